"""End to end: ``mobipulator calibrate --port`` against the real firmware, with a simulated person.

The command's own handler runs the interactive dialog over a pty (``PtyBridge``) to the firmware
ELF in libsimavr. Four modified servos (the known curves of ``synthetic_servos``) are turned by
the pulse widths the simulated firmware *puts on its pins* — the recorded pin edges, not the
commands the host sent — integrated in simulated time. A simulated operator answers the prompts
from that wheel state: "still/forward/backward" from the model's speed at the pulses output while
it watches, Enter at the simulated instant the integrated angle passes the mark, late by a seeded
human reaction time. The dialog's clock is the simulation's clock.

Simulated seconds cost about a fifth of a wall-clock second here, so the rotations are
shortened through the command's options: four offsets instead of six (``--offsets-us
120,85,50,25``; fastest first, so the first wait for the mark is short) and one timing of two
turns per offset and side (``--angles-deg 720 --repeats 1``) instead of two of one turn. Each
timing then starts just after the wheel reverses from the previous one, so the waits for the mark
are short. About 220 simulated seconds (45 s) for the whole calibration. One turn per timing would
take half as long, but then a single unlucky pair of keystrokes on the fastest rotation (3 sd)
already brings the fit within 0.04 rad/s of the tolerance; with two turns the largest error over
60 seeds of the same noise, fitted offline, is 0.18 rad/s against the tolerance of 0.4.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from synthetic_servos import (
    NOISY_MAX_ERR_RAD_S,
    NOISY_RMS_ERR_RAD_S,
    REACTION_MEAN_S,
    REACTION_SD_S,
    STOP_TOL_US,
    TRUE_SERVOS,
    TrueServo,
    curve_errors,
)

from mobipulator.cli import build_parser
from mobipulator.cli.robot import EXIT_INTERRUPTED, EXIT_OK, cmd_calibrate
from mobipulator.hardware import firmware
from mobipulator.hardware import protocol as p
from mobipulator.hardware.calibration import load_calibration
from mobipulator.hardware.calibration_fit import read_measurements_csv
from mobipulator.hardware.calibration_procedure import MOTION_PROMPT_SUFFIX
from mobipulator.hardware.simavr import F_CPU_HZ, PtyBridge, SimulatedUno

FRAME_S = 0.020
# An analog servo drives its motor from one pulse to the next; without pulses it stops.
PULSE_HOLD_S = 0.025
# The slowest motion a person watching a marked wheel for a moment still sees (about 1 deg/s).
VISIBLE_RAD_S = 0.02
# How long the operator watches a wheel before answering still/forward/backward (simulated s).
WATCH_S = 0.1
# Nothing reacts faster than this (and the operator must first see the mark pass in the edges).
MIN_REACTION_S = 0.1
# Give up waiting for the mark after this much simulated time (a stopped wheel: a broken test).
MARK_TIMEOUT_S = 60.0
# Simulated seconds per wall-clock second asked of the bridge: more than this machine manages,
# so the simulation runs flat out (about 4x real time here).
SIM_SPEED = 8.0
# The link watchdog during the dialog (simulated ms): at SIM_SPEED the host's heartbeat every
# 0.1 s of wall time is at most 0.8 s of simulated time apart; on a loaded machine the heartbeat
# thread can be held up for half a second or more of wall time, so the margin is wide.
WATCHDOG_MS = 6000
OFFSETS_US = "120,85,50,25"
ANGLES_DEG = "720"
WIDTH_TOL_US = 1.0  # measured within 0.50 us (docs/PROTOCOL.md)


class WheelModels:
    """The four true servos turned by the pulses the simulated Uno output, in simulated time.

    ``update()`` reads the new pin edges; each pulse's width sets the wheel speed
    (``TrueServo.wheel_speed``) from its falling edge to the next pulse's (at most
    ``PULSE_HOLD_S``). Each wheel's angle (rad, kinematic sense) is piecewise linear between
    breakpoints at the falling edges.
    """

    def __init__(self, uno: SimulatedUno, truth: tuple[TrueServo, ...], angle0: np.ndarray):
        self.uno = uno
        self.truth = truth
        self._seen = 0
        self._rise: list[int | None] = [None] * 4
        self._speed = [0.0] * 4
        self.times: list[list[float]] = [[0.0] for _ in range(4)]
        self.angles: list[list[float]] = [[float(a)] for a in angle0]
        # (rise time s, width us, wheel speed rad/s) of every pulse.
        self.pulses: list[list[tuple[float, float, float]]] = [[] for _ in range(4)]

    def update(self) -> None:
        edges = self.uno.edges[self._seen :]  # a list slice is atomic: the bridge appends
        self._seen += len(edges)
        for e in edges:
            c = e.channel
            if e.level:
                self._rise[c] = e.cycle
                continue
            rise = self._rise[c]
            if rise is None:
                continue
            self._rise[c] = None
            t = e.cycle / F_CPU_HZ
            t0, a0, v = self.times[c][-1], self.angles[c][-1], self._speed[c]
            if t - t0 > PULSE_HOLD_S:
                self.times[c].append(t0 + PULSE_HOLD_S)
                self.angles[c].append(a0 + v * PULSE_HOLD_S)
                a0 = self.angles[c][-1]
                v = 0.0
                t0 = self.times[c][-1]
            self.times[c].append(t)
            self.angles[c].append(a0 + v * (t - t0))
            width = (e.cycle - rise) * 1e6 / F_CPU_HZ
            self._speed[c] = float(self.truth[c].wheel_speed(width))
            self.pulses[c].append((rise / F_CPU_HZ, width, self._speed[c]))

    def known_until(self, wheel: int) -> float:
        return self.times[wheel - 1][-1]

    def angle_at(self, wheel: int, t: float) -> float:
        return float(np.interp(t, self.times[wheel - 1], self.angles[wheel - 1]))

    def first_exit(
        self, wheel: int, t_from: float, lo: float, hi: float, start: int = 0
    ) -> tuple[float | None, int]:
        """First time >= ``t_from`` at which the angle reaches ``lo`` or ``hi`` (from between).

        Returns (time or None if not yet in the recorded edges, breakpoint index to resume from).
        """
        ts, ans = self.times[wheel - 1], self.angles[wheel - 1]
        first = max(start, 1)
        while first < len(ts) and ts[first] <= t_from:
            first += 1
        for k in range(first, len(ts)):
            t0, a0, t1, a1 = ts[k - 1], ans[k - 1], ts[k], ans[k]
            if t0 < t_from:  # the segment holding t_from: start from the angle at t_from
                a0, t0 = a0 + (a1 - a0) * (t_from - t0) / (t1 - t0), t_from
            for level in (lo, hi):
                if (a0 - level) * (a1 - level) <= 0.0 and a1 != a0:
                    return t0 + (level - a0) / (a1 - a0) * (t1 - t0), k
        return None, max(len(ts) - 1, 1)

    def mean_speed(self, wheel: int, t0: float, t1: float) -> float:
        speeds = [w for r, _, w in self.pulses[wheel - 1] if t0 <= r < t1]
        if not speeds:
            raise AssertionError(f"no pulse on wheel {wheel} between {t0:.3f} and {t1:.3f} s")
        return float(np.mean(speeds))

    def turned(self, wheel: int, t0: float, t1: float) -> float:
        """Largest angle (rad) the wheel was away from where it was at ``t0``, up to ``t1``."""
        ts = np.asarray(self.times[wheel - 1])
        a = np.asarray(self.angles[wheel - 1])
        inside = a[(ts > t0) & (ts <= t1)]
        return float(np.max(np.abs(inside - self.angle_at(wheel, t0)), initial=0.0))


@dataclass
class Timing:
    wheel: int
    prompt_s: float
    mark_s: float = math.nan  # the true instant the mark passed the pointer
    end_s: float = math.nan  # the true instant the wheel had turned the angle
    press_s: float = math.nan  # the instant the operator pressed Enter for the end


@dataclass
class SimulatedOperator:
    """A person at the terminal who watches the wheel a prompt names and answers from its motion.

    ``interrupt_at_timing``: raise KeyboardInterrupt (Ctrl-C) at that timing's second prompt
    (1-based count over the whole dialog), a moment after it appears, while the wheel turns.
    """

    uno: SimulatedUno
    wheels: WheelModels
    rng: np.random.Generator
    interrupt_at_timing: int | None = None
    # Holds simulated time at each press until the dialog has read its clock (so a thread that
    # runs late on a loaded machine still presses at the instant it meant).
    bridge: PtyBridge | None = None
    prompts: list[tuple[float, str, str]] = field(default_factory=list)
    timings: list[Timing] = field(default_factory=list)
    interrupted_s: float | None = None
    # Simulated time by which each press came later than the person meant (machine latency).
    late_s: list[float] = field(default_factory=list)

    def now(self) -> float:
        return self.uno.time_s

    def wait_until(self, t: float) -> None:
        deadline = time.monotonic() + 60.0
        while self.now() < t - 1e-6:
            assert time.monotonic() < deadline, f"the simulation did not reach {t} s"
            time.sleep(0.001)

    def watch(self, wheel: int, since: float) -> float:
        """Watch ``wheel`` for ``WATCH_S``: the model's mean speed at the pulses output then."""
        self.wait_until(since + WATCH_S)
        while True:
            self.wheels.update()
            if self.wheels.known_until(wheel) >= since + WATCH_S - FRAME_S:
                break
            time.sleep(0.001)
        # New widths reach the pins at the next servo frame (within 20 ms of the reply).
        return self.wheels.mean_speed(wheel, since + FRAME_S, since + WATCH_S)

    def reaction(self) -> float:
        return max(float(self.rng.normal(REACTION_MEAN_S, REACTION_SD_S)), MIN_REACTION_S)

    def press_when(self, wheel: int, t_from: float, lo: float, hi: float) -> float:
        """Press Enter a reaction time after the angle reaches ``lo`` or ``hi``; the instant."""
        index = 0
        while True:
            self.wheels.update()
            t, index = self.wheels.first_exit(wheel, t_from, lo, hi, index)
            if t is not None:
                press = t + self.reaction()
                if self.bridge is not None:
                    self.bridge.hold_s = press  # released when the dialog reads its clock
                self.wait_until(press)
                self.late_s.append(self.now() - press)
                return t
            if self.now() > t_from + MARK_TIMEOUT_S:
                raise AssertionError(f"wheel {wheel} did not pass the mark in {MARK_TIMEOUT_S} s")
            if self.bridge is not None:  # never more than the shortest reaction past this look
                self.bridge.hold_s = self.now() + MIN_REACTION_S
            time.sleep(0.001)

    def __call__(self, prompt: str) -> str:
        answer = self.answer(prompt)
        self.prompts.append((self.now(), prompt, answer))
        return answer

    def answer(self, prompt: str) -> str:
        t = self.now()
        match = re.search(r"wheel (\d)", prompt)
        assert match, prompt
        wheel = int(match.group(1))
        if prompt.endswith(MOTION_PROMPT_SUFFIX):
            w = self.watch(wheel, t)
            return "s" if abs(w) < VISIBLE_RAD_S else ("f" if w > 0 else "b")
        turned = re.search(r"turned ([0-9.]+) degrees", prompt)
        if turned is None:  # the mark is to pass the pointer
            if abs(self.watch(wheel, t)) < VISIBLE_RAD_S:
                return "s"
            theta = self.wheels.angle_at(wheel, t)
            lo = 2.0 * math.pi * math.floor(theta / (2.0 * math.pi))
            timing = Timing(wheel, t)
            timing.mark_s = self.press_when(wheel, t, lo, lo + 2.0 * math.pi)
            self.timings.append(timing)
            return ""
        timing = self.timings[-1]
        if len(self.timings) == self.interrupt_at_timing:
            self.wait_until(t + 0.3)
            self.interrupted_s = self.now()
            raise KeyboardInterrupt
        start = self.wheels.angle_at(wheel, timing.mark_s)
        angle = math.radians(float(turned.group(1)))
        timing.end_s = self.press_when(wheel, timing.mark_s, start - angle, start + angle)
        timing.press_s = self.now()
        return ""


