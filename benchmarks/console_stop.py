"""The console's Stop on the virtual robot, from the click to the servos at their stop pulses.

Each click is a closed-loop run on the virtual robot (the firmware in libsimavr behind a
pseudo-terminal, as ``mobipulator robot sim``, its model servos and simulated camera) started
from the page in headless Chromium, and the page's Stop button clicked a seeded 0.3-0.4 s after
the wheels turn. Measured per click, in ms:

- ``hop`` (wall): the click reaching the button (the page's ``Date.now()``) to the console
  receiving it (``Console.stop`` called: the page's socket, the event loop);
- ``host`` (wall): the console receiving it to the STOP frame written on the port;
- ``board`` (the board's clock): the STOP frame's last byte in the board's UART (after any bytes
  queued before it) to the first servo frame from which every servo is at its stop pulse (at
  most a servo frame, 20 ms, whatever the host's load);
- ``total``: ``hop`` plus the board's time from the console receiving the click to that frame
  (what the console's old test bounded by 100 ms);
- ``in call``: the clicks whose STOP was written before ``Console.stop`` returned.

With ``--peer-src DIR`` (another checkout's ``src``, e.g. ``git archive main | tar -x -C /tmp/b``
then ``/tmp/b/src``) the same clicks are made by that code in the same run, alternately, each
code in a process of its own; ``--hogs N`` repeats everything beside N busy loops
(``nice -n 19 sh -c 'while :; do :; done'``). Medians (and the largest) per code and load.

Run: ``nice -n 10 .venv/bin/python benchmarks/console_stop.py --clicks 10 --hogs 2 --peer-src
/tmp/b/src`` (about 6 min); a test runs it at one click with the test's browser.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
#: The console tests' short carry (a plan of a few segments, found in well under a second).
SCENARIO = ROOT / "tests" / "data" / "short-carry.toml"
FIELDS = ("hop", "host", "board", "total")
BUSY = ("planning", "running", "stopping")


class _Sent:
    """Every frame the host writes, in :attr:`frames`: (wall time [s], board time [s], type, tag)
    (a test's own record may be used instead: tuples that begin with those four)."""

    def __init__(self, uno: Any) -> None:
        self.uno = uno
        self.frames: list[tuple[float, float, int, int]] = []

    def __call__(self, frame: Any, data: bytes) -> bytes:
        if frame is not None:
            self.frames.append((time.time(), self.uno.time_s, frame.type, frame.tag))
        return data


@contextlib.contextmanager
def _console(scenario: Path):
    """A console (served in this process) on the virtual robot: (console, url, world, sent)."""
    import uvicorn

    from mobipulator.console.app import create_app
    from mobipulator.console.robot import RobotWorld
    from mobipulator.console.server import bind
    from mobipulator.console.session import Console, ConsoleConfig
    from mobipulator.hardware import firmware
    from mobipulator.hardware.link import Link, LinkSettings, open_serial_port
    from mobipulator.hardware.port_filter import FilteredPort
    from mobipulator.hardware.virtual_robot import ServoModelSettings, model_servo_calibration
    from mobipulator.hardware.virtual_world import VirtualWorld
    from mobipulator.scenario import load_scenario

    with tempfile.TemporaryDirectory() as tmp:
        elf, library = firmware.build(tmp).elf_path, firmware.build_simulator_library(tmp)
        servos = ServoModelSettings()
        calibration = model_servo_calibration(servos)
        vw = VirtualWorld(elf, library, load_scenario(scenario), servos=servos, keep_edges=True)
        vw.start()
        vw.uno.record_inputs = True
        sent = _Sent(vw.uno)
        link = Link(
            FilteredPort(open_serial_port(vw.port), on_tx=sent),
            settings=LinkSettings(ready_timeout_s=2.0),
        )
        link.connect()
        world = RobotWorld(link, calibration, vw.feed, port=vw.port, truth=vw.truth)
        config = ConsoleConfig(robot=world)
        console = Console(tomllib.loads(scenario.read_text()), str(scenario), config)
        sock = bind("127.0.0.1", 0)
        server = uvicorn.Server(
            uvicorn.Config(create_app(console, None), log_level="warning", lifespan="on")
        )
        thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
        thread.start()
        try:
            yield console, f"http://127.0.0.1:{sock.getsockname()[1]}/", vw, sent
        finally:
            server.should_exit = True
            thread.join(30)
            link.close()
            vw.close()


def _wait(cond: Any, timeout_s: float, what: str) -> Any:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        got = cond()
        if got:
            return got
        time.sleep(0.005)
    raise SystemExit(f"timed out waiting for {what}")


def _load(path: Path) -> Any:
    """The module of this tree's file ``path``, whatever code the process imports otherwise."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"console_stop_{path.stem}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _board_clock() -> Any:
    """This tree's ``mobipulator.hardware.board_clock``, read from its file: the same measure
    whichever code is measured (a peer checkout may not have it)."""
    return _load(ROOT / "src" / "mobipulator" / "hardware" / "board_clock.py")


def _click(page: Any, console: Any, vw: Any, sent: _Sent, delay_s: float) -> dict[str, Any]:
    """One run started and stopped from the page; its figures (module docstring)."""
    from mobipulator.hardware import protocol as p

    clock = _board_clock()
    page.click("[data-testid=go-button]")
    _wait(lambda: vw.speeds().any(), 60, "the wheels turning")
    time.sleep(delay_s)
    calls: list[tuple[float, float, int, int]] = []
    ask = console.stop

    def noted(client: str | None) -> None:
        wall, board, before = time.time(), vw.uno.time_s, len(sent.frames)
        ask(client)
        calls.append((wall, board, before, len(sent.frames)))

    console.stop = noted
    try:
        page.click("[data-testid=stop-button]")
        _wait(lambda: console.status.value in ("stopped", "failed", "done"), 30, "the run's end")
        _wait(lambda: (console.stop_info or {}).get("confirmed_ms"), 10, "STOP confirmed")
    finally:
        del console.stop
    clicked = page.evaluate("window.stopClickedAt") / 1000.0
    wall, board_at, before, after = calls[0]
    stop = next(f for f in sent.frames[before:] if f[2] == p.MsgType.STOP)
    # The board's part from the STOP's last byte in the UART (bytes queued before it enter
    # first); a peer without that reading: from its hand-over.
    entered = getattr(clock, "frame_entered_s", clock.frame_arrival_s)
    arrived = entered(vw.uno, p.MsgType.STOP, stop[3])
    stops = tuple(int(x) for x in console.config.robot.calibration.stop_pulses_us)
    stopped = clock.stopped_from_s(vw.uno, stops, arrived)
    hop = wall - clicked
    return {
        "status": console.status.value,
        "hop": 1000 * hop,
        "host": 1000 * (stop[0] - wall),
        "board": 1000 * (stopped - arrived),
        "total": 1000 * (hop + stopped - board_at),
        "in_call": any(f[2] == p.MsgType.STOP for f in sent.frames[before:after]),
    }


def worker(
    clicks: int, seed: int, browser: Any = None, made: tuple[Any, str, Any, Any] | None = None
) -> list[dict[str, Any]]:
    """``clicks`` runs stopped from the page, with the code this process imports; ``made``: a
    console on the virtual robot already made (console, URL, virtual world, its frames' record),
    else one is made here."""
    rng = random.Random(seed)
    out = []
    with contextlib.ExitStack() as stack:
        if made is None:
            made = stack.enter_context(_console(SCENARIO))
        console, url, vw, sent = made
        # benchmarks/console.py's: the given browser, or headless Debian Chromium for the run.
        b = stack.enter_context(_load(ROOT / "benchmarks" / "console.py")._browser(browser))
        page = b.new_page(viewport={"width": 1200, "height": 800})
        try:
            page.goto(url)
            _wait(lambda: console.status.value not in BUSY, 30, "the console at rest")
            mine = "document.querySelector('#control').textContent.startsWith('you')"
            _wait(lambda: page.evaluate(mine), 30, "the page in control")
            page.evaluate(
                "document.querySelector('[data-testid=stop-button]').addEventListener('click',"
                " () => { window.stopClickedAt = Date.now(); }, {capture: true})"
            )
            for _ in range(clicks):
                out.append(_click(page, console, vw, sent, 0.3 + 0.1 * rng.random()))
        finally:
            page.close()
    return out


def _run_worker(src: Path, clicks: int, seed: int) -> list[dict[str, Any]]:
    """:func:`worker` in a process of its own importing the code under ``src``."""
    env = {**os.environ, "PYTHONPATH": str(src)}
    cmd = [sys.executable, __file__, "--worker", "--clicks", str(clicks), "--seed", str(seed)]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600, check=False)
    if done.returncode != 0:
        raise SystemExit(f"worker ({src}) failed:\n{done.stderr[-3000:]}")
    return [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]


@contextlib.contextmanager
def _hogs(n: int):
    procs = [
        subprocess.Popen(["nice", "-n", "19", "sh", "-c", "while :; do :; done"]) for _ in range(n)
    ]
    try:
        yield
    finally:
        for proc in procs:
            proc.kill()
            proc.wait()


def _row(load: str, code: str, rows: list[dict[str, Any]]) -> str:
    def med(key: str) -> str:
        values = [r[key] for r in rows]
        return f"{statistics.median(values):.1f} ({max(values):.1f})"

    stopped = sum(r["status"] == "stopped" for r in rows)
    in_call = sum(bool(r["in_call"]) for r in rows)
    cells = " | ".join(med(k) for k in FIELDS)
    return f"| {load} | {code} | {len(rows)} | {stopped} | {in_call} | {cells} |"


def main(
    argv: list[str] | None = None,
    browser: Any = None,
    made: tuple[Any, str, Any, Any] | None = None,
) -> int:
    """The table; ``browser`` and ``made`` (see :func:`worker`): a test's, without a peer."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clicks", type=int, default=10, help="clicks per code and load (10)")
    ap.add_argument("--rounds", type=int, default=2, help="alternations of the codes (2)")
    ap.add_argument(
        "--hogs", type=int, default=2, help="busy loops of the loaded half (2; 0: none)"
    )
    ap.add_argument("--peer-src", type=Path, help="another checkout's src to compare against")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        for row in worker(args.clicks, args.seed):
            print(json.dumps(row), flush=True)
        return 0
    codes = {"this code": ROOT / "src"}
    if args.peer_src is not None:
        codes["peer"] = args.peer_src.resolve()
    loads = ["idle"] + ([f"{args.hogs} hogs"] if args.hogs > 0 else [])
    table: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for load in loads:
        with _hogs(args.hogs if load != "idle" else 0):
            for r in range(args.rounds):
                for code, src in codes.items():
                    n = args.clicks // args.rounds + (r < args.clicks % args.rounds)
                    if n == 0:
                        continue
                    seed = args.seed + 1000 * r
                    if args.peer_src is None:  # this process's code, in this process
                        got = worker(n, seed, browser, made)
                    else:
                        got = _run_worker(src, n, seed)
                    table.setdefault((load, code), []).extend(got)
    print(
        "| load | code | clicks | stopped | STOP in the call | hop ms | host ms | board ms "
        "| total ms |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for (load, code), rows in table.items():
        print(_row(load, code, rows))
    print("(median (largest) over the clicks; hop, host: wall clock; board: the board's clock)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
