"""Servo pulse accuracy of the firmware in the AVR simulator, against the classic edge placement.

Compared in the same run, on the same traffic:
  - mobipulator: the compare interrupt fires 20 us early and waits for the edge's exact Timer1 tick
    with interrupts off (the shipped firmware);
  - edge at ISR entry: the same firmware built with SERVO_LEAD_TICKS=0, so the edge is written
    when the interrupt gets to run, as the Arduino Servo library does; other interrupts' latency
    then lands in the pulse width.
Also: segment switching lag over 100 queued segments and the link watchdog latency.

Usage: python benchmarks/firmware_timing.py [--seconds 1.0]
"""

from __future__ import annotations

import argparse
import math
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from mobipulator.hardware import firmware
from mobipulator.hardware import protocol as p
from mobipulator.hardware.simavr import F_CPU_HZ, SimulatedUno

COMMAND = (1100, 1900, 1337, 2222)


def traffic(n_bytes: int, seed: int) -> bytes:
    rng = np.random.default_rng(seed)
    out = bytearray()
    tag = 2
    while len(out) < n_bytes:
        kind = rng.integers(3)
        if kind == 0:
            out += p.encode_heartbeat(tag)
        elif kind == 1:
            out += p.encode_status(tag)
        else:
            out += bytes(rng.integers(1, 256, 12, dtype=np.uint8)) + b"\x00"
        tag = tag % 250 + 2
    return bytes(out)


def width_errors(elf: Path, lib: Path, seconds: float, busy: bool) -> np.ndarray:
    with SimulatedUno(elf, lib) as uno:
        uno.run_for(0.01)
        uno.request(p.SetStopPulses((1500, 1500, 1500, 1500)), 250)  # outputs on (protocol 2)
        uno.request(p.SetPulses(COMMAND), 1)
        uno.run_for(0.021)
        since = uno.cycle
        if busy:
            # Keep the receiver saturated (and the watchdog fed) for the whole window.
            uno.write(traffic(int(seconds * 11520) + 2000, 5))
            uno.run_for(seconds)
            assert uno.pending_input > 0
        else:
            for _ in range(math.ceil(seconds / 0.2)):
                uno.run_for(0.2)
                uno.request(p.Heartbeat(), 3)
        pulses = [q for q in uno.pulses(since_cycle=since) if q.fall_cycle]
        return np.array([q.width_us - COMMAND[q.channel] for q in pulses])


def segment_lag(elf: Path, lib: Path) -> np.ndarray:
    durations = np.random.default_rng(11).integers(20, 71, 100)
    with SimulatedUno(elf, lib) as uno:
        uno.run_for(0.01)
        uno.request(p.SetStopPulses((1500, 1500, 1500, 1500)), 250)  # outputs on (protocol 2)
        k = 0
        for _ in range(16):
            uno.request(p.QueueSegment(k, int(durations[k]), (1000 + 11 * k, 1500, 1500, 1500)), 1)
            k += 1
        uno.request(p.Start(), 2)
        while not any(isinstance(m.message, p.Event) for _, m in uno.messages):
            uno.run_for(0.08)
            while k < 100:
                r = uno.request(
                    p.QueueSegment(k, int(durations[k]), (1000 + 11 * k,) + (1500,) * 3), 1
                )
                if isinstance(r, p.Nack):
                    break
                k += 1
            uno.request(p.Heartbeat(), 3)
        ch0 = uno.pulses(0)
        first = [
            next(q.rise_cycle for q in ch0 if abs(q.width_us - (1000 + 11 * j)) <= 2)
            for j in range(100)
        ]
    cum = np.concatenate([[0], np.cumsum(durations)[:-1]]) * (F_CPU_HZ // 1000)
    return (np.array(first) - first[0] - cum) / F_CPU_HZ * 1000  # ms


def watchdog_latency(elf: Path, lib: Path, trials: int) -> np.ndarray:
    out = []
    rng = np.random.default_rng(1)
    with SimulatedUno(elf, lib) as uno:
        uno.run_for(0.01)
        uno.request(p.SetStopPulses((1500, 1500, 1500, 1500)), 250)  # outputs on (protocol 2)
        for _ in range(trials):
            uno.request(p.SetPulses((1700, 1300, 1700, 1300)), 1)
            uno.run_for(float(rng.uniform(0.0, 0.02)))  # random phase against the servo frame
            uno.request(p.Heartbeat(), 2)
            last = uno.last_input_cycle
            uno.run_for(0.3)
            stop = next(q.rise_cycle for q in uno.pulses(0, last) if abs(q.width_us - 1500) <= 2)
            out.append((stop - last) / F_CPU_HZ * 1000)
    return np.array(out)


def row(name: str, e: np.ndarray) -> str:
    a = np.abs(e)
    return (
        f"| {name} | {e.size} | {np.median(e):+.2f} | {e.min():+.2f} | {e.max():+.2f} "
        f"| {np.percentile(a, 99):.2f} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="simulated s per measurement")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        ours = firmware.build(Path(tmp) / "ours")
        lib = firmware.build_simulator_library(Path(tmp) / "ours")
        src = firmware.firmware_source_dir()
        naive_dir = Path(tmp) / "naive"
        subprocess.run(
            ["make", "-s", "-C", str(src), f"BUILD={naive_dir}", "EXTRA_DEFS=-DSERVO_LEAD_TICKS=0"],
            check=True,
            capture_output=True,
        )
        naive = naive_dir / "mobipulator.elf"
        print(f"pulse width error, us (command {COMMAND}, {args.seconds} s simulated each)\n")
        print("| edge placement, UART | pulses | median | min | max | p99 abs |")
        print("|---|---|---|---|---|---|")
        for busy in (False, True):
            label = "frames streaming in" if busy else "idle"
            print(
                row(
                    f"mobipulator (wait for tick), {label}",
                    width_errors(ours.elf_path, lib, args.seconds, busy),
                )
            )
            print(row(f"edge at ISR entry, {label}", width_errors(naive, lib, args.seconds, busy)))
        lag = segment_lag(ours.elf_path, lib)
        print("\nsegment switching lag behind start + sum of durations, 100 segments of 20-70 ms\n")
        print("| segments | lag min ms | lag median ms | lag max ms | lag, last 10, max ms |")
        print("|---|---|---|---|---|")
        print(
            f"| {lag.size} | {lag.min():.3f} | {np.median(lag):.3f} | {lag.max():.3f} "
            f"| {lag[-10:].max():.3f} |"
        )
        wd = watchdog_latency(ours.elf_path, lib, 10)
        print("\nlink watchdog (250 ms): last frame written to the UART -> first stop frame\n")
        print("| trials | min ms | median ms | max ms | bound ms |")
        print("|---|---|---|---|---|")
        print(
            f"| {wd.size} | {wd.min():.2f} | {np.median(wd):.2f} | {wd.max():.2f} "
            "| 270 + 0.5 (frame on the wire) |"
        )
        print(
            f"\nflash {ours.flash_bytes} bytes, static RAM {ours.ram_bytes} bytes "
            f"({ours.ram_free_bytes} free)"
        )


if __name__ == "__main__":
    main()
