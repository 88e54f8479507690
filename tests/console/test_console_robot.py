"""The console driving the virtual robot: the real firmware in libsimavr behind a pseudo-terminal
(as `mobipulator robot sim`), its model servos moving a simulated desk that a simulated camera
watches. Stop puts every servo back at its stop pulse within 100 ms on the board's clock, with
the STOP confirmed; a page that goes away mid-run stops it within 0.5 s."""

from __future__ import annotations

import shutil
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from console_support import InProcessServer
from websockets.sync.client import connect

from mobipulator.hardware.simavr import F_CPU_HZ
from support import skip_or_fail

SIM_HEADER = Path("/usr/include/simavr/sim_avr.h")
CORE_DIR = Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino")


@pytest.fixture(scope="module")
def robot(tmp_path_factory: pytest.TempPathFactory, scenario_file: Path):
    from mobipulator.console.robot import RobotWorld
    from mobipulator.console.session import Console, ConsoleConfig
    from mobipulator.hardware import firmware
    from mobipulator.hardware.link import Link, LinkSettings, open_serial_port
    from mobipulator.hardware.virtual_robot import ServoModelSettings, model_servo_calibration
    from mobipulator.hardware.virtual_world import VirtualWorld
    from mobipulator.scenario import load_scenario

    missing = [t for t in ("avr-gcc", "avr-g++", "make", "gcc") if shutil.which(t) is None]
    missing += [str(p) for p in (SIM_HEADER, CORE_DIR) if not p.exists()]
    if missing:
        skip_or_fail(f"missing {', '.join(missing)} (install with `make system-deps`)")
    build = tmp_path_factory.mktemp("firmware")
    elf = firmware.build(build).elf_path
    library = firmware.build_simulator_library(build)
    servos = ServoModelSettings()
    calibration = model_servo_calibration(servos)
    sc = load_scenario(scenario_file)
    vw = VirtualWorld(elf, library, sc, servos=servos, keep_edges=True).start()
    link = Link(open_serial_port(vw.port), settings=LinkSettings(ready_timeout_s=2.0))
    link.connect()
    world = RobotWorld(link, calibration, vw.feed, port=vw.port, truth=vw.truth)
    data = tomllib.loads(scenario_file.read_text())
    console = Console(data, str(scenario_file), ConsoleConfig(robot=world))
    server = InProcessServer(console)
    stops = tuple(int(x) for x in calibration.stop_pulses_us)
    yield server, vw, stops
    server.close()
    link.close()
    vw.close()
    assert vw.error is None and vw.bridge.error is None


def start_run(server, vw, client: str) -> None:
    server.ok("POST", "/api/control", {"action": "take"}, client=client)
    server.ok("POST", "/api/go", {}, client=client)
    # The wheels turn (the executor has settled, planned and sent its first windows).
    server.wait_for(lambda: vw.speeds().any(), 30, "the wheels turning", period_s=0.01)
    time.sleep(0.3)


def back_at_stop(vw, stops, after_s: float) -> float:
    """[s] of board time from ``after_s`` until every servo's pulses are at its stop pulse for
    good (each channel's first stop pulse after which no other width follows)."""
    latest = after_s
    for ch, stop in enumerate(stops):
        rises = [(q.rise_cycle / F_CPU_HZ, q.width_us) for q in vw.uno.pulses(channel=ch)]
        later = [(t, w) for t, w in rises if t >= after_s]
        moving = [t for t, w in later if abs(w - stop) > 3]
        first_stop = min(t for t, w in later if abs(w - stop) <= 3 and t > max(moving, default=-1))
        latest = max(latest, first_stop)
    return latest - after_s


def test_stop_on_the_robot_is_confirmed_within_100_ms_on_the_board_clock(robot) -> None:
    server, vw, stops = robot
    start_run(server, vw, "robot-page")
    t_board = vw.uno.time_s
    server.ok("POST", "/api/stop", {}, client="someone-else")  # Stop needs no control
    st = server.wait_status("stopped", "failed", "done", timeout_s=20)
    assert st["status"] == "stopped", st["message"]
    assert back_at_stop(vw, stops, t_board) <= 0.100
    stop = st["stop"]
    assert stop["stop_pulses_us"] == list(stops)
    assert stop["confirmed_ms"] < 1000.0  # shown on the page; its figure is in BENCHMARKS.md
    time.sleep(0.2)
    assert not vw.speeds().any()
    assert any("STOP confirmed in" in e["text"] for e in st["log"])
    server.ok("POST", "/api/control", {"action": "release"}, client="robot-page")


def test_a_page_that_goes_away_mid_run_stops_the_robot_within_half_a_second(robot) -> None:
    server, vw, stops = robot
    url = f"ws://127.0.0.1:{server.port}/api/live?client=robot-page-2"
    with connect(url, open_timeout=10) as ws:
        ws.recv(timeout=10)
        start_run(server, vw, "robot-page-2")
        t_board = vw.uno.time_s
    st = server.wait_status("stopped", "failed", "done", timeout_s=20)
    assert st["status"] == "stopped", st["message"]
    assert "page closed" in st["stop"]["why"]
    assert back_at_stop(vw, stops, t_board) <= 0.5
    time.sleep(0.2)
    assert not np.any(vw.speeds())
