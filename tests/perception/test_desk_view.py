"""A frame rectified onto the desk (perception.desk_view): the tags of a tilted camera with lens
distortion land where the layout puts them, checked by detecting them in the rectified image
with OpenCV's own ArUco detector (not the tracker)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mobipulator import se2
from mobipulator.perception.camera import overhead_camera, project
from mobipulator.perception.layout import CameraIntrinsics, Layout, SceneSize, TagSpec
from mobipulator.state import State

DESK = (0.8, 0.5)


def _layout() -> Layout:
    W, D = DESK
    desk = tuple(
        TagSpec(i, np.array(c), 0.05)
        for i, c in enumerate(
            [(0.05, 0.05), (W - 0.05, 0.05), (W - 0.05, D - 0.05), (0.05, D - 0.05)]
        )
    )
    sheet = tuple(
        TagSpec(20 + i, np.array(c), 0.04)
        for i, c in enumerate([(0.08, 0.05), (-0.08, 0.05), (-0.08, -0.05), (0.08, -0.05)])
    )
    scene = SceneSize(np.array(DESK), np.array([0.21, 0.148]), np.array([0.12, 0.09]))
    return Layout("tag36h11", desk, TagSpec(10, np.zeros(2), 0.04, height=0.05), sheet, None, scene)


def detect_centres(image: np.ndarray) -> dict[int, np.ndarray]:
    """Tag id -> centre (u, v) [px] found by cv2.aruco's AprilTag 36h11 dictionary."""
    import cv2

    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11))
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    corners, ids, _ = det.detectMarkers(gray)
    return (
        {}
        if ids is None
        else {
            int(i): c.reshape(4, 2).mean(axis=0) for i, c in zip(ids.ravel(), corners, strict=True)
        }
    )


def to_desk(uv: np.ndarray, size_px: tuple[int, int]) -> np.ndarray:
    """The documented raster: pixel centres at whole numbers, row 0 along y = D."""
    W, D = DESK
    return np.array([(uv[0] + 0.5) * W / size_px[0], D - (uv[1] + 0.5) * D / size_px[1]])


@pytest.mark.parametrize("distortion", [[0, 0, 0, 0, 0], [-0.14, 0.04, 0.001, -0.001, 0.0]])
def test_rectified_tags_are_where_the_layout_puts_them(camera_stack: None, distortion) -> None:
    from mobipulator.perception.desk_view import DeskRaster, rectify_to_desk
    from mobipulator.perception.render import RenderOptions, SyntheticCamera

    intr = CameraIntrinsics(
        (800, 600),
        np.array([[560.0, 0.0, 406.0], [0.0, 562.0, 296.0], [0.0, 0.0, 1.0]]),
        np.array(distortion, dtype=float),
    )
    # Tilted, turned and rolled: the frame is far from a top view.
    cam = overhead_camera(intr, (0.4, 0.25), 0.75, tilt=0.45, azimuth=-2.2, roll=0.15)
    layout = _layout().with_camera(intr)
    sheet = np.array([0.45, 0.24, 0.6])
    robot = np.array([0.2, 0.3, -0.4])
    state = State(robot, se2.relative(sheet, robot))
    opts = RenderOptions(blur_sigma_px=0.6, noise_sigma=1.5)
    image = SyntheticCamera(layout, cam, opts).render(state, np.random.default_rng(4))
    raster = DeskRaster.fit(DESK, 800)
    assert (raster.width, raster.height) == (800, 500)
    top = rectify_to_desk(image, cam.intrinsics, cam.pose, raster)
    assert top.shape == (500, 800)
    found = detect_centres(top)
    expect = {t.id: t.center for t in layout.desk}
    c, s = math.cos(sheet[2]), math.sin(sheet[2])
    for t in layout.sheet:
        expect[t.id] = sheet[:2] + np.array([[c, -s], [s, c]]) @ t.center
    assert set(expect) <= set(found)
    errors = {}
    for i, xy in expect.items():
        err = np.linalg.norm(to_desk(found[i], (800, 500)) - xy)
        errors[i] = err
    assert max(errors.values()) < 0.0015, errors
    # The map itself: a frame whose values are their own column (row) index, rectified, gives
    # where each raster pixel was sampled; against every pixel centre projected exactly.
    w, h = intr.size
    cols = np.tile(np.arange(w, dtype=np.float32), (h, 1))
    rows = np.tile(np.arange(h, dtype=np.float32)[:, None], (1, w))
    got = np.stack(
        [rectify_to_desk(c, cam.intrinsics, cam.pose, raster, -1) for c in (cols, rows)], -1
    )
    W, D = DESK
    x = (np.arange(800) + 0.5) * W / 800
    y = D - (np.arange(500) + 0.5) * D / 500
    X, Y = np.meshgrid(x, y)
    exact = project(intr, cam.pose.to_cam(np.stack([X, Y, 0 * X], -1).reshape(-1, 3)))
    exact = exact.reshape(500, 800, 2)
    inside = (exact[..., 0] >= 1) & (exact[..., 0] <= w - 2) & (exact[..., 1] >= 1)
    inside &= exact[..., 1] <= h - 2
    assert inside.mean() > 0.5
    assert np.abs(got - exact)[inside].max() < 0.05  # px: the nodes' interpolation


def test_raster_refuses_bad_sizes() -> None:
    from mobipulator.errors import InvalidValueError
    from mobipulator.perception.desk_view import DeskRaster

    assert DeskRaster.fit((0.6, 0.45), 640) == DeskRaster((0.6, 0.45), 640, 480)
    for desk, px in [((0.6, math.nan), 640), ((0.0, 0.4), 640), ((0.6, 0.4), 4), ((0.6, 0.4), 1.5)]:
        with pytest.raises(InvalidValueError):
            DeskRaster.fit(desk, px)  # type: ignore[arg-type]
