"""OpenCV, imported when a camera feature first needs it: the core install has no OpenCV."""

from __future__ import annotations

import os
from types import ModuleType

from mobipulator.errors import MissingDependencyError

_INSTALL = "pip install 'mobipulator[camera]'"


def cv2() -> ModuleType:
    """The ``cv2`` module, or a MissingDependencyError saying how to install it.

    OpenCV's and FFmpeg's own console logging is turned down to errors-never: a missing device
    or a broken video is reported once, by our error, as one line.
    """
    os.environ.setdefault("OPENCV_LOG_LEVEL", "SILENT")
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    os.environ.setdefault("OPENCV_VIDEOIO_DEBUG", "0")
    try:
        import cv2 as module
    except ImportError as exc:
        raise MissingDependencyError(
            f"the camera features need OpenCV, which is not installed ({exc}): {_INSTALL}"
        ) from None
    return module


def pupil_apriltags() -> ModuleType:
    """The ``pupil_apriltags`` module, or a MissingDependencyError."""
    try:
        import pupil_apriltags as module
    except ImportError as exc:
        raise MissingDependencyError(
            f"the apriltag detector needs pupil-apriltags, which is not installed ({exc}): "
            f"{_INSTALL}"
        ) from None
    return module
