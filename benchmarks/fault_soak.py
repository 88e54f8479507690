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
    kept memory), this process's C heap in use (glibc's ``mallinfo2``: every malloc arena plus
    the chunks mapped on their own), Python's allocated blocks, live objects and open file
    descriptors. Judged after a warm-up (``--warmup``, :data:`WARMUP_ROUNDS`: the first replans
    import the planner and fill its per-process caches): growth per round between the medians
    of the first and last tenth of the rounds after it, against
    :data:`NATIVE_BOUND_KB_PER_ROUND`, :data:`BLOCKS_BOUND_PER_ROUND` and
    :data:`OBJECTS_BOUND_PER_ROUND`, and no descriptor more at the end than after the warm-up.
    Resident memory and what the malloc arenas hold from the system are reported beside it,
    not judged (without glibc resident memory is judged): resident memory also counts memory
    the allocators keep free after a round. glibc's per-thread arenas (the pty bridge's, the
    in-process run-closed's and the camera staller's threads allocate in them) keep the pages
    they have touched, and Python keeps each 1 MB object arena while any object in it lives,
    so resident memory ratchets up to the highest peak a round has reached (run-closed under
    line noise, the one kind that runs its whole plan in this process, the longer the more
    loaded the machine) while the memory in use stays flat; see
    BENCHMARKS.md and benchmarks/results-fault-soak.md for the 200-round measurement.
    ``--inject-leak-kb KB`` keeps that much C heap per round on purpose: the verdict must then
    say GROWING (exit status 1).

Usage: python benchmarks/fault_soak.py [--faults 200] [--seed 1] [--build-dir DIR] [--out FILE]
       [--kinds reset,garbage,...] [--frame-logs DIR] [--warmup N] [--inject-leak-kb KB]
"""

from __future__ import annotations

import argparse
import ctypes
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
from typing import TYPE_CHECKING

import numpy as np

from mobipulator.hardware import firmware
from mobipulator.hardware.calibration import save_calibration
from mobipulator.hardware.link import port_holders
from mobipulator.hardware.simavr import F_CPU_HZ, Edge, Pulse
from mobipulator.hardware.virtual_robot import ServoModelSettings, model_servo_calibration

if TYPE_CHECKING:
    from mobipulator.hardware.virtual_world import VirtualWorld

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
#: [kB per round] the most the C heap in use (resident memory where that is not measured) may
#: grow per round after the warm-up (a leaked simulated Uno is 11 kB, its traces or a round's
#: world hundreds of kB to MB per round).
NATIVE_BOUND_KB_PER_ROUND = 20.0
#: [blocks per round] the most Python's allocated blocks may grow per round after the warm-up
#: (strings and numbers are blocks but not tracked objects; at most ~100 B each here).
BLOCKS_BOUND_PER_ROUND = 100.0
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

    def __init__(self, world: VirtualWorld) -> None:
        self.world = world
        self.uno = world.uno
        self._rise: dict[int, int] = {}
        self.pulses: list[Pulse] = []
        self._inner: Callable[[], None] | None = world.bridge.on_step
        world.bridge.on_step = self._step

    def _step(self) -> None:
        # The bridge thread both appends the edges and (in the servo models) empties the list
        # on every step, so each call sees exactly the edges of the last step.
        with self.uno._lock:
            edges: list[Edge] = list(self.uno.edges)
        self._take(edges)
        if self._inner is not None:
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


@dataclass(frozen=True)
class MemorySample:
    """The soak process's memory after a round and a full collection.

    ``heap_kb`` is what the C heap has in use, over every glibc malloc arena (the main one and
    the per-thread ones) plus the chunks malloc mapped on their own (``mallinfo2``: uordblks +
    hblkhd): numpy's buffers, the simulated Uno's harness and simavr, ctypes buffers, Python's
    objects over 512 bytes. ``heap_system_kb`` is what those arenas hold from the system, in use
    or free. ``rss_mb`` also counts the free pages the arenas keep (touched once, never given
    back unless trimmed), the code pages of the libraries as they are first run and Python's
    own 1 MB object arenas. Both heap figures are None off glibc.
    """

    rss_mb: float
    heap_kb: float | None
    heap_system_kb: float | None
    blocks: int
    objects: int
    fds: int
    garbage: int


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
    memory: MemorySample
    detail: str


def _rss_mb() -> float:
    """This process's resident memory, MB (Linux /proc)."""
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6


