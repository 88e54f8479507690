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
    """``cv2.aruco.ArucoDetector`` with corner refinement.

    Args:
        family: tag family (a key of :data:`FAMILIES`).
        refinement: ``"edges"`` (the default: OpenCV's contour refinement, then every side
            refitted by :func:`refine_edges`), or one of OpenCV's own: ``"subpix"``,
            ``"contour"``, ``"apriltag"``, ``"none"``.
    """

    REFINEMENTS = ("edges", "subpix", "contour", "apriltag", "none")

    def __init__(self, family: str, refinement: str = "edges") -> None:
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
        self._detector = cv2.aruco.ArucoDetector(dictionary, params)

    def detect(self, gray: np.ndarray) -> list[Detection]:
        corners, ids, _rejected = self._detector.detectMarkers(gray)
        if ids is None:
            return []
        found = [
            Detection(int(i), np.asarray(c, dtype=float).reshape(4, 2))
            for c, i in zip(corners, ids.ravel(), strict=True)
        ]
        if self._edges:
            found = [refine_edges(gray, d, self._cells) for d in found]
        return found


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
        found = self._detector.detect(np.ascontiguousarray(gray, dtype=np.uint8))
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


def to_gray(image: np.ndarray) -> np.ndarray:
    """A uint8 grey image from a grey or BGR(A) image."""
    img = np.asarray(image)
    if img.ndim == 3:
        cv2 = _cv.cv2()
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code)
    if img.dtype != np.uint8:
        img = np.clip(img, 0, 255).astype(np.uint8)
    return img


def refine_edges(
    gray: np.ndarray, detection: Detection, cells: int, samples: int = 12
) -> Detection:
    """The tag's corners as the intersections of its four outer edges, each edge a straight line
    fitted to where intensity profiles across it pass half-way between dark and light.

    Why: OpenCV's contour corners lie on the thresholded black pixels, up to ~1 px inside the
    square, so every tag looks smaller than it is and the desk's corners misfit by ~1 px. The
    half-way point of a blurred step is the step's true position whatever the blur (for a
    symmetric blur) and the threshold. Profiles (bicubic, 0.25 px steps) run across each side
    at ``samples`` places between 20 % and 80 % of its length, reaching half a cell either way
    (the white quiet zone outside, the black border cell inside; the data cells stay out). A
    side with fewer than 4 clear profiles (contrast < 20 grey levels), or corners that move by
    more than 3 px, keeps the detector's corners.
    """
    cv2 = _cv.cv2()
    c = detection.corners_px
    side = float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))
    reach = float(np.clip(0.5 * side / cells, 1.5, 5.0))
    step = 0.25
    offsets = np.arange(-reach, reach + 1e-9, step)
    t = np.linspace(0.2, 0.8, samples)
    ends = np.roll(c, -1, axis=0)
    d = (ends - c) / np.linalg.norm(ends - c, axis=1, keepdims=True)  # (4, 2) along each side
    n = np.column_stack([-d[:, 1], d[:, 0]])  # (4, 2) across it
    base = c[:, None, :] + t[None, :, None] * (ends - c)[:, None, :]  # (4, S, 2)
    pts = base[:, :, None, :] + offsets[None, None, :, None] * n[:, None, None, :]  # (4, S, K, 2)
    flat = pts.reshape(4 * samples, len(offsets), 2).astype(np.float32)
    prof = cv2.remap(
        np.asarray(gray, dtype=np.float32),
        np.ascontiguousarray(flat[..., 0]),
        np.ascontiguousarray(flat[..., 1]),
        cv2.INTER_CUBIC,
        borderMode=cv2.BORDER_REPLICATE,
    ).astype(float)
    lo, hi = prof.min(axis=1), prof.max(axis=1)
    mid = 0.5 * (lo + hi)
    # dark (the tag) on one end, light (the quiet zone) on the other: first crossing of mid
    rising = np.sign(prof[:, -1] - prof[:, 0])
    above = (prof - mid[:, None]) * rising[:, None] > 0
    k = np.clip(np.argmax(above, axis=1), 1, len(offsets) - 1)
    rows = np.arange(len(prof))
    p0, p1 = prof[rows, k - 1], prof[rows, k]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(p1 != p0, (mid - p0) / (p1 - p0), 0.5)
    off = offsets[k - 1] + step * np.clip(frac, 0.0, 1.0)
    ok = (np.argmax(above, axis=1) > 0) & (hi - lo > 20.0) & (rising != 0)
    off, ok = off.reshape(4, samples), ok.reshape(4, samples)
    lines = []
    for i in range(4):
        if ok[i].sum() < 4:
            return detection
        p = base[i][ok[i]] + off[i][ok[i], None] * n[i]
        centre = p.mean(axis=0)
        _, _, vt = np.linalg.svd(p - centre)
        lines.append((centre, vt[0]))
    corners = np.empty((4, 2))
    for i in range(4):
        (p, u), (q, v) = lines[(i - 1) % 4], lines[i]
        m = np.array([[u[0], -v[0]], [u[1], -v[1]]])
        if abs(np.linalg.det(m)) < 1e-6:
            return detection
        corners[i] = p + np.linalg.solve(m, q - p)[0] * u
    if np.max(np.linalg.norm(corners - c, axis=1)) > 3.0:
        return detection
    return Detection(detection.id, corners)
