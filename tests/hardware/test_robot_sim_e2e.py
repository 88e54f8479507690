"""`mobipulator robot sim` end to end: the virtual robot as its own process, every `robot` command
against the port it prints, and each fault it injects.

The model servos' true stop pulses are the test calibration's, so a stopped robot shows exactly
zero wheel speed in the simulator's output.
"""

from __future__ import annotations

import os
import re
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from synthetic_servos import synthetic_measurements

from mobipulator.cli import build_parser, main
from mobipulator.cli.robot import cmd_calibrate
from mobipulator.hardware import firmware
from mobipulator.hardware.calibration import save_calibration
from mobipulator.hardware.calibration_fit import fit_calibration

REPO = Path(__file__).resolve().parents[2]
PLAN = REPO / "plans" / "carry-and-turn.json"


@dataclass
class VirtualRobot:
    process: subprocess.Popen[str]
    port: str
    lines: list[str] = field(default_factory=list)

    def wait_for(self, pattern: str, timeout_s: float = 5.0, start: int = 0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in list(self.lines)[start:]:
                if re.search(pattern, line):
                    return line
            time.sleep(0.02)
        raise AssertionError(f"no line matching {pattern!r} in {self.lines[-10:]}")


@pytest.fixture(scope="module")
def calibration_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    cal = fit_calibration(synthetic_measurements(np.random.default_rng(0))).calibration
    path = tmp_path_factory.mktemp("cal") / "servos.toml"
    save_calibration(cal, path)
    return path, ",".join(str(int(x)) for x in cal.stop_pulses_us)


@pytest.fixture
def start_sim(
    firmware_build: firmware.BuildResult,
    simulator_library: Path,
    build_dir: Path,
    calibration_file: tuple[Path, str],
) -> Iterator[Callable[..., VirtualRobot]]:
    started: list[VirtualRobot] = []

    def start(*options: str) -> VirtualRobot:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "mobipulator.cli",
                "robot",
                "sim",
                "--build-dir",
                str(build_dir),
                "--servo-stops",
                calibration_file[1],
                *options,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        assert process.stdout is not None
        ready, _, _ = select.select([process.stdout], [], [], 20.0)
        assert ready, "robot sim printed nothing"
        first = process.stdout.readline()
        match = re.fullmatch(r"port: (\S+)\n", first)
        assert match, first
        robot = VirtualRobot(process, match.group(1))

        def collect() -> None:
            assert process.stdout is not None
            for line in process.stdout:
                robot.lines.append(line.rstrip("\n"))

        threading.Thread(target=collect, daemon=True).start()
        started.append(robot)
        return robot

    yield start
    for robot in started:
        robot.process.send_signal(signal.SIGINT)
        _, err = robot.process.communicate(timeout=10)
        assert robot.process.returncode == 0, err
        assert "virtual robot stopped" in err


def test_every_robot_command_against_the_virtual_robot_and_a_reset(
    start_sim, calibration_file, capsys, tmp_path
) -> None:
    cal, stops = calibration_file
    sim = start_sim("--reset-after", "1")
    port = ["--port", sim.port]
    assert main(["robot", "status", *port]) == 0
    out = capsys.readouterr().out
    assert "protocol 2, firmware 2.0.0" in out and "outputs off" in out
    assert "pulses: none" in out

    assert main(["robot", "set-stop", *port, "--pulses", stops]) == 0
    assert f"stop pulses {stops.replace(',', ', ')} us set and kept" in capsys.readouterr().out
    assert main(["robot", "status", *port]) == 0  # re-opened: the board reset (DTR) meanwhile
    out = capsys.readouterr().out
    assert "stop pulses from EEPROM" in out and f"pulses: {stops.replace(',', ', ')} us" in out

    # A jog shorter than the fault time: wheel 3 turns forward at about 2 rad/s, then stops.
    assert (
        main(
            [
                "robot",
                "jog",
                *port,
                "--wheel",
                "3",
                "--speed",
                "2",
                "--for",
                "0.5",
                "--calibration",
                str(cal),
            ]
        )
        == 0
    )
    done = re.search(r"done: wheel 3 at 2 rad/s \((\d+) us\)", capsys.readouterr().out)
    assert done
    line = sim.wait_for(r"wheels rad/s \+0\.00 \+0\.00 \+(?!0\.00)\d\.\d\d \+0\.00")
    speed = float(line.split("rad/s")[1].split()[2])
    # The model servo: 0.03 rad/s per us past its 4 us dead band around its stop (1500 us).
    # The pulse is within one Timer1 tick (0.5 us) of the command (docs/PROTOCOL.md: measured
    # within 0.50 us; a clean clone beside two CPU hogs read 1556.5 us for 1557, 1.57 rad/s),
    # and the line prints two decimals: a glitch of 50-120 us (1.5-3.6 rad/s) is far outside.
    tick = 0.03 * 0.5 + 0.005
    assert speed == pytest.approx(0.03 * (int(done.group(1)) - 1500 - 4), abs=tick + 1e-9)

    # The run: reset 1 s after START, noticed, named, stopped. Half a second in, `robot status`
    # tries the port: refused, naming the holder; the run is not disturbed.
    busy: list[int] = []
    before_run = len(sim.lines)

    def status_during_the_run() -> None:
        sim.wait_for(r"^client opened", start=before_run)
        time.sleep(0.5)
        busy.append(main(["robot", "status", *port]))

    t = time.monotonic()
    intruder = threading.Thread(target=status_during_the_run)
    intruder.start()
    rc = main(["robot", "run", str(PLAN), *port, "--calibration", str(cal), "--no-progress"])
    intruder.join()
    err = capsys.readouterr().err
    assert busy == [1]
    assert f"serial port '{sim.port}' is in use by pid {os.getpid()}: this process" in err
    assert rc == 1
    assert time.monotonic() - t < 4.0  # the plan is 6.4 s long
    assert (
        "the board reset (external reset (DTR or button); seen as a READY banner) during the "
        "run: 1 of 4 segments had started" in err
    )
    assert err.rstrip().endswith("stop pulses re-sent, STOP confirmed")
    sim.wait_for(r"^fault: reset at 1\.0\d\d s after the first motion")

    assert main(["robot", "stop", *port, "--calibration", str(cal)]) == 0
    assert "stopped: every servo at its stop pulse" in capsys.readouterr().out

    # The calibration dialog drives the virtual robot; q ends it with STOP confirmed.
    said: list[str] = []
    args = build_parser().parse_args(["calibrate", *port, "-o", str(tmp_path / "c.toml")])
    assert cmd_calibrate(args, ask=lambda prompt: "q", say=said.append) == 130
    assert "STOP confirmed" in said[-1] and "nothing written" in said[-1]
    assert not (tmp_path / "c.toml").exists()

    # Outside the stop-pulse band: refused before the port is opened.
    opened = sum("client opened" in x for x in sim.lines)
    rc = main(
        ["robot", "run", str(PLAN), *port, "--calibration", str(cal), "--stop-band", "1495,1600"]
    )
    assert rc == 2
    assert "wheel.1.stop_pulse_us = 1488: expected 1495..1600 us" in capsys.readouterr().err
    assert sum("client opened" in x for x in sim.lines) == opened


@pytest.mark.parametrize(
    ("option", "expected"),
    [
        ("--brownout-after", "the board reset (brown-out; seen as a READY banner)"),
        ("--cut-link-after", "STOP could not be confirmed"),
    ],
)
def test_faults_of_the_virtual_robot(
    start_sim, calibration_file, capsys, option: str, expected: str
) -> None:
    cal, _stops = calibration_file
    sim = start_sim(option, "0.5")
    rc = main(
        ["robot", "run", str(PLAN), "--port", sim.port, "--calibration", str(cal), "--no-progress"]
    )
    err = capsys.readouterr().err
    assert rc == 1 and expected in err, err
    kind = "brownout" if "brownout" in option else "cut-link"
    fault = sim.wait_for(rf"^fault: {kind} at 0\.5\d\d s")
    # Whatever the fault, the model wheels end stopped: after the fault, a line with all zeros
    # (the link watchdog for a cut link, the reset and the host's STOP otherwise).
    sim.wait_for(r"wheels rad/s \+0\.00 \+0\.00 \+0\.00 \+0\.00", start=sim.lines.index(fault))
    if kind == "cut-link":
        assert "the board's link watchdog stops every servo" in err
