"""The console driving the virtual robot: the real firmware in libsimavr behind a pseudo-terminal
(as `mobipulator robot sim`), its model servos moving a simulated desk that a simulated camera
watches.

A Stop (the page's button on its socket, POST /api/stop, a page that goes away) is judged in
order and on the board's clock, never on the host's: the thread that receives it writes STOP
before it returns, even while another thread's request waits for its reply (the tests hold one
such request on purpose), and it is the first frame written after the request; nothing that
starts the wheels is written after it; from the first servo frame that begins after the STOP
reached the board, every servo is at its stop pulse (one frame, 20 ms of board time, whatever
the host's load); the run ends stopped with the STOP confirmed. The wall-clock latency of a
click is benchmarks/console_stop.py's."""

from __future__ import annotations

import json
import shutil
import threading
import time
import tomllib
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from console_support import InProcessServer, wait_js
from websockets.sync.client import connect

from mobipulator.hardware import protocol as p
from mobipulator.hardware.board_clock import (
    SERVO_FRAME_S,
    board_sleep,
    frame_arrival_s,
    frame_entered_s,
    stopped_from_s,
)
from mobipulator.hardware.port_filter import FilteredPort
from mobipulator.hardware.simavr import F_CPU_HZ
from support import skip_or_fail

SIM_HEADER = Path("/usr/include/simavr/sim_avr.h")
CORE_DIR = Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino")


@pytest.fixture(scope="module")
def firmware_files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    from mobipulator.hardware import firmware

    missing = [t for t in ("avr-gcc", "avr-g++", "make", "gcc") if shutil.which(t) is None]
    missing += [str(p) for p in (SIM_HEADER, CORE_DIR) if not p.exists()]
    if missing:
        skip_or_fail(f"missing {', '.join(missing)} (install with `make system-deps`)")
    build = tmp_path_factory.mktemp("firmware")
    return firmware.build(build).elf_path, firmware.build_simulator_library(build)


#: [s] the firmware's loop reading a STOP frame once its bytes are in, on top of the frame it
#: may have just missed.
STOP_ENTRY_S = 0.001
#: [s] a cap on holding a request, should a test fail before it lets go (never reached).
HOLD_CAP_S = 10.0
STARTERS = frozenset({p.MsgType.QUEUE_SEGMENT, p.MsgType.START, p.MsgType.SET_PULSES})


class WatchedPort(FilteredPort):
    """The console's link port: every frame the host writes is kept in ``frames`` as (wall time
    [s], board time [s], frame type, tag, writing thread's id) (as the Stop benchmark keeps
    them); :meth:`hold_next` makes the thread that writes the next
    frame wait in its next read (its request waiting for its reply, with the link's request
    lock held) until :meth:`release`."""

    def __init__(self, port, vw) -> None:
        super().__init__(port, on_tx=self._sent)
        self.vw = vw
        self.frames: list[tuple[float, float, int, int, int]] = []
        self._armed = False
        self._held: int | None = None
        self.holding = threading.Event()
        self._go = threading.Event()

    def _sent(self, frame, data: bytes) -> bytes:
        if frame is not None:
            me = threading.get_ident()
            self.frames.append((time.time(), self.vw.uno.time_s, frame.type, frame.tag, me))
            if self._armed:
                self._armed, self._held = False, me
        return data

    def hold_next(self) -> None:
        self._go.clear()
        self.holding.clear()
        self._armed = True

    def release(self) -> None:
        self._go.set()

    def read(self, size: int = 1) -> bytes:
        if self._held is not None and self._held == threading.get_ident():
            self.holding.set()
            self._go.wait(HOLD_CAP_S)
            self._held = None
        return super().read(size)


