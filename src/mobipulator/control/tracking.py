"""The plan as a reference in time, and the feedback law that keeps the robot on it.

The robot is two differential drives (ARCHITECTURE.md): the feet drive the rear-axle midpoint
``Q = T_desk_robot (-a, 0, 0)`` over the desk, the hands drive the front-axle midpoint
``H = T_sheet_robot (+a, 0, 0)`` over the sheet, each like a unicycle (speed ``c (wl + wr) / 2``,
rate ``c (wr - wl) / 2b``). Each is tracked with Kanayama's law (Kanayama, Kimura, Miyazaki,
Noguchi, ICRA 1990): with the reference in the point's own frame ``e = inverse(X) X_ref =
(ex, ey, eth)``,

    v  = v_r cos(eth) + kx ex
    om = om_r + v_r ky ey + |v_r| kth sin(eth) + k_hold sin(eth)

(``|v_r|`` so that reversing segments still turn the heading error out; ``k_hold`` corrects the
heading of a drive that stands still). The result is the wheel speeds the wheels should turn
at; the executor turns them into commands through the estimated servo errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from mobipulator.control import pose_math as pm
from mobipulator.errors import check_numbers
from mobipulator.kinematics import segment_states
from mobipulator.robot import Robot
from mobipulator.schedule import Plan
from mobipulator.se2 import FloatArray
from mobipulator.state import State


@dataclass(frozen=True)
class TrackingGains:
    """Gains of the feedback law of the module docstring.

    Attributes:
        kx: [1/s] along-track error to speed.
        ky: [1/m^2] lateral error to turn rate (times the speed).
        kth: [1/m] heading error to turn rate (times the speed).
        k_hold: [1/s] heading error to turn rate, moving or not.
    """

    kx: float = 1.5
    ky: float = 1000.0
    kth: float = 45.0
    k_hold: float = 1.0

    def __post_init__(self) -> None:
        check_numbers(self, ("kx", "ky", "kth", "k_hold"), prefix="tracking.")


class PlanReference:
    """Where the plan says the robot should be, ``tau`` seconds after it started at ``start``."""

    def __init__(self, plan: Plan, start: State) -> None:
        self.plan = plan
        self.robot = plan.robot
        self.segments = tuple(s for s in plan.segments if s.duration > 0)
        n = len(self.segments)
        self.t_start = np.concatenate([[0.0], np.cumsum([s.duration for s in self.segments])])
        self.T, self.S = segment_states(
            self.robot, start.T_desk_robot, start.T_sheet_robot, self.segments
        )
        assert self.T.shape == (n + 1, 3)

    @property
    def duration(self) -> float:
        return float(self.t_start[-1])

    @property
    def final(self) -> State:
        return State(self.T[-1].copy(), self.S[-1].copy())

    def sampled(self, step_s: float) -> list[State]:
        """The reference at most ``step_s`` [s] apart from the start to the end (both included):
        the planned path, to draw."""
        n = max(2, math.ceil(self.duration / step_s) + 1)
        taus = np.linspace(0.0, self.duration, n)[:-1]
        return [self.at(float(tau))[0] for tau in taus] + [self.final]

    def at(self, tau: float) -> tuple[State, FloatArray]:
        """The reference state at ``tau`` [s] and the plan's wheel speeds there (zero after)."""
        n = len(self.segments)
        if n == 0 or tau >= self.duration:
            return self.final, np.zeros(4)
        i = int(np.searchsorted(self.t_start, max(tau, 0.0), side="right") - 1)
        i = min(max(i, 0), n - 1)
        seg = self.segments[i]
        w = seg.wheel_speeds
        T, S = pm.step(
            self.robot.a,
            self.robot.b,
            self.robot.c,
            _pose(self.T[i]),
            _pose(self.S[i]),
            (float(w[0]), float(w[1]), float(w[2]), float(w[3])),
            tau - float(self.t_start[i]),
        )
        return State(np.array(T), np.array(S)), np.asarray(w, dtype=float)


def _pose(T: ArrayLike) -> pm.Pose:
    arr = np.asarray(T, dtype=float)
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _unicycle_law(
    X: pm.Pose, X_ref: pm.Pose, v_r: float, om_r: float, k: TrackingGains
) -> tuple[float, float]:
    ex, ey, eth = pm.compose(pm.inverse(X), X_ref)
    eth = pm.wrap(eth)
    v = v_r * math.cos(eth) + k.kx * ex
    om = om_r + v_r * k.ky * ey + (abs(v_r) * k.kth + k.k_hold) * math.sin(eth)
    return v, om


def tracking_wheel_speeds(
    robot: Robot,
    estimate: State,
    reference: State,
    plan_wheel_speeds: ArrayLike,
    gains: TrackingGains,
) -> FloatArray:
    """Wheel speeds (4,) [rad/s] that make the estimate follow the reference.

    ``plan_wheel_speeds`` are the plan's (feed-forward) speeds at this instant.
    """
    a, b, c = robot.a, robot.b, robot.c
    w = np.asarray(plan_wheel_speeds, dtype=float)
    rear: pm.Pose = (-a, 0.0, 0.0)
    front: pm.Pose = (a, 0.0, 0.0)
    Q = pm.compose(_pose(estimate.T_desk_robot), rear)
    Q_ref = pm.compose(_pose(reference.T_desk_robot), rear)
    vf, omf = _unicycle_law(Q, Q_ref, 0.5 * c * (w[2] + w[3]), c / (2 * b) * (w[3] - w[2]), gains)
    H = pm.compose(_pose(estimate.T_sheet_robot), front)
    H_ref = pm.compose(_pose(reference.T_sheet_robot), front)
    vh, omh = _unicycle_law(H, H_ref, 0.5 * c * (w[0] + w[1]), c / (2 * b) * (w[1] - w[0]), gains)
    return np.array([vh - b * omh, vh + b * omh, vf - b * omf, vf + b * omf]) / c


def limit_speeds(w: ArrayLike, limit: float) -> FloatArray:
    """Scale all four speeds together so that none exceeds ``limit`` [rad/s] in magnitude."""
    arr = np.asarray(w, dtype=float)
    peak = float(np.abs(arr).max())
    return arr * (limit / peak) if peak > limit else arr
