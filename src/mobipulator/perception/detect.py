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
        refinement: ``"subpix"``, ``"contour"``, ``"apriltag"`` or ``"none"``.
    """

    REFINEMENTS = ("subpix", "contour", "apriltag", "none")

    def __init__(self, family: str, refinement: str = "contour") -> None:
        cv2 = _cv.cv2()
        if refinement not in self.REFINEMENTS:
            raise InvalidValueError("refinement", refinement, f"one of {list(self.REFINEMENTS)}")
        info = _family(family)
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, info.opencv_name))
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = {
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
        return [
            Detection(int(i), np.asarray(c, dtype=float).reshape(4, 2))
            for c, i in zip(corners, ids.ravel(), strict=True)
        ]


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
