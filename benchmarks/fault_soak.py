"""Fault soak: `robot run` and `robot run-closed` against the virtual robot while faults strike.

Each round powers on a fresh virtual robot (the real firmware in libsimavr behind a pty, model
servos, an ideal-model desk and a simulated camera: ``hardware.virtual_world.VirtualWorld``, what
``robot sim`` runs plus a world the camera watches), starts one command against its port and
injects one fault at a seeded random time 0.2-1.5 s after the first motion: a board reset, a
brown-out, the link cut (restored when the port is closed), 48 garbage bytes each way, or (for
``run-closed``) the camera stalling. ``robot run`` runs as its own process (``python -m
mobipulator.cli``), as a person starts it; ``run-closed`` runs in this process with the world's
simulated camera in place of the tracker (the camera is the only thing replaced).

After each round it checks, and counts every miss:
  - stopped: after the command returned (and the link watchdog's 0.3 s), every servo pin of the
    board shows only its stop pulse, or no pulse at all (from the pins' recorded edges);
  - status: the exit status and message the fault calls for (a reset or brown-out named as such,
    a cut link's unconfirmed STOP and the board's watchdog, a stalled camera named, line noise
    shrugged off: the run completes);
  - no hang: the command ends within 60 s; no orphan: no child process left; no port lock: no
    process holds the pty; threads: back to the count before the round;
  - memory: after a full garbage collection (cyclic garbage waiting for the collector is not
    kept memory), this process's resident memory, Python's allocated blocks, live objects and
    open file descriptors. Judged after a warm-up (:data:`WARMUP_ROUNDS`: the first replans
    import the planner and fill its per-process caches, the allocator's arenas grow to their
    working size): growth per round between the medians of the first and last tenth of the
    rounds after it, against :data:`RSS_BOUND_KB_PER_ROUND` and :data:`OBJECTS_BOUND_PER_ROUND`,
    and no descriptor more at the end than after the warm-up.

Usage: python benchmarks/fault_soak.py [--faults 200] [--seed 1] [--build-dir DIR] [--out FILE]
       [--kinds reset,garbage,...] [--frame-logs DIR]
"""

from __future__ import annotations

import argparse
import gc
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mobipulator.hardware import firmware
from mobipulator.hardware.calibration import save_calibration
from mobipulator.hardware.link import port_holders
from mobipulator.hardware.simavr import F_CPU_HZ, Edge, Pulse
from mobipulator.hardware.virtual_robot import ServoModelSettings, model_servo_calibration

ROOT = Path(__file__).resolve().parents[1]
PLAN = ROOT / "plans" / "carry-and-turn.json"
SERVOS = ServoModelSettings()
CALIBRATION = model_servo_calibration(SERVOS)
STOPS = tuple(int(x) for x in CALIBRATION.stop_pulses_us)
COMMAND_TIMEOUT_S = 60.0
#: [s] run-closed's own real-time limit (--time-limit): it ends, STOP confirmed, before the
#: soak's hang cap (its 5 s grace included) however slow the loaded machine makes the board.
CLOSED_TIME_LIMIT_S = 50.0
WATCHDOG_WAIT_S = 0.6
#: Rounds not judged for memory: the first replans import the planner's modules and kernels and
#: build its per-process caches (grasp graph, memos), the allocator's arenas reach their size.
WARMUP_ROUNDS = 20
#: [kB per round] the most the resident memory may grow per round after the warm-up (a leaked
#: simulated Uno, its traces or a round's world is hundreds of kB to MB per round).
RSS_BOUND_KB_PER_ROUND = 20.0
#: [objects per round] the most Python's live objects may grow per round after the warm-up.
OBJECTS_BOUND_PER_ROUND = 10.0

#: A short carry with a small turn (about 3.5 s of plan): the run-closed tests' scenario.
SCENARIO = (ROOT / "tests" / "data" / "short-carry.toml").read_text(encoding="utf-8")

RUN_FAULTS = ("reset", "brownout", "cut-link", "garbage")
CLOSED_FAULTS = ("reset", "brownout", "cut-link", "garbage", "camera-stall")