class _MallInfo2(ctypes.Structure):
    _fields_ = [
        (name, ctypes.c_size_t)
        for name in (
            "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost".split()
        )
    ]


def _heap_kb() -> tuple[float, float] | None:
    """(C heap in use, kB; what the malloc arenas hold from the system, kB) over every arena
    (glibc's ``mallinfo2`` sums them; mmapped chunks counted in both); None without glibc 2.33+."""
    try:
        mallinfo2 = ctypes.CDLL(None).mallinfo2
    except (OSError, AttributeError):
        return None
    mallinfo2.restype = _MallInfo2
    m = mallinfo2()
    return (m.uordblks + m.hblkhd) / 1e3, (m.arena + m.hblkhd) / 1e3


def _memory() -> MemorySample:
    """The process's memory after a full collection (cycles a round left are the collector's to
    free, at its own time: not kept memory), with the number of objects that collection found
    unreachable (what the round left to the collector)."""
    garbage = gc.collect()
    fds = len(os.listdir("/proc/self/fd"))
    heap = _heap_kb()
    return MemorySample(
        _rss_mb(),
        None if heap is None else heap[0],
        None if heap is None else heap[1],
        sys.getallocatedblocks(),
        len(gc.get_objects()),
        fds,
        garbage,
    )


#: What ``--inject-leak-kb`` keeps (a deliberate leak: the verdict must call it GROWING).
_KEPT: list[bytearray] = []


def _inject_leak(kb: float) -> None:
    """Keep ``kb`` kB of the C heap for good (a bytearray: malloc'ed and written)."""
    if kb > 0:
        _KEPT.append(bytearray(b"\x01" * int(kb * 1e3)))


@dataclass(frozen=True)
class MemoryTrend:
    """The soak process's memory after the warm-up: medians of the first and last ``k`` judged
    rounds and the growth per round between them (the medians' centres ``span`` rounds apart).

    Judged (:attr:`flat`): the C heap in use, Python's allocated blocks and live objects, open
    fds. Resident memory is reported, not judged, where the heap figure exists: it grows while
    the allocator's arenas touch more of the free memory they keep (see the module docstring).
    """

    warmup: int
    k: int
    span: int
    rss_mb: tuple[float, float]
    heap_kb: tuple[float, float] | None
    heap_system_kb: tuple[float, float] | None
    blocks: tuple[float, float]
    objects: tuple[float, float]
    fds: tuple[int, int]

    def _per_round(self, pair: tuple[float, float]) -> float:
        return (pair[1] - pair[0]) / self.span

    @property
    def rss_kb_per_round(self) -> float:
        return self._per_round(self.rss_mb) * 1e3

    @property
    def heap_kb_per_round(self) -> float | None:
        return None if self.heap_kb is None else self._per_round(self.heap_kb)

    @property
    def blocks_per_round(self) -> float:
        return self._per_round(self.blocks)

    @property
    def objects_per_round(self) -> float:
        return self._per_round(self.objects)

    @property
    def native_kb_per_round(self) -> float:
        """The judged native growth: the C heap in use, or resident memory without it."""
        heap = self.heap_kb_per_round
        return self.rss_kb_per_round if heap is None else heap

    @property
    def flat(self) -> bool:
        return (
            self.native_kb_per_round <= NATIVE_BOUND_KB_PER_ROUND
            and self.blocks_per_round <= BLOCKS_BOUND_PER_ROUND
            and self.objects_per_round <= OBJECTS_BOUND_PER_ROUND
            and self.fds[1] <= self.fds[0]
        )