class StopSeen:
    """What the link wrote around one Stop the console received through ``name`` (``stop``:
    a page's button or POST /api/stop; ``_request_stop``: a page that went away): the frames
    written before it came, while the receiving thread was in it, and (after the run) since.
    The request held by :meth:`WatchedPort.hold_next` is let go once the call has returned."""

    def __init__(self, server, name: str) -> None:
        self.console = server.console
        self.port: WatchedPort = self.console.config.robot.link.port
        self.name = name
        self.calls: list[tuple[float, int, int]] = []  # (board time [s], frames before, after)
        self.ask = getattr(self.console, name)

    def __enter__(self) -> StopSeen:
        def noted(*args):
            before = len(self.port.frames)
            board = self.port.vw.uno.time_s
            try:
                self.ask(*args)
            finally:
                self.calls.append((board, before, len(self.port.frames)))
                self.port.release()

        setattr(self.console, self.name, noted)
        return self

    def __exit__(self, *exc) -> None:
        delattr(self.console, self.name)
        self.port.release()

    def hold_a_request(self) -> None:
        """Hold the next request written on the link (whoever writes it) until the Stop."""
        self.port.hold_next()
        assert self.port.holding.wait(HOLD_CAP_S), "no request on the link"

    def check(self, vw, stops) -> None:
        """The Stop came once; its thread wrote STOP and nothing else before it returned,
        although a request was held waiting for its reply; nothing starting the wheels was
        written after it; every servo at its stop pulse from the first servo frame after
        the STOP reached the board."""
        assert len(self.calls) == 1, self.calls
        _, before, after = self.calls[0]
        written = self.port.frames[before:after]
        assert [f[2] for f in written] == [p.MsgType.STOP], written
        later = self.port.frames[after:]
        assert not [f for f in later if f[2] in STARTERS], later
        assert frame_arrival_s(vw.uno, p.MsgType.STOP, written[0][3]) >= written[0][1]
        # From its last byte's entry: bytes another thread wrote just before (a heartbeat, a
        # status poll) enter the UART first (a clean clone beside two CPU hogs read 22.2 ms
        # from the STOP's hand-over).
        entered = frame_entered_s(vw.uno, p.MsgType.STOP, written[0][3])
        assert stopped_from_s(vw.uno, stops, entered) - entered <= SERVO_FRAME_S + STOP_ENTRY_S


@contextmanager
def console_on_virtual_robot(
    firmware_files, scenario_file: Path, faults=(), *, open_loop: bool = False, camera: bool = True
):
    """A console (served in this process) driving the virtual robot: (server, world, stops);
    ``open_loop``: as ``--open-loop``; ``camera`` False: no camera (as without ``--layout``)."""
    from mobipulator.console.robot import RobotWorld
    from mobipulator.console.session import Console, ConsoleConfig
    from mobipulator.hardware.link import Link, LinkSettings, open_serial_port
    from mobipulator.hardware.virtual_robot import ServoModelSettings, model_servo_calibration
    from mobipulator.hardware.virtual_world import VirtualWorld
    from mobipulator.scenario import load_scenario

    elf, library = firmware_files
    servos = ServoModelSettings()
    calibration = model_servo_calibration(servos)
    sc = load_scenario(scenario_file)
    vw = VirtualWorld(elf, library, sc, servos=servos, keep_edges=True, faults=faults).start()
    vw.uno.record_inputs = True  # the host's frames with the board's cycle they arrived at
    port = WatchedPort(open_serial_port(vw.port), vw)
    link = Link(port, settings=LinkSettings(ready_timeout_s=2.0))
    link.connect()
    world = RobotWorld(link, calibration, vw.feed if camera else None, port=vw.port, truth=vw.truth)
    data = tomllib.loads(scenario_file.read_text())
    config = ConsoleConfig(robot=world, open_loop=open_loop)
    server = InProcessServer(Console(data, str(scenario_file), config))
    try:
        yield server, vw, tuple(int(x) for x in calibration.stop_pulses_us)
    finally:
        server.close()
        link.close()
        vw.close()
    assert vw.error is None and vw.bridge.error is None


@pytest.fixture(scope="module")
def robot(firmware_files, scenario_file: Path):
    with console_on_virtual_robot(firmware_files, scenario_file) as made:
        yield made


def start_run(server, vw, client: str) -> None:
    server.ok("POST", "/api/control", {"action": "take"}, client=client)
    server.ok("POST", "/api/go", {}, client=client)
    # The wheels turn (the executor has settled, planned and sent its first windows).
    server.wait_for(lambda: vw.speeds().any(), 30, "the wheels turning", period_s=0.01)
    time.sleep(0.3)


