"""Camera intrinsics from photos of a ChArUco board (OpenCV's CharucoDetector + calibrateCamera).

A ChArUco board is a chessboard whose white squares carry ArUco markers: the markers say which
chessboard corner is which, so a partly seen board still gives identified corners, and the
chessboard corners (saddle points) are located more precisely than marker corners. Each photo
gives its identified corners; ``cv2.calibrateCamera`` fits the matrix and the five distortion
coefficients k1 k2 p1 p2 k3 to all of them (k3 is held at 0 unless ``fit_k3``: with a handful of
photos it only absorbs noise).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobipulator.errors import InvalidValueError
from mobipulator.perception import _cv
from mobipulator.perception.io import MAX_IMAGE_PIXELS
from mobipulator.perception.layout import FAMILIES, CameraIntrinsics

MIN_CORNERS = 8
MIN_VIEWS = 3
#: A fit is believed only with fx / width and fy / width in this range (a 180-degree fisheye
#: is about 0.3, a long telephoto lens under 20) and fx / fy within 20 % of 1.
FOCAL_PER_WIDTH_RANGE = (0.1, 20.0)
MAX_ASPECT_DEVIATION = 0.2
#: |k1|, |k2|, |k3| of a believable fit (strong wide-angle lenses stay under 5).
MAX_FITTED_RADIAL = 20.0
#: RMS reprojection error [px] of a believable fit.
MAX_RMS_PX = 5.0


@dataclass(frozen=True)
class CharucoBoardSpec:
    """A ChArUco board.

    Attributes:
        squares: (columns, rows) of chessboard squares.
        square: [m] side of a chessboard square as printed.
        marker: [m] side of a marker (smaller than ``square``).
        dictionary: an OpenCV ArUco dictionary name or an AprilTag family (:data:`FAMILIES`).
    """

    squares: tuple[int, int] = (7, 5)
    square: float = 0.04
    marker: float = 0.03
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self) -> None:
        cols, rows = self.squares
        if cols < 3 or rows < 3 or cols > 40 or rows > 40:
            raise InvalidValueError("--squares", f"{cols}x{rows}", "3x3 to 40x40 squares")
        if not 0 < self.marker < self.square:
            raise InvalidValueError(
                "--marker", self.marker, f"a size > 0 and < the square ({self.square} m)"
            )
        if not isinstance(self.dictionary, str) or self.dictionary not in FAMILIES:
            raise InvalidValueError("--dictionary", self.dictionary, f"one of {sorted(FAMILIES)}")
        # A ChArUco board puts one marker on every other square, each with its own id:
        # OpenCV refuses (cv2.error) a board with more markers than the dictionary has ids.
        count = FAMILIES[self.dictionary].count
        if self.markers > count:
            raise InvalidValueError(
                "--squares",
                f"{cols}x{rows}",
                f"a board of at most {count} markers with {self.dictionary} (this one needs "
                f"{self.markers}: fewer squares, or a dictionary with more ids)",
            )

    @property
    def markers(self) -> int:
        """Markers on the board: one on every other square."""
        return self.squares[0] * self.squares[1] // 2

    def check_image(self, px_per_square: int, margin_squares: float = 0.5) -> None:
        """Refuse an :meth:`image` of more than MAX_IMAGE_PIXELS (what ``track`` would read)."""
        cols, rows = self.squares
        # OpenCV asserts (cv2.error) when a marker has fewer pixels than cells with borders.
        cells = FAMILIES[self.dictionary].cells
        least = math.ceil((cells + 2) * self.square / self.marker) + 1
        if px_per_square < least:
            raise InvalidValueError(
                "--px-per-square",
                px_per_square,
                f"at least {least} pixels a square ({self.dictionary} markers of "
                f"{self.marker * 1000:g} mm on {self.square * 1000:g} mm squares need "
                f"{cells + 2} pixels across)",
            )
        m = round(margin_squares * px_per_square)
        w, h = cols * px_per_square + 2 * m, rows * px_per_square + 2 * m
        if w * h > MAX_IMAGE_PIXELS:
            raise InvalidValueError(
                "--px-per-square",
                px_per_square,
                f"a board image of at most {MAX_IMAGE_PIXELS / 1e6:.0f} megapixels (this one "
                f"is {w} x {h})",
            )

    def board(self) -> Any:
        """The ``cv2.aruco.CharucoBoard``."""
        cv2 = _cv.cv2()
        info = FAMILIES[self.dictionary]
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, info.opencv_name))
        return cv2.aruco.CharucoBoard(self.squares, self.square, self.marker, dictionary)

    def image(self, px_per_square: int = 100, margin_squares: float = 0.5) -> np.ndarray:
        """The board as a grey image, ``px_per_square`` pixels a square, with a white margin."""
        self.check_image(px_per_square, margin_squares)
        cols, rows = self.squares
        m = round(margin_squares * px_per_square)
        size = (cols * px_per_square + 2 * m, rows * px_per_square + 2 * m)
        img: np.ndarray = self.board().generateImage(size, marginSize=m, borderBits=1)
        return img


@dataclass(frozen=True)
class CalibrationResult:
    """What calibration found.

    Attributes:
        intrinsics: the fitted camera.
        rms_px: [px] RMS reprojection error over every corner used.
        used: indices of the images that gave at least MIN_CORNERS corners.
        skipped: indices of the others (board not found or too little of it).
        duplicates: (index, index of the first copy) of photos identical to an earlier one
            (the same photo twice adds no view: it only makes the fit look better than it is).
    """

    intrinsics: CameraIntrinsics
    rms_px: float
    used: tuple[int, ...]
    skipped: tuple[int, ...] = field(default_factory=tuple)
    duplicates: tuple[tuple[int, int], ...] = field(default_factory=tuple)


def calibrate(
    images: Iterable[np.ndarray], spec: CharucoBoardSpec, fit_k3: bool = False
) -> CalibrationResult:
    """Fit intrinsics to photos (grey or BGR, all the same size) of the board ``spec``.

    The photos are read one at a time (a generator is fine). Identical photos count once. The
    fit is refused unless it is believable (see :func:`check_fit`): the same scene photographed
    three times gives fx = 1e11 px, which no lens has.

    Raises:
        InvalidValueError: images of different sizes, fewer than MIN_VIEWS distinct usable
            photos, or a fit the photos do not determine.
    """
    cv2 = _cv.cv2()
    board = spec.board()
    views = _board_views(images, board)
    if len(views.used) < MIN_VIEWS or views.size is None:
        raise InvalidValueError(
            "images",
            f"{len(views.used)} of {views.count} with the board found"
            + (f", {len(views.duplicates)} duplicates" if views.duplicates else ""),
            f"at least {MIN_VIEWS} photos showing {MIN_CORNERS}+ corners of a "
            f"{spec.squares[0]}x{spec.squares[1]} {spec.dictionary} ChArUco board",
        )
    flags = 0 if fit_k3 else cv2.CALIB_FIX_K3
    rms, K, dist, _r, _t = cv2.calibrateCamera(
        views.obj_points, views.img_points, views.size, None, None, flags=flags
    )
    dist5 = np.zeros(5)
    d = np.asarray(dist, dtype=float).ravel()
    dist5[: min(5, d.size)] = d[:5]
    intr = CameraIntrinsics(views.size, np.asarray(K, dtype=float), dist5)
    check_fit(intr, float(rms), len(views.used))
    return CalibrationResult(
        intr, float(rms), tuple(views.used), tuple(views.skipped), tuple(views.duplicates)
    )


@dataclass
class _BoardViews:
    """The board's corners found in a stream of photos.

    Attributes:
        obj_points, img_points: per used photo, the corners on the board (M, 1, 3) [m] and in
            the image (M, 1, 2) [px], float32 as OpenCV's calibration takes them.
        used, skipped: indices of the photos with at least MIN_CORNERS corners, and without.
        duplicates: (index, index of the identical photo seen first).
        size: (width, height) [px] of the photos, None before the first.
        count: photos read.
    """

    obj_points: list[np.ndarray] = field(default_factory=list)
    img_points: list[np.ndarray] = field(default_factory=list)
    used: list[int] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    duplicates: list[tuple[int, int]] = field(default_factory=list)
    size: tuple[int, int] | None = None
    count: int = 0


def _board_views(images: Iterable[np.ndarray], board: Any) -> _BoardViews:
    """The corners of the OpenCV ChArUco ``board`` in each of ``images``, read one at a time;
    an identical photo counts once, a photo of another size than the first is refused."""
    from mobipulator.perception.detect import native_image, to_gray

    cv2 = _cv.cv2()
    detector = cv2.aruco.CharucoDetector(board)
    views = _BoardViews()
    seen: dict[bytes, int] = {}
    for k, image in enumerate(images):
        views.count += 1
        gray = native_image(to_gray(image))
        digest = hashlib.sha256(gray.tobytes()).digest()
        if digest in seen:
            views.duplicates.append((k, seen[digest]))
            continue
        seen[digest] = k
        h, w = gray.shape[:2]
        if views.size is None:
            views.size = (w, h)
        elif views.size != (w, h):
            raise InvalidValueError(
                f"image {k} size", [w, h], f"the size of the first image {list(views.size)}"
            )
        corners, ids, _mc, _mi = detector.detectBoard(gray)
        if ids is None or len(ids) < MIN_CORNERS:
            views.skipped.append(k)
            continue
        obj, img = board.matchImagePoints(corners, ids)
        views.obj_points.append(np.asarray(obj, dtype=np.float32).reshape(-1, 1, 3))
        views.img_points.append(np.asarray(img, dtype=np.float32).reshape(-1, 1, 2))
        views.used.append(k)
    return views


def check_fit(intr: CameraIntrinsics, rms_px: float, views: int) -> None:
    """Refuse a fit the photos do not determine, before it is written into a layout.

    Photos of the board from (nearly) one pose leave focal length and distortion free: the
    solver then returns huge numbers (fx = 1.36e11, k2 = 17520) with a small RMS. A fit is
    kept when it is finite, believable (:data:`FOCAL_PER_WIDTH_RANGE`,
    :data:`MAX_ASPECT_DEVIATION`, :data:`MAX_FITTED_RADIAL`, :data:`MAX_RMS_PX`) and a camera
    table the layout reader accepts.
    """
    K, d = intr.matrix, intr.distortion
    w = intr.size[0]
    lo, hi = FOCAL_PER_WIDTH_RANGE
    fx, fy = float(K[0, 0]), float(K[1, 1])
    believable = (
        bool(np.all(np.isfinite(K)) and np.all(np.isfinite(d)) and np.isfinite(rms_px))
        and lo * w <= fx <= hi * w
        and lo * w <= fy <= hi * w
        and abs(fx / fy - 1.0) <= MAX_ASPECT_DEVIATION
        and bool(np.all(np.abs(d[[0, 1, 4]]) <= MAX_FITTED_RADIAL))
        and rms_px <= MAX_RMS_PX
    )
    shown = f"fx {fx:.4g} fy {fy:.4g} px, k1 {d[0]:.4g} k2 {d[1]:.4g}, RMS {rms_px:.3g} px"
    if not believable:
        raise InvalidValueError(
            "images",
            f"{views} photos giving {shown} for a {w} px wide image",
            "photos of the board from different angles and distances, filling different "
            "parts of the image (these do not determine the camera)",
        )
    table = {
        "size": list(intr.size),
        "matrix": K.tolist(),
        "distortion": d.tolist(),
    }
    _check_loadable(table, shown)


def _check_loadable(table: dict[str, Any], shown: str) -> None:
    """The fitted camera must be one ``load_layout`` reads back."""
    from mobipulator.perception.layout import camera_from_dict

    try:
        camera_from_dict(table, "calibration")
    except InvalidValueError as exc:
        raise InvalidValueError(
            "images", shown, f"a fit the layout accepts ({exc.field}: {exc.accepted})"
        ) from None
