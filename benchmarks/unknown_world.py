"""Worlds the software does not know: perturbed desks written apart from the project's models.

Nothing here imports the project's friction model, servo model or kinematics: the robot's
geometry (``a``, ``b``, ``c`` of the scenario's Robot) is all it takes, and the motion is
integrated with its own SE(2) arithmetic. A world is

- **servos** (:class:`ServoLaw`): each wheel's speed follows the command through a dead band
  (``|w| < dead_band`` gives 0, above it ``w - sign(w) dead_band``: a neutral pulse that needs a
  push), a gain and an offset, then a first-order lag of ``lag_s`` (law "lag") or a slew-rate
  limit with a short lag (law "slew"); each wheel's radius is off by ``radius_error``;
- **the sheet on the desk** (:class:`SheetLaw`): held viscously, with a hold that varies over
  the desk (a smooth field of ``hold`` at the desk's centre to ``hold * (1 + spread)`` at the
  stickiest place). Law "viscous": the sheet makes ``1 / (1 + hold)`` of the motion the hands
  would give it (the hands slip over it by the rest); law "stiction": below ``creep_m_s`` of
  sheet speed the sheet does not move at all, above it as "viscous"; law "spring": the sheet is
  pulled towards where the hands would have put it with a time constant (it lags, then
  catches up), with ``1 / (1 + hold)`` of that pull lost. The feet skid while they carry the
  held sheet: the robot turns at ``1 / (1 + foot_skid * hold)`` of its wheels' rate on the desk
  (a turn skids more than a straight line: its translation loses a third of that);
- **the camera** (:class:`UnknownCamera`): frames every ``period_s`` late by ``latency_s``,
  lost with probability ``dropout``, Gaussian noise, and now and then (``outlier_rate``) a pose
  ``outlier_m`` off in a random direction; ``fault`` = (start, end) makes every pose in that
  interval such an outlier (a camera fault).

:func:`draw_world` draws one world from a seed, in the issue's ranges ("nominal") or at their
upper ends ("harsh"), or with only one harsh part ("servos", "sheet", "camera").
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobipulator.control.sensor import Measurement
from mobipulator.physics import StepSlip, no_slip
from mobipulator.robot import Robot
from mobipulator.state import State

#: Internal integration step [s] of the servos and the sheet (the executor steps 20 ms).
SUBSTEP_S = 0.005

#: The sets of ranges :func:`draw_world` draws from.
SETS = ("nominal", "harsh", "servos", "sheet", "camera")


# -- own SE(2) arithmetic (independent of mobipulator.se2) -----------------------------------


def _compose(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, ...]:
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2])


def _inverse(a: tuple[float, ...]) -> tuple[float, float, float]:
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2])


def _exp(vx: float, vy: float, om: float) -> tuple[float, float, float]:
    """The pose reached by holding the body twist (vx, vy, om) for one unit of time."""
    if abs(om) < 1e-9:
        return (vx, vy, om)
    s, c = math.sin(om), math.cos(om)
    return ((s * vx - (1 - c) * vy) / om, ((1 - c) * vx + s * vy) / om, om)


def _log(p: tuple[float, ...]) -> tuple[float, float, float]:
    """The body twist whose :func:`_exp` is ``p``."""
    x, y, t = p
    t = math.atan2(math.sin(t), math.cos(t))
    if abs(t) < 1e-9:
        return (x, y, t)
    s, c = math.sin(t), math.cos(t)
    k = t / (s * s + (1 - c) ** 2)  # the inverse of _exp's matrix [[s, c - 1], [1 - c, s]] / t
    vx = k * (s * x + (1 - c) * y)
    vy = k * (-(1 - c) * x + s * y)
    return (vx, vy, t)


def _blend(p: tuple[float, ...], q: tuple[float, ...], k: float) -> tuple[float, ...]:
    """The pose ``k`` of the way from ``p`` to ``q`` along the screw between them."""
    d = _log(_compose(_inverse(p), q))
    return _compose(p, _exp(k * d[0], k * d[1], k * d[2]))


# -- the laws ------------------------------------------------------------------------------


@dataclass(frozen=True)
class ServoLaw:
    """Each wheel's servo (arrays of 4, wheels 1, 2 the hands, 3, 4 the feet).

    Attributes:
        law: "lag" (first-order lag) or "slew" (slew-rate limit after a short lag).
        gain, offset: [-], [rad/s] after the dead band.
        dead_band: [rad/s] a command below it in magnitude does not turn the wheel.
        lag_s: [s] time constant of the lag.
        slew_rad_s2: [rad/s^2] ("slew") the largest change of speed per second.
        radius_error: each wheel's radius is ``c (1 + radius_error)``.
    """

    law: str
    gain: np.ndarray
    offset: np.ndarray
    dead_band: np.ndarray
    lag_s: float
    slew_rad_s2: float
    radius_error: np.ndarray


@dataclass(frozen=True)
class SheetLaw:
    """How the sheet sits on the desk (see the module docstring).

    Attributes:
        law: "viscous", "stiction" or "spring".
        hold: the hold at the desk's centre (0: the sheet follows the hands exactly).
        spread: the hold reaches ``hold * (1 + spread)`` at the stickiest place.
        sticky_xy: [m] (2,) the stickiest place on the desk.
        width_m: [m] how far the sticky patch reaches.
        creep_m_s: [m/s] ("stiction") the sheet speed below which it does not move.
        spring_s: [s] ("spring") time constant of the catch-up.
        foot_skid: the feet's turn is slowed by ``1 / (1 + foot_skid * hold)``.
    """

    law: str
    hold: float
    spread: float
    sticky_xy: np.ndarray
    width_m: float
    creep_m_s: float
    spring_s: float
    foot_skid: float

    def hold_at(self, x: float, y: float) -> float:
        d2 = (x - float(self.sticky_xy[0])) ** 2 + (y - float(self.sticky_xy[1])) ** 2
        return self.hold * (1.0 + self.spread * math.exp(-d2 / (2 * self.width_m**2)))


@dataclass(frozen=True)
class CameraLaw:
    """The camera: period, latency, dropout, noise and outliers (SI units)."""

    period_s: float
    latency_s: float
    dropout: float
    position_noise_m: float
    angle_noise_rad: float
    outlier_rate: float
    outlier_m: float
    fault: tuple[float, float] | None = None


@dataclass(frozen=True)
class WorldDraw:
    """One drawn world: its laws and the seed of its noise."""

    servo: ServoLaw
    sheet: SheetLaw
    camera: CameraLaw
    seed: int
    kind: str = "nominal"
    notes: dict[str, Any] = field(default_factory=dict)


class UnknownWorld:
    """A Physics (state, time, reset, step, slip) of the drawn laws."""

    model = "unknown"

    def __init__(self, robot: Robot, state: State, draw: WorldDraw) -> None:
        self.robot = robot
        self.draw = draw
        self.reset(state)

    def reset(self, state: State) -> None:
        self._T = tuple(float(v) for v in state.T_desk_robot)
        S = tuple(float(v) for v in state.T_sheet_robot)
        self._P = _compose(self._T, _inverse(S))
        self._target = self._P  # ("spring") where the hands would have put the sheet
        self._speed = np.zeros(4)  # the wheels' actual speeds [rad/s]
        self._time = 0.0

    @property
    def state(self) -> State:
        S = _compose(_inverse(self._P), self._T)
        return State(np.array(self._T), np.array(S))

    @property
    def time(self) -> float:
        return self._time

    def slip(self) -> StepSlip:
        return no_slip()

    def _servo_target(self, w: np.ndarray) -> np.ndarray:
        s = self.draw.servo
        mag = np.maximum(np.abs(w) - s.dead_band, 0.0)
        return s.gain * np.sign(w) * mag + s.offset

    def step(self, wheel_speeds: Any, dt: float) -> State:
        w = np.asarray(wheel_speeds, dtype=float)
        if w.shape != (4,) or not np.all(np.isfinite(w)) or not (dt >= 0):
            raise ValueError(f"bad step: {wheel_speeds!r}, {dt!r}")
        left = float(dt)
        target = self._servo_target(w)
        while left > 1e-12:
            h = min(SUBSTEP_S, left)
            self._substep(target, h)
            left -= h
        self._time += float(dt)
        return self.state

    def _substep(self, target: np.ndarray, h: float) -> None:
        s, sh = self.draw.servo, self.draw.sheet
        if s.law == "lag":
            self._speed = self._speed + (target - self._speed) * (1 - math.exp(-h / s.lag_s))
        else:  # slew: a short lag, then at most slew_rad_s2 of change per second
            want = self._speed + (target - self._speed) * (1 - math.exp(-h / (0.3 * s.lag_s)))
            step = np.clip(want - self._speed, -s.slew_rad_s2 * h, s.slew_rad_s2 * h)
            self._speed = self._speed + step
        r = self.robot.c * (1.0 + s.radius_error)
        a, b = self.robot.a, self.robot.b
        v = self._speed * r  # rim speeds [m/s]
        hold = sh.hold_at(self._P[0], self._P[1])
        # Feet: the robot's twist over the desk, its turn slowed by the sheet's drag.
        om_f = (v[3] - v[2]) / (2 * b)
        skid = 1.0 / (1.0 + sh.foot_skid * hold)
        vx_f = 0.5 * (v[2] + v[3]) * (1.0 - (1.0 - skid) / 3.0)
        om_f *= skid
        T1 = _compose(self._T, _exp(vx_f * h, a * om_f * h, om_f * h))
        # Hands: the robot's twist over the sheet; the sheet where the hands would put it.
        om_h = (v[1] - v[0]) / (2 * b)
        S = _compose(_inverse(self._P), self._T)
        S1 = _compose(S, _exp(0.5 * (v[0] + v[1]) * h, -a * om_h * h, om_h * h))
        P_kin = _compose(T1, _inverse(S1))
        follow = 1.0 / (1.0 + hold)
        if sh.law == "viscous":
            P1 = _blend(self._P, P_kin, follow)
        elif sh.law == "stiction":
            d = _log(_compose(_inverse(self._P), P_kin))
            speed = math.hypot(d[0], d[1]) / h + 0.05 * abs(d[2]) / h
            P1 = _blend(self._P, P_kin, follow) if speed > sh.creep_m_s else self._P
        else:  # spring: the sheet is pulled towards where the hands put it, and lags
            # The target moves with the hands (what the sheet would do rigidly held)...
            self._target = _compose(P_kin, _compose(_inverse(self._P), self._target))
            k = 1.0 - math.exp(-h / sh.spring_s)
            P1 = _blend(self._P, self._target, k)
            # ... and a share of the pull is lost to the hold (the hands slip for good).
            self._target = _blend(self._target, P1, min(1.0, hold * k))
        self._T, self._P = T1, P1


class UnknownCamera:
    """A Sensor over an :class:`UnknownWorld` with the draw's camera law."""

    def __init__(self, world: UnknownWorld, law: CameraLaw, seed: int) -> None:
        self.world = world
        self.law = law
        self.rng = np.random.default_rng(seed + 7919)
        self._next = 0.0
        self._pending: deque[tuple[float, Measurement]] = deque()
        self.frames_taken = 0
        self.frames_lost = 0
        self.outliers = 0
        self.lost_frame_times: list[float] = []

    def poll(self) -> list[Measurement]:
        now = self.world.time
        law = self.law
        if now + 1e-9 >= self._next:
            self._take(now)
            self._next += (math.floor((now + 1e-9 - self._next) / law.period_s) + 1) * law.period_s
        out = []
        while self._pending and self._pending[0][0] <= now + 1e-9:
            out.append(self._pending.popleft()[1])
        return out

    def _take(self, now: float) -> None:
        law = self.law
        self.frames_taken += 1
        lost = self.rng.random() < law.dropout
        noise = self.rng.standard_normal(6)
        odd = self.rng.random(2) < law.outlier_rate
        dirs = self.rng.uniform(0, 2 * math.pi, 2)
        if law.fault is not None and law.fault[0] <= now < law.fault[1]:
            odd[:] = True
        if lost:
            self.frames_lost += 1
            self.lost_frame_times.append(now)
            return
        st = self.world.state
        poses = []
        for i, pose in enumerate((st.T_desk_robot, st.T_desk_sheet)):
            p = np.asarray(pose, dtype=float).copy()
            p[:2] += noise[3 * i : 3 * i + 2] * law.position_noise_m
            p[2] += noise[3 * i + 2] * law.angle_noise_rad
            if odd[i]:
                self.outliers += 1
                p[:2] += law.outlier_m * np.array([math.cos(dirs[i]), math.sin(dirs[i])])
            poses.append(p)
        m = Measurement(now, poses[0], poses[1], law.position_noise_m, law.angle_noise_rad)
        self._pending.append((now + law.latency_s, m))