@dataclass
class Rig:
    uno: SimulatedUno
    bridge: PtyBridge
    wheels: WheelModels


@pytest.fixture
def rig(firmware_build: firmware.BuildResult, simulator_library: Path) -> Iterator[Rig]:
    uno = SimulatedUno(firmware_build.elf_path, simulator_library)
    angle0 = np.random.default_rng(7).uniform(0.0, 2.0 * math.pi, size=4)
    wheels = WheelModels(uno, TRUE_SERVOS, angle0)
    bridge = PtyBridge(uno, speed=SIM_SPEED, step_s=0.004)
    bridge.start()
    try:
        yield Rig(uno, bridge, wheels)
    finally:
        bridge.stop()
        uno.close()
    assert bridge.error is None


def calibrate(rig: Rig, operator: Callable[[str], str], tmp_path: Path) -> tuple[int, list[str]]:
    """Run the calibrate command's handler as the CLI would, with the operator and sim clock."""
    args = build_parser().parse_args(
        [
            "calibrate",
            "--port",
            rig.bridge.port,
            "-o",
            str(tmp_path / "servos.toml"),
            "--save-measurements",
            str(tmp_path / "m.csv"),
            "--offsets-us",
            OFFSETS_US,
            "--angles-deg",
            ANGLES_DEG,
            "--repeats",
            "1",
            "--watchdog-ms",
            str(WATCHDOG_MS),
        ]
    )
    assert args.handler is cmd_calibrate
    said: list[str] = []

    def clock() -> float:
        t = rig.uno.time_s
        rig.bridge.hold_s = None  # the operator's press (if held) has been timed
        return t

    rc = cmd_calibrate(args, ask=operator, clock=clock, say=said.append)
    return rc, said


