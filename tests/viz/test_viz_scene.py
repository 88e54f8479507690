"""Geometry the viewers draw: interpolation against the simulator, outlines against the robot."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from viz_support import state_at

from mobipulator import geometry, se2
from mobipulator.robot import Robot
from mobipulator.viz import scene


def test_interpolated_state_is_the_simulated_state_between_samples(long_result):
    traj = long_result.trajectory
    rng = np.random.default_rng(5)
    times = np.concatenate([rng.uniform(0, traj.times[-1], 12), [0.0, traj.times[-1]]])
    T, S, P = scene.interpolate_state(traj.times, traj.T_desk_robot, traj.T_sheet_robot, times)
    for i, t in enumerate(times):
        T_ref, S_ref, P_ref = state_at(long_result, float(t))
        np.testing.assert_allclose(T[i], T_ref, atol=1e-10)
        np.testing.assert_allclose(S[i], S_ref, atol=1e-10)
        np.testing.assert_allclose(P[i], P_ref, atol=1e-10)


def test_interpolation_hits_the_samples_and_clamps_outside(carry_result):
    traj = carry_result.trajectory
    P = scene.interpolate_poses(traj.times, traj.T_desk_robot, traj.times)
    np.testing.assert_allclose(P, traj.T_desk_robot, atol=1e-12)
    before = scene.interpolate_poses(traj.times, traj.T_desk_robot, -1.0)
    after = scene.interpolate_poses(traj.times, traj.T_desk_robot, traj.times[-1] + 5)
    np.testing.assert_allclose(before, traj.T_desk_robot[0])
    np.testing.assert_allclose(after, traj.T_desk_robot[-1], atol=1e-12)


def test_linear_interpolation_is_not_what_the_simulator_does(long_result):
    """The geodesic matters: straight-line interpolation of a turning robot is off by more."""
    traj = long_result.trajectory
    i = int(np.argmax(np.abs(np.diff(traj.T_desk_robot[:, 2]))))
    t = 0.5 * (traj.times[i] + traj.times[i + 1])
    lin = 0.5 * (traj.T_desk_robot[i] + traj.T_desk_robot[i + 1])
    geo = scene.interpolate_poses(traj.times, traj.T_desk_robot, t)
    ref = state_at(long_result, float(t))[0]
    assert np.abs(geo - ref).max() < 1e-10
    assert np.abs(lin[:2] - ref[:2]).max() > 100 * np.abs(geo[:2] - ref[:2]).max()


def test_clearance_interpolation_keeps_infinity():
    times = np.array([0.0, 1.0, 2.0])
    V = np.array([[0.0, np.inf], [1.0, np.inf], [3.0, np.inf]])
    out = scene.interpolate_values(times, V, np.array([0.5, 1.5, 2.0]))
    np.testing.assert_allclose(out[:, 0], [0.5, 2.0, 3.0])
    assert np.isposinf(out[:, 1]).all()


def test_segment_at_boundaries_belong_to_the_next_segment():
    starts = np.array([0.0, 1.0, 1.0, 2.5])  # a zero-length segment at 1.0
    assert scene.segment_at(starts, 0.0) == 0
    assert scene.segment_at(starts, 0.999) == 0
    assert scene.segment_at(starts, 1.0) == 2
    assert scene.segment_at(starts, 3.0) == 3
    assert scene.segment_at(starts, -1.0) == 0


@settings(max_examples=40, deadline=None)
@given(
    x=st.floats(-1, 1),
    y=st.floats(-1, 1),
    th=st.floats(-10, 10),
    a=st.floats(0.01, 0.2),
    b=st.floats(0.01, 0.2),
)
def test_robot_outline_is_the_robot_moved(x, y, th, a, b):
    robot = Robot(half_length=a, half_width=b)
    T = np.array([x, y, th])
    o = scene.robot_outline(robot, T)
    # wheel patches are centred on the wheel contact points, 2c long along the heading
    centres = o.wheels.mean(axis=1)
    np.testing.assert_allclose(centres, se2.apply(T, robot.wheel_positions()), atol=1e-12)
    along = o.wheels[:, 0] - o.wheels[:, 1]
    np.testing.assert_allclose(np.hypot(*along.T), 2 * robot.c, rtol=1e-9)
    np.testing.assert_allclose(
        along / (2 * robot.c), np.tile([np.cos(th), np.sin(th)], (4, 1)), atol=1e-9
    )
    # the footprint keeps its shape; every wheel lies inside it
    assert geometry.polygon_area(o.footprint) == pytest.approx(
        geometry.polygon_area(robot.footprint()), rel=1e-9
    )
    assert geometry.inside_polygon(o.wheels.reshape(-1, 2), o.footprint).min() >= -1e-12
    # the nose points along the heading, from the centre to the front edge
    np.testing.assert_allclose(o.nose[0], [x, y], atol=1e-12)
    d = o.nose[1] - o.nose[0]
    np.testing.assert_allclose(d, (a + robot.c) * np.array([np.cos(th), np.sin(th)]), atol=1e-12)


def test_sheet_mark_lies_on_the_positive_x_edge():
    size = (0.297, 0.21)
    T = np.array([0.3, 0.2, 0.7])
    mark = scene.sheet_axis_mark(size, T)
    local = se2.apply_inverse(T, mark)
    np.testing.assert_allclose(local[:, 0].max(), 0.297 / 2, atol=1e-12)
    np.testing.assert_allclose(local[:, 0].min(), 0.297 / 2 - 0.297 / 12, atol=1e-12)
    np.testing.assert_allclose(np.abs(local[:, 1]), 0.105, atol=1e-12)


def test_motion_bounds_grow_then_cut():
    pts = np.array([[0.1, 0.2], [0.3, 0.5]])
    np.testing.assert_allclose(scene.motion_bounds(pts, 0.05), [0.05, 0.35, 0.15, 0.55])
    np.testing.assert_allclose(
        scene.motion_bounds(pts, 0.15, (0.0, 0.4, 0.0, 0.6)), [0.0, 0.4, 0.05, 0.6]
    )
