"""OpenCV, imported when a camera feature first needs it: the core install has no OpenCV."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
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


@contextlib.contextmanager
def quiet_stderr() -> Iterator[None]:
    """Send what native code prints on file descriptor 2 (``libpng error: ...``, FFmpeg's
    notes) to /dev/null for the duration: the command's own error says it, in one line.

    Python's ``sys.stderr`` is flushed first and keeps working; only the descriptor is
    swapped, and put back even on an exception.
    """
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield  # no descriptor 2 to protect
        return
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, 2)
        finally:
            os.close(devnull)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