def stopped_frames(rig: Rig, after_s: float, duration_s: float) -> list[np.ndarray]:
    """Run the simulation ``duration_s`` past ``after_s``; widths (us) of the frames after it."""
    deadline = time.monotonic() + 10.0
    while rig.uno.time_s < after_s + duration_s and time.monotonic() < deadline:
        time.sleep(0.01)
    rig.wheels.update()
    out = []
    per_channel = [[(r, w) for r, w, _ in rig.wheels.pulses[c] if r > after_s] for c in range(4)]
    for k in range(min(len(ch) for ch in per_channel)):
        out.append(np.array([per_channel[c][k][1] for c in range(4)]))
    return out


def test_interactive_calibration_against_the_simulated_firmware(rig: Rig, tmp_path: Path):
    operator = SimulatedOperator(rig.uno, rig.wheels, np.random.default_rng(3), bridge=rig.bridge)
    rc, said = calibrate(rig, operator, tmp_path)
    end_s = rig.uno.time_s
    assert rc == EXIT_OK, said[-3:]

    cal = load_calibration(tmp_path / "servos.toml")
    assert "interactive calibration" in cal.source
    for s in TRUE_SERVOS:
        servo = cal.servo(s.wheel)
        assert abs(servo.stop_pulse_us - s.stop_pulse_us) < STOP_TOL_US, s.wheel
        assert servo.mounting_sign == s.mounting_sign
        # The timed range: stop +- the widest offset.
        assert servo.above_stop.max_offset_us == pytest.approx(120.0, abs=1.0)
    for wheel, (max_err, rms_err) in enumerate(curve_errors(cal, TRUE_SERVOS), start=1):
        assert max_err < NOISY_MAX_ERR_RAD_S, wheel
        assert rms_err < NOISY_RMS_ERR_RAD_S, wheel

    # The keystroke times are simulated time: each timed rotation took the model's time for the
    # angle, give or take the difference of two reaction times (sd 0.03 s each).
    rows = [m for m in read_measurements_csv(tmp_path / "m.csv") if m.direction != "still"]
    assert len(rows) == len(operator.timings) == 4 * 4 * 2
    # The bridge holds simulated time at each press: every press came when meant.
    assert max(operator.late_s) < 0.005
    err = np.array(
        [m.time_s - (t.end_s - t.mark_s) for m, t in zip(rows, operator.timings, strict=True)]
    )
    assert np.max(np.abs(err)) < 5 * math.sqrt(2) * REACTION_SD_S
    assert abs(np.mean(err)) < 0.03 and np.std(err) < 2 * math.sqrt(2) * REACTION_SD_S
    # Every rotation lasted over a second, so a wall clock in the dialog (off by the simulation's
    # speed, about 4x) could not pass the bound above.
    assert min(t.end_s - t.mark_s for t in operator.timings) > 1.0

    # While a wheel's rotations were timed, the three others stood still at their stop pulses.
    # The previous wheel's last pulse may still be on the pins at the first prompt (new widths start
    # with the next frame, and the model servo holds a pulse's speed for PULSE_HOLD_S): the window
    # opens a frame and a hold after that prompt.
    for w in (1, 2, 3, 4):
        own = [t for t in operator.timings if t.wheel == w]
        t0, t1 = own[0].prompt_s + FRAME_S + PULSE_HOLD_S, own[-1].press_s
        for other in {1, 2, 3, 4} - {w}:
            assert rig.wheels.turned(other, t0, t1) == 0.0, (w, other)

    # The keepalive held off the link watchdog for the whole dialog.
    events = [m.message for _, m in rig.uno.messages if isinstance(m.message, p.Event)]
    assert not [e for e in events if e.event == p.EventCode.WATCHDOG_STOP]

    # Afterwards the firmware outputs every servo at its calibrated stop pulse: every wheel still.
    frames = stopped_frames(rig, end_s + FRAME_S, 0.3)
    assert len(frames) >= 10
    stops = np.array([round(cal.servo(w).stop_pulse_us) for w in (1, 2, 3, 4)])
    for widths in frames:
        assert np.all(np.abs(widths - stops) <= WIDTH_TOL_US), widths
        assert all(float(s.wheel_speed(x)) == 0.0 for s, x in zip(TRUE_SERVOS, widths, strict=True))


