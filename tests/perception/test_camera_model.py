"""The pinhole + distortion model against OpenCV's own projection; camera placement."""

from __future__ import annotations

import math

import numpy as np
import pytest
from camera_support import example_layout

from mobipulator.perception.camera import overhead_camera
from mobipulator.perception.layout import CameraIntrinsics
from mobipulator.perception.poses import fit_se2, rays_to_plane, undistort


def test_projection_matches_opencv(camera_stack: None) -> None:
    import cv2

    intr = CameraIntrinsics(
        (1280, 960),
        np.array([[810.0, 0.0, 630.0], [0.0, 805.0, 470.0], [0.0, 0.0, 1.0]]),
        np.array([-0.12, 0.03, 0.002, -0.001, 0.004]),
    )
    cam = overhead_camera(intr, [0.6, 0.4], 1.1, tilt=0.4, azimuth=-2.0, roll=0.2)
    rng = np.random.default_rng(0)
    pts = np.column_stack(
        [rng.uniform(0, 1.2, 50), rng.uniform(0, 0.8, 50), rng.uniform(0, 0.1, 50)]
    )
    rvec, _ = cv2.Rodrigues(cam.pose.R_cam_desk)
    ref, _ = cv2.projectPoints(pts, rvec, cam.pose.t_cam_desk, intr.matrix, intr.distortion)
    np.testing.assert_allclose(cam.project(pts), ref.reshape(-1, 2), atol=1e-9)
    # and undistort + ray-plane intersection inverts it
    for h in (0.0, 0.05):
        on = pts.copy()
        on[:, 2] = h
        px = cam.project(on)
        np.testing.assert_allclose(rays_to_plane(intr, cam.pose, px, h), on[:, :2], atol=1e-9)
    xy = undistort(intr, cam.project(pts))
    pc = cam.pose.to_cam(pts)
    np.testing.assert_allclose(xy, pc[:, :2] / pc[:, 2:], atol=1e-9)


def test_overhead_camera_looks_at_the_target() -> None:
    intr = CameraIntrinsics.ideal((1280, 960), 800.0)
    straight = overhead_camera(intr, [0.6, 0.4], 1.0)
    np.testing.assert_allclose(straight.project([[0.6, 0.4, 0.0]]), [[640.0, 480.0]], atol=1e-9)
    # desk x runs right along the rows, desk y toward the image top, 0.8 px/mm at 1 m
    u0, u1 = straight.project([[0.6, 0.4, 0.0], [0.7, 0.5, 0.0]])
    np.testing.assert_allclose(u1 - u0, [80.0, -80.0], atol=1e-9)
    tilted = overhead_camera(intr, [0.6, 0.4], 1.0, tilt=0.3)
    np.testing.assert_allclose(tilted.project([[0.6, 0.4, 0.0]]), [[640.0, 480.0]], atol=1e-9)
    c = tilted.pose.center_desk
    assert c[2] == pytest.approx(1.0)
    assert c[1] == pytest.approx(0.4 - math.tan(0.3))
    assert np.linalg.det(tilted.pose.R_cam_desk) == pytest.approx(1.0)


def test_fit_se2_recovers_a_motion() -> None:
    rng = np.random.default_rng(3)
    host = rng.uniform(-0.1, 0.1, (12, 2))
    T = np.array([0.4, 0.3, 2.9])
    c, s = math.cos(T[2]), math.sin(T[2])
    desk = host @ np.array([[c, -s], [s, c]]).T + T[:2]
    fitted, rms = fit_se2(host, desk)
    np.testing.assert_allclose(fitted, T, atol=1e-12)
    assert rms < 1e-12


def test_layout_scene_defaults() -> None:
    layout = example_layout()
    np.testing.assert_allclose(layout.scene.sheet_size, [0.297, 0.210])
    assert layout.scene.robot_size[0] > layout.scene.robot_size[1] > 0