#: (command, fault) -> (exit status, a pattern the output must hold).
EXPECTED: dict[tuple[str, str], tuple[int, str]] = {
    ("run", "reset"): (1, r"the board reset \(external reset.*STOP confirmed"),
    ("run", "brownout"): (1, r"the board reset \(brown-out.*STOP confirmed"),
    ("run", "cut-link"): (1, r"STOP could not be confirmed.*link watchdog stops every servo"),
    ("run", "garbage"): (0, r"completed: \d+ of \d+ segments run"),
    ("run-closed", "reset"): (1, r"board reset \(external reset"),
    ("run-closed", "brownout"): (1, r"board reset \(brown-out"),
    ("run-closed", "cut-link"): (1, r"STOP could not be confirmed"),
    ("run-closed", "garbage"): (0, r"STOP confirmed"),
    ("run-closed", "camera-stall"): (1, r"camera"),
}


class PinWatch:
    """Keeps the servo pins' recent pulses (from the edges, before the servo models trim them)."""

    def __init__(self, world: object) -> None:
        self.world = world
        self.uno = world.uno  # type: ignore[attr-defined]
        self._rise: dict[int, int] = {}
        self.pulses: list[Pulse] = []
        self._inner: Callable[[], None] = world.bridge.on_step  # type: ignore[attr-defined]
        world.bridge.on_step = self._step  # type: ignore[attr-defined]

    def _step(self) -> None:
        # The bridge thread both appends the edges and (in the servo models) empties the list
        # on every step, so each call sees exactly the edges of the last step.
        with self.uno._lock:
            edges: list[Edge] = list(self.uno.edges)
        self._take(edges)
        self._inner()

    def _take(self, edges: list[Edge]) -> None:
        for e in edges:
            if e.level:
                self._rise[e.channel] = e.cycle
            elif e.channel in self._rise:
                self.pulses.append(Pulse(e.channel, self._rise.pop(e.channel), e.cycle))
        cut = self.uno.cycle - F_CPU_HZ  # keep one simulated second
        if self.pulses and self.pulses[0].fall_cycle < cut:
            self.pulses = [q for q in self.pulses if q.fall_cycle >= cut]

    def stopped_since(self, cycle: int) -> tuple[bool, str]:
        """Every pulse falling after ``cycle`` is a stop pulse (or there is none)."""
        late = [q for q in self.pulses if q.fall_cycle >= cycle]
        bad = [q for q in late if abs(q.width_us - STOPS[q.channel]) > 3.0]
        if bad:
            q = bad[0]
            return False, f"wheel {q.channel + 1} pulse {q.width_us:.1f} us after the end"
        return True, f"{len(late)} stop pulses"


@dataclass
class Round:
    command: str
    fault: str
    after_s: float
    code: int | None
    ok_status: bool
    stopped: bool
    hang: bool
    orphans: int
    locked: int
    threads_left: int
    rss_mb: float
    blocks: int
    objects: int
    fds: int
    garbage: int
    detail: str


def _rss_mb() -> float:
    """This process's resident memory, MB (Linux /proc)."""
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6


def _memory() -> tuple[float, int, int, int, int]:
    """(resident MB, Python's allocated blocks, live objects, open fds) after a full collection
    (cycles a round left are the collector's to free, at its own time: not kept memory), and
    the objects that collection found unreachable (what the round left to the collector)."""
    garbage = gc.collect()
    fds = len(os.listdir("/proc/self/fd"))
    return _rss_mb(), sys.getallocatedblocks(), len(gc.get_objects()), fds, garbage


@dataclass(frozen=True)
class MemoryTrend:
    """The soak process's memory after the warm-up: medians of the first and last ``k`` judged
    rounds and the growth per round between them (the medians' centres ``span`` rounds apart)."""

    warmup: int
    k: int
    span: int
    rss_mb: tuple[float, float]
    blocks: tuple[float, float]
    objects: tuple[float, float]
    fds: tuple[int, int]

    @property
    def rss_kb_per_round(self) -> float:
        return (self.rss_mb[1] - self.rss_mb[0]) * 1e3 / self.span

    @property
    def objects_per_round(self) -> float:
        return (self.objects[1] - self.objects[0]) / self.span

    @property
    def flat(self) -> bool:
        return (
            self.rss_kb_per_round <= RSS_BOUND_KB_PER_ROUND
            and self.objects_per_round <= OBJECTS_BOUND_PER_ROUND
            and self.fds[1] <= self.fds[0]
        )


