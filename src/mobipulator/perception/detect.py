"""Tag detection: OpenCV's ArucoDetector or pupil-apriltags, corners in one order.

Both detectors return :class:`Detection` objects with corners top-left, top-right, bottom-right,
bottom-left of the printed tag (OpenCV's order, the layout's). The AprilTag library reports
them in another order (TOOLCHAIN-NOTES.md); :func:`APRILTAG_TO_OPENCV` reindexes them. OpenCV 5
dropped ``cv2.aruco.detectMarkers``: only the ``ArucoDetector`` object is used.

``benchmarks/camera.py`` measures both on the synthetic camera; OpenCV is the default (see
BENCHMARKS.md for the numbers behind the choice).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from mobipulator.errors import InvalidValueError
from mobipulator.perception import _cv
from mobipulator.perception.layout import FAMILIES, Family
from mobipulator.se2 import FloatArray

# pupil-apriltags' corners[[1, 0, 3, 2]] are TL, TR, BR, BL; its pixel centres sit at
# half-integers, OpenCV's at integers (the tests check both against rendered truth).
APRILTAG_TO_OPENCV = [1, 0, 3, 2]
APRILTAG_PIXEL_OFFSET = -0.5

DETECTORS = ("opencv", "apriltag")


@dataclass(frozen=True)
class Detection:
    """One tag seen in an image.

    Attributes:
        id: the tag's id in its family.
        corners_px: (4, 2) [px] top-left, top-right, bottom-right, bottom-left of the printed tag.
    """

    id: int
    corners_px: FloatArray

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "corners_px": np.round(self.corners_px, 3).tolist()}


class Detector(Protocol):
    """Finds tags in a grey image (uint8, H x W)."""

    def detect(self, gray: np.ndarray) -> list[Detection]: ...


class OpenCVDetector:
    """``cv2.aruco.ArucoDetector`` with corner refinement, adapting to the tags' size.

    OpenCV thresholds the image adaptively once per window size (3, 13, 23 px by default),
    which is most of its time. After a frame, the detector keeps one window, about 2.5 cells of
    the tags it saw (an odd number of pixels in 5..45), and uses only that on the next frame; a
    frame where it finds fewer tags than the frame before is detected again with every window.
    A fixed camera therefore costs one thresholding pass a frame; set ``adapt=False`` for
    images that have nothing to do with each other.

    Args:
        family: tag family (a key of :data:`FAMILIES`).
        refinement: ``"edges"`` (the default: OpenCV's contour refinement, then every side
            refitted by :func:`refine_edges`), or one of OpenCV's own: ``"subpix"``,
            ``"contour"``, ``"apriltag"``, ``"none"``.
        adapt: keep one threshold window from frame to frame (see above).
    """

    REFINEMENTS = ("edges", "subpix", "contour", "apriltag", "none")

    def __init__(self, family: str, refinement: str = "edges", adapt: bool = True) -> None:
        cv2 = _cv.cv2()
        if refinement not in self.REFINEMENTS:
            raise InvalidValueError("refinement", refinement, f"one of {list(self.REFINEMENTS)}")
        info = _family(family)
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, info.opencv_name))
        params = cv2.aruco.DetectorParameters()
        self._edges = refinement == "edges"
        self._cells = info.cells
        params.cornerRefinementMethod = {
            "edges": cv2.aruco.CORNER_REFINE_CONTOUR,
            "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
            "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
            "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
            "none": cv2.aruco.CORNER_REFINE_NONE,
        }[refinement]
        if refinement == "subpix":
            params.cornerRefinementWinSize = 3
            params.cornerRefinementMaxIterations = 50
            params.cornerRefinementMinAccuracy = 0.01
        self._params = params
        self._detector = cv2.aruco.ArucoDetector(dictionary, params)
        self._fast = cv2.aruco.ArucoDetector(dictionary, params) if adapt else None
        self._adapt = adapt
        self.window_px: int | None = None  # the kept threshold window, once one is known
        self._last_count = 0

    def detect(self, gray: np.ndarray) -> list[Detection]:
        gray = native_image(gray)
        found: list[Detection] | None = None
        if self._fast is not None and self.window_px is not None:
            found = self._run(self._fast, gray)
            if len(found) < self._last_count:
                found = None  # lost a tag: look again with every window
        if found is None:
            found = self._run(self._detector, gray)
        self._last_count = len(found)
        if self._adapt and found:
            self._keep_window(found)
        if self._edges:
            found = refine_edges(gray, found, self._cells)
        return found

    def _run(self, detector: Any, gray: np.ndarray) -> list[Detection]:
        corners, ids, _rejected = detector.detectMarkers(gray)
        if ids is None:
            return []
        return [
            Detection(int(i), np.asarray(c, dtype=float).reshape(4, 2))
            for c, i in zip(corners, ids.ravel(), strict=True)
        ]

    def _keep_window(self, found: list[Detection]) -> None:
        sides = [
            float(np.mean(np.linalg.norm(d.corners_px - np.roll(d.corners_px, -1, 0), axis=1)))
            for d in found
        ]
        cell = float(np.median(sides)) / self._cells
        window = int(np.clip(round(2.5 * cell), 5, 45)) | 1
        if window != self.window_px and self._fast is not None:
            p = self._params
            p.adaptiveThreshWinSizeMin = window
            p.adaptiveThreshWinSizeMax = window
            self._fast.setDetectorParameters(p)
            self.window_px = window


class AprilTagDetector:
    """pupil-apriltags' detector (AprilTag 3), corners reindexed to OpenCV's order.

    Args:
        family: an AprilTag family (``tag36h11``, ...).
        decimate: ``quad_decimate``: detect quads on an image this many times smaller (faster,
            corners are then refined on the full image).
        threads: worker threads of the library.
    """

    def __init__(self, family: str, decimate: float = 2.0, threads: int = 1) -> None:
        info = _family(family)
        if info.apriltag_name is None:
            accepted = sorted(k for k, f in FAMILIES.items() if f.apriltag_name)
            raise InvalidValueError(
                "markers.family", family, f"an AprilTag family for this detector: {accepted}"
            )
        lib = _cv.pupil_apriltags()
        self._detector = lib.Detector(
            families=info.apriltag_name, nthreads=threads, quad_decimate=decimate
        )
        self._count = info.count
        # pupil-apriltags 1.0.4 frees the tag family before the detector, whose destructor then
        # writes into the freed family (heap corruption, an abort at exit). Detaching the
        # families first makes its own clean-up safe.
        weakref.finalize(
            self,
            self._detector.libc.apriltag_detector_clear_families,
            self._detector.tag_detector_ptr,
        )

    def detect(self, gray: np.ndarray) -> list[Detection]:
        found = self._detector.detect(native_image(gray))
        return [
            Detection(
                int(d.tag_id),
                np.asarray(d.corners, dtype=float)[APRILTAG_TO_OPENCV] + APRILTAG_PIXEL_OFFSET,
            )
            for d in found
            if d.hamming == 0 and 0 <= d.tag_id < self._count
        ]


def make_detector(name: str, family: str) -> Detector:
    """A detector by name: ``"opencv"`` or ``"apriltag"``."""
    if name == "opencv":
        return OpenCVDetector(family)
    if name == "apriltag":
        return AprilTagDetector(family)
    raise InvalidValueError("detector", name, f"one of {list(DETECTORS)}")


def _family(name: str) -> Family:
    if name not in FAMILIES:
        raise InvalidValueError("markers.family", name, f"one of {sorted(FAMILIES)}")
    return FAMILIES[name]


def native_image(gray: np.ndarray) -> np.ndarray:
    """``gray`` as the native detectors require it, or an InvalidValueError.

    pupil-apriltags' C code reads out of bounds (SIGSEGV, no message) on an image with a side
    of a few pixels, and both libraries want one contiguous uint8 plane: checked here, at the
    one door to the native code, whatever the frame came from (a file, a video, a device).
    """
    from mobipulator.perception.io import check_image_size

    img = np.asarray(gray)
    if img.ndim != 2:
        raise InvalidValueError("image", list(img.shape), "a grey image (height, width)")
    check_image_size(
        int(img.shape[1]), int(img.shape[0]), "image", f"{img.shape[1]} x {img.shape[0]}"
    )
    return np.ascontiguousarray(img, dtype=np.uint8)


def to_gray(image: np.ndarray) -> np.ndarray:
    """A uint8 grey image from a grey or BGR(A) image (other dtypes clipped to 0..255)."""
    img = np.asarray(image)
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (1, 3, 4)):
        raise InvalidValueError(
            "image", list(img.shape), "a grey (height, width) or BGR(A) (height, width, 3|4) image"
        )
    if img.dtype != np.uint8:  # before cvtColor, which takes only 8-bit, 16-bit or float32
        img = np.clip(np.nan_to_num(img.astype(float)), 0, 255).astype(np.uint8)
    if img.ndim == 3:
        if img.shape[2] == 1:
            return np.ascontiguousarray(img[..., 0])
        cv2 = _cv.cv2()
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code)
    return img


def refine_edges(
    gray: np.ndarray, detections: list[Detection], cells: int, samples: int = 12
) -> list[Detection]:
    """Each tag's corners as the intersections of its four outer edges, each edge a straight
    line fitted to where intensity profiles across it pass half-way between dark and light.

    Why: OpenCV's contour corners lie on the thresholded black pixels, up to ~1 px inside the
    square, so every tag looks smaller than it is and the desk's corners misfit by ~1 px. The
    half-way point of a blurred step is the step's true position whatever the blur (for a
    symmetric blur) and the threshold. Profiles (bicubic, 0.25 px steps) run across each side
    at ``samples`` places between 20 % and 80 % of its length, reaching half a cell either way
    (the white quiet zone outside, the black border cell inside; the data cells stay out). A tag
    with a side of fewer than 4 clear profiles (contrast < 20 grey levels), or whose corners
    would move by more than 3 px, keeps the detector's corners. All tags are done at once.
    """
    if not detections:
        return []
    c = np.stack([d.corners_px for d in detections])  # (T, 4, 2)
    prof, profiles = _side_profiles(gray, c, cells, samples)
    off, ok = _edge_offsets(prof, profiles)
    # edge points and a total-least-squares line per side (weights: the clear profiles)
    p = profiles.base + off[..., None] * profiles.normal[:, :, None, :]  # (T, 4, S, 2)
    centre, u, count = _side_lines(p, ok)
    corners, det = _side_intersections(centre, u)
    out = []
    for i, det_i in enumerate(detections):
        good = (
            np.all(count[i] >= 4)
            and np.all(np.abs(det[i]) > 1e-6)
            and np.all(np.isfinite(corners[i]))
            and np.max(np.linalg.norm(corners[i] - c[i], axis=1)) <= 3.0
        )
        out.append(Detection(det_i.id, corners[i]) if good else det_i)
    return out


#: Spacing [px] of the samples along an edge profile at its longest reach (5 px).
_PROFILE_STEP_PX = 0.25


@dataclass(frozen=True)
class _Profiles:
    """Where :func:`refine_edges` samples across the sides of T tags, S places a side.

    Attributes:
        base: (T, 4, S, 2) [px] the profiles' centres on each side (side i from corner i to
            corner i + 1).
        normal: (T, 4, 2) unit vector across each side.
        unit: (K,) [px] the sample offsets along a profile for a reach of 5 px.
        scale: (T,) each tag's reach over 5 px (the offsets of tag t are ``unit * scale[t]``).
    """

    base: FloatArray
    normal: FloatArray
    unit: np.ndarray
    scale: FloatArray


def _side_profiles(
    gray: np.ndarray, c: FloatArray, cells: int, samples: int
) -> tuple[FloatArray, _Profiles]:
    """Grey levels (T * 4 * S, K) along profiles across each side of the tags whose corners
    are ``c`` (T, 4, 2) [px], sampled bicubically, reaching half a cell (1.5 to 5 px) either
    way; and where they were taken."""
    cv2 = _cv.cv2()
    step = _PROFILE_STEP_PX
    ends = np.roll(c, -1, axis=1)
    side = np.linalg.norm(ends - c, axis=2)  # (T, 4)
    d = (ends - c) / side[..., None]
    n = np.stack([-d[..., 1], d[..., 0]], axis=-1)  # across each side
    reach = np.clip(0.5 * side.mean(axis=1) / cells, 1.5, 5.0)  # (T,)
    k_max = int(np.ceil(5.0 / step))
    unit = np.arange(-k_max, k_max + 1) * step  # offsets, scaled per tag below
    scale = reach / 5.0
    offsets = unit[None, :] * scale[:, None]  # (T, K)
    t = np.linspace(0.2, 0.8, samples)
    base = c[:, :, None, :] + t[None, None, :, None] * (ends - c)[:, :, None, :]  # (T, 4, S, 2)
    pts = base[:, :, :, None, :] + offsets[:, None, None, :, None] * n[:, :, None, None, :]
    T = len(c)
    flat = pts.reshape(T * 4 * samples, len(unit), 2).astype(np.float32)
    prof = cv2.remap(
        np.asarray(gray, dtype=np.float32),
        np.ascontiguousarray(flat[..., 0]),
        np.ascontiguousarray(flat[..., 1]),
        cv2.INTER_CUBIC,
        borderMode=cv2.BORDER_REPLICATE,
    ).astype(float)
    return prof, _Profiles(base, n, unit, scale)


def _edge_offsets(prof: FloatArray, profiles: _Profiles) -> tuple[FloatArray, np.ndarray]:
    """Where each profile of ``prof`` (T * 4 * S, K) first passes half-way between its darkest
    and lightest sample: the offset (T, 4, S) [px] from the side along its normal (linear
    between samples), and whether the profile is clear (a rise of more than 20 grey levels)."""
    unit, scale = profiles.unit, profiles.scale
    T, _, samples, _ = profiles.base.shape
    lo, hi = prof.min(axis=1), prof.max(axis=1)
    mid = 0.5 * (lo + hi)
    # dark (the tag) at one end, light (the quiet zone) at the other: first crossing of mid
    rising = np.sign(prof[:, -1] - prof[:, 0])
    above = (prof - mid[:, None]) * rising[:, None] > 0
    first = np.argmax(above, axis=1)
    k = np.clip(first, 1, len(unit) - 1)
    rows = np.arange(len(prof))
    p0, p1 = prof[rows, k - 1], prof[rows, k]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(p1 != p0, (mid - p0) / (p1 - p0), 0.5)
    step_t = np.repeat(_PROFILE_STEP_PX * scale, 4 * samples)
    off = unit[k - 1] * np.repeat(scale, 4 * samples) + step_t * np.clip(frac, 0.0, 1.0)
    ok = (first > 0) & (hi - lo > 20.0) & (rising != 0)
    return off.reshape(T, 4, samples), ok.reshape(T, 4, samples)


def _side_lines(p: FloatArray, ok: np.ndarray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A total-least-squares line through each side's edge points ``p`` (T, 4, S, 2) [px],
    those where ``ok`` only: its centroid (T, 4, 2) [px], its unit direction (T, 4, 2) and
    the points it was fitted to (T, 4)."""
    w = ok.astype(float)
    count = w.sum(axis=2)  # (T, 4)
    centre = (p * w[..., None]).sum(axis=2) / np.maximum(count, 1.0)[..., None]
    q = (p - centre[:, :, None, :]) * np.sqrt(w)[..., None]
    cov = np.einsum("tesi,tesj->teij", q, q)
    _, vecs = np.linalg.eigh(cov)
    u = vecs[..., :, 1]  # (T, 4, 2) direction of each side (largest eigenvalue)
    return centre, u, count


def _side_intersections(centre: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Corner i (T, 4, 2) [px] where the line of side i - 1 meets that of side i (lines through
    ``centre`` along ``u``, both (T, 4, 2)), and the determinant (T, 4) of each pair's
    directions (near 0: parallel, no corner)."""
    p_prev, u_prev = np.roll(centre, 1, axis=1), np.roll(u, 1, axis=1)
    det = u_prev[..., 0] * (-u[..., 1]) - (-u[..., 0]) * u_prev[..., 1]
    rhs = centre - p_prev
    with np.errstate(divide="ignore", invalid="ignore"):
        s_prev = (rhs[..., 0] * (-u[..., 1]) - (-u[..., 0]) * rhs[..., 1]) / det
    return p_prev + s_prev[..., None] * u_prev, det
