"""Helpers of the camera tests: the OpenCV rule, the example layout, truth from the renderer."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np

from mobipulator import se2
from mobipulator.perception.layout import Layout, TagSpec, load_layout
from support import skip_or_fail

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE_LAYOUT = ROOT / "examples" / "camera.toml"


def require_camera_stack() -> None:
    """Skip without OpenCV and pupil-apriltags; fail instead when CI is set (the test extra
    installs both)."""
    missing = [m for m in ("cv2", "pupil_apriltags") if importlib.util.find_spec(m) is None]
    if missing:
        skip_or_fail(f"missing {', '.join(missing)} (pip install -e '.[test]')")


def example_layout() -> Layout:
    return load_layout(EXAMPLE_LAYOUT)


def tag_corners_desk(layout: Layout, tag: TagSpec, T_desk_host: np.ndarray) -> np.ndarray:
    """(4, 3) [m] the tag's corners TL, TR, BR, BL in the desk frame, at the tag's height."""
    c = tag.corners_host()
    R = se2.rotation(T_desk_host[2])
    xy = c @ R.T + np.asarray(T_desk_host[:2])
    return np.column_stack([xy, np.full(4, tag.height)])


def pose_errors(measured: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Position error [mm] and angle error [deg]."""
    d = np.asarray(measured) - np.asarray(truth)
    return (
        1000.0 * math.hypot(d[0], d[1]),
        math.degrees(abs(float(se2.wrap_angle(d[2])))),
    )
