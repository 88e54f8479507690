"""The record of one run: the trace sampled every control step, the camera's measurements and
what became of them, the events and the plans; each told to an observer as it is recorded."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mobipulator.control.estimator import ROBOT, SHEET, FusionOutcome
from mobipulator.control.observer import RunObserver
from mobipulator.control.result import MEASUREMENT_FATES, EventKind, RunEvent, RunTrace
from mobipulator.control.sensor import Measurement
from mobipulator.schedule import Plan
from mobipulator.se2 import FloatArray
from mobipulator.state import State

_FATE = {name: i for i, name in enumerate(MEASUREMENT_FATES)}


class Recorder:
    """The trace and events of a run, told to ``observer`` as they are recorded."""

    def __init__(self, observer: RunObserver | None = None) -> None:
        self.observer = observer
        self.times: list[float] = []
        self.true_robot: list[FloatArray] = []
        self.true_sheet: list[FloatArray] = []
        self.est_robot: list[FloatArray] = []
        self.est_sheet: list[FloatArray] = []
        self.cov_robot: list[FloatArray] = []
        self.cov_sheet: list[FloatArray] = []
        self.commands: list[FloatArray] = []
        self.measurements: list[list[float]] = []
        self.fates: list[tuple[int, int]] = []
        self.events: list[RunEvent] = []
        self.plans: list[tuple[float, Plan]] = []
        self.plan_starts: list[State] = []

    def sample(
        self, t: float, true: State, est_x: FloatArray, est_P: FloatArray, w: FloatArray
    ) -> None:
        self.times.append(t)
        self.true_robot.append(np.asarray(true.T_desk_robot, dtype=float))
        self.true_sheet.append(np.asarray(true.T_desk_sheet, dtype=float))
        self.est_robot.append(est_x[ROBOT].copy())
        self.est_sheet.append(est_x[SHEET].copy())
        self.cov_robot.append(est_P[0:2, 0:2].copy())
        self.cov_sheet.append(est_P[3:5, 3:5].copy())
        self.commands.append(np.asarray(w, dtype=float).copy())
        if self.observer is not None:
            self.observer.sample(t, true, est_x, est_P, w)

    def measurement(
        self, m: Measurement, out: FusionOutcome, dropped: tuple[str, ...] = ()
    ) -> None:
        """Record ``m`` as the camera gave it; ``dropped``: parts the frame gate refused."""
        nan3 = [math.nan] * 3
        r = nan3 if m.robot is None else [float(v) for v in m.robot]
        s = nan3 if m.sheet is None else [float(v) for v in m.sheet]
        self.measurements.append([m.time, *r, *s])
        gated = {name for name, _ in out.rejected} | set(dropped)

        def fate(name: str, pose: FloatArray | None) -> int:
            if pose is None:
                return _FATE["unseen"]
            if out.dropped:
                return _FATE["late"]
            if name in out.reacquired:
                return _FATE["reacquired"]
            return _FATE["gated"] if name in gated else _FATE["fused"]

        fates = (fate("robot", m.robot), fate("sheet", m.sheet))
        self.fates.append(fates)
        if self.observer is not None:
            self.observer.measurement(m, (MEASUREMENT_FATES[fates[0]], MEASUREMENT_FATES[fates[1]]))

    def event(self, t: float, kind: EventKind | str, detail: str, **data: Any) -> None:
        self.events.append(RunEvent(t, EventKind(kind), detail, data))
        if self.observer is not None:
            self.observer.event(self.events[-1])

    def plan(self, t: float, plan: Plan, start: State) -> None:
        self.plans.append((t, plan))
        self.plan_starts.append(start)
        if self.observer is not None:
            self.observer.plan(t, plan, start)

    def trace(self, sensor: object = None) -> RunTrace:
        """The samples; ``sensor``'s ``lost_frame_times`` when it has them."""

        def arr(xs: list[FloatArray], shape: tuple[int, ...]) -> FloatArray:
            return np.stack(xs) if xs else np.zeros((0, *shape))

        meas = np.array(self.measurements, dtype=float).reshape(-1, 7)
        return RunTrace(
            np.array(self.times, dtype=float),
            arr(self.true_robot, (3,)),
            arr(self.true_sheet, (3,)),
            arr(self.est_robot, (3,)),
            arr(self.est_sheet, (3,)),
            arr(self.cov_robot, (2, 2)),
            arr(self.cov_sheet, (2, 2)),
            arr(self.commands, (4,)),
            meas,
            np.array(self.fates, dtype=int).reshape(-1, 2),
            np.array(getattr(sensor, "lost_frame_times", ()), dtype=float),
        )