def test_ctrl_c_mid_calibration_stops_every_servo_and_writes_nothing(rig: Rig, tmp_path: Path):
    operator = SimulatedOperator(
        rig.uno, rig.wheels, np.random.default_rng(4), interrupt_at_timing=2, bridge=rig.bridge
    )
    rc, said = calibrate(rig, operator, tmp_path)
    end_s = rig.uno.time_s
    assert rc == EXIT_INTERRUPTED
    assert operator.interrupted_s is not None
    assert not (tmp_path / "servos.toml").exists() and not (tmp_path / "m.csv").exists()
    assert "interrupted" in said[-1] and "STOP confirmed" in said[-1]
    frames = stopped_frames(rig, end_s + FRAME_S, 0.5)
    # Ctrl-C came while wheel 1 turned (its second timing, 120 us below its stop pulse).
    t = operator.interrupted_s
    assert abs(rig.wheels.mean_speed(1, t - 0.1, t)) > 1.0
    # The board confirmed STOP with the stop pulses found, and outputs them: every wheel still.
    status = [m.message for _, m in rig.uno.messages if isinstance(m.message, p.Status)][-1]
    assert status.state == p.State.IDLE
    assert len(frames) >= 20
    for widths in frames:
        assert np.all(np.abs(widths - np.asarray(status.pulse_us)) <= WIDTH_TOL_US), widths
        assert all(float(s.wheel_speed(x)) == 0.0 for s, x in zip(TRUE_SERVOS, widths, strict=True))