def test_stop_clicked_on_the_page_goes_out_at_once_and_stops_within_a_servo_frame(
    robot, browser
) -> None:
    server, vw, stops = robot
    page = browser.new_page(viewport={"width": 1200, "height": 800})
    try:
        page.goto(server.url)
        page.wait_for_selector("[data-testid=run-status]:text-is('idle')")
        wait_js(page, "document.querySelector('#control').textContent.startsWith('you')")
        assert "robot" in page.locator("[data-testid=world]").text_content()
        page.click("[data-testid=go-button]")
        server.wait_for(lambda: vw.speeds().any(), 30, "the wheels turning", period_s=0.01)
        time.sleep(0.3)
        # The click comes on the page's socket while a request of the run waits for its reply.
        with StopSeen(server, "stop") as seen:
            seen.hold_a_request()
            page.click("[data-testid=stop-button]")
            st = server.wait_status("stopped", "failed", "done", timeout_s=20)
        assert st["status"] == "stopped", st["message"]
        seen.check(vw, stops)
        # The executor's observer gave the page its estimate step by step: the last one shown
        # is the trace's last sample.
        tr, est = server.console.result.trace, server.console.live.estimate
        assert est is not None and est["time"] == tr.times[-1]
        np.testing.assert_allclose(est["ellipse"]["center"], tr.est_sheet[-1][:2], atol=1e-9)
        stop = server.wait_for(
            lambda: (i := server.status()["stop"]) and "confirmed_ms" in i and i,
            5,
            "STOP confirmed",
        )
        assert stop["stop_pulses_us"] == list(stops)
        # The confirmation and its time are shown on the page.
        page.wait_for_selector("[data-testid=result]:has-text('STOP confirmed in')")
        shown = page.locator("[data-testid=result]").text_content()
        assert f"STOP confirmed in {stop['confirmed_ms']:.0f} ms" in shown
        assert (
            "port" not in shown and vw.port in page.locator("[data-testid=run-info]").text_content()
        )
        board_sleep(vw.uno, 0.2)  # the model servos move on the board's clock
        assert not vw.speeds().any()
        code, log, _ = server.request("GET", "/api/run/log.jsonl")
        kinds = {json.loads(line)["kind"] for line in log.splitlines()}
        assert code == 200 and {"command", "measurement", "note", "result"} <= kinds
    finally:
        page.close()
    server.wait_for(lambda: server.status()["controlled_by"] is None, 5, "the page gone")


def test_a_page_that_goes_away_mid_run_stops_the_robot_as_its_socket_closes(robot) -> None:
    server, vw, stops = robot
    url = f"ws://127.0.0.1:{server.port}/api/live?client=robot-page-2"
    with StopSeen(server, "_request_stop") as seen:
        with connect(url, open_timeout=10) as ws:
            ws.recv(timeout=10)
            start_run(server, vw, "robot-page-2")
            seen.hold_a_request()
        st = server.wait_status("stopped", "failed", "done", timeout_s=20)
    assert st["status"] == "stopped", st["message"]
    assert "page closed" in st["stop"]["why"]
    seen.check(vw, stops)
    board_sleep(vw.uno, 0.2)  # the model servos move on the board's clock
    assert not np.any(vw.speeds())


def test_a_board_reset_mid_run_is_a_banner_and_the_robot_ends_stopped(
    firmware_files, scenario_file
) -> None:
    with console_on_virtual_robot(firmware_files, scenario_file, (("reset", 0.6),)) as made:
        server, vw, stops = made
        server.ok("POST", "/api/control", {"action": "take"})
        server.ok("POST", "/api/go", {})
        st = server.wait_status("stopped", "failed", "done", timeout_s=30)
        assert st["status"] == "failed"
        assert st["message"].startswith("the board reset (external reset"), st["message"]
        assert st["message"].endswith(f"STOP confirmed, pulses {list(stops)} us")
        board_sleep(vw.uno, 0.2)  # the model servos move on the board's clock
        assert not vw.speeds().any()
        assert server.request("GET", "/api/status")[0] == 200  # the console is still up


def moving_spans(vw, stops, after_s: float) -> list[tuple[float, int]]:
    """(board time [s], the four pulse widths [us]) at each pulse of channel 0 after
    ``after_s``, the other channels' latest widths then (their pulses share the frame)."""
    trains = [
        [(q.rise_cycle / F_CPU_HZ, q.width_us) for q in vw.uno.pulses(channel=ch)]
        for ch in range(len(stops))
    ]
    out = []
    for t, _ in trains[0]:
        if t < after_s:
            continue
        widths = []
        for train in trains:
            before = [w for tt, w in train if tt <= t + 0.005]
            widths.append(before[-1] if before else 0)
        out.append((t, tuple(widths)))
    return out


