"""Pose estimator: an extended Kalman filter on SE(2) x SE(2) with late camera frames.

State ``x`` (all SI, desk frame): the robot's pose ``T_desk_robot`` (x, y, theta), the sheet's
pose ``T_desk_sheet`` (x, y, theta) and, with ``estimate_servo_errors``, each wheel's speed
gain ``g`` and offset ``o`` [rad/s]: a wheel commanded ``w`` turns at ``g w + o``, the servo
mismatch of the seed paper (the friction model's servo model, mobipulator.sim); and each
drive's *turn efficiency* ``eta`` (hands, feet): a skid-steered pair turns at ``eta`` times the
rate its wheels' difference gives without slip, as if its track were ``b / eta`` wide (the
"effective track width"; the seed paper's robot slipped most when it turned).

Prediction is the exact kinematics of KINEMATICS.md §2 at the wheels' effective speeds
``u = g w + o``, each drive's rate times its ``eta``: the feet move the robot over the desk,
``T' = T Exp(dt xi_R(u))``; the hands move it over the sheet, ``S' = S Exp(dt xi_rel(u))`` with
``S = T_sheet_robot = inverse(P) T``; and the sheet follows, ``P' = T' inverse(S')``. The
Jacobians in the poses, ``eta`` and ``u`` are taken by finite differences (the map is smooth and
cheap); those in ``g`` and ``o`` follow by the chain rule. Process noise is wheel-speed noise
pushed through the same map: each wheel is off by ``rel |w| + abs`` with correlation time
``tau`` (slip is not white: it lasts), so over a step the variance of wheel ``i`` is
``sigma_i^2 tau / dt``; plus a small floor on every pose.

A camera frame arrives ``latency`` after it was taken. The filter keeps the steps of the last
``history_s`` seconds (start time, wheel speeds, duration, state and covariance before the step);
a frame is fused at the time it was taken (the step it falls in is split there) and the steps
after it are predicted again up to now. Frames older than the history, or older than a frame
already fused, are dropped (counted).

Each of the two poses in a frame is gated on its own: the Mahalanobis distance of the innovation
(3 degrees of freedom) must stay below ``gate_chi2``; a pose rejected ``reacquire_after`` times in
a row is taken as the truth (the estimate was lost, e.g. after a large slip), its covariance reset
to the initial one. Before that, from the ``adapt_after``-th rejection in a row on, the pose's
covariance is faded (a fading-memory filter): scaled by the least factor from
``1.5 d2 / gate_chi2`` up in steps of 1.5, at most ``adapt_max_scale``, that brings it inside
the gate, and fused. A pose that
disagrees with the prediction frame after frame by a few millimetres is motion the model does
not have (a sheet that lags the hands and catches up after they stop, feet that skid), not
an outlier; the frame gate (:mod:`~mobipulator.control.gating`) has already dropped the
one-frame jumps.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mobipulator.control import pose_math as pm
from mobipulator.control.sensor import Measurement
from mobipulator.errors import InvalidValueError, check_numbers
from mobipulator.robot import Robot
from mobipulator.se2 import FloatArray, wrap_angle
from mobipulator.state import State

#: Indices of the two poses in the state vector.
ROBOT = slice(0, 3)
SHEET = slice(3, 6)
GAINS = slice(6, 10)
OFFSETS = slice(10, 14)
TURN = slice(14, 16)  # turn efficiency of the hands' drive, of the feet's drive
FOLLOW = 16  # the share of the hands' motion the sheet makes over the desk (1: no slip)
N_WITH_SERVO = 17
_ETA_RANGE = (0.1, 1.5)
_FOLLOW_RANGE = (0.5, 1.05)
_ANGLES = (2, 5)
_TIME_EPS = 1e-9


@dataclass(frozen=True)
class EstimatorOptions:
    """Options of :class:`PoseEstimator` (SI units).

    Attributes:
        wheel_speed_noise_rel: a wheel's speed error as a fraction of its commanded speed.
        wheel_speed_noise_abs: [rad/s] every wheel's speed error on top of that (moving or
            not: the offsets that are not estimated, slip).
        noise_correlation_s: [s] correlation time of the wheel-speed error (slip and servo
            mismatch are not white: they last).
        pose_noise_floor_m: [m/sqrt(s)] random walk of every position, moving or not.
        angle_noise_floor_rad: [rad/sqrt(s)] random walk of every heading.
        estimate_servo_errors: add the four wheels' speed gains and offsets and the two drives'
            turn efficiencies to the state.
        gain_prior_std: standard deviation of each gain at the start (1 is the mean).
        offset_prior_std: [rad/s] standard deviation of each offset at the start (0 the mean).
        gain_random_walk: [1/sqrt(s)] drift of each gain.
        offset_random_walk: [rad/s/sqrt(s)] drift of each offset.
        estimate_turn_efficiency: let the turn efficiencies move from 1 (off by default: the
            friction model's slip has a threshold in the curvature, not a constant ratio, and a
            learnt ratio makes the feedback ask for tighter turns that slip more).
        turn_prior_std: standard deviation of each drive's turn efficiency at the start (1 is
            the mean: no slip).
        turn_random_walk: [1/sqrt(s)] drift of each turn efficiency (slip changes with where
            the wheels stand).
        gate_chi2: Mahalanobis gate of each measured pose (3 dof; 16.27 is 99.9 %).
        reacquire_after: a pose rejected this many times in a row is taken as it is measured.
        adapt_after: from this many rejections of a pose in a row on (and before
            ``reacquire_after``), its covariance is faded so that it is fused (see the module
            docstring); 0: off.
        adapt_max_scale: the largest factor the fading scales a pose's covariance by.
        history_s: [s] of steps kept to fuse late frames.
        estimate_sheet_follow: learn the sheet's follow factor ``kappa``: over a step the
            sheet makes ``kappa`` of the motion over the desk the hands' kinematics gives it
            (the rest is the hands slipping over a sheet the desk holds back: it lags the
            hands in a carry, moves less than pushed), along the screw between the two poses.
        follow_prior_std: standard deviation of ``kappa`` at the start (1 is the mean).
        follow_random_walk: [1/sqrt(s)] drift of ``kappa`` (the desk holds the sheet more in
            some places than in others).
        initial_position_std_m, initial_angle_std_rad: uncertainty of the starting poses.
    """

    wheel_speed_noise_rel: float = 0.05
    wheel_speed_noise_abs: float = 0.05
    noise_correlation_s: float = 0.5
    pose_noise_floor_m: float = 2e-4
    angle_noise_floor_rad: float = 1e-3
    estimate_servo_errors: bool = True
    gain_prior_std: float = 0.1
    offset_prior_std: float = 0.2
    gain_random_walk: float = 0.005
    offset_random_walk: float = 0.01
    estimate_turn_efficiency: bool = False
    turn_prior_std: float = 0.3
    turn_random_walk: float = 0.05
    gate_chi2: float = 16.27
    reacquire_after: int = 5
    adapt_after: int = 2
    adapt_max_scale: float = 100.0
    history_s: float = 1.0
    estimate_sheet_follow: bool = True
    follow_prior_std: float = 0.05
    follow_random_walk: float = 0.01
    initial_position_std_m: float = 0.01
    initial_angle_std_rad: float = 0.05

    def __post_init__(self) -> None:
        non_negative = (
            "wheel_speed_noise_rel",
            "wheel_speed_noise_abs",
            "pose_noise_floor_m",
            "angle_noise_floor_rad",
            "gain_prior_std",
            "offset_prior_std",
            "gain_random_walk",
            "offset_random_walk",
            "turn_prior_std",
            "turn_random_walk",
            "follow_prior_std",
            "follow_random_walk",
        )
        check_numbers(self, non_negative, note=" (SI units)")
        positive = (
            "noise_correlation_s",
            "gate_chi2",
            "history_s",
            "initial_position_std_m",
            "initial_angle_std_rad",
            "adapt_max_scale",
        )
        check_numbers(self, positive, positive=True, note=" (SI units)")
        r = self.reacquire_after
        if isinstance(r, bool) or not isinstance(r, int) or r < 1:
            raise InvalidValueError("reacquire_after", r, "an integer >= 1")
        a = self.adapt_after
        if isinstance(a, bool) or not isinstance(a, int) or a < 0:
            raise InvalidValueError("adapt_after", a, "an integer >= 0 (0: off)")


@dataclass(frozen=True)
class FusionOutcome:
    """What happened to one measurement.

    Attributes:
        time: [s] the frame's time.
        accepted: the parts fused ("robot", "sheet").
        rejected: the parts the gate refused, with their Mahalanobis distance squared.
        reacquired: the parts taken as measured after too many rejections.
        dropped: why the whole frame was not used ("" when it was).
        adapted: the accepted parts that were fused only after their covariance was faded
            (``EstimatorOptions.adapt_after``).
    """

    time: float
    accepted: tuple[str, ...] = ()
    rejected: tuple[tuple[str, float], ...] = ()
    reacquired: tuple[str, ...] = ()
    dropped: str = ""
    adapted: tuple[str, ...] = ()


#: What slip adds to a step's twists: (6,) offsets of the robot's twist over the desk and of
#: its twist over the sheet (at R, robot axes) and (6,) their standard deviations.
Slip = tuple[FloatArray, FloatArray]

#: A slip model: (the estimated state, the wheels' effective speeds (4,)) -> Slip.
SlipModel = Callable[[State, FloatArray], Slip]


@dataclass
class _Step:
    t0: float
    w: FloatArray
    dt: float
    x0: FloatArray
    P0: FloatArray
    slip: Slip | None = None


# --------------------------------------------------------------------------------------------
# The process model on plain floats (called ~12 times per control step)


def effective_speeds(x: FloatArray, w: FloatArray) -> FloatArray:
    """(4,) [rad/s] the wheels' speeds ``g w + o`` under the state's servo errors (if any)."""
    if x.shape[0] >= N_WITH_SERVO:
        return np.asarray(x[GAINS] * w + x[OFFSETS], dtype=float)
    return np.asarray(w, dtype=float)


def turn_efficiency(x: FloatArray) -> tuple[float, float]:
    """(hands, feet) turn efficiencies of the state, clipped to a sane range (1, 1 without)."""
    if x.shape[0] >= N_WITH_SERVO:
        lo, hi = _ETA_RANGE
        return (min(max(float(x[14]), lo), hi), min(max(float(x[15]), lo), hi))
    return (1.0, 1.0)


def sheet_follow(x: FloatArray) -> float:
    """The state's sheet follow factor, clipped to a sane range (1 without)."""
    if x.shape[0] >= N_WITH_SERVO:
        lo, hi = _FOLLOW_RANGE
        return min(max(float(x[FOLLOW]), lo), hi)
    return 1.0


