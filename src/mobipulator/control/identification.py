"""Online identification of the servos' lag, slew rate and dead band from the camera, per run.

The estimator (:mod:`~mobipulator.control.estimator`) learns each wheel's speed gain ``g`` and
offset ``o`` (a wheel commanded ``w`` turns at ``g w + o``). A real servo also answers late
(its speed follows the command with a lag) and not at all to a small command (a dead band
around its neutral pulse), and some cannot change speed faster than a slew rate (an
acceleration limit); left out of the prediction, every change of command makes the
estimate run ahead of the camera, the gate refuses the frames and the plan's tube is left.

:class:`ServoDynamics` is the generic servo front the prediction and the commands go through:
the command through a dead band ``d`` [rad/s] (``|w| <= d`` gives 0, above it ``w - d sign(w)``)
and then a first-order lag of ``lag_s`` [s] (exactly discretised per control step) whose change
of speed is at most ``slew_rad_s2`` [rad/s^2] (``inf``: no limit) per second. Its
:meth:`~ServoDynamics.compensate` is the command that gives a wanted speed through the dead band.

:class:`ServoIdentifier` fits ``(lag_s, d)`` from what the run did: the commands of every control
step and the robot's poses the estimator fused. Between two fused frames ``Delta t`` apart the
feet's unicycle (the rear-axle midpoint on the desk) moved forward by ``D`` and turned by
``Theta``: the feet's wheels turned by ``phi_3, phi_4`` (KINEMATICS.md §2: ``D = c (phi_3 +
phi_4) / 2``, ``Theta = c (phi_4 - phi_3) / 2b``). For each ``(lag, d)`` of a grid, the
commands through :class:`ServoDynamics` give each wheel's turn ``Phi_i`` over the interval, and
``phi_i = g_i Phi_i + o_i Delta t`` is a linear least-squares fit of ``(g_i, o_i)``; the pair
with the least residual wins, when it beats the plain model (no lag, no dead band) by
``min_improvement`` and the run has moved enough. With ``fit_slew`` the grid's triples are
``(lag, d, slew)``; a finite slew rate is taken only when it beats the best unlimited fit by
``min_improvement`` too (a world without one reads ``inf``, the lag and dead band fitted
exactly as without the term).
A slew limit left out reads as a shorter lag and a smaller dead band. Only the feet are used:
the hands' motion on the sheet also carries the sheet's slip under them (the estimator's
sheet-follow factor). The
fit assumes only this generic structure (lag, slew rate, dead band, gain, offset), not any
world's model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mobipulator.control import pose_math as pm
from mobipulator.errors import InvalidValueError, is_finite_number
from mobipulator.robot import Robot
from mobipulator.se2 import FloatArray

#: [s] the lags tried (0 included: no lag).
LAG_GRID = (0.0, 0.02, 0.04, 0.06, 0.08, 0.10, 0.12, 0.14, 0.17, 0.2)
#: [rad/s] the dead bands tried (0 included: none).
DEAD_BAND_GRID = (0.0, 0.04, 0.08, 0.12, 0.16, 0.2, 0.25)
#: [rad/s^2] the slew-rate limits tried (inf first: no limit).
SLEW_GRID = (math.inf, 60.0, 40.0, 30.0, 22.0, 16.0, 11.0)


def _slew_limited(
    s0: FloatArray, new: FloatArray, mean: FloatArray, limit: Any, dt: float
) -> tuple[FloatArray, FloatArray]:
    """The speed after one step of ``dt`` [s] and its mean over the step, with the change of
    speed ``new - s0`` held to ``limit`` [rad/s^2] (broadcast; ``inf``: unchanged). A clipped
    step is a ramp at the limit, whose mean is its midpoint."""
    lim = limit * dt
    step = np.clip(new - s0, -lim, lim)
    clipped = step != new - s0
    return s0 + step, np.where(clipped, s0 + 0.5 * step, mean)


class ServoDynamics:
    """The command through a dead band, then a first-order lag whose change of speed is held to
    a slew rate (see the module docstring).

    ``speeds`` (4,) [rad/s] is the lagged command (before the gains and offsets) now."""

    def __init__(
        self, lag_s: float = 0.0, dead_band: float = 0.0, slew_rad_s2: float = math.inf
    ) -> None:
        self.lag_s = float(lag_s)
        self.dead_band = float(dead_band)
        self.slew_rad_s2 = float(slew_rad_s2)
        self.speeds = np.zeros(4)

    def target(self, w: ArrayLike) -> FloatArray:
        """(4,) the command after the dead band."""
        arr = np.asarray(w, dtype=float)
        return np.sign(arr) * np.maximum(np.abs(arr) - self.dead_band, 0.0)

    def advance(self, w: ArrayLike, dt: float) -> FloatArray:
        """Hold the command ``w`` (4,) for ``dt`` [s]; the mean lagged command over the step
        (what the wheels turn at, before the gains and offsets, on average: the estimator
        predicts with it)."""
        tgt = self.target(w)
        s0 = self.speeds
        if dt <= 0:
            return tgt
        if self.lag_s <= 0:
            new, mean = tgt.copy(), tgt
        else:
            k = math.exp(-dt / self.lag_s)
            new = tgt + (s0 - tgt) * k
            # Mean of tgt + (s0 - tgt) exp(-t / lag) over [0, dt].
            mean = np.asarray(tgt + (s0 - tgt) * self.lag_s * (1.0 - k) / dt, dtype=float)
        if math.isfinite(self.slew_rad_s2):
            new, mean = _slew_limited(s0, new, mean, self.slew_rad_s2, dt)
        self.speeds = new
        return np.asarray(mean, dtype=float)

    def compensate(self, x: ArrayLike, smooth: float = 0.02) -> FloatArray:
        """(4,) [rad/s] the command whose dead-banded value is ``x``: ``x + d sign(x)``,
        ramped in over ``|x| < smooth`` [rad/s] (no chatter about zero)."""
        arr = np.asarray(x, dtype=float)
        if self.dead_band <= 0:
            return arr
        ramp = np.clip(np.abs(arr) / smooth, 0.0, 1.0)
        return np.asarray(arr + self.dead_band * np.sign(arr) * ramp, dtype=float)


@dataclass(frozen=True)
class Identified:
    """The servos' lag, dead band and slew rate the run's data say, with how sure the fit is.

    Attributes:
        lag_s: [s].
        dead_band: [rad/s].
        slew_rad_s2: [rad/s^2] the largest change of speed per second (``inf``: none seen).
        residual: [rad] RMS residual of the wheel turns at the fit.
        plain_residual: [rad] the same with no lag and no dead band.
        intervals: frame intervals of the feet used.
        time: [s] world time of the fit.
        hand_intervals: frame intervals of the hands used (``fit_hands``; 0: none).
    """

    lag_s: float
    dead_band: float
    residual: float
    plain_residual: float
    intervals: int
    time: float
    slew_rad_s2: float = math.inf
    hand_intervals: int = 0


@dataclass(frozen=True)
class IdentificationOptions:
    """Options of :class:`ServoIdentifier` (SI units).

    Attributes:
        window_s: [s] of history fitted (the newest).
        every_s: [s] of world time between fits.
        min_intervals: frame intervals needed before a fit is used.
        min_turn_rad: [rad] the feet's wheels must have turned this much in all (excitation).
        min_improvement: the fit must beat the plain model's residual by this fraction.
        interval_s: (shortest, longest) [s] frame interval used.
        fit_slew: also fit a slew-rate limit (``SLEW_GRID``). Off by default: in the closed
            loop's unknown worlds (benchmarks/unknown_world.py, tuning seeds 200-210) the camera's
            noise leaves a slew limit only 2-4 % better than none, and the runs where it was
            taken ended no closer (docs/closed-loop.md).
        fit_hands: fit the dead band from the hands' motion too (the robot's poses on the
            sheet), one dead band for all four servos: the feet mostly turn one way, where a
            dead band reads as an offset, while the hands hold the sheet still and turn it
            both ways in the corrective moves. Off by default: it finished the two harsh
            unknown worlds whose heading was left over a degree off (a4-carry 111,
            letter-obstacles 120), but the hands' data over-read the dead band under some
            sheet laws (a4-obstacle-course 203: 0.25 rad/s for 0.14-0.18) and the held-out
            harsh a4-corner 101 failed with it (docs/closed-loop.md).
        feet_still_rad: [rad] the hands' fit uses the frame intervals in which each foot
            turned less than this (a carry drags the sheet under the standing hands).
    """

    window_s: float = 20.0
    every_s: float = 1.0
    min_intervals: int = 12
    min_turn_rad: float = 6.0
    min_improvement: float = 0.1
    interval_s: tuple[float, float] = (0.3, 0.8)
    fit_slew: bool = False
    fit_hands: bool = False
    feet_still_rad: float = 0.5

    def __post_init__(self) -> None:
        for flag in ("fit_slew", "fit_hands"):
            if not isinstance(getattr(self, flag), bool):
                raise InvalidValueError(
                    f"identification.{flag}", getattr(self, flag), "true or false"
                )
        for name in ("window_s", "every_s", "min_turn_rad", "feet_still_rad"):
            v = getattr(self, name)
            if not is_finite_number(v) or v <= 0:
                raise InvalidValueError(f"identification.{name}", v, "a finite number > 0")
        v = self.min_improvement
        if not is_finite_number(v) or not (0 <= v < 1):
            raise InvalidValueError("identification.min_improvement", v, "a number in [0, 1)")
        n = self.min_intervals
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise InvalidValueError("identification.min_intervals", n, "an integer >= 2")
        lo, hi = self.interval_s
        if not (is_finite_number(lo) and is_finite_number(hi) and 0 < lo < hi):
            raise InvalidValueError("identification.interval_s", self.interval_s, "0 < lo < hi")


class ServoIdentifier:
    """Fits the servos' lag and dead band from commands and fused robot poses."""

    def __init__(self, robot: Robot, options: IdentificationOptions | None = None) -> None:
        self.robot = robot
        self.o = options or IdentificationOptions()
        self.t0: float | None = None
        self.dt: float | None = None
        self.commands: list[FloatArray] = []  # one per control step from t0
        self.frames: list[tuple[float, pm.Pose]] = []  # (time, robot pose), fused
        # (time, the robot's pose on the sheet, on the desk) of frames whose two poses were
        # both fused (the hands' data, fit_hands).
        self.shapes: list[tuple[float, pm.Pose, pm.Pose]] = []
        self.last_fit = -math.inf
        self.result: Identified | None = None

    def command(self, t: float, w: ArrayLike, dt: float) -> None:
        """The command ``w`` (4,) held from ``t`` [s] for ``dt`` (one control step)."""
        if self.t0 is None:
            self.t0, self.dt = float(t), float(dt)
        self.commands.append(np.asarray(w, dtype=float).copy())

    def frame(self, t: float, robot_pose: ArrayLike, sheet_pose: ArrayLike | None = None) -> None:
        """A robot pose the estimator fused, taken at ``t`` [s], and the sheet pose of the same
        frame when that was fused too."""
        p = np.asarray(robot_pose, dtype=float)
        T = (float(p[0]), float(p[1]), float(p[2]))
        self.frames.append((float(t), T))
        if sheet_pose is not None:
            q = np.asarray(sheet_pose, dtype=float)
            P = (float(q[0]), float(q[1]), float(q[2]))
            self.shapes.append((float(t), pm.compose(pm.inverse(P), T), T))

    def maybe_fit(self, now: float) -> Identified | None:
        """Fit again when ``every_s`` has passed; the newest accepted fit (or None)."""
        if now - self.last_fit < self.o.every_s:
            return self.result
        self.last_fit = now
        r = self.result
        fit = self.fit(now, None if r is None else (r.lag_s, r.dead_band, r.slew_rad_s2))
        if fit is not None:
            self.result = fit
        return self.result

    def _intervals(self, now: float, hands: bool = False) -> tuple[Any, FloatArray, FloatArray]:
        """(K, 2) step indices [start, end), (K, 2) measured turns of the axle's two wheels
        [rad]: 3, 4 from the robot's poses on the desk (the feet's axle at ``x = -a``), or
        (``hands``) 1, 2 from its poses on the sheet (the hands' axle at ``x = +a``), only over
        intervals in which the feet turned less than ``feet_still_rad`` (a carry drags the
        sheet under the hands, which the hands' commands do not explain)."""
        assert self.t0 is not None and self.dt is not None
        lo, hi = self.o.interval_s
        frames = [
            f
            for f in (self.shapes if hands else self.frames)
            if f[0] >= now - self.o.window_s and f[0] >= self.t0
        ]
        spans, turns, lengths = [], [], []
        i = 0
        n_steps = len(self.commands)
        while i < len(frames) - 1:
            t_a = frames[i][0]
            j = i + 1
            while j < len(frames) and frames[j][0] - t_a < lo:
                j += 1
            if j >= len(frames):
                break
            t_b = frames[j][0]
            if t_b - t_a <= hi:
                ka = round((t_a - self.t0) / self.dt)
                kb = round((t_b - self.t0) / self.dt)
                if 0 <= ka < kb <= n_steps:
                    feet = self._axle_turns(frames[i][-1], frames[j][-1], -self.robot.a)
                    if not hands:
                        spans.append((ka, kb))
                        turns.append(feet)
                        lengths.append((kb - ka) * self.dt)
                    elif max(abs(feet[0]), abs(feet[1])) < self.o.feet_still_rad:
                        spans.append((ka, kb))
                        turns.append(self._axle_turns(frames[i][1], frames[j][1], self.robot.a))
                        lengths.append((kb - ka) * self.dt)
            i = j
        return (
            np.array(spans, dtype=int).reshape(-1, 2),
            np.array(turns, dtype=float).reshape(-1, 2),
            np.array(lengths, dtype=float),
        )

    def _axle_turns(self, T_a: pm.Pose, T_b: pm.Pose, axle: float) -> tuple[float, float]:
        """[rad] the turns of an axle's two wheels (left, right) between two poses of the
        robot (on the desk for the feet, on the sheet for the hands), the axle at ``x =
        axle`` [m] in robot axes: the axle's midpoint is a unicycle (KINEMATICS.md §2)."""
        b, c = self.robot.b, self.robot.c
        Q_a = pm.compose(T_a, (axle, 0.0, 0.0))
        Q_b = pm.compose(T_b, (axle, 0.0, 0.0))
        rel = pm.compose(pm.inverse(Q_a), Q_b)
        th = pm.wrap(rel[2])
        # The forward distance of the arc that joins them.
        chord = math.hypot(rel[0], rel[1])
        arc = chord if abs(th) < 1e-6 else chord * (0.5 * th) / math.sin(0.5 * th)
        dist = math.copysign(arc, rel[0])
        s_sum = 2 * dist / c  # phi3 + phi4 (phi1 + phi2)
        s_diff = 2 * b * th / c  # phi4 - phi3 (phi2 - phi1)
        return (0.5 * (s_sum - s_diff), 0.5 * (s_sum + s_diff))

    def fit(
        self, now: float, current: tuple[float, float, float] | None = None
    ) -> Identified | None:
        """The best (lag, dead band, slew rate) of the grid over the window, or None when the
        data do not say (too few intervals, too little motion, or no better than the plain
        model). ``current``: the triple in use, kept unless the best beats it by
        ``min_improvement`` (the fit does not flip between neighbours of the grid that the data
        cannot tell apart, e.g. the dead band while the feet stand still)."""
        slews = SLEW_GRID if self.o.fit_slew else SLEW_GRID[:1]
        feet = self._grid(now, False, slews)
        if feet is None:
            return None
        res, L, B, S, n = feet
        plain = float(res[0])  # lag 0, dead band 0, no slew limit is the grid's first point
        hands = self._grid(now, True, SLEW_GRID[:1]) if self.o.fit_hands else None
        if hands is not None:
            # One dead band for all four servos: the hands' residual at each dead band (at
            # their own best lag: the sheet's slip under them reads as a lag) is added to the
            # feet's, weighed by the intervals of each.
            res_h, _, _, _, n_h = hands
            by_band = res_h.reshape(len(LAG_GRID), len(DEAD_BAND_GRID)).min(axis=0)
            grid = np.broadcast_to(
                by_band[None, :, None], (len(LAG_GRID), len(DEAD_BAND_GRID), len(slews))
            )
            res = np.sqrt((n * res**2 + n_h * grid.ravel() ** 2) / (n + n_h))
            plain = math.sqrt((n * plain**2 + n_h * float(res_h[0]) ** 2) / (n + n_h))
            if self.result is not None and self.result.hand_intervals == 0:
                # The fit in use saw the feet alone (their dead band often reads as an
                # offset): the first fit with the hands chooses afresh.
                current = None
        fit = self._choose(res, L, B, S, current, n, now, plain)
        if fit is None or hands is None:
            return fit
        return replace(fit, hand_intervals=hands[4])

    def _grid(
        self, now: float, hands: bool, slews: tuple[float, ...]
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, int] | None:
        """The residuals of one axle (the feet, or the ``hands``) over the grid with the slew
        rates ``slews``, the grid's (lag, dead band, slew) and the intervals used; None when
        the axle's data do not say (too few intervals, too little motion)."""
        if self.t0 is None or self.dt is None or len(self.commands) < 2:
            return None
        spans, turns, lengths = self._intervals(now, hands)
        if len(spans) < self.o.min_intervals:
            return None
        W = np.stack(self.commands)[:, 0:2] if hands else np.stack(self.commands)[:, 2:4]
        first = int(spans[:, 0].min())
        # Start the servo filter a second before the first interval (its state settles).
        k0 = max(0, first - round(1.0 / self.dt))
        W = W[k0:]
        spans = spans - k0
        if float(np.abs(turns).sum()) < self.o.min_turn_rad:
            return None
        L, B, S = (g.ravel() for g in np.meshgrid(LAG_GRID, DEAD_BAND_GRID, slews, indexing="ij"))
        res = self._residuals(W, spans, turns, lengths, L, B, S)
        return res, L, B, S, len(spans)

    def _residuals(
        self,
        W: FloatArray,
        spans: Any,
        turns: FloatArray,
        lengths: FloatArray,
        L: FloatArray,
        B: FloatArray,
        S: FloatArray,
    ) -> FloatArray:
        """(G,) [rad] RMS residual of the feet's wheel turns for each grid triple ``(L, B, S)``
        (lag [s], dead band [rad/s], slew rate [rad/s^2]) with the commands ``W`` (n, 2)."""
        assert self.dt is not None
        dt = self.dt
        k = np.where(L > 0, np.exp(-dt / np.maximum(L, 1e-12)), 0.0)
        mean_k = np.where(L > 0, L * (1 - k) / dt, 0.0)
        limited = np.isfinite(S)[:, None]
        n = W.shape[0]
        tgt = np.sign(W)[None] * np.maximum(np.abs(W)[None] - B[:, None, None], 0.0)  # (G, n, 2)
        s = np.zeros((len(L), 2))
        mean = np.empty_like(tgt)
        for i in range(n):
            t_i = tgt[:, i]
            m_i = t_i + (s - t_i) * mean_k[:, None]
            s_i = t_i + (s - t_i) * k[:, None]
            # The unlimited rows are left exactly as the lag alone gives them.
            s_c, m_c = _slew_limited(s, s_i, m_i, S[:, None], dt)
            mean[:, i] = np.where(limited, m_c, m_i)
            s = np.where(limited, s_c, s_i)
        cum = np.concatenate([np.zeros((len(L), 1, 2)), np.cumsum(mean * dt, axis=1)], axis=1)
        Phi = cum[:, spans[:, 1]] - cum[:, spans[:, 0]]  # (G, K, 2)
        res = np.empty(len(L))
        for g in range(len(L)):
            total = 0.0
            for wheel in range(2):
                A = np.column_stack([Phi[g, :, wheel], lengths])
                y = turns[:, wheel]
                coef, *_ = np.linalg.lstsq(A, y, rcond=None)
                r = y - A @ coef
                total += float(r @ r)
            res[g] = math.sqrt(total / (2 * len(spans)))
        return res

    def _choose(
        self,
        res: FloatArray,
        L: FloatArray,
        B: FloatArray,
        S: FloatArray,
        current: tuple[float, float, float] | None,
        intervals: int,
        now: float,
        plain: float,
    ) -> Identified | None:
        """The grid point to use: the best without a slew limit, replaced by the best with one
        only when that beats it by ``min_improvement``; None when no better than the ``plain``
        model's residual; the ``current`` triple kept unless beaten by ``min_improvement``."""
        keep = 1 - self.o.min_improvement
        unlimited = np.flatnonzero(~np.isfinite(S))
        best = int(unlimited[np.argmin(res[unlimited])])
        best_any = int(np.argmin(res))
        if math.isfinite(S[best_any]) and res[best_any] < keep * res[best]:
            best = best_any
        if res[best] > keep * plain:
            return None
        if current is not None:
            here = np.flatnonzero(
                np.isclose(L, current[0]) & np.isclose(B, current[1]) & (S == current[2])
            )
            if here.size and res[best] > keep * float(res[here[0]]):
                best = int(here[0])
        return Identified(
            float(L[best]),
            float(B[best]),
            float(res[best]),
            plain,
            intervals,
            now,
            float(S[best]),
        )
