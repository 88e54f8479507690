"""Camera intrinsics from photos of a ChArUco board (OpenCV's CharucoDetector + calibrateCamera).

A ChArUco board is a chessboard whose white squares carry ArUco markers: the markers say which
chessboard corner is which, so a partly seen board still gives identified corners, and the
chessboard corners (saddle points) are located more precisely than marker corners. Each photo
gives its identified corners; ``cv2.calibrateCamera`` fits the matrix and the five distortion
coefficients k1 k2 p1 p2 k3 to all of them (k3 is held at 0 unless ``fit_k3``: with a handful of
photos it only absorbs noise).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobipulator.errors import InvalidValueError
from mobipulator.perception import _cv
from mobipulator.perception.layout import FAMILIES, CameraIntrinsics

MIN_CORNERS = 8
MIN_VIEWS = 3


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
        if cols < 3 or rows < 3:
            raise InvalidValueError("--squares", f"{cols}x{rows}", "at least 3x3 squares")
        if not 0 < self.marker < self.square:
            raise InvalidValueError(
                "--marker", self.marker, f"a size > 0 and < the square ({self.square} m)"
            )
        if self.dictionary not in FAMILIES:
            raise InvalidValueError("--dictionary", self.dictionary, f"one of {sorted(FAMILIES)}")

    def board(self) -> Any:
        """The ``cv2.aruco.CharucoBoard``."""
        cv2 = _cv.cv2()
        info = FAMILIES[self.dictionary]
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, info.opencv_name))
        return cv2.aruco.CharucoBoard(self.squares, self.square, self.marker, dictionary)

    def image(self, px_per_square: int = 100, margin_squares: float = 0.5) -> np.ndarray:
        """The board as a grey image, ``px_per_square`` pixels a square, with a white margin."""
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
    """

    intrinsics: CameraIntrinsics
    rms_px: float
    used: tuple[int, ...]
    skipped: tuple[int, ...] = field(default_factory=tuple)


def calibrate(
    images: Sequence[np.ndarray], spec: CharucoBoardSpec, fit_k3: bool = False
) -> CalibrationResult:
    """Fit intrinsics to photos (grey or BGR, all the same size) of the board ``spec``.

    Raises:
        InvalidValueError: images of different sizes, or fewer than MIN_VIEWS usable photos.
    """
    cv2 = _cv.cv2()
    from mobipulator.perception.detect import to_gray

    board = spec.board()
    detector = cv2.aruco.CharucoDetector(board)
    obj_points, img_points, used, skipped = [], [], [], []
    size: tuple[int, int] | None = None
    for k, image in enumerate(images):
        gray = to_gray(image)
        h, w = gray.shape[:2]
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise InvalidValueError(
                f"image {k} size", [w, h], f"the size of the first image {list(size)}"
            )
        corners, ids, _mc, _mi = detector.detectBoard(gray)
        if ids is None or len(ids) < MIN_CORNERS:
            skipped.append(k)
            continue
        obj, img = board.matchImagePoints(corners, ids)
        obj_points.append(np.asarray(obj, dtype=np.float32).reshape(-1, 1, 3))
        img_points.append(np.asarray(img, dtype=np.float32).reshape(-1, 1, 2))
        used.append(k)
    if len(used) < MIN_VIEWS or size is None:
        raise InvalidValueError(
            "images",
            f"{len(used)} of {len(images)} with the board found",
            f"at least {MIN_VIEWS} photos showing {MIN_CORNERS}+ corners of a "
            f"{spec.squares[0]}x{spec.squares[1]} {spec.dictionary} ChArUco board",
        )
    flags = 0 if fit_k3 else cv2.CALIB_FIX_K3
    rms, K, dist, _r, _t = cv2.calibrateCamera(
        obj_points, img_points, size, None, None, flags=flags
    )
    dist5 = np.zeros(5)
    d = np.asarray(dist, dtype=float).ravel()
    dist5[: min(5, d.size)] = d[:5]
    intr = CameraIntrinsics(size, np.asarray(K, dtype=float), dist5)
    return CalibrationResult(intr, float(rms), tuple(used), tuple(skipped))