def predict_poses(
    robot: Robot, x: FloatArray, u: FloatArray, dt: float, offset: FloatArray | None = None
) -> FloatArray:
    """The state after the wheels turned at speeds ``u`` (4,) [rad/s] for ``dt`` [s].

    Only the two poses change; servo errors (if in ``x``) are carried unchanged. ``offset``
    (6,): added to the robot's twist over the desk and over the sheet (a slip model's).
    """
    a, b, c = robot.a, robot.b, robot.c
    eta_h, eta_f = turn_efficiency(x)
    w1, w2, w3, w4 = (float(v) for v in u)
    T = (float(x[0]), float(x[1]), float(x[2]))
    P = (float(x[3]), float(x[4]), float(x[5]))
    S = pm.compose(pm.inverse(P), T)
    om = eta_f * c / (2 * b) * (w4 - w3)
    om_rel = eta_h * c / (2 * b) * (w2 - w1)
    xi_t = [0.5 * c * (w3 + w4), a * om, om]
    xi_s = [0.5 * c * (w1 + w2), -a * om_rel, om_rel]
    if offset is not None:
        for i in range(3):
            xi_t[i] += float(offset[i])
            xi_s[i] += float(offset[3 + i])
    T1 = pm.compose(T, pm.exp(xi_t[0] * dt, xi_t[1] * dt, xi_t[2] * dt))
    S1 = pm.compose(S, pm.exp(xi_s[0] * dt, xi_s[1] * dt, xi_s[2] * dt))
    P1 = pm.compose(T1, pm.inverse(S1))
    kappa = sheet_follow(x)
    if kappa != 1.0:
        # The sheet makes kappa of its kinematic motion; the robot's pose on it follows.
        d = pm.log(pm.compose(pm.inverse(P), P1))
        P1 = pm.compose(P, pm.exp(kappa * d[0], kappa * d[1], kappa * d[2]))
    out = x.copy()
    out[0:3] = T1
    out[3:6] = P1
    return out


