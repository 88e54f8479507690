"""A planner that builds a malformed plan is a failed plan with its reason, not a crash of the
run: the executor stops safely and says why."""

from __future__ import annotations

from typing import Any

from control_support import scenario, start_of

import mobipulator.control.executor as ex
import mobipulator.control.replanning as replanning
from mobipulator.control.result import RunStatus
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.errors import PlanFormatError
from mobipulator.sim import KinematicPhysics


class _Broken:
    def plan(self, *args: Any, **kwargs: Any) -> Any:
        raise PlanFormatError("duration", 5241.77, "a finite number of seconds in [0, 3600]")


def test_a_malformed_plan_is_a_failed_plan(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(replanning, "make_planner", lambda name, **opts: _Broken())
    sc = scenario("a5-open")
    world = KinematicPhysics(sc.robot, start_of(sc))
    r = ex.run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing))
    assert r.status is RunStatus.FAILED and "no plan" in r.reason
    failed = [e for e in r.events if e.kind == "plan-failed"]
    assert failed and "malformed" in failed[0].detail and "5241.77" in failed[0].detail
