"""The console's planning: the page's plan, made in a worker and drawn for the page.

:class:`Planning` holds the last Plan's result, its drawing (:func:`plan_view`: the exact
simulator's samples, the segments, the control switches and reversals) and the budget report
of a Plan that Stop cancelled; its worker plans as the executor would (the same budgets,
planner options and margins) so that the plan drawn is one the executor can track. The
console's status machine (:mod:`.session`) starts it and reads what it made.
"""

from __future__ import annotations

import math
import os
import threading
import time
from typing import Any

import numpy as np

from mobipulator.console.status import ConsoleRef, ConsoleStatus
from mobipulator.scenario import Scenario
from mobipulator.state import State

#: [s] between two samples of a drawn plan.
PLAN_SAMPLE_S = 0.05


def plan_view(
    sc: Scenario,
    plan: Any,
    *,
    status: str,
    reason: str,
    planning_time_s: float,
    start: State | None = None,
) -> dict[str, Any]:
    """A plan as the page draws it: the exact simulator's samples of the robot and the sheet
    from ``start`` (default the scenario's), the segments (label, contact mode, wheel speeds,
    start time) and the instants of control switches (the moving axle changes) and reversals
    (the robot's forward speed changes sign)."""
    from mobipulator.kinematics import robot_twist
    from mobipulator.sim import simulate

    sim = simulate(sc, plan, sample_step=PLAN_SAMPLE_S, check_constraints=False, start=start)
    tr = sim.trajectory
    segments = []
    marks = []
    t = 0.0
    prev_axles: tuple[bool, bool] | None = None
    prev_dir = 0.0
    for i, s in enumerate(plan.segments):
        w = np.asarray(s.wheel_speeds, dtype=float)
        axles = (bool(np.any(w[:2] != 0)), bool(np.any(w[2:] != 0)))
        u = float(robot_twist(plan.robot, w)[0])
        direction = math.copysign(1.0, u) if abs(u) > 1e-9 else 0.0
        if prev_axles is not None and any(axles) and axles != prev_axles:
            marks.append({"time": t, "kind": "switch", "segment": i})
        if direction and prev_dir and direction != prev_dir:
            marks.append({"time": t, "kind": "reversal", "segment": i})
        if any(axles):
            prev_axles = axles
        if direction:
            prev_dir = direction
        segments.append(
            {
                "start": t,
                "duration": s.duration,
                "label": s.label,
                "mode": s.mode,
                "wheel_speeds": [float(v) for v in w],
            }
        )
        t += s.duration
    return {
        "planner": None,
        "status": status,
        "reason": reason,
        "planning_time_s": planning_time_s,
        "duration_s": plan.duration,
        "samples": {
            "t": [float(v) for v in tr.times],
            "robot": [[float(v) for v in row] for row in tr.T_desk_robot],
            "sheet": [[float(v) for v in row] for row in tr.T_desk_sheet],
            "segment": [int(k) for k in tr.segment],
        },
        "segments": segments,
        "marks": marks,
        "plan": plan.to_dict(),
    }


def lower_priority() -> None:
    """Lower this thread's CPU priority (Linux: per thread): the pages and the server's event
    loop stay responsive while a plan computes. The plan is the same (its budget is work)."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 10)
    except (AttributeError, OSError):  # another system, or not allowed: plan at normal priority
        pass


class Planning:
    """The page's plan (module docstring).

    Attributes:
        result: the PlanningResult of the last Plan (None: none, or not usable).
        doc: its drawing (:func:`plan_view`), or the executor's plan drawn; None: none.
        version: counts the drawings (the page fetches the plan when it moved).
        started: :func:`time.monotonic` when the Plan under way began, or None.
        budget: [s] its budget.
        cancelled: the budget report of the last plan Stop cancelled (ended_by
            "cancelled"), or None.
    """

    def __init__(self, console: ConsoleRef) -> None:
        self.console = console
        self.result: Any = None
        self.doc: dict[str, Any] | None = None
        self.version = 0
        self.started: float | None = None
        self.budget = 0.0
        self.cancelled: Any = None

    def begin(self, budget: float) -> None:
        """A Plan with ``budget`` [s] begins (under the console's lock)."""
        self.started = time.monotonic()
        self.budget = budget
        self.cancelled = None

    def progress(self) -> dict[str, float] | None:
        """[s] how long the Plan under way has run, and its budget; None before any."""
        if self.started is None:
            return None
        return {"elapsed_s": time.monotonic() - self.started, "budget_s": self.budget}

    def show(self, doc: dict[str, Any]) -> None:
        """Draw ``doc`` as the page's plan (the executor's own plan)."""
        self.doc = doc
        self.version += 1

    def forget(self) -> None:
        """Drop the plan (the scenario it was made for changed)."""
        self.result = None
        self.doc = None
        self.version += 1

    def plan_once(self, sc: Scenario, name: str, budget: float) -> Any:
        """One plan, bounded as the executor bounds its plans (a work budget worth ``budget``
        seconds by default: the same plan at any load). Closed loop, it plans as the executor
        does (its planner options and widened margins), so that the plan drawn is one the
        executor can track."""
        from mobipulator.control.executor import plan_budget, planner_options, planning_scenario
        from mobipulator.planning.base import make_planner

        o = self.console.executor_options()
        wall, work = plan_budget(o, budget)
        task, opts = sc, {}
        if not self.console.config.open_loop:
            start = State(np.asarray(sc.robot_start, dtype=float), sc.shape_start)
            task, opts = planning_scenario(sc, start, o.replanner.plan_margin_m), planner_options(o)
        return make_planner(name, **opts).plan(task, time_budget=wall, work_budget=work)

    def work(self, sc: Scenario, name: str, budget: float) -> None:
        """The worker of a Plan: one plan of ``sc`` with planner ``name`` and ``budget`` [s],
        drawn, and the console's status after it (planned, failed, or stopped)."""
        from mobipulator.planning.budget import PlanningCancelled, cancellable

        c = self.console
        lower_priority()
        try:
            # Stop sets the event: the planner ends at its next budget check.
            with cancellable(c.stop_event):
                result = self.plan_once(sc, name, budget)
            doc = None
            if result.plan.segments:
                doc = plan_view(
                    sc,
                    result.plan,
                    status=result.status.value,
                    reason=result.reason,
                    planning_time_s=result.planning_time,
                )
            if doc is not None:
                doc["planner"] = name
        except PlanningCancelled as exc:
            with c.lock:
                c.status = ConsoleStatus.STOPPED
                c.message = f"planning stopped: {exc}; no plan, nothing runs"
                self.cancelled = exc.report
                c.note("plan", c.message)
            return
        except Exception as exc:  # a planner failure is a banner, never a dead console
            with c.lock:
                c.status = ConsoleStatus.FAILED
                c.message = f"planning failed: {exc}"
                c.note("error", c.message)
            return
        with c.lock:
            if c.stop_event.is_set():
                c.status = ConsoleStatus.STOPPED
                c.message = "planning stopped; its plan was dropped"
                c._bump()
                return
            usable = result.plan.segments and result.status.value != "infeasible"
            self.result = result if usable else None
            self.doc = doc if usable else None
            self.version += 1
            c.status = ConsoleStatus.PLANNED if usable else ConsoleStatus.FAILED
            c.message = f"{name} planner: {result.status.value}: {result.reason}"
            c.note("plan", c.message)