def memory_trend(rounds: list[Round], warmup: int = WARMUP_ROUNDS) -> MemoryTrend | None:
    """Memory growth after ``warmup`` rounds (None: fewer than 4 rounds after it)."""
    judged = [r.memory for r in rounds[warmup:]]
    if len(judged) < 4:
        return None
    k = max(2, len(judged) // 10)
    first, last = judged[:k], judged[-k:]

    def medians(values: Callable[[MemorySample], float]) -> tuple[float, float]:
        return statistics.median(map(values, first)), statistics.median(map(values, last))

    glibc = all(m.heap_kb is not None and m.heap_system_kb is not None for m in judged)
    return MemoryTrend(
        warmup,
        k,
        len(judged) - k,
        medians(lambda m: m.rss_mb),
        medians(lambda m: m.heap_kb or 0.0) if glibc else None,  # (all measured when glibc)
        medians(lambda m: m.heap_system_kb or 0.0) if glibc else None,
        medians(lambda m: m.blocks),
        medians(lambda m: m.objects),
        (first[0].fds, max(m.fds for m in judged)),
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


def _run_closed(world: VirtualWorld, files: dict[str, Path]) -> tuple[int | None, str, bool]:
    """`robot run-closed` in this process, the world's camera in place of the tracker."""
    import contextlib
    import io

    from mobipulator.cli import main, robot_closed

    feed = world.feed
    # Put back afterwards: the stand-in would keep this round's feed (its frames) alive.
    real_open_camera = robot_closed.open_camera
    robot_closed.open_camera = lambda args, scenario: (feed, lambda: None)
    argv = ["robot", "run-closed", str(files["plan"]), "--scenario", str(files["scenario"])]
    argv += ["--port", world.port, "--calibration", str(files["cal"])]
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
    robot_closed.open_camera = real_open_camera  # (a hung run has opened its camera long ago)
    if th.is_alive():
        return None, text.getvalue(), True
    return (box[0] if box else None), text.getvalue(), False


def _stall_camera_after(world: VirtualWorld, after_s: float, stop: threading.Event) -> None:
    """Black the camera out ``after_s`` of world time after the wheels first turn."""
    moved_at: float | None = None
    while not stop.wait(0.005):
        now = world.world.time
        if moved_at is None and world.peak_speeds.any():
            moved_at = now
        if moved_at is not None and now >= moved_at + after_s:
            world.camera.blackout = (now, now + 3600.0)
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
    # The round's own world (its board's records, the pins' pulses) is not memory kept after
    # the round: measured once it is gone.
    del world, pins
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
        _memory(),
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


def _record_cost(n: int = 200) -> tuple[float, float]:
    """(Python's blocks, live objects) one round's record (a :class:`Round` and its
    :class:`MemorySample`) keeps, measured on ``n`` made-up ones: the soak keeps every round's
    record, so they are in the growth it reads (and judged with it: the bounds leave room)."""
    gc.collect()
    blocks, objects = sys.getallocatedblocks(), len(gc.get_objects())
    kept = [
        Round(
            "run",
            "reset",
            0.5 + i * 1e-3,
            1,
            True,
            True,
            False,
            0,
            0,
            0,
            MemorySample(50.0 + i * 1e-3, 9e3 + i, 2e4 + i, 150_000 + i, 32_000 + i, 6, 600 + i),
            "",
        )
        for i in range(n)
    ]
    gc.collect()
    blocks, objects = sys.getallocatedblocks() - blocks, len(gc.get_objects()) - objects
    del kept
    return blocks / n, objects / n


def _memory_line(rounds: list[Round], seconds: float, warmup: int = WARMUP_ROUNDS) -> str:
    """The memory verdict (module docstring), with the first round's figures for the warm-up."""
    r0 = rounds[0].memory
    heap0 = "" if r0.heap_kb is None else f"C heap in use {r0.heap_kb:.0f} kB, "
    head = (
        f"Memory of the soak process (after a full collection): round 1 {heap0}resident "
        f"{r0.rss_mb:.1f} MB, {r0.blocks} blocks, {r0.objects} objects, {r0.fds} fds; "
    )
    m = memory_trend(rounds, warmup)
    if m is None:
        return (
            head + f"too few rounds to judge after a {warmup}-round warm-up; {seconds:.0f} s wall."
        )
    resident = (
        f"resident {m.rss_mb[0]:.1f} -> {m.rss_mb[1]:.1f} MB ({m.rss_kb_per_round:+.1f} kB per "
        "round"
    )
    if m.heap_kb is None or m.heap_system_kb is None:
        native = f"{resident}, bound {NATIVE_BOUND_KB_PER_ROUND:g}; no glibc: RSS judged)"
        kept = ""
    else:
        native = (
            f"C heap in use {m.heap_kb[0]:.0f} -> {m.heap_kb[1]:.0f} kB "
            f"({m.heap_kb_per_round:+.1f} kB per round, bound {NATIVE_BOUND_KB_PER_ROUND:g})"
        )
        kept = (
            f"; not judged: {resident}; the malloc arenas hold {m.heap_system_kb[0] / 1e3:.1f} "
            f"-> {m.heap_system_kb[1] / 1e3:.1f} MB from the system, in use or free)"
        )
    garbage = statistics.median(r.memory.garbage for r in rounds)
    own_blocks, own_objects = _record_cost()
    return head + (
        f"after a {m.warmup}-round warm-up, medians of {m.k} rounds, {m.span} rounds apart: "
        f"{native}, Python's blocks {m.blocks[0]:.0f} -> {m.blocks[1]:.0f} "
        f"({m.blocks_per_round:+.1f} per round, of them {own_blocks:.0f} the soak's own record "
        f"of the round; bound {BLOCKS_BOUND_PER_ROUND:g}), live objects {m.objects[0]:.0f} -> "
        f"{m.objects[1]:.0f} ({m.objects_per_round:+.1f} per round, of them {own_objects:.0f} "
        f"the record; bound {OBJECTS_BOUND_PER_ROUND:g}), open fds {m.fds[0]} -> at most "
        f"{m.fds[1]}: "
        f"{'flat' if m.flat else 'GROWING'}{kept}; objects left to the collector per round: "
        f"median {garbage:.0f}; {seconds:.0f} s wall."
    )


def table(rounds: list[Round], seconds: float, warmup: int = WARMUP_ROUNDS) -> str:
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
    lines += ["", _memory_line(rounds, seconds, warmup)]
    misses = [r for r in rounds if r.detail]
    for r in misses[:20]:
        lines.append(f"- miss: {r.command} / {r.fault} at {r.after_s:.2f} s: {r.detail}")
    return "\n".join(lines)


def _count(text: str) -> int:
    """A whole number >= 0 (argparse type)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= 0")
    return value


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faults", type=_count, default=200, help="rounds, one fault each")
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
    ap.add_argument(
        "--warmup",
        type=_count,
        default=WARMUP_ROUNDS,
        metavar="N",
        help=f"rounds not judged for memory (default {WARMUP_ROUNDS})",
    )
    ap.add_argument(
        "--inject-leak-kb",
        type=float,
        default=0.0,
        metavar="KB",
        help="keep this much C heap per round on purpose (shows the memory verdict failing)",
    )
    args = ap.parse_args(argv)
    if not args.inject_leak_kb >= 0.0 or args.inject_leak_kb > 1e5:
        ap.error(f"--inject-leak-kb: {args.inject_leak_kb:g} is not in [0, 100000] kB")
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
            kinds: tuple[str, ...] = RUN_FAULTS if command == "run" else CLOSED_FAULTS
            if args.kinds:
                kinds = tuple(k for k in kinds if k in args.kinds.split(",")) or kinds
            fault = kinds[int(rng.integers(len(kinds)))]
            after_s = float(rng.uniform(0.2, 1.5))
            log = None
            if args.frame_logs is not None and command == "run":
                log = args.frame_logs / f"round-{i + 1}.jsonl"
            _inject_leak(args.inject_leak_kb)
            r = soak_round(command, fault, after_s, build, lib, files, log)
            rounds.append(r)
            heap = "" if r.memory.heap_kb is None else f"heap {r.memory.heap_kb:.0f} kB "
            print(
                f"{i + 1:4d} {command:10s} {fault:12s} {after_s:5.2f} s exit {r.code} "
                f"{heap}rss {r.memory.rss_mb:.1f} MB "
                f"{'ok' if r.ok_status and r.stopped else 'MISS'} {r.detail}",
                file=sys.stderr,
                flush=True,
            )
        text = table(rounds, time.monotonic() - t0, args.warmup)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n")
    bad = [r for r in rounds if not (r.ok_status and r.stopped) or r.hang or r.orphans or r.locked]
    trend = memory_trend(rounds, args.warmup)
    return 0 if not bad and (trend is None or trend.flat) else 1


if __name__ == "__main__":
    raise SystemExit(main())