@pytest.fixture(scope="module")
def open_robot(firmware_files, scenario_file: Path):
    """A console open loop (as ``--port --open-loop``) on the virtual robot, with its camera."""
    with console_on_virtual_robot(firmware_files, scenario_file, open_loop=True) as made:
        yield made


@contextmanager
def without_camera(server):
    """The robot world without its camera (as without ``--layout/--device``)."""
    world = server.console.config.robot
    world.sensor, kept = None, world.sensor
    try:
        yield
    finally:
        world.sensor = kept


def check_plan_run_log(server, plan, wire, res, tmp_path: Path) -> None:
    """The console's MCAP download of an open-loop robot run holds what ``robot run --log
    FILE.mcap`` writes (tests/hardware/test_robot_run_log.py), counted against the driver's
    report ``res`` and the ``wire`` segments."""
    import io

    from mcap.reader import make_reader

    code, data, headers = server.get_bytes("/api/run/log.mcap")
    assert code == 200 and headers["content-type"].startswith("application/"), (code, headers)
    reader = make_reader(io.BytesIO(data))
    summary = reader.get_summary()
    assert summary is not None  # a closed file (its summary written)
    counts = {
        ch.topic: summary.statistics.channel_message_counts.get(cid, 0)
        for cid, ch in summary.channels.items()
    }
    # robot run's topics but /events: the run completed and the console keeps its port open
    # (robot run's log has "port closed" there).
    assert set(counts) == {
        "/link/frames",
        "/plans",
        "/scene",
        "/wheels/commanded",
        "/wheels/sent",
        "/tf/estimate",
        "/outcome",
    }, counts
    # Each started segment commanded, then zeros at the plan's end and at the confirmed stop;
    # a predicted robot and sheet at each; one plan, one outcome.
    assert counts["/wheels/commanded"] == counts["/wheels/sent"] == res["started"] + 2
    assert counts["/tf/estimate"] == 2 * (res["started"] + 1)
    assert counts["/plans"] == counts["/outcome"] == 1
    # Decoded with the file's own schemas, by the library's reader (as `log info` does).
    from mobipulator.logs.reader import log_info, read_log

    path = tmp_path / "console-open-run.mcap"
    path.write_bytes(data)
    c = read_log(path)
    assert c.complete and c.run["mode"] == "open" and c.run["physics"] == "robot"
    queued = [f for f in c.of("/link/frames") if f.direction == "tx" and f.type == "QUEUE_SEGMENT"]
    assert [tuple(json.loads(f.fields_json)["pulse_us"]) for f in queued] == [
        w.pulse_us for w in wire
    ]
    speeds = np.array([[j.velocity for j in m.joints] for m in c.of("/wheels/commanded")])
    np.testing.assert_array_equal(speeds, np.vstack([plan.wheel_speed_array(), np.zeros((2, 4))]))
    outcome = log_info(c).outcome
    assert outcome is not None
    for key in ("status", "wire_segments", "started", "stop_pulses_us"):
        assert outcome[key] == res[key], key
    # The replay page is that log read back (logs.reader.run_from_log, as view --log): the
    # plan's segments, the commanded speeds, the plan's prediction (nothing measured it).
    import re

    from mobipulator.control.tracking import PlanReference
    from mobipulator.state import State

    code, html, _ = server.request("GET", "/api/run/replay.html")
    assert code == 200, (code, html)
    found = re.search(
        r'<script type="application/json" id="replay-data">(.*?)</script>', html, re.S
    )
    assert found is not None
    doc = json.loads(found.group(1))
    assert doc["run"]["mode"] == "open" and "nothing measured" in doc["run"]["reason"]
    path0 = doc["run"]["plans"][0]
    assert path0["segments"] == len(plan.segments)
    assert abs(path0["duration"] - plan.duration) < 1e-9
    sc = server.console.scenario
    ref = PlanReference(plan, State(sc.robot_start, sc.shape_start))
    assert len(doc["samples"]["t"]) > plan.duration / 0.05  # drawn between segments too
    for t, robot in zip(doc["samples"]["t"], doc["samples"]["robot"], strict=True):
        np.testing.assert_allclose(robot, ref.at(t)[0].T_desk_robot, atol=1e-9)
    commanded = np.array(doc["run"]["commands"])
    assert {tuple(w) for w in commanded} == {
        *(tuple(sg.wheel_speeds) for sg in plan.segments),
        (0.0, 0.0, 0.0, 0.0),
    }
    assert doc["end_time"] >= plan.duration - 0.01
    assert [b["label"] for b in doc["bands"]][-1] == "plan 1"  # the streamed plan's band


