"""A virtual robot: the real firmware in libsimavr behind a pseudo-terminal, with model servos.

``mobipulator robot sim`` runs :func:`run_virtual_robot`: it builds the firmware and the
simulator harness (once, into a cache folder), powers on a simulated Uno, connects its UART to a
pty (:class:`~mobipulator.hardware.simavr.PtyBridge`; ``os.openpty``, so no fixed link name
collides, unlike simavr's ``uart_pty``), prints ``port: PATH`` and then runs in real time until
stopped. Every ``robot`` command and ``calibrate --port`` work against that port.

Four model servos are turned by the pulse widths the firmware *puts on its pins* (not by what the
host asked): :class:`ServoModels`. A servo's speed is ``gain * (|d| - deadband)`` rad/s past its
dead band, ``d`` = pulse width - its true stop pulse, capped at ``max_speed``; the sign of the gain
is the mounting (negative: mirrored, the kinematic wheel speed is reversed). A servo that gets no
pulse for 25 ms stops, as an analog servo does. The wheels' speeds and turns are printed as they
change, and ``wheel N mark`` each time a wheel's mark passes its pointer (a whole turn), so that a
person can run the calibration dialog against the virtual robot.

Faults (:meth:`PtyBridge.schedule_fault`), timed from the client's first START or SET_PULSES
after it opened the port, once per opening: a reset (MCUSR external), a brown-out (MCUSR
brown-out), a cut link (until the client closes the port).
"""

from __future__ import annotations

import json
import math
import os
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from mobipulator.errors import HardwareError, InvalidValueError, is_finite_number
from mobipulator.hardware import protocol
from mobipulator.hardware.calibration import WHEELS, Calibration, ServoCalibration, SpeedCurve
from mobipulator.hardware.simavr import (
    EEPROM_BYTES,
    F_CPU_HZ,
    SERVO_CHANNELS,
    Edge,
    InputEvent,
    PtyBridge,
    SimulatedUno,
)

#: An analog servo keeps driving its motor this long after a pulse; without pulses it stops.
PULSE_HOLD_S = 0.025
DEFAULT_GAINS = (0.03, -0.03, 0.03, -0.03)
#: True stop pulses of the model servos: not 1500 us, as with real modified servos.
DEFAULT_STOPS = (1494.0, 1507.0, 1500.0, 1497.0)
DEFAULT_DEADBAND_US = 4.0
DEFAULT_MAX_SPEED = 4.6


