"""The executor: closed loop beats open loop under servo mismatch; safe stops with a reason."""

from __future__ import annotations

import json

import numpy as np
import pytest
from control_support import GAIN, OFFSET, mismatched_world, scenario, start_of

from mobipulator import se2
from mobipulator.constraints import clearance_matrix
from mobipulator.control.executor import ExecutorOptions, run_closed_loop, run_open_loop
from mobipulator.control.result import RunStatus
from mobipulator.control.sensor import Measurement, SimulatedCamera
from mobipulator.errors import InvalidValueError
from mobipulator.sensing import SensingConfig
from mobipulator.sim import KinematicPhysics


@pytest.fixture(scope="module")
def runs():  # type: ignore[no-untyped-def]
    sc = scenario("a5-open")
    open_ = run_open_loop(sc, mismatched_world(sc, GAIN, OFFSET))
    world = mismatched_world(sc, GAIN, OFFSET)
    closed = run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing))
    return sc, open_, closed, world


def test_closed_loop_reaches_what_open_loop_misses(runs) -> None:  # type: ignore[no-untyped-def]
    sc, open_, closed, world = runs
    assert open_.status is RunStatus.APPROXIMATE
    assert open_.goal_error[0] > 0.01  # centimetres off
    assert closed.status is RunStatus.EXACT
    assert closed.goal_error[0] < 0.002 and np.degrees(closed.goal_error[1]) < 1.0
    # The result reports the TRUE world, not the estimate.
    np.testing.assert_array_equal(closed.final.T_desk_robot, world.state.T_desk_robot)
    dp, _ = se2.distance(closed.final.T_desk_sheet, sc.sheet_goal)
    assert float(dp) == pytest.approx(closed.goal_error[0])


def test_the_true_world_never_breaks_a_constraint(runs) -> None:  # type: ignore[no-untyped-def]
    sc, _, closed, _ = runs
    tr = closed.trace
    S = se2.compose(se2.inverse(tr.true_sheet), tr.true_robot)
    M = clearance_matrix(sc.world, sc.robot, tr.true_robot, S)
    assert M.min() > 0.0


def test_the_json_document(runs) -> None:  # type: ignore[no-untyped-def]
    _, _, closed, _ = runs
    doc = json.loads(json.dumps(closed.to_dict()))
    assert doc["status"] == "exact"
    assert len(doc["final"]["robot"]) == 3 and len(doc["final"]["sheet"]) == 3
    assert set(doc["goal_error"]) >= {"position_m", "angle_rad"}
    assert doc["replans"] == closed.replans
    assert doc["events"][0]["kind"] == "plan"
    assert doc["time_s"] > 0


def test_a_camera_that_stops_is_a_safe_stop_with_its_reason() -> None:
    sc = scenario("a5-open")
    world = mismatched_world(sc, GAIN, OFFSET)
    cam = SimulatedCamera(world, sc.sensing, blackout=(1.0, 1e9))
    r = run_closed_loop(sc, world, cam)
    assert r.status is RunStatus.FAILED
    assert "camera stopped delivering frames" in r.reason
    kinds = [e.kind for e in r.events]
    assert "camera-lost" in kinds and kinds[-1] == "stop"
    assert r.time_s < 30.0


class _SheetOnly:
    """A tracker that never finds the robot's tag."""

    def __init__(self, inner: SimulatedCamera) -> None:
        self.inner = inner

    def poll(self) -> list[Measurement]:
        return [
            Measurement(m.time, None, m.sheet, m.position_std_m, m.angle_std_rad)
            for m in self.inner.poll()
        ]


def test_a_robot_never_seen_stops_before_moving() -> None:
    sc = scenario("a5-open")
    world = KinematicPhysics(sc.robot, start_of(sc))
    r = run_closed_loop(sc, world, _SheetOnly(SimulatedCamera(world, sc.sensing)))
    assert r.status is RunStatus.FAILED
    assert "never saw the robot" in r.reason
    np.testing.assert_allclose(r.final.T_desk_robot, sc.robot_start, atol=1e-3)


def test_the_start_waits_for_a_camera_that_shows_nothing_at_first() -> None:
    """The first 0.9 s of frames are lost: the loop stands still until it has seen robot and
    sheet (first_sight_s, 2 s), then one settle more; with first_sight_s at one settle it
    stops, as before, without moving."""
    from mobipulator.control.drive import RunStopped
    from mobipulator.control.executor import _ClosedLoop

    sc = scenario("a5-open")
    world = KinematicPhysics(sc.robot, start_of(sc))
    loop = _ClosedLoop(sc, world, SimulatedCamera(world, sc.sensing, (0.0, 0.9)), ExecutorOptions())
    loop.first_sight()
    assert all(loop.drive.seen.values())
    # The first frame after the blackout arrives after 0.9 s + latency; one settle more.
    assert 0.9 + 0.4 <= world.time <= 0.9 + sc.sensing.latency_s + 0.4 + 0.4 + 1e-6
    assert loop.drive.est.position_std(slice(3, 6)) < 0.002

    world = KinematicPhysics(sc.robot, start_of(sc))
    cam = SimulatedCamera(world, sc.sensing, (0.0, 0.9))
    loop = _ClosedLoop(sc, world, cam, ExecutorOptions(first_sight_s=0.4))
    with pytest.raises(RunStopped, match=r"never saw the robot and the sheet in the first 0\.40 s"):
        loop.first_sight()
    np.testing.assert_allclose(world.state.T_desk_robot, sc.robot_start, atol=1e-3)


def test_lossy_late_camera_still_reaches_the_goal() -> None:
    sc = scenario("a5-open")
    world = mismatched_world(sc, GAIN, OFFSET)
    cfg = SensingConfig(rate_hz=5, latency_s=0.25, dropout=0.3, seed=4)
    r = run_closed_loop(sc, world, SimulatedCamera(world, cfg))
    assert r.status is RunStatus.EXACT, r.reason


def test_bad_options_are_refused() -> None:
    with pytest.raises(InvalidValueError, match="control_step_s"):
        ExecutorOptions(control_step_s=0.0)
    with pytest.raises(InvalidValueError, match="speed_fraction"):
        ExecutorOptions(speed_fraction=1.5)


def test_the_start_waits_for_three_poses_of_each() -> None:
    """A 5 Hz camera 0.25 s late has delivered one pose of each part by the end of the first
    settle (0.4 s): the start waits until it has FIRST_POSES (3) of each, then one settle
    more, so a single outlier cannot set the estimate the first plan starts from."""
    from mobipulator.control.executor import FIRST_POSES, _ClosedLoop

    sc = scenario("a5-open")
    world = KinematicPhysics(sc.robot, start_of(sc))
    cfg = SensingConfig(rate_hz=5, latency_s=0.25, seed=3)
    loop = _ClosedLoop(sc, world, SimulatedCamera(world, cfg), ExecutorOptions())
    loop.first_sight()
    assert FIRST_POSES == 3
    assert min(loop.drive.poses.values()) >= 3
    # The third frame (taken at 0.4 s) arrives at 0.65 s; then one settle more.
    assert 0.65 + 0.4 - 1e-6 <= world.time <= 0.65 + 0.4 + 0.05
