"""Images from files: a clear error for a file that is not an image."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mobipulator.errors import InvalidValueError
from mobipulator.perception import _cv


def load_image(path: str | Path) -> np.ndarray:
    """The image at ``path`` as a uint8 grey array (H, W).

    Raises:
        InvalidValueError: the file is missing or is not an image OpenCV can decode.
    """
    cv2 = _cv.cv2()
    p = Path(path)
    if not p.is_file():
        raise InvalidValueError("image", str(p), "an existing image file")
    data = np.fromfile(p, dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data.size else None
    if img is None:
        raise InvalidValueError("image", str(p), "an image file OpenCV can decode (PNG, JPEG, ...)")
    return np.asarray(img)