def test_open_loop_go_runs_the_plan_through_the_driver_without_a_camera(
    open_robot, browser, tmp_path: Path
) -> None:
    from mobipulator.hardware.driver import plan_to_wire_segments

    server, vw, stops = open_robot
    with without_camera(server):
        server.ok("POST", "/api/control", {"action": "take"})
        # A shorter carry (a plan of 4 segments, 1.5 s), the board runs it in real time.
        server.ok("POST", "/api/scenario", {"goal": [0.295, 0.205, 0.05]})
        code, text, _ = server.request("POST", "/api/go", {})
        assert code == 409 and "press Plan first" in text["error"], text
        server.ok("POST", "/api/plan", {})
        assert server.wait_status("planned", "failed", timeout_s=20)["status"] == "planned"
        console = server.console
        plan = console.planning.plan
        wire = plan_to_wire_segments(plan, console.config.robot.calibration)
        samples = console.plan_doc["samples"]
        page = browser.new_page(viewport={"width": 1200, "height": 800})
        try:
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(server.url)
            page.wait_for_selector("[data-testid=run-status]:text-is('planned')")
            t_board = vw.uno.time_s
            server.ok("POST", "/api/go", {})
            seen: list[dict] = []

            def running() -> bool:
                st = server.status()
                d = st["drive"]
                if st["status"] == "running" and d and d["board"]["state"] == "running":
                    seen.append({"drive": d, "robot": st["robot"]})
                return st["status"] != "running"

            server.wait_for(running, 20, "the open-loop run to end", period_s=0.05)
            page.wait_for_selector("[data-testid=drive-info]:has-text('planned, not measured')")
            assert errors == []
            assert "open loop" in page.locator("[data-testid=world]").text_content()
            assert "; no camera" in page.locator("[data-testid=run-info]").text_content()
        finally:
            page.close()
        st = server.status()
        assert st["status"] == "done", st["message"]
        assert "not measured" in st["message"] and st["goal_error"] is None
        # The driver's own count: every wire segment of the plan queued and started.
        res = st["drive_result"]
        assert res["status"] == "completed" and res["started"] == res["wire_segments"] == len(wire)
        assert res["stop_pulses_us"] == list(stops)
        # Its MCAP log is robot run --log FILE.mcap's (logs.plan_run): read back with the mcap
        # reader, its topics and counts are what the driver reported.
        check_plan_run_log(server, plan, wire, res, tmp_path)
        # Live: each STATUS shown carries the running segment's pulses, and the robot drawn is
        # the plan's own pose near the plan's time (no camera: planned, not measured).
        assert len(seen) >= 10
        by_segment = {w.index: w.pulse_us for w in wire}
        for s in seen:
            d = s["drive"]
            assert d["poses"] == "planned"
            assert tuple(d["board"]["pulse_us"]) == by_segment[d["segment"]]
            k = max(i for i, t in enumerate(samples["t"]) if t <= d["elapsed_s"] + 0.2)
            near = [samples["robot"][i] for i in range(max(k - 8, 0), k + 1)]
            assert any(np.allclose(s["robot"], r, atol=1e-9) for r in near), s
        # The board executed the plan: from its first non-stop frame, each wire segment's
        # pulses at its middle (board clock), back at the stop pulses after the plan's end.
        frames = moving_spans(vw, stops, t_board)
        start = next(
            t for t, w in frames if any(abs(a - b) > 3 for a, b in zip(w, stops, strict=True))
        )
        for seg in wire:
            mid = start + (seg.start_ms + seg.duration_ms / 2) / 1000.0
            at = [w for t, w in frames if t <= mid][-1]
            assert all(abs(a - b) <= 3 for a, b in zip(at, seg.pulse_us, strict=True)), (seg, at)
        end = start + (wire[-1].start_ms + wire[-1].duration_ms) / 1000.0
        after = [w for t, w in frames if t > end + 0.045]
        assert after and all(abs(a - b) <= 3 for w in after for a, b in zip(w, stops, strict=True))
        assert not vw.speeds().any()


