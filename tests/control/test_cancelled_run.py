"""A run whose plan is cancelled (:func:`mobipulator.planning.budget.cancellable`, the console's
Stop) ends by the executor's safe stop at the plan's next budget check: the wheels still, the
run's result, events and log kept, the reason naming the check."""

from __future__ import annotations

import io
import json
import threading
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from control_support import scenario, start_of

import mobipulator.control.executor as ex
from mobipulator.control.result import RunStatus
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.hardware.robot_link import RunLog, write_result_log
from mobipulator.planning.budget import cancellable
from mobipulator.sim import KinematicPhysics


class CancelAfter(threading.Event):
    """An event that reads as set from its ``k``-th look on (the ``k``-th budget check of
    the run's plans: nothing else looks at it)."""

    def __init__(self, k: int) -> None:
        super().__init__()
        self.k = k
        self.looks = 0

    def is_set(self) -> bool:
        self.looks += 1
        return self.looks >= self.k


class Recorded(KinematicPhysics):
    """The ideal world, every command and the world time it was given at recorded."""

    def __init__(self, *args: Any) -> None:
        super().__init__(*args)
        self.commands: list[tuple[float, list[float], float]] = []

    def step(self, wheel_speeds: Any, dt: float) -> Any:
        self.commands.append((self.time, [float(v) for v in wheel_speeds], float(dt)))
        return super().step(wheel_speeds, dt)


@pytest.fixture(scope="module")
def first_plan() -> tuple[Any, int]:
    """The executor's plan of a5-open (seeded camera, work budget: the same at any load) and
    the budget checks its planning made (none cancelled)."""
    sc = scenario("a5-open")
    world = KinematicPhysics(sc.robot, start_of(sc))
    never = CancelAfter(10**9)
    with cancellable(never):
        r = ex.run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing))
    assert r.status is RunStatus.EXACT and len(r.plans) == 1
    return r.plans[0][1], never.looks


# (A replan of a5-open from the first segment's end makes 62 checks, its first plan 139.)
@pytest.mark.parametrize(("given", "k"), [(False, 1), (False, 70), (True, 30)])
def test_a_cancelled_plan_is_the_runs_safe_stop(
    first_plan: tuple[Any, int], given: bool, k: int
) -> None:
    full, checks = first_plan
    assert checks > 70  # the cancelled plans end half-way, not at their end
    sc = scenario("a5-open")
    world = Recorded(sc.robot, start_of(sc))
    # Given: the plan's first segment only, so the run must replan (the sheet is too far from
    # its goal for a corrective move); else the executor's first plan is the one cancelled.
    plan = replace(full, segments=full.segments[:1]) if given else None
    event = CancelAfter(k)
    with cancellable(event):
        r = ex.run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing), plan=plan)
    # Ended at the k-th budget check exactly: the planner did not go on to its budget.
    assert event.looks == k
    stops = [e for e in r.events if e.kind == "stop"]
    assert len(stops) == 1 and stops[0] is r.events[-1]
    assert stops[0].detail.startswith(
        f"planning stopped: planning cancelled at its budget check {k} "
    )
    assert stops[0].data["checks"] == k
    assert r.status is RunStatus.FAILED and r.reason.startswith(
        stops[0].detail + "; the sheet ends"
    )
    assert r.arrival == "none"
    # No plan was made by the cancelled planning: only the given one; no replan event.
    assert [e.kind for e in r.events if e.kind in ("plan", "replan")] == (["plan"] if given else [])
    assert len(r.plans) == (1 if given else 0)
    assert r.replans == (1 if given else 0)  # the replan that was asked for
    # The world stood from the stop on: the last command is "wheels still", and after the
    # cancelled plan nothing moved (the stop is at the world time the planning began).
    assert world.commands[-1][1] == [0.0] * 4
    assert stops[0].time == pytest.approx(world.time)
    moving = [t for t, w, dt in world.commands if dt > 0 and any(v != 0 for v in w)]
    assert moving and max(moving) < stops[0].time  # (identification moves, the given segment)
    assert all(w == [0.0] * 4 for t, w, _ in world.commands if t >= stops[0].time - 1e-9)
    assert r.time_s == pytest.approx(world.time)
    assert r.planning_time_s > 0
    # The true final state is the world's; the trace and the log are kept.
    assert np.allclose(r.final.T_desk_robot, world.state.T_desk_robot)
    assert len(r.trace.times) > 0 and r.trace.times[-1] <= world.time + 1e-9
    stream = io.StringIO()
    write_result_log(RunLog(stream), r)
    records = [json.loads(line) for line in stream.getvalue().splitlines()]
    last = records[-1]
    assert last["events"][-1]["detail"] == stops[0].detail
    assert last["events"][-1]["checks"] == k
    assert sum(1 for rec in records if rec.get("kind") == "estimate") == len(r.trace.times)


def test_open_loop_planning_cancelled_is_a_stopped_run() -> None:
    sc = scenario("a5-open")
    world = Recorded(sc.robot, start_of(sc))
    event = CancelAfter(40)
    with cancellable(event):
        r = ex.run_open_loop(sc, world)
    assert event.looks == 40
    assert r.status is RunStatus.FAILED
    assert r.reason.startswith("planning stopped: planning cancelled at its budget check 40 ")
    assert [e.kind for e in r.events] == ["stop"] and not r.plans
    assert all(w == [0.0] * 4 for _, w, _ in world.commands) and world.time == 0.0
