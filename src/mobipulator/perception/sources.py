"""Where frames come from: an image file, a video file or a V4L2 device (OpenCV's VideoCapture).

Every source yields ``(time, image)``: the time [s] is the container's timestamp for a video
(``CAP_PROP_POS_MSEC``), seconds since the device was opened by the monotonic clock for a live
camera, and None for a still image. A missing device or an unreadable file is refused with an
InvalidValueError that names the path.
"""

from __future__ import annotations

import abc
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mobipulator.errors import InvalidValueError
from mobipulator.inputs import check_input_file
from mobipulator.perception import _cv
from mobipulator.perception.io import MAX_IMAGE_BYTES, check_image_size, load_image

#: Largest video file [bytes]: videos are read frame by frame, so this only keeps out nonsense.
MAX_VIDEO_BYTES = 1 << 40
#: Highest V4L2 device number (the kernel's VIDEO_NUM_DEVICES is 256).
MAX_DEVICE = 255

#: File suffixes read as still images; anything else is opened as a video.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")


@dataclass(frozen=True)
class Frame:
    """One frame: ``time`` [s] (None for a still image) and the image (grey or BGR, uint8)."""

    time: float | None
    image: np.ndarray


class FrameSource(abc.ABC):
    """An iterable of :class:`Frame`; ``is_stream`` is False for a single image."""

    is_stream = True
    fps: float = 30.0
    size: tuple[int, int] = (0, 0)

    @abc.abstractmethod
    def __iter__(self) -> Iterator[Frame]:
        """The frames in time order."""

    def close(self) -> None:  # noqa: B027 - a still image holds nothing to release
        """Release the file or device."""


class ImageSource(FrameSource):
    """One still image as a source of a single frame."""

    is_stream = False

    def __init__(self, path: str | Path) -> None:
        self.image = load_image(path)
        h, w = self.image.shape[:2]
        self.size = (w, h)

    def __iter__(self) -> Iterator[Frame]:
        yield Frame(None, self.image)


class CaptureSource(FrameSource):
    """A video file or a device through ``cv2.VideoCapture``."""

    def __init__(self, target: str | int, what: str, shown: str, live: bool) -> None:
        cv2 = _cv.cv2()
        logging = cv2.utils.logging
        level = logging.getLogLevel()
        logging.setLogLevel(logging.LOG_LEVEL_SILENT)  # our error says it once, in one line
        try:
            with _cv.quiet_stderr():
                if live:
                    cap = cv2.VideoCapture(int(target), cv2.CAP_V4L2)
                else:
                    cap = cv2.VideoCapture(str(target))
                ok = cap.isOpened()
                first = None
                if ok:
                    ok, first = cap.read()
        finally:
            logging.setLogLevel(level)
        if not ok or first is None:
            cap.release()
            accepted = "a camera device that opens" if live else "a video file OpenCV can read"
            raise InvalidValueError(what, shown, accepted)
        try:
            check_image_size(int(first.shape[1]), int(first.shape[0]), what, shown)
        except InvalidValueError:
            cap.release()
            raise
        self._cap = cap
        self._live = live
        self._t0 = time.monotonic()
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = fps if 1.0 <= fps <= 1000.0 else 30.0
        self.size = (int(first.shape[1]), int(first.shape[0]))
        self._first: np.ndarray | None = first
        self._first_time = self._stamp(0, None)

    def _stamp(self, index: int, previous: float | None) -> float:
        """The frame just read: the clock for a device, the container's time for a video (the
        frame index over the nominal rate where the container has no increasing times)."""
        if self._live:
            return round(time.monotonic() - self._t0, 6)
        cv2 = _cv.cv2()
        t = float(self._cap.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0
        if previous is not None and not t > previous:
            t = index / self.fps
        return round(t, 6)

    def __iter__(self) -> Iterator[Frame]:
        if self._first is None:
            return
        previous = self._first_time
        yield Frame(previous, self._first)
        self._first = None
        index = 1
        while True:
            with _cv.quiet_stderr():  # a damaged frame: FFmpeg's notes stay off stderr
                ok, img = self._cap.read()
            if not ok or img is None:
                return
            if (img.shape[1], img.shape[0]) != self.size:
                return  # a stream whose frame size changes mid-way ends there
            previous = self._stamp(index, previous)
            yield Frame(previous, img)
            index += 1

    def close(self) -> None:
        self._cap.release()


def open_source(path: str | Path | None = None, device: int | None = None) -> FrameSource:
    """An image or video file, or the V4L2 device ``/dev/video<device>``."""
    if device is not None:
        if isinstance(device, bool) or not 0 <= device <= MAX_DEVICE:
            raise InvalidValueError("--device", device, f"a device number 0..{MAX_DEVICE}")
        return CaptureSource(device, "--device", f"/dev/video{device}", live=True)
    if path is None:
        raise InvalidValueError("input", None, "an image or video file, or --device N")
    p = Path(path)
    if p.suffix.lower() in IMAGE_SUFFIXES:
        check_input_file(p, "image or video file", max_bytes=MAX_IMAGE_BYTES, field="input")
        return ImageSource(p)
    check_input_file(p, "image or video file", max_bytes=MAX_VIDEO_BYTES, field="input")
    return CaptureSource(str(p), "video", str(p), live=False)
