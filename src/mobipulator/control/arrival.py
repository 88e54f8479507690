"""The closed loop's arrival judge: when the run may say the sheet is at its goal.

:class:`ArrivalJudge` keeps the sheet poses the camera took since the robot last stood still
and decides, once the estimated sheet is within the finish tolerance, whether arrival is
confirmed (the estimate and the median of those poses are within the scenario's tolerance by
``finish_sigmas`` standard deviations), whether to wait for more frames, or whether the run
ends with arrival unconfirmed (``FinishOptions.honest_finish``).
"""

from __future__ import annotations

import math
from enum import StrEnum

import numpy as np

from mobipulator import se2
from mobipulator.control.drive import Drive
from mobipulator.control.estimator import SHEET
from mobipulator.control.options import FinishOptions
from mobipulator.scenario import Scenario
from mobipulator.se2 import FloatArray


def finish_tolerance(scenario: Scenario, options: FinishOptions) -> tuple[float, float]:
    """(position [m], angle [rad]) the corrective phase aims for: the scenario's tolerance,
    tightened to ``options.finish_tolerance``."""
    tp, ta = scenario.tolerance
    fp, fa = options.finish_tolerance
    return min(tp, fp), min(ta, fa)


class Verdict(StrEnum):
    """What :meth:`ArrivalJudge.judge` says of an estimated sheet within the finish tolerance."""

    CONFIRMED = "confirmed"
    UNCONFIRMED = "unconfirmed"
    WAIT = "wait"


class ArrivalJudge:
    """Judges arrival for one run (see the module docstring); ``arrival`` is the run's
    :attr:`~mobipulator.control.result.RunResult.arrival` ("none" until judged)."""

    def __init__(self, drive: Drive, scenario: Scenario, options: FinishOptions) -> None:
        self.drive = drive
        self.sc = scenario
        self.o = options
        self.arrival = "none"  # "confirmed", "unconfirmed" (RunResult.arrival)
        # The sheet poses fused whose frames were taken since the robot last stood still.
        self.still_since = math.inf
        self.still_sheet: list[FloatArray] = []

    def saw_sheet(self, time: float, pose: FloatArray) -> None:
        """A sheet pose the estimator accepted, taken at ``time`` [s]."""
        if time >= self.still_since:
            self.still_sheet.append(pose)

    def stood_still(self) -> None:
        """The robot stands still from now: count the sheet poses taken from now on."""
        self.still_since, self.still_sheet = self.drive.physics.time, []

    def sure(self) -> tuple[bool, str]:
        """Whether the sheet is within the scenario's tolerance by a margin that covers the
        estimate's uncertainty, on the estimate and on the median of the camera's poses since
        the robot stood still; and why not."""
        o = self.o
        n = len(self.still_sheet)
        if n < o.finish_frames:
            return False, f"{n} sheet poses seen standing still (needs {o.finish_frames})"
        tp, ta = self.sc.tolerance
        goal = np.asarray(self.sc.sheet_goal, dtype=float)
        poses = np.stack(self.still_sheet)
        d = poses - goal
        d[:, 2] = se2.wrap_angle(d[:, 2])
        med = np.median(d, axis=0)
        mp, ma = float(np.hypot(med[0], med[1])), abs(float(med[2]))
        _, ep, ea = self.drive.estimated_error()
        k = o.finish_sigmas
        est = self.drive.est
        sp, sa = est.position_std(SHEET), est.angle_std(SHEET)
        need_p, need_a = max(ep, mp) + k * sp, max(ea, ma) + k * sa
        if need_p <= tp and need_a <= ta:
            return True, ""
        return False, (
            f"the estimate or the camera's median ({max(ep, mp) * 1000:.2f} mm, "
            f"{math.degrees(max(ea, ma)):.2f} deg) plus {k:g} sigma ({sp * 1000:.2f} mm, "
            f"{math.degrees(sa):.2f} deg) is not within the tolerance"
        )

    def judge(self, ep: float, ea: float, waits: int) -> Verdict:
        """The verdict on an estimated sheet ``ep`` [m], ``ea`` [rad] from its goal, within the
        finish tolerance, after ``waits`` waits for more frames; a final verdict is recorded
        (``arrival`` and its event)."""
        now = self.drive.physics.time
        rec = self.drive.rec
        if self.o.honest_finish:
            sure, why = self.sure()
            if not sure and waits < self.o.finish_waits:
                return Verdict.WAIT  # stand still for more frames, keeping those seen
            if not sure:
                self.arrival = "unconfirmed"
                rec.event(
                    now,
                    "unconfirmed",
                    f"arrival not confirmed: {why}",
                    position_m=ep,
                    angle_rad=ea,
                )
                return Verdict.UNCONFIRMED
        self.arrival = "confirmed"
        rec.event(
            now,
            "done",
            "the estimated sheet is within the finish tolerance",
            position_m=ep,
            angle_rad=ea,
        )
        return Verdict.CONFIRMED