def test_open_loop_stop_half_way_goes_out_at_once_and_stops_within_a_servo_frame(
    open_robot,
) -> None:
    server, vw, stops = open_robot
    server.ok("POST", "/api/control", {"action": "take"})
    server.ok("POST", "/api/plan", {})
    assert server.wait_status("planned", "failed", timeout_s=20)["status"] == "planned"
    console = server.console
    server.ok("POST", "/api/go", {})
    half = server.wait_for(
        lambda: (d := server.status()["drive"]) and d["fraction"] >= 0.4 and d,
        20,
        "the plan half-way",
        period_s=0.01,
    )
    assert half["poses"] == "camera"
    # POST /api/stop while the driver's STATUS waits for its reply.
    with StopSeen(server, "stop") as seen:
        seen.hold_a_request()
        server.ok("POST", "/api/stop", {})
        st = server.wait_status("stopped", "failed", "done", timeout_s=10)
    assert st["status"] == "stopped", st["message"]
    seen.check(vw, stops)
    res = st["drive_result"]
    assert res["status"] == "interrupted" and 0 < res["started"] < res["wire_segments"]
    stop = server.wait_for(
        lambda: (i := server.status()["stop"]) and "confirmed_ms" in i and i, 5, "STOP"
    )
    assert stop["stop_pulses_us"] == list(stops)
    # With the camera, the poses shown are the camera's (its measurement of the true world).
    seen = console.live.seen
    truth = vw.truth()
    assert seen is not None
    np.testing.assert_allclose(seen["robot"][:2], truth.T_desk_robot[:2], atol=0.01)
    assert "the camera sees the sheet" in st["message"]
    board_sleep(vw.uno, 0.2)  # the model servos move on the board's clock
    assert not vw.speeds().any()


def test_the_command_line_opens_the_robot_open_loop_without_a_camera(
    firmware_files, scenario_file
) -> None:
    from mobipulator.cli import build_parser
    from mobipulator.cli.console import _robot_world, scenario_table
    from mobipulator.hardware.simavr import PtyBridge, SimulatedUno

    elf, library = firmware_files
    uno = SimulatedUno(elf, library)
    bridge = PtyBridge(uno)
    bridge.start()
    try:
        args = build_parser().parse_args(
            [
                "console",
                str(scenario_file),
                "--port",
                bridge.port,
                "--open-loop",
                "--stop-band",
                "1400,1600",
                "--ready-timeout",
                "2",
            ]
        )
        data, source = scenario_table(args.scenario)
        world, close = _robot_world(args, data, source)
        try:
            # No camera; `robot run`'s settings with the --stop-band given; the board answered.
            assert world.sensor is None and world.health()["camera"] is False
            assert world.drive.stop_band_us == (1400, 1600)
            assert world.link.hello is not None and world.link.hello.queue_capacity > 0
        finally:
            close()
    finally:
        bridge.stop()
        uno.close()
    assert bridge.error is None


def test_the_stop_benchmark_prints_its_table(robot, browser, capsys) -> None:
    import importlib.util

    from console_support import ROOT

    path = ROOT / "benchmarks" / "console_stop.py"
    spec = importlib.util.spec_from_file_location("benchmark_console_stop", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    # One click on this module's console, with the session's browser (Playwright's sync API:
    # one instance at a time).
    server, vw, _ = robot
    made = (server.console, server.url, vw, server.console.config.robot.link.port)
    argv = ["--clicks", "1", "--rounds", "1", "--hogs", "0"]
    assert module.main(argv, browser, made) == 0
    rows = [r for r in capsys.readouterr().out.splitlines() if r.startswith("| idle |")]
    assert len(rows) == 1, rows
    cells = [c.strip() for c in rows[0].strip("|").split("|")]
    # Stopped, its STOP written in the call that received it, the board's part within a frame.
    assert cells[:5] == ["idle", "this code", "1", "1", "1"], cells
    board_ms = float(cells[7].split()[0])
    assert 0 <= board_ms <= 1000 * (SERVO_FRAME_S + STOP_ENTRY_S), cells
