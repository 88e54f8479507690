"""Tracking rendered frames: corner order, accuracy over seeded frames, refusals.

The synthetic camera knows the truth; the accuracy goals of the issue (95th percentile: sheet
1 mm / 0.3 deg, robot 2 mm / 0.5 deg at moderate blur and noise) are asserted over a few dozen
frames at two heights and two tilts. benchmarks/camera.py measures more frames and the speed.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from camera_support import example_layout, pose_errors, tag_corners_desk

from mobipulator.perception.camera import overhead_camera
from mobipulator.perception.layout import Layout
from mobipulator.perception.render import RenderOptions, SyntheticCamera, random_state
from mobipulator.perception.tracker import Tracker, TrackOptions
from mobipulator.state import State

DESK = np.array([1.2, 0.8])


@pytest.fixture(scope="module")
def layout() -> Layout:
    return example_layout()


def _camera(layout: Layout, height: float, tilt: float):
    assert layout.camera is not None
    return overhead_camera(layout.camera, DESK / 2, height, tilt=tilt)


@pytest.fixture(scope="module")
def straight(layout: Layout) -> SyntheticCamera:
    from camera_support import require_camera_stack

    require_camera_stack()
    return SyntheticCamera(layout, _camera(layout, 1.0, 0.0))


@pytest.mark.parametrize("detector", ["opencv", "apriltag"])
def test_corners_in_the_layout_order(
    straight: SyntheticCamera, layout: Layout, detector: str
) -> None:
    state = State(np.array([0.45, 0.35, 0.3]), np.array([-0.12, 0.0, 0.0]))
    img = straight.render(state, np.random.default_rng(1))
    result = Tracker(layout, TrackOptions(detector=detector)).track(img)
    assert result.reason is None
    hosts = {"desk": np.zeros(3), "robot": state.T_desk_robot, "sheet": state.T_desk_sheet}
    tags = {t.id: t for t in layout.all_tags()}
    assert {m.id for m in result.markers} >= {0, 1, 2, 3, 4, 5, 10}
    for m in result.markers:
        role = layout.role_of(m.id)
        assert role is not None
        truth = straight.camera.project(tag_corners_desk(layout, tags[m.id], hosts[role]))
        # a corner out of order would be off by a tag's side (tens of pixels)
        assert np.max(np.linalg.norm(m.corners_px - truth, axis=1)) < 0.6, (m.id, detector)


@pytest.mark.parametrize(("height", "tilt"), [(1.0, 0.0), (1.0, 0.3), (1.2, 0.15), (0.9, 0.35)])
def test_pose_accuracy_over_seeded_frames(layout: Layout, height: float, tilt: float) -> None:
    from camera_support import require_camera_stack

    require_camera_stack()
    synth = SyntheticCamera(layout, _camera(layout, height, tilt), RenderOptions())
    tracker = Tracker(layout)
    rng = np.random.default_rng(int(height * 100 + tilt * 10))
    robot, sheet = [], []
    for _ in range(8):
        state = random_state(rng, DESK, layout.scene.sheet_size)
        r = tracker.track(synth.render(state, rng))
        assert r.robot is not None and r.sheet is not None, r.reason
        assert r.reprojection_px is not None and r.reprojection_px < 0.5
        robot.append(pose_errors(r.robot, state.T_desk_robot))
        sheet.append(pose_errors(r.sheet, state.T_desk_sheet))
    robot_p95 = np.percentile(robot, 95, axis=0)
    sheet_p95 = np.percentile(sheet, 95, axis=0)
    assert robot_p95[0] < 2.0 and robot_p95[1] < 0.5, robot_p95
    assert sheet_p95[0] < 1.0 and sheet_p95[1] < 0.3, sheet_p95


def test_robot_covering_a_sheet_tag(straight: SyntheticCamera, layout: Layout) -> None:
    # the robot's plate right over sheet tag 21 (at (-0.115, 0.07) on the sheet)
    T_desk_sheet = np.array([0.6, 0.4, 0.0])
    T_sheet_robot = np.array([-0.115, 0.07, 0.0])
    state = State(T_desk_sheet + T_sheet_robot * [1, 1, 0], T_sheet_robot)
    r = Tracker(layout).track(straight.render(state, np.random.default_rng(2)))
    assert 21 not in r.seen["sheet"] and len(r.seen["sheet"]) == 3
    assert r.sheet is not None and r.robot is not None
    assert pose_errors(r.sheet, T_desk_sheet)[0] < 1.0


def _without(layout: Layout, ids: set[int]) -> Layout:
    return replace(
        layout,
        desk=tuple(t for t in layout.desk if t.id not in ids),
        sheet=tuple(t for t in layout.sheet if t.id not in ids),
    )


def _render_with(layout: Layout, printed: Layout, state: State) -> np.ndarray:
    assert layout.camera is not None
    synth = SyntheticCamera(printed, overhead_camera(layout.camera, DESK / 2, 1.0))
    return synth.render(state, np.random.default_rng(4))


STATE = State(np.array([0.45, 0.35, 0.3]), np.array([-0.12, 0.0, 0.0]))


def test_missing_tags_give_reasons(layout: Layout, camera_stack: None) -> None:
    tracker = Tracker(layout)
    # a sheet tag not printed: the other three still give the sheet
    r = tracker.track(_render_with(layout, _without(layout, {22}), STATE))
    assert r.sheet is not None and 22 not in r.seen["sheet"]
    # the robot's tag hidden (a robot of another layout): robot null with the reason
    other = replace(layout, robot=replace(layout.robot, id=11))
    r = tracker.track(_render_with(layout, other, STATE))
    assert r.robot is None and r.sheet is not None
    assert r.reason is not None and "robot tag 10 not seen" in r.reason
    # one desk tag only: no camera pose, nothing reported
    one_desk = replace(layout, desk=layout.desk[:1])
    r = tracker.track(_render_with(layout, one_desk, STATE))
    assert r.robot is None and r.sheet is None and r.camera_pose is None
    assert r.reason is not None and "1 of 6 desk tags seen, need 2" in r.reason


def test_wrong_layout_is_refused(straight: SyntheticCamera, layout: Layout) -> None:
    img = straight.render(STATE, np.random.default_rng(5))
    moved = list(layout.desk)
    moved[2] = replace(moved[2], center=moved[2].center + np.array([0.05, 0.0]))
    r = Tracker(replace(layout, desk=tuple(moved))).track(img)
    assert r.robot is None and r.sheet is None
    assert r.reason is not None and "desk tags disagree with the layout" in r.reason
    bigger = tuple(replace(t, size=t.size * 1.3) for t in layout.sheet)
    r = Tracker(replace(layout, sheet=bigger)).track(img)
    assert r.sheet is None and r.robot is not None
    assert r.reason is not None and "sheet tags disagree" in r.reason
    other_ids = replace(layout, desk=tuple(replace(t, id=t.id + 100) for t in layout.desk))
    r = Tracker(other_ids).track(img)
    assert r.robot is None and "0 of 6 desk tags seen" in (r.reason or "")


def test_blank_and_wrong_size_images(layout: Layout, camera_stack: None) -> None:
    from mobipulator.errors import InvalidValueError

    tracker = Tracker(layout)
    r = tracker.track(np.full((960, 1280), 128, dtype=np.uint8))
    assert r.robot is None and r.sheet is None and r.markers == ()
    assert r.to_dict()["robot"] is None
    with pytest.raises(InvalidValueError, match=r"camera\.size"):
        tracker.track(np.zeros((480, 640), dtype=np.uint8))


def test_focal_estimated_without_matrix(layout: Layout) -> None:
    from camera_support import require_camera_stack

    require_camera_stack()
    assert layout.camera is not None
    ideal = replace(layout.camera, distortion=np.zeros(5))
    rng = np.random.default_rng(8)
    # tilted: f is determined, both poses are measured
    synth = SyntheticCamera(layout, overhead_camera(ideal, DESK / 2, 1.0, tilt=0.35))
    state = random_state(rng, DESK, layout.scene.sheet_size)
    r = Tracker(layout.with_camera(None)).track(synth.render(state, rng))
    assert r.focal_estimated and r.intrinsics is not None
    assert r.intrinsics.focal_px == pytest.approx(800.0, rel=0.03)
    assert r.robot is not None and r.sheet is not None, r.reason
    assert pose_errors(r.robot, state.T_desk_robot)[0] < 3.0
    assert pose_errors(r.sheet, state.T_desk_sheet)[0] < 2.0
    assert "focal_px_estimated" in r.to_dict()
    # face-on: the desk plane still gives the sheet; the raised robot tag is refused
    synth = SyntheticCamera(layout, overhead_camera(ideal, DESK / 2, 1.0, tilt=0.0))
    r = Tracker(layout.with_camera(None)).track(synth.render(state, rng))
    assert r.sheet is not None and pose_errors(r.sheet, state.T_desk_sheet)[0] < 2.0
    assert r.robot is None and r.reason is not None and "focal length" in r.reason


def test_rendering_is_seeded(straight: SyntheticCamera) -> None:
    a = straight.render(STATE, np.random.default_rng(9))
    b = straight.render(STATE, np.random.default_rng(9))
    c = straight.render(STATE, np.random.default_rng(10))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_motion_blur_still_tracks(layout: Layout, camera_stack: None) -> None:
    assert layout.camera is not None
    opts = RenderOptions(motion_blur_px=3.0, motion_blur_angle=0.5)
    synth = SyntheticCamera(layout, overhead_camera(layout.camera, DESK / 2, 1.0), opts)
    r = Tracker(layout).track(synth.render(STATE, np.random.default_rng(11)))
    assert r.robot is not None and r.sheet is not None
    assert pose_errors(r.robot, STATE.T_desk_robot)[0] < 3.0
