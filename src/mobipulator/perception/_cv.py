"""OpenCV, imported when a camera feature first needs it: the core install has no OpenCV."""

from __future__ import annotations

from types import ModuleType

from mobipulator.errors import MissingDependencyError

_INSTALL = "pip install 'mobipulator[camera]'"


def cv2() -> ModuleType:
    """The ``cv2`` module, or a MissingDependencyError saying how to install it."""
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