def draw_world(
    seed: int, kind: str = "nominal", desk: tuple[float, float] = (0.8, 0.6)
) -> WorldDraw:
    """One world from ``seed``: the issue's ranges ("nominal"), their upper ends ("harsh"),
    or one harsh part with the rest nominal ("servos", "sheet", "camera")."""
    if kind not in SETS:
        raise ValueError(f"kind {kind!r}: one of {', '.join(SETS)}")
    rng = np.random.default_rng(10_000 + seed)
    harsh_servo = kind in ("harsh", "servos")
    harsh_sheet = kind in ("harsh", "sheet")
    harsh_camera = kind in ("harsh", "camera")

    def up_to(lo: float, hi: float, harsh: bool) -> float:
        """A magnitude up to the range's (``lo``, ``hi``) upper end: uniform in [0.5 lo, hi],
        or at hi (harsh: the upper end)."""
        return hi if harsh else float(rng.uniform(0.5 * lo, hi))

    signs = lambda: rng.choice([-1.0, 1.0], 4)  # noqa: E731
    gmax = up_to(0.12, 0.20, harsh_servo)
    omax = up_to(0.12, 0.20, harsh_servo)
    gain = 1.0 + signs() * rng.uniform(0.5, 1.0, 4) * gmax
    offset = signs() * rng.uniform(0.5, 1.0, 4) * omax
    dead = np.full(4, 0.2 if harsh_servo else float(rng.uniform(0.1, 0.2)))
    lag = 0.12 if harsh_servo else float(rng.uniform(0.06, 0.12))
    servo = ServoLaw(
        law=("lag", "slew")[seed % 2],
        gain=gain,
        offset=offset,
        dead_band=dead * rng.uniform(0.8, 1.0, 4),
        lag_s=lag,
        slew_rad_s2=float(rng.uniform(15.0, 30.0)),
        radius_error=rng.uniform(-0.02, 0.02, 4),
    )
    sheet = SheetLaw(
        law=("viscous", "stiction", "spring")[seed % 3],
        hold=0.04 if harsh_sheet else float(rng.uniform(0.005, 0.03)),
        spread=2.0 if harsh_sheet else float(rng.uniform(0.5, 1.5)),
        sticky_xy=rng.uniform([0.0, 0.0], desk),
        width_m=float(rng.uniform(0.1, 0.25)),
        creep_m_s=float(rng.uniform(0.001, 0.003)),
        spring_s=float(rng.uniform(0.1, 0.3)),
        foot_skid=float(rng.uniform(1.0, 3.0)),
    )
    camera = CameraLaw(
        period_s=0.1,
        latency_s=0.15 if harsh_camera else float(rng.uniform(0.10, 0.15)),
        dropout=0.25 if harsh_camera else float(rng.uniform(0.10, 0.25)),
        position_noise_m=0.0005,
        angle_noise_rad=0.005,
        outlier_rate=0.03 if harsh_camera else 0.015,
        outlier_m=0.02,
    )
    return WorldDraw(servo, sheet, camera, seed, kind)


