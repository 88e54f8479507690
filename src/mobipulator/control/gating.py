"""Frame gating before the estimator: a pose that jumps for one frame is dropped, a run of
jumps is a camera fault.

The estimator's Mahalanobis gate refuses a pose far from the prediction, but it lets through a
pose 2 cm off while the estimate is uncertain (at the start, after a move that may have
skidded), and it cannot tell a frame that is wrong from an estimate that is. :class:`FrameGate`
looks at the camera alone: each pose (robot, sheet) is compared with the last pose it judged
good; one that moved further than the robot can move in the time between them (``jump_m``
plus ``max_speed_m_s`` per second, ``jump_rad`` plus ``max_rate_rad_s`` per second) is
*suspect* and its frame is held back. The next frame decides: close to the last good pose, the
suspect was an outlier (dropped, the rest of its frame fused); close to the suspect, the pose
really moved (a slip: both fused, one frame late). ``fault_after`` suspects in a row that agree
neither with the last good pose nor with each other are a camera fault, reported once per run
of them; the poses stay out until the camera agrees with itself again.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from mobipulator.control.sensor import Measurement
from mobipulator.errors import InvalidValueError, is_finite_number
from mobipulator.se2 import FloatArray, wrap_angle

PARTS = ("robot", "sheet")


@dataclass(frozen=True)
class GateOptions:
    """Options of :class:`FrameGate` (SI units; see the module docstring)."""

    #: [m], [rad] what a pose may move between frames beyond its speed (noise, slip).
    jump_m: float = 0.004
    jump_rad: float = 0.05
    #: [m/s], [rad/s] the fastest a pose moves (the robot's wheels at 4.5 rad/s: 57 mm/s).
    max_speed_m_s: float = 0.06
    max_rate_rad_s: float = 1.3
    fault_after: int = 3

    def __post_init__(self) -> None:
        for name in ("jump_m", "jump_rad", "max_speed_m_s", "max_rate_rad_s"):
            v = getattr(self, name)
            if not is_finite_number(v) or v <= 0:
                raise InvalidValueError(f"gate.{name}", v, "a finite number > 0 (SI units)")
        n = self.fault_after
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise InvalidValueError("gate.fault_after", n, "an integer >= 2")


@dataclass(frozen=True)
class GateOutcome:
    """What the gate let through at one push.

    Attributes:
        ready: measurements to fuse now, oldest first (outlier poses set to None).
        originals: each of ``ready`` as the camera gave it (outliers and all).
        outliers: (time, part) of each pose dropped as a one-frame jump.
        faults: (time, part) where a run of jumps became a camera fault.
    """

    ready: tuple[Measurement, ...]
    originals: tuple[Measurement, ...] = ()
    outliers: tuple[tuple[float, str], ...] = ()
    faults: tuple[tuple[float, str], ...] = ()


class FrameGate:
    """The gate of the module docstring; :meth:`push` each measurement as it arrives."""

    def __init__(self, options: GateOptions | None = None) -> None:
        self.o = options or GateOptions()
        self.good: dict[str, tuple[float, FloatArray] | None] = dict.fromkeys(PARTS)
        self.held: Measurement | None = None
        self.suspect: dict[str, bool] = dict.fromkeys(PARTS, False)
        self.run: dict[str, int] = dict.fromkeys(PARTS, 0)
        self.in_fault: dict[str, bool] = dict.fromkeys(PARTS, False)
        self.outliers = 0
        self.faults = 0
        self.speed, self.rate = self.o.max_speed_m_s, self.o.max_rate_rad_s

    def _close(self, a: tuple[float, FloatArray], b: tuple[float, FloatArray]) -> bool:
        dt = abs(b[0] - a[0])
        dp = float(np.hypot(*(b[1][:2] - a[1][:2])))
        da = abs(float(wrap_angle(b[1][2] - a[1][2])))
        o = self.o
        return dp <= o.jump_m + self.speed * dt and da <= o.jump_rad + self.rate * dt

    def push(
        self, m: Measurement, speed_m_s: float | None = None, rate_rad_s: float | None = None
    ) -> GateOutcome:
        """Judge ``m``; ``speed_m_s``, ``rate_rad_s``: how fast a pose can have moved lately
        (from the commands: a robot standing still moves little), at most the options'."""
        o = self.o
        self.speed = o.max_speed_m_s if speed_m_s is None else min(speed_m_s, o.max_speed_m_s)
        self.rate = o.max_rate_rad_s if rate_rad_s is None else min(rate_rad_s, o.max_rate_rad_s)
        ready: list[Measurement] = []
        originals: list[Measurement] = []
        outliers: list[tuple[float, str]] = []
        faults: list[tuple[float, str]] = []
        held = self.held
        # A suspect of the held frame is fused only when this frame confirms it.
        keep_held = {p: not self.suspect[p] for p in PARTS}
        suspect_now = dict.fromkeys(PARTS, False)
        for part in PARTS:
            pose = getattr(m, part)
            if pose is None:
                continue
            now = (float(m.time), np.asarray(pose, dtype=float))
            good = self.good[part]
            held_pose = None if held is None else getattr(held, part)
            h = None if held_pose is None else (float(held.time), np.asarray(held_pose))  # type: ignore[union-attr]
            if h is not None and self.suspect[part] and self._close(h, now):
                # Two frames agree on the new place: the pose really moved.
                keep_held[part] = True
                self.good[part] = now
                self.run[part] = 0
                self.in_fault[part] = False
            elif good is None or self._close(good, now):
                if h is not None and self.suspect[part]:
                    # Back where it was: the suspect was a one-frame jump.
                    outliers.append((h[0], part))
                self.good[part] = now
                self.run[part] = 0
                self.in_fault[part] = False
            else:
                suspect_now[part] = True
                self.run[part] += 1
                if h is not None and self.suspect[part]:
                    outliers.append((h[0], part))
                if self.run[part] >= self.o.fault_after and not self.in_fault[part]:
                    self.in_fault[part] = True
                    self.faults += 1
                    faults.append((now[0], part))
        if held is not None:
            drop = {p: None for p in PARTS if not keep_held[p]}
            ready.append(replace(held, **drop) if drop else held)  # type: ignore[arg-type]
            originals.append(held)
        if any(suspect_now.values()):
            # Hold the frame back until the next one says whether its suspects are outliers.
            self.held = m
            self.suspect = suspect_now
        else:
            self.held = None
            self.suspect = dict.fromkeys(PARTS, False)
            ready.append(m)
            originals.append(m)
        self.outliers += len(outliers)
        return GateOutcome(tuple(ready), tuple(originals), tuple(outliers), tuple(faults))