def predict_mean(robot: Robot, x: FloatArray, w: FloatArray, dt: float) -> FloatArray:
    """The state after holding the commanded wheel speeds ``w`` (4,) [rad/s] for ``dt`` [s]."""
    return predict_poses(robot, x, effective_speeds(x, w), dt)


def _jacobians(
    robot: Robot, x: FloatArray, w: FloatArray, dt: float, offset: FloatArray | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Mean after the step, d(mean)/dx and d(mean)/du (u the effective speeds)."""
    u = effective_speeds(x, w)
    f0 = predict_poses(robot, x, u, dt, offset)
    n = x.shape[0]
    F = np.eye(n)
    h = 1e-7
    for j in range(6) if n < N_WITH_SERVO else (0, 1, 2, 3, 4, 5, 14, 15, FOLLOW):
        xp = x.copy()
        xp[j] += h
        F[:6, j] = (predict_poses(robot, xp, u, dt, offset)[:6] - f0[:6]) / h
    G = np.zeros((n, 4))
    hw = 1e-6
    for j in range(4):
        up = u.copy()
        up[j] += hw
        G[:6, j] = (predict_poses(robot, x, up, dt, offset)[:6] - f0[:6]) / hw
    if n >= N_WITH_SERVO:
        F[:6, GAINS] = G[:6] * w  # du_j/dg_j = w_j
        F[:6, OFFSETS] = G[:6]  # du_j/do_j = 1
    return f0, F, G


class PoseEstimator:
    """The EKF of the module docstring. ``time`` [s] is the world-clock time of the estimate."""

    def __init__(
        self,
        robot: Robot,
        start: State,
        options: EstimatorOptions | None = None,
        time: float = 0.0,
        slip_model: SlipModel | None = None,
    ) -> None:
        self.robot = robot
        self.slip_model = slip_model
        self.options = o = options or EstimatorOptions()
        n = N_WITH_SERVO if o.estimate_servo_errors else 6
        x = np.zeros(n)
        x[ROBOT] = np.asarray(start.T_desk_robot, dtype=float)
        x[SHEET] = np.asarray(start.T_desk_sheet, dtype=float)
        if n == N_WITH_SERVO:
            x[GAINS] = 1.0
            x[TURN] = 1.0
            x[FOLLOW] = 1.0
        self.x = x
        self.P = self._initial_cov()
        self.time = float(time)
        self.history: list[_Step] = []
        self.last_fused_time = -math.inf
        self.last_accepted_time = -math.inf
        self._rejections = {"robot": 0, "sheet": 0}
        self.frames_dropped = 0
        #: ([m], [rad]) the noise the last measurement fused says it has.
        self.last_noise = (0.0, 0.0)

    def _initial_cov(self) -> FloatArray:
        o = self.options
        p2, a2 = o.initial_position_std_m**2, o.initial_angle_std_rad**2
        d = [p2, p2, a2, p2, p2, a2]
        if o.estimate_servo_errors:
            d += [o.gain_prior_std**2] * 4 + [o.offset_prior_std**2] * 4
            d += [o.turn_prior_std**2 if o.estimate_turn_efficiency else 0.0] * 2
            d += [o.follow_prior_std**2 if o.estimate_sheet_follow else 0.0]
        return np.diag(d)

    # ------------------------------------------------------------------------------------
    @property
    def state(self) -> State:
        """The estimated state (robot on the desk, robot on the sheet)."""
        T = self.x[ROBOT].copy()
        P = self.x[SHEET]
        S = np.array(pm.compose(pm.inverse((P[0], P[1], P[2])), (T[0], T[1], T[2])))
        return State(T, S)

    @property
    def gains(self) -> FloatArray:
        """(4,) the estimated wheel speed gains (ones when they are not estimated)."""
        return self.x[GAINS].copy() if self.x.shape[0] >= N_WITH_SERVO else np.ones(4)

    @property
    def offsets(self) -> FloatArray:
        """(4,) [rad/s] the estimated wheel speed offsets (zeros when not estimated)."""
        return self.x[OFFSETS].copy() if self.x.shape[0] >= N_WITH_SERVO else np.zeros(4)

    @property
    def follow(self) -> float:
        """The estimated sheet follow factor (1 when it is not estimated)."""
        return sheet_follow(self.x)

    @property
    def turn(self) -> tuple[float, float]:
        """(hands, feet) the estimated turn efficiencies (1, 1 when not estimated)."""
        return turn_efficiency(self.x)

    def command_for(self, u: ArrayLike) -> FloatArray:
        """(4,) [rad/s] the command that makes the drives move as wheel speeds ``u`` would
        without slip: each pair's difference divided by its turn efficiency, then through the
        servo errors, ``(u' - o) / g`` (gains clipped to [0.5, 2] against a wild estimate)."""
        uu = np.asarray(u, dtype=float).copy()
        for (i, j), eta in zip(((0, 1), (2, 3)), self.turn, strict=True):
            mean, half = 0.5 * (uu[i] + uu[j]), 0.5 * (uu[j] - uu[i]) / eta
            uu[i], uu[j] = mean - half, mean + half
        return (uu - self.offsets) / np.clip(self.gains, 0.5, 2.0)

    def position_std(self, part: slice) -> float:
        """[m] the largest standard deviation of the part's position (robot or sheet)."""
        B = self.P[part, part][:2, :2]
        return float(math.sqrt(max(np.linalg.eigvalsh(B)[-1], 0.0)))

    def angle_std(self, part: slice) -> float:
        """[rad] standard deviation of the part's heading."""
        i = part.start + 2
        return float(math.sqrt(max(self.P[i, i], 0.0)))

    # ------------------------------------------------------------------------------------
    def _propagate(
        self, x: FloatArray, P: FloatArray, w: FloatArray, dt: float, slip: Slip | None = None
    ) -> tuple[FloatArray, FloatArray]:
        if dt <= 0:
            return x, P
        o = self.options
        offset = None if slip is None else slip[0]
        x1, F, G = _jacobians(self.robot, x, w, dt, offset)
        u = effective_speeds(x, w)
        sigma = o.wheel_speed_noise_rel * np.abs(u) + o.wheel_speed_noise_abs
        Qw = np.diag(sigma**2 * (o.noise_correlation_s / dt))
        Q = G @ Qw @ G.T
        if slip is not None and float(np.abs(slip[1]).max()) > 0:
            # The slip model's uncertainty, a twist error as correlated as the wheels'.
            base = np.zeros(6) if offset is None else np.asarray(offset, dtype=float)
            Gd = np.zeros((6, 6))
            for j in range(6):
                dp = base.copy()
                dp[j] += 1e-6
                Gd[:, j] = (predict_poses(self.robot, x, u, dt, dp)[:6] - x1[:6]) / 1e-6
            Qd = np.diag(np.asarray(slip[1], dtype=float) ** 2 * (o.noise_correlation_s / dt))
            Q[:6, :6] += Gd @ Qd @ Gd.T
        fp, fa = o.pose_noise_floor_m**2 * dt, o.angle_noise_floor_rad**2 * dt
        Q[np.diag_indices(6)] += [fp, fp, fa, fp, fp, fa]
        if x.shape[0] >= N_WITH_SERVO:
            Q[np.arange(6, 10), np.arange(6, 10)] += o.gain_random_walk**2 * dt
            Q[np.arange(10, 14), np.arange(10, 14)] += o.offset_random_walk**2 * dt
            if o.estimate_turn_efficiency:
                Q[np.arange(14, 16), np.arange(14, 16)] += o.turn_random_walk**2 * dt
            if o.estimate_sheet_follow:
                Q[FOLLOW, FOLLOW] += o.follow_random_walk**2 * dt
        P1 = F @ P @ F.T + Q
        return x1, 0.5 * (P1 + P1.T)

    def predict(self, wheel_speeds: ArrayLike, dt: float) -> None:
        """Advance the estimate by holding the commanded ``wheel_speeds`` (4,) for ``dt`` [s]."""
        w = np.asarray(wheel_speeds, dtype=float)
        if dt <= 0:
            return
        slip = None
        if self.slip_model is not None:
            slip = self.slip_model(self.state, effective_speeds(self.x, w))
        self.history.append(_Step(self.time, w.copy(), dt, self.x.copy(), self.P.copy(), slip))
        self.x, self.P = self._propagate(self.x, self.P, w, dt, slip)
        self.time += dt
        horizon = self.time - self.options.history_s
        while self.history and self.history[0].t0 + self.history[0].dt < horizon:
            self.history.pop(0)

    def inflate(self, position_std_m: float, angle_std_rad: float) -> None:
        """Add the variance of an unmodelled motion to both poses: ``position_std_m`` [m] on
        each coordinate and ``angle_std_rad`` [rad] on each angle, now and in the buffered
        steps (a late frame predicts again from them), so the next frames pull the estimate
        where the camera sees it (after a move that may have skidded, for example)."""
        p, a = float(position_std_m) ** 2, float(angle_std_rad) ** 2
        add = np.array([p, p, a, p, p, a])
        idx = np.diag_indices(6)
        self.P[idx] += add
        for step in self.history:
            step.P0 = step.P0.copy()
            step.P0[idx] += add

    def widen_offsets(self, std: ArrayLike) -> None:
        """Add ``std`` (4,) [rad/s] of standard deviation to each wheel's estimated offset, now
        and in the buffered steps (as :meth:`inflate`), so the next frames learn the offsets
        again (after the servo model in front of them changed); nothing without servo errors
        in the state."""
        if self.x.shape[0] < N_WITH_SERVO:
            return
        add = np.asarray(std, dtype=float) ** 2
        idx = (np.arange(OFFSETS.start, OFFSETS.stop),) * 2
        self.P[idx] += add
        for step in self.history:
            step.P0 = step.P0.copy()
            step.P0[idx] += add

    # ------------------------------------------------------------------------------------
    def fuse(self, m: Measurement) -> FusionOutcome:
        """Fuse a frame at the time it was taken and predict again up to now."""
        tm = float(m.time)
        if tm < self.last_fused_time - _TIME_EPS:
            self.frames_dropped += 1
            return FusionOutcome(tm, dropped="older than a frame already fused")
        tm = min(tm, self.time)
        if tm < self.time - _TIME_EPS:
            j = next(
                (
                    k
                    for k in range(len(self.history) - 1, -1, -1)
                    if self.history[k].t0 <= tm + _TIME_EPS
                ),
                None,
            )
            if j is None:
                self.frames_dropped += 1
                return FusionOutcome(tm, dropped="older than the filter's history")
            step = self.history[j]
            head = tm - step.t0
            x, P = self._propagate(step.x0, step.P0, step.w, head, step.slip)
            x, P, outcome = self._update(x, P, m)
            tail = step.t0 + step.dt - tm
            if head > _TIME_EPS:
                step.dt = head
                self.history.insert(j + 1, _Step(tm, step.w, tail, x.copy(), P.copy(), step.slip))
                rest = self.history[j + 1 :]
            else:
                step.x0, step.P0 = x.copy(), P.copy()
                rest = self.history[j:]
            x, P = self._propagate(x, P, rest[0].w, rest[0].dt, rest[0].slip)
            for s in rest[1:]:
                s.x0, s.P0 = x.copy(), P.copy()
                x, P = self._propagate(x, P, s.w, s.dt, s.slip)
            self.x, self.P = x, P
        else:
            self.x, self.P, outcome = self._update(self.x, self.P, m)
        self.last_fused_time = tm
        if outcome.accepted or outcome.reacquired:
            self.last_accepted_time = max(self.last_accepted_time, tm)
        return outcome

    def _update(
        self, x: FloatArray, P: FloatArray, m: Measurement
    ) -> tuple[FloatArray, FloatArray, FusionOutcome]:
        o = self.options
        accepted: list[str] = []
        rejected: list[tuple[str, float]] = []
        reacquired: list[str] = []
        adapted: list[str] = []
        R = np.diag([m.position_std_m**2, m.position_std_m**2, m.angle_std_rad**2])
        self.last_noise = (float(m.position_std_m), float(m.angle_std_rad))
        for name, part, z in (("robot", ROBOT, m.robot), ("sheet", SHEET, m.sheet)):
            if z is None:
                continue
            zz = np.asarray(z, dtype=float)
            y = zz - x[part]
            y[2] = float(wrap_angle(y[2]))
            S = P[part, part] + R
            d2 = float(y @ np.linalg.solve(S, y))
            k = self._rejections[name] + 1  # this rejection's place in a row of them
            if d2 > o.gate_chi2 and o.adapt_after and o.adapt_after <= k < o.reacquire_after:
                # Fade the pose's own covariance block by the least factor, in steps of 1.5,
                # that brings the pose inside the gate, and fuse it then: (lam - 1) times the
                # block is the process noise of a motion the model did not have; it is added
                # to that pose alone (the correlations kept as they are), so the other pose
                # is not dragged along by it.
                lam = 1.5 * d2 / o.gate_chi2
                while True:
                    lam = min(lam, o.adapt_max_scale)
                    Pf = P.copy()
                    Pf[part, part] = lam * P[part, part]
                    Sf = Pf[part, part] + R
                    d2f = float(y @ np.linalg.solve(Sf, y))
                    if d2f <= o.gate_chi2:
                        P, S, d2 = Pf, Sf, d2f
                        adapted.append(name)
                        break
                    if lam >= o.adapt_max_scale:
                        break
                    lam *= 1.5
            if d2 > o.gate_chi2:
                self._rejections[name] += 1
                if self._rejections[name] < o.reacquire_after:
                    rejected.append((name, d2))
                    continue
                # Lost: take the pose as measured, forget its correlations.
                x = x.copy()
                x[part] = x[part] + y
                P = P.copy()
                P[part, :] = 0.0
                P[:, part] = 0.0
                P[part, part] = self._initial_cov()[part, part]
                self._rejections[name] = 0
                reacquired.append(name)
                continue
            self._rejections[name] = 0
            K = np.linalg.solve(S, P[part, :]).T  # P H^T S^-1, H selects the part
            x = x + K @ y
            IKH = np.eye(P.shape[0])
            IKH[:, part] -= K
            P = IKH @ P @ IKH.T + K @ R @ K.T
            P = 0.5 * (P + P.T)
            accepted.append(name)
        out = FusionOutcome(m.time, tuple(accepted), tuple(rejected), tuple(reacquired))
        return x, P, replace(out, adapted=tuple(adapted))

    def to_dict(self) -> dict[str, Any]:
        """The estimate as plain lists (robot, sheet, gains, covariance diagonal)."""
        return {
            "time": self.time,
            "robot": [float(v) for v in self.x[ROBOT]],
            "sheet": [float(v) for v in self.x[SHEET]],
            "gains": [float(v) for v in self.gains],
            "offsets": [float(v) for v in self.offsets],
            "turn_efficiency": list(self.turn),
            "sheet_follow": sheet_follow(self.x),
            "std": [float(math.sqrt(max(v, 0.0))) for v in np.diag(self.P)],
        }