def memory_trend(rounds: list[Round], warmup: int = WARMUP_ROUNDS) -> MemoryTrend | None:
    """Memory growth after ``warmup`` rounds (None: fewer than 4 rounds after it)."""
    judged = rounds[warmup:]
    if len(judged) < 4:
        return None
    k = max(2, len(judged) // 10)
    first, last = judged[:k], judged[-k:]

    def medians(values: Callable[[Round], float]) -> tuple[float, float]:
        return statistics.median(map(values, first)), statistics.median(map(values, last))

    return MemoryTrend(
        warmup,
        k,
        len(judged) - k,
        medians(lambda r: r.rss_mb),
        medians(lambda r: r.blocks),
        medians(lambda r: r.objects),
        (first[0].fds, max(r.fds for r in judged)),
    )


def _children() -> list[int]:
    """Pids of this process's living children (Linux /proc; zombies count: not reaped)."""
    me = os.getpid()
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        fields = text[text.rindex(")") + 2 :].split()
        if int(fields[1]) == me:
            out.append(int(stat.parent.name))
    return out


def _run_command(
    port: str, files: dict[str, Path], frame_log: Path | None = None
) -> tuple[int | None, str, bool]:
    """`robot run` as its own process: (exit status, stderr+stdout, hung); ``frame_log``: its
    ``--log`` (every frame of the link)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    argv = [sys.executable, "-m", "mobipulator.cli", "robot", "run", str(PLAN), "--port", port]
    argv += ["--calibration", str(files["cal"]), "--no-progress"]
    if frame_log is not None:
        argv += ["--log", str(frame_log)]
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    try:
        out, err = proc.communicate(timeout=COMMAND_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        return None, out + err, True
    return proc.returncode, err + out, False


def _run_closed(world: object, files: dict[str, Path]) -> tuple[int | None, str, bool]:
    """`robot run-closed` in this process, the world's camera in place of the tracker."""
    import contextlib
    import io

    from mobipulator.cli import main, robot_closed

    feed = world.feed  # type: ignore[attr-defined]
    robot_closed.open_camera = lambda args, scenario: (feed, lambda: None)  # type: ignore[assignment]
    argv = ["robot", "run-closed", str(files["plan"]), "--scenario", str(files["scenario"])]
    argv += ["--port", world.port, "--calibration", str(files["cal"])]  # type: ignore[attr-defined]
    argv += ["--layout", str(files["layout"]), "--device", "0"]
    argv += ["--time-limit", f"{CLOSED_TIME_LIMIT_S:g}"]
    text = io.StringIO()
    box: list[int] = []

    def target() -> None:
        with contextlib.redirect_stdout(text), contextlib.redirect_stderr(text):
            box.append(main(argv))

    th = threading.Thread(target=target, name="run-closed", daemon=True)
    th.start()
    th.join(COMMAND_TIMEOUT_S)
    if th.is_alive():
        return None, text.getvalue(), True
    return (box[0] if box else None), text.getvalue(), False


def _stall_camera_after(world: object, after_s: float, stop: threading.Event) -> None:
    """Black the camera out ``after_s`` of world time after the wheels first turn."""
    moved_at: float | None = None
    while not stop.wait(0.005):
        now = world.world.time  # type: ignore[attr-defined]
        if moved_at is None and world.peak_speeds.any():  # type: ignore[attr-defined]
            moved_at = now
        if moved_at is not None and now >= moved_at + after_s:
            world.camera.blackout = (now, now + 3600.0)  # type: ignore[attr-defined]
            return


def soak_round(
    command: str,
    fault: str,
    after_s: float,
    build: firmware.BuildResult,
    lib: Path,
    files: dict,
    frame_log: Path | None = None,
) -> Round:
    """One round (module docstring); ``frame_log``: where `robot run` logs every frame of its
    link, kept only if the round missed (its path is then in the detail)."""
    from mobipulator.hardware.virtual_world import VirtualWorld
    from mobipulator.scenario import load_scenario

    scenario = load_scenario(files["scenario"])
    threads_before = threading.active_count()
    # Children that were there before the round (a test runner's browser, a server of another
    # test) are not this round's orphans.
    children_before = set(_children())
    bridge_fault = () if fault == "camera-stall" else ((fault, after_s),)
    world = VirtualWorld(build.elf_path, lib, scenario, servos=SERVOS, faults=bridge_fault)
    pins = PinWatch(world)
    stop = threading.Event()
    staller = None
    with world:
        if fault == "camera-stall":
            staller = threading.Thread(target=_stall_camera_after, args=(world, after_s, stop))
            staller.start()
        if command == "run":
            code, text, hang = _run_command(world.port, files, frame_log)
        else:
            code, text, hang = _run_closed(world, files)
        stop.set()
        if staller is not None:
            staller.join()
        ended = world.uno.cycle
        t_end = time.monotonic() + WATCHDOG_WAIT_S
        while time.monotonic() < t_end or world.uno.cycle < ended + WATCHDOG_WAIT_S * F_CPU_HZ:
            time.sleep(0.02)
            if time.monotonic() > t_end + 30:
                break
        # The board's watchdog (0.3 s) has had its time; judge the last 0.2 s of pins.
        stopped, why = pins.stopped_since(world.uno.cycle - int(0.2 * F_CPU_HZ))
        locked = len(port_holders(world.port))
        error = world.error or world.bridge.error
    orphans = len(set(_children()) - children_before)
    code_want, pattern = EXPECTED[(command, fault)]
    fired = fault == "camera-stall" or bool(world.bridge.faults_fired)
    ok_status = (
        code == code_want and re.search(pattern, text, re.S) is not None and fired and not error
    )
    detail = "" if ok_status else f"exit {code}: {text.strip().splitlines()[-1:] or ['']}"
    if not fired:
        detail += " (the fault never fired)"
    if not stopped:
        detail += f" [{why}]"
    if frame_log is not None and frame_log.exists():
        if ok_status and stopped and not hang:
            frame_log.unlink()
        else:
            detail += f" (frame log {frame_log})"
    return Round(
        command,
        fault,
        after_s,
        code,
        ok_status,
        stopped,
        hang,
        orphans,
        locked,
        threading.active_count() - threads_before,
        *_memory(),
        detail,
    )


def _files(folder: Path, plan_closed: bool) -> dict[str, Path]:
    """The scenario, calibration, layout and (with ``plan_closed``) run-closed's plan."""
    from mobipulator.control.executor import ExecutorOptions
    from mobipulator.planning.search import SearchPlanner
    from mobipulator.scenario import load_scenario
    from mobipulator.schedule import save_plan

    scenario = folder / "soak-carry.toml"
    scenario.write_text(SCENARIO)
    cal = folder / "servos.toml"
    save_calibration(CALIBRATION, cal)
    layout = folder / "camera.toml"
    layout.write_text("# not read: the world's simulated camera replaces the tracker\n")
    files = {"scenario": scenario, "cal": cal, "layout": layout}
    if not plan_closed:
        return files
    found = SearchPlanner(speed_fraction=0.8, **ExecutorOptions().planner).plan(
        load_scenario(scenario), time_budget=10.0
    )
    plan = folder / "carry.json"
    save_plan(found.plan, plan)
    return {**files, "plan": plan}


def _memory_line(rounds: list[Round], seconds: float) -> str:
    """The memory verdict (module docstring), with the first round's figures for the warm-up."""
    r0 = rounds[0]
    head = (
        f"Memory of the soak process (after a full collection): round 1 {r0.rss_mb:.1f} MB, "
        f"{r0.blocks} blocks, {r0.objects} objects, {r0.fds} fds; "
    )
    m = memory_trend(rounds)
    if m is None:
        return (
            head
            + f"too few rounds to judge after a {WARMUP_ROUNDS}-round warm-up; "
            + f"{seconds:.0f} s wall."
        )
    return head + (
        f"after a {m.warmup}-round warm-up, medians of {m.k} rounds, {m.span} rounds apart: "
        f"resident {m.rss_mb[0]:.1f} -> {m.rss_mb[1]:.1f} MB ({m.rss_kb_per_round:+.1f} kB per "
        f"round, bound {RSS_BOUND_KB_PER_ROUND:g}), Python's blocks {m.blocks[0]:.0f} -> "
        f"{m.blocks[1]:.0f}, live objects {m.objects[0]:.0f} -> {m.objects[1]:.0f} "
        f"({m.objects_per_round:+.1f} per round, bound {OBJECTS_BOUND_PER_ROUND:g}), open fds "
        f"{m.fds[0]} -> at most {m.fds[1]}: {'flat' if m.flat else 'GROWING'}; objects left "
        f"to the collector per round: median {statistics.median(r.garbage for r in rounds):.0f}; "
        f"{seconds:.0f} s wall."
    )


def table(rounds: list[Round], seconds: float) -> str:
    by = Counter((r.command, r.fault) for r in rounds)
    lines = [
        "| command | fault | rounds | right exit + message | wheels stopped on the pins | "
        "hangs | orphans | port locks | threads left |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (cmd, fault), n in sorted(by.items()):
        rs = [r for r in rounds if (r.command, r.fault) == (cmd, fault)]
        lines.append(
            f"| {cmd} | {fault} | {n} | {sum(r.ok_status for r in rs)} | "
            f"{sum(r.stopped for r in rs)} | {sum(r.hang for r in rs)} | "
            f"{sum(r.orphans > 0 for r in rs)} | {sum(r.locked > 0 for r in rs)} | "
            f"{sum(r.threads_left > 0 for r in rs)} |"
        )
    lines.append(
        f"| all | {len(by)} kinds | {len(rounds)} | {sum(r.ok_status for r in rounds)} | "
        f"{sum(r.stopped for r in rounds)} | {sum(r.hang for r in rounds)} | "
        f"{sum(r.orphans > 0 for r in rounds)} | {sum(r.locked > 0 for r in rounds)} | "
        f"{sum(r.threads_left > 0 for r in rounds)} |"
    )
    lines += ["", _memory_line(rounds, seconds)]
    misses = [r for r in rounds if r.detail]
    for r in misses[:20]:
        lines.append(f"- miss: {r.command} / {r.fault} at {r.after_s:.2f} s: {r.detail}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faults", type=int, default=200, help="rounds, one fault each")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--build-dir", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=None, help="also write the table here")
    ap.add_argument(
        "--kinds", default=None, help="only these faults, comma-separated (default: all)"
    )
    ap.add_argument(
        "--frame-logs",
        type=Path,
        default=None,
        metavar="DIR",
        help="keep the frame log of every `robot run` round that missed here",
    )
    args = ap.parse_args(argv)
    if args.frame_logs is not None:
        args.frame_logs.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        build_dir = args.build_dir or folder / "build"
        build = firmware.build(build_dir)
        lib = firmware.build_simulator_library(build_dir)
        files = _files(folder, plan_closed=args.faults > 1)
        rounds: list[Round] = []
        t0 = time.monotonic()
        for i in range(args.faults):
            command = "run" if i % 2 == 0 else "run-closed"
            kinds = RUN_FAULTS if command == "run" else CLOSED_FAULTS
            if args.kinds:
                kinds = tuple(k for k in kinds if k in args.kinds.split(",")) or kinds
            fault = kinds[int(rng.integers(len(kinds)))]
            after_s = float(rng.uniform(0.2, 1.5))
            log = None
            if args.frame_logs is not None and command == "run":
                log = args.frame_logs / f"round-{i + 1}.jsonl"
            r = soak_round(command, fault, after_s, build, lib, files, log)
            rounds.append(r)
            print(
                f"{i + 1:4d} {command:10s} {fault:12s} {after_s:5.2f} s exit {r.code} "
                f"{'ok' if r.ok_status and r.stopped else 'MISS'} {r.detail}",
                file=sys.stderr,
                flush=True,
            )
        text = table(rounds, time.monotonic() - t0)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n")
    bad = [r for r in rounds if not (r.ok_status and r.stopped) or r.hang or r.orphans or r.locked]
    trend = memory_trend(rounds)
    return 0 if not bad and (trend is None or trend.flat) else 1


if __name__ == "__main__":
    raise SystemExit(main())