def default_build_dir() -> Path:
    """Where the firmware and the harness are built for ``robot sim``: the user's cache."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "mobipulator" / "robot-sim"


@dataclass(frozen=True)
class ServoModelSettings:
    """The four model servos: gains (rad/s per us, sign = mounting), true stop pulses (us)."""

    gains: tuple[float, float, float, float] = DEFAULT_GAINS
    stops_us: tuple[float, float, float, float] = DEFAULT_STOPS
    deadband_us: float = DEFAULT_DEADBAND_US
    max_speed_rad_s: float = DEFAULT_MAX_SPEED

    def __post_init__(self) -> None:
        if len(self.gains) != SERVO_CHANNELS or not all(
            is_finite_number(g) and 0 < abs(g) <= 1.0 for g in self.gains
        ):
            raise InvalidValueError(
                "servo_gains", self.gains, "four gains, 0 < |g| <= 1 rad/s per us (sign: mounting)"
            )
        if len(self.stops_us) != SERVO_CHANNELS or not all(
            is_finite_number(s) and 1000 <= s <= 2000 for s in self.stops_us
        ):
            raise InvalidValueError("servo_stops", self.stops_us, "four pulse widths 1000..2000 us")
        if not (is_finite_number(self.deadband_us) and 0 <= self.deadband_us <= 100):
            raise InvalidValueError("servo_deadband", self.deadband_us, "0..100 us")
        if not (is_finite_number(self.max_speed_rad_s) and self.max_speed_rad_s > 0):
            raise InvalidValueError("servo_max_speed", self.max_speed_rad_s, "a speed > 0 rad/s")

    def wheel_speed(self, wheel: int, width_us: float) -> float:
        """Kinematic wheel speed (rad/s) of wheel ``wheel`` (0..3) at pulse width ``width_us``."""
        d = width_us - self.stops_us[wheel]
        over = abs(d) - self.deadband_us
        if over <= 0:
            return 0.0
        gain = self.gains[wheel]
        speed = min(abs(gain) * over, self.max_speed_rad_s)
        return math.copysign(speed, d) * math.copysign(1.0, gain)


def model_servo_calibration(settings: ServoModelSettings, source: str = "") -> Calibration:
    """The calibration that describes the model servos of ``settings`` exactly: their stop
    pulses and linear speed curves past the dead band (knots every 10 us, and half a
    microsecond past the dead band so the monotone cubic does not round its corner), up to
    the largest offset a pulse may take or to the speed cap.

    What ``calibrate`` would find on a perfect measurement; a test gives the virtual robot other
    servos than the calibration says to make a servo mismatch."""
    servos = []
    for i, wheel in enumerate(WHEELS):
        g = abs(settings.gains[i])
        stop = settings.stops_us[i]
        db = settings.deadband_us
        room = min(stop - protocol.PULSE_MIN_US, protocol.PULSE_MAX_US - stop)
        full = min(db + settings.max_speed_rad_s / g, room)
        offsets = [0.0, db, db + 0.5] if db > 0 else [0.0]
        k = 1
        while db + 10.0 * k < full:
            offsets.append(db + 10.0 * k)
            k += 1
        if full > offsets[-1]:
            offsets.append(full)
        speeds = [min(g * max(d - db, 0.0), settings.max_speed_rad_s) for d in offsets]
        curve = SpeedCurve(tuple(offsets), tuple(speeds))
        sign = 1 if settings.gains[i] > 0 else -1
        servos.append(ServoCalibration(wheel, stop, sign, curve, curve))
    return Calibration(
        tuple(servos),  # type: ignore[arg-type]
        source or "the virtual robot's model servos (exact)",
    )


class ServoModels:
    """Wheel speeds and angles from the pin edges the simulated Uno recorded.

    Call :meth:`update` (in the bridge thread, after each step); it consumes ``sim.edges`` and,
    with ``trim``, deletes the consumed ones (a long run).
    """

    def __init__(self, sim: SimulatedUno, settings: ServoModelSettings, trim: bool = True) -> None:
        self.sim = sim
        self.settings = settings
        self.trim = trim
        self._next = 0
        self._rise: list[int | None] = [None] * SERVO_CHANNELS
        self._speed = [0.0] * SERVO_CHANNELS  # rad/s, from the last pulse
        self._since = [0] * SERVO_CHANNELS  # cycle of the last falling edge
        self._angle = [0.0] * SERVO_CHANNELS  # rad up to _since
        self.marks: list[tuple[int, float]] = []  # (wheel 1..4, sim time s) of each whole turn

    def update(self) -> None:
        with self.sim._lock:
            edges = self.sim.edges[self._next :]
            if self.trim:
                del self.sim.edges[:]
                self._next = 0
            else:
                self._next += len(edges)
        for e in edges:
            ch = e.channel
            if e.level:
                self._rise[ch] = e.cycle
                continue
            rise = self._rise[ch]
            if rise is None:
                continue
            self._advance(ch, e.cycle)
            self._speed[ch] = self.settings.wheel_speed(ch, (e.cycle - rise) * 1e6 / F_CPU_HZ)
            self._rise[ch] = None

    def _advance(self, ch: int, cycle: int) -> None:
        dt = min((cycle - self._since[ch]) / F_CPU_HZ, PULSE_HOLD_S)
        before = self._angle[ch]
        self._angle[ch] = before + self._speed[ch] * max(dt, 0.0)
        turns_before = math.floor(before / (2 * math.pi))
        turns_after = math.floor(self._angle[ch] / (2 * math.pi))
        if turns_after != turns_before:
            self.marks.append((ch + 1, cycle / F_CPU_HZ))
        self._since[ch] = cycle

    def speeds(self, cycle: int | None = None) -> tuple[float, ...]:
        """Wheel speeds (rad/s) at ``cycle`` (default: now): 0 for a wheel without pulses."""
        now = self.sim.cycle if cycle is None else cycle
        return tuple(
            self._speed[ch] if (now - self._since[ch]) / F_CPU_HZ <= PULSE_HOLD_S else 0.0
            for ch in range(SERVO_CHANNELS)
        )

    def turns(self, cycle: int | None = None) -> tuple[float, ...]:
        """Wheel angles in turns (kinematic sense) at ``cycle`` (default: now)."""
        now = self.sim.cycle if cycle is None else cycle
        out = []
        for ch in range(SERVO_CHANNELS):
            dt = min(max((now - self._since[ch]) / F_CPU_HZ, 0.0), PULSE_HOLD_S)
            out.append((self._angle[ch] + self._speed[ch] * dt) / (2 * math.pi))
        return tuple(out)


@dataclass(frozen=True)
class VirtualRobotOptions:
    """What ``robot sim`` runs.

    Attributes:
        build_dir: where the firmware and the harness are built (default: the user's cache).
        faults: (kind, seconds after the first motion) pairs; kinds as in ``PtyBridge``.
        servos: the model servos.
        eeprom_path: keep the board's EEPROM in this file between runs (loaded if it exists,
            written at exit); None: a blank chip each time.
        report_interval_s: at most one wheel line per this many seconds.
        trace_path: write every input (bytes, resets, with their cycles) and every servo pin edge
            to this JSON-lines file (:func:`load_trace`; the inputs replay the run exactly).
    """

    build_dir: Path | None = None
    faults: tuple[tuple[str, float], ...] = ()
    servos: ServoModelSettings = field(default_factory=ServoModelSettings)
    eeprom_path: Path | None = None
    report_interval_s: float = 0.25
    trace_path: Path | None = None


class TraceWriter:
    """Appends the simulated Uno's new inputs and pin edges to a JSON-lines file.

    Call it in the bridge thread after each step, before anything trims ``sim.edges``: it writes
    all edges the list holds from its own index on and the inputs recorded since the last call.
    """

    def __init__(self, sim: SimulatedUno, stream: IO[str]) -> None:
        self.sim = sim
        self.stream = stream
        self.next_edge = 0
        sim.record_inputs = True
        stream.write(json.dumps({"kind": "start", "cycle": sim.cycle}) + "\n")

    def __call__(self) -> None:
        with self.sim._lock:
            edges = self.sim.edges[self.next_edge :]
            inputs = list(self.sim.inputs)
            del self.sim.inputs[:]
        self.next_edge += len(edges)
        rows: list[tuple[int, dict[str, object]]] = [
            (i.cycle, {"kind": i.kind, "cycle": i.cycle, "data": i.data.hex(), "value": i.value})
            for i in inputs
        ]
        rows += [
            (e.cycle, {"kind": "edge", "cycle": e.cycle, "channel": e.channel, "level": e.level})
            for e in edges
        ]
        for _, row in sorted(rows, key=lambda r: r[0]):
            self.stream.write(json.dumps(row) + "\n")
        self.stream.flush()

    def edges_trimmed(self) -> None:
        """``sim.edges`` was emptied (the servo models consumed it)."""
        self.next_edge = 0


def load_trace(path: Path) -> tuple[list[InputEvent], list[Edge]]:
    """The inputs and edges of a trace written by :class:`TraceWriter`."""
    inputs: list[InputEvent] = []
    edges: list[Edge] = []
    with open(path, encoding="utf-8") as f:
        for line in f:
            row = json.loads(line)
            if row["kind"] == "edge":
                edges.append(Edge(row["cycle"], row["channel"], row["level"]))
            elif row["kind"] != "start":
                inputs.append(
                    InputEvent(row["cycle"], row["kind"], bytes.fromhex(row["data"]), row["value"])
                )
    return inputs, edges


class WheelReporter:
    """Prints the model wheels' speeds and turns when they change, and each wheel's marks."""

    def __init__(
        self, models: ServoModels, say: Callable[[str], None], interval_s: float = 0.25
    ) -> None:
        self.models = models
        self.say = say
        self.interval_s = interval_s
        #: While the wheels keep their speeds (a creeping wheel too), a line this often.
        self.idle_interval_s = 2.0
        self._last_line_s = -math.inf
        self._last_speeds: tuple[float, ...] = (0.0,) * SERVO_CHANNELS
        self._marks = 0

    def __call__(self) -> None:
        m = self.models
        m.update()
        now_s = m.sim.time_s
        for wheel, t in m.marks[self._marks :]:
            self.say(f"t={t:9.3f} s  wheel {wheel} mark")
        self._marks = len(m.marks)
        speeds = tuple(round(v, 2) for v in m.speeds())
        moving = any(v != 0.0 for v in speeds)
        changed = any(abs(a - b) > 0.02 for a, b in zip(speeds, self._last_speeds, strict=True))
        since = now_s - self._last_line_s
        if (changed and since >= self.interval_s) or (moving and since >= self.idle_interval_s):
            turns = m.turns()
            self.say(
                f"t={now_s:9.3f} s  wheels rad/s {' '.join(f'{v:+5.2f}' for v in speeds)}"
                f"  turns {' '.join(f'{x:+7.2f}' for x in turns)}"
            )
            self._last_line_s = now_s
            self._last_speeds = speeds


def _printer(stream: IO[str]) -> Callable[[str], None]:
    lock = threading.Lock()

    def say(text: str) -> None:
        with lock:
            stream.write(text + "\n")
            stream.flush()

    return say


def start_virtual_robot(
    options: VirtualRobotOptions, say: Callable[[str], None]
) -> tuple[SimulatedUno, PtyBridge]:
    """Build (if needed), power on and bridge the simulated Uno; the caller stops both."""
    from mobipulator.hardware import firmware

    build_dir = options.build_dir or default_build_dir()
    build_dir.mkdir(parents=True, exist_ok=True)
    result = firmware.build(build_dir)
    library = firmware.build_simulator_library(build_dir)
    sim = SimulatedUno(result.elf_path, library)
    if options.eeprom_path is not None and options.eeprom_path.exists():
        data = options.eeprom_path.read_bytes()
        if len(data) != EEPROM_BYTES:
            sim.close()
            raise InvalidValueError(
                "--eeprom", str(options.eeprom_path), f"a file of {EEPROM_BYTES} bytes"
            )
        sim.write_eeprom(data)
    bridge = PtyBridge(sim)
    bridge.trim_history = True
    for kind, after_s in options.faults:
        bridge.schedule_fault(kind, after_s)
    models = ServoModels(sim, options.servos)
    reporter = WheelReporter(models, say, options.report_interval_s)
    bridge.on_step = reporter
    if options.trace_path is not None:
        try:
            options.trace_path.parent.mkdir(parents=True, exist_ok=True)
            stream = open(options.trace_path, "w", encoding="utf-8")
        except OSError as exc:
            sim.close()
            raise InvalidValueError(
                "--trace", str(options.trace_path), f"a writable file path ({exc.strerror})"
            ) from None
        trace = TraceWriter(sim, stream)

        def step() -> None:
            trace()
            reporter()
            trace.edges_trimmed()

        def close() -> None:
            trace()
            trace.stream.close()

        bridge.on_step = step
        bridge.on_stop = close
    bridge.on_report = say
    return sim, bridge


def run_virtual_robot(
    options: VirtualRobotOptions,
    out: IO[str],
    stop: threading.Event,
    on_port: Callable[[str], None] | None = None,
) -> None:
    """Run the virtual robot until ``stop`` is set; ``port: PATH`` is the first line on ``out``.

    Raises:
        HardwareError: the toolchain is missing (names the packages), or the simulation failed.
    """
    say = _printer(out)
    sim, bridge = start_virtual_robot(options, say)
    try:
        bridge.start()
        say(f"port: {bridge.port}")
        if on_port is not None:
            on_port(bridge.port)
        say(
            "virtual robot: the firmware in libsimavr; servo stops "
            f"{', '.join(f'{s:g}' for s in options.servos.stops_us)} us, gains "
            f"{', '.join(f'{g:g}' for g in options.servos.gains)} rad/s per us; Ctrl-C ends it"
        )
        while not stop.wait(0.1):
            if bridge.error is not None:
                raise HardwareError(f"simulation failed: {bridge.error}") from bridge.error
    finally:
        bridge.stop()
        if options.eeprom_path is not None:
            options.eeprom_path.write_bytes(sim.eeprom(0, EEPROM_BYTES))
        sim.close()


def parse_four(text: str, name: str) -> tuple[float, float, float, float]:
    """Four comma-separated numbers (a CLI option)."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise InvalidValueError(name, text, "four comma-separated numbers") from None
    if len(values) != SERVO_CHANNELS or not all(math.isfinite(v) for v in values):
        raise InvalidValueError(name, text, "four comma-separated finite numbers")
    return values  # type: ignore[return-value]


def fault_list(pairs: Sequence[tuple[str, float | None]]) -> tuple[tuple[str, float], ...]:
    """The given faults (kind, seconds) without the unset ones, each time checked."""
    out = []
    for kind, after in pairs:
        if after is None:
            continue
        if not (is_finite_number(after) and 0 <= after <= 86_400):
            raise InvalidValueError(f"--{kind}-after", after, "0..86400 s")
        out.append((kind, float(after)))
    return tuple(out)
