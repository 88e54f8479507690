"""Images from files, checked before they are decoded: a clear error for a file that is not an
image, is too large, or too small for the detectors.

The file goes through :func:`mobipulator.inputs.read_bytes` (a regular file, at most
:data:`MAX_IMAGE_BYTES`: no FIFO, no device, no endless read), then its header is read by
pillow, which decodes nothing: an image whose header claims more than :data:`MAX_IMAGE_PIXELS`
(a 68-byte PNG that claims 60000 x 60000 pixels) is refused before any memory is allocated for
it, and one with a side under :data:`MIN_IMAGE_SIDE` before it reaches the native detectors
(pupil-apriltags crashes the process on a 4 x 4 image). Only then does OpenCV decode it, with
its C libraries' console messages (``libpng error: ...``) kept off stderr: our error says it
once.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np

from mobipulator.errors import InvalidValueError
from mobipulator.inputs import read_bytes
from mobipulator.perception import _cv

#: Largest image file read [bytes].
MAX_IMAGE_BYTES = 256 << 20
#: Most pixels of an image (width x height): 50 MP, e.g. 8000 x 6000; a grey copy of it is
#: 50 MB and every detector pass a few times that.
MAX_IMAGE_PIXELS = 50_000_000
#: Shortest side [px]: the smallest tag OpenCV or AprilTag finds is about 10 px, and the
#: native detectors' decimation breaks on images of a few pixels.
MIN_IMAGE_SIDE = 16


def check_image_size(width: int, height: int, field: str, shown: str) -> None:
    """Refuse an image size outside [MIN_IMAGE_SIDE, ...] x [...] and MAX_IMAGE_PIXELS."""
    if width < MIN_IMAGE_SIDE or height < MIN_IMAGE_SIDE:
        raise InvalidValueError(
            field,
            shown,
            f"an image at least {MIN_IMAGE_SIDE} x {MIN_IMAGE_SIDE} pixels (it is "
            f"{width} x {height})",
        )
    if width * height > MAX_IMAGE_PIXELS:
        raise InvalidValueError(
            field,
            shown,
            f"an image of at most {MAX_IMAGE_PIXELS / 1e6:.0f} megapixels (it is {width} x "
            f"{height})",
        )


def image_header_size(data: bytes, field: str, shown: str) -> tuple[int, int]:
    """(width, height) from the image header, without decoding the pixels."""
    from PIL import Image

    # Pillow's own decompression-bomb check (a warning, then an error past 179 MP) is off
    # while the header is read: the size is checked here, by check_image_size, in one line.
    limit = Image.MAX_IMAGE_PIXELS
    Image.MAX_IMAGE_PIXELS = None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with Image.open(io.BytesIO(data)) as img:
                width, height = img.size
    except Exception:  # pillow raises many kinds for a file that is not an image
        raise InvalidValueError(
            field, shown, "an image file (PNG, JPEG, BMP, TIFF, PGM/PPM, WebP)"
        ) from None
    finally:
        Image.MAX_IMAGE_PIXELS = limit
    return int(width), int(height)


def decode_image(data: bytes, field: str, shown: str) -> np.ndarray:
    """Decode image bytes into a uint8 grey array (H, W), its size checked first."""
    width, height = image_header_size(data, field, shown)
    check_image_size(width, height, field, shown)
    cv2 = _cv.cv2()
    with _cv.quiet_stderr():
        try:
            img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
        except cv2.error:
            img = None
    if img is None:
        raise InvalidValueError(
            field, shown, "an image file OpenCV can decode (this one is damaged or truncated)"
        )
    out = np.ascontiguousarray(img, dtype=np.uint8)
    check_image_size(out.shape[1], out.shape[0], field, shown)
    return out


def load_image(path: str | Path, field: str = "image") -> np.ndarray:
    """The image at ``path`` as a uint8 grey array (H, W).

    Raises:
        InvalidValueError: the file is missing, not a regular file, too large, not an image,
            or an image too large or too small (see the module docstring).
    """
    p = Path(path)
    data = read_bytes(p, "image file", max_bytes=MAX_IMAGE_BYTES, field=field)
    if not data:
        raise InvalidValueError(field, str(p), "an image file (this one is empty)")
    return decode_image(data, field, str(p))