def make(
    robot: Robot, start: State, seed: int, kind: str = "nominal"
) -> tuple[UnknownWorld, UnknownCamera]:
    """A drawn world holding ``start`` and its camera."""
    d = draw_world(seed, kind)
    world = UnknownWorld(robot, start, d)
    return world, UnknownCamera(world, d.camera, seed)


def main(argv: list[str] | None = None) -> int:
    """Print the drawn laws of a few seeds (what a benchmark run of them meets)."""
    import argparse

    ap = argparse.ArgumentParser(description="The unknown worlds drawn from seeds.")
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    ap.add_argument("--kind", choices=SETS, default="nominal")
    args = ap.parse_args(argv)
    print(
        "| seed | servo law | lag [ms] | dead band [rad/s] | max gain error | max offset "
        "[rad/s] | sheet law | hold | camera late [s] | dropout |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for seed in args.seeds:
        d = draw_world(seed, args.kind)
        s, sh, c = d.servo, d.sheet, d.camera
        print(
            f"| {seed} | {s.law} | {s.lag_s * 1000:.0f} | {float(s.dead_band.max()):.2f} | "
            f"{float(np.abs(s.gain - 1).max()):.2f} | {float(np.abs(s.offset).max()):.2f} | "
            f"{sh.law} | {sh.hold:.3f} (x{1 + sh.spread:.1f}) | {c.latency_s:.2f} | "
            f"{c.dropout:.2f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
