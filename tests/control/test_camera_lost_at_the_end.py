"""A camera lost as the plan ends: the corrective phase waits for it instead of judging the end
on a stale estimate (on the robot the camera is the only truth), and the run stops safely."""

from __future__ import annotations

from control_support import GAIN, OFFSET, mismatched_world, scenario

from mobipulator.control.executor import run_closed_loop
from mobipulator.control.result import RunStatus
from mobipulator.control.sensor import SimulatedCamera


def test_no_corrective_move_and_no_done_without_the_camera() -> None:
    sc = scenario("a5-open")
    world = mismatched_world(sc, GAIN, OFFSET)
    first = run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing))
    t_plan, plan = first.plans[-1]
    end = t_plan + plan.duration  # the last plan's end (it was tracked to its end)
    world = mismatched_world(sc, GAIN, OFFSET)
    blind = SimulatedCamera(world, sc.sensing, blackout=(end - 0.3, 1e9))
    r = run_closed_loop(sc, world, blind)
    # Stopped for the camera (the status is judged on the true sheet, which may be within the
    # tolerance already), and no arrival claimed.
    assert r.status is not RunStatus.APPROXIMATE and r.arrival == "none"
    assert "camera stopped delivering frames" in r.reason
    late = [e.kind for e in r.events if e.time > end]
    assert "done" not in late and "correction" not in late
    assert "camera-lost" in [e.kind for e in r.events]
