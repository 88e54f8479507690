"""How fast the command line starts: `mobipulator --help` and `mobipulator info` against Python.

Run: .venv/bin/python benchmarks/startup.py [--repeats 15] [--before OTHER/src] [--instructions]
[--write FILE] (FILE is replaced by the table: benchmarks/results-startup.md keeps the history,
so a new table goes in there by hand, above the older ones)

Each command runs ``--repeats`` times as a fresh process, interleaved with its peers (so load
changes hit all alike), started as the installed ``mobipulator`` script starts it
(``from mobipulator.cli import run``). The table gives the median wall and CPU (user + system,
every thread) times of each and the CPU ratios to the bare interpreter (`python -c pass`) and to
`python -c "import numpy"` measured in the same run.

What the figures mean (benchmarks/results-startup.md has the measurements behind this):

- The CPU time of a process that runs on one thread is its wall time on an idle machine (what
  the < 150 ms target is about). The command line runs numpy's BLAS on one thread
  (:func:`mobipulator.cli.default_math_threads`); a bare `import numpy` starts an OpenBLAS
  thread per core, which spins for a while and counts in its CPU time (221 ms of CPU for 146 ms
  of wall at load 0.1 on 2 cores). So the peer is measured both ways, and ``info``'s ratio is
  taken against the one-thread import (``OPENBLAS_NUM_THREADS=1``), the import it does.
- A wall time beside other work counts the waits for a core, the more so under ``nice``: the
  same import took 454 ms beside a busy loop at its own priority and 1,299 ms nine nice levels
  below it (CPU 168 / 177 ms). Read the CPU columns on a shared machine.
- ``--instructions`` adds each command's instruction count under valgrind (one run each, about
  20 s apiece): it does not depend on the load at all, so its ratios are the same on any machine.
- The modules' bytecode is cached as in an installed package (pip compiles it; an editable
  install writes it on first import), in a temporary folder (``PYTHONPYCACHEPREFIX``) even where
  the environment sets ``PYTHONDONTWRITEBYTECODE``: without it every start compiles the package
  again (40 ms more CPU for ``info``). The interpreter's and numpy's own start are unchanged by
  the folder (the same medians with and without it), and one round before the measured ones
  writes it.

Targets (idle machine): `--help` and `info` under 150 ms. The `--help` path imports no command
module and no numpy; `info` imports only its own (cli.core: numpy, the scenario, constraints).
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: The installed ``mobipulator`` script's code (pyproject's ``mobipulator.cli:run``); the
#: command's arguments follow it (``python -c CODE info``: sys.argv[1:] is ``["info"]``).
ENTRY = "import sys; from mobipulator.cli import run; sys.exit(run())"
#: numpy's BLAS on one thread, as the command line sets it (mobipulator.cli.MATH_THREAD_VARIABLES).
ONE_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
BARE = "python -c pass"
NUMPY = 'python -c "import numpy"'
NUMPY_ONE = 'python -c "import numpy", one BLAS thread'

#: (label, argv after the interpreter, extra environment): the measured commands and their peers.
COMMANDS: list[tuple[str, list[str], dict[str, str]]] = [
    (BARE, ["-c", "pass"], {}),
    (NUMPY, ["-c", "import numpy"], {}),
    (NUMPY_ONE, ["-c", "import numpy"], ONE_THREAD),
    ("mobipulator --help", ["-c", ENTRY, "--help"], {}),
    ("mobipulator info", ["-c", ENTRY, "info"], {}),
]


def time_once(argv: list[str], env: dict[str, str]) -> tuple[float, float]:
    """[s] wall time and CPU time (user + system, all threads) of one fresh ``python argv``
    (its output discarded; it must succeed)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, *argv],
        env=env,
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def instructions_once(argv: list[str], env: dict[str, str]) -> int:
    """The instructions one fresh ``python argv`` executes (valgrind's count, every thread)."""
    done = subprocess.run(
        [
            "valgrind",
            "--tool=cachegrind",
            "--cache-sim=no",
            "--cachegrind-out-file=/dev/null",
            sys.executable,
            *argv,
        ],
        env=env,
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    for line in done.stderr.splitlines():
        if "I" in line and "refs:" in line:
            return int(line.split("refs:")[1].replace(",", "").strip())
    raise RuntimeError(f"no instruction count in valgrind's output:\n{done.stderr}")


def commands(before: Path | None) -> list[tuple[str, list[str], dict[str, str]]]:
    """The measured commands; with ``before`` (another tree's ``src``) its two commands too."""
    out = list(COMMANDS)
    if before is not None:
        old = f"import sys; sys.path.insert(0, {str(before)!r}); from mobipulator.cli import run; "
        out += [
            ("before: mobipulator --help", ["-c", old + "sys.exit(run())", "--help"], {}),
            ("before: mobipulator info", ["-c", old + "sys.exit(run())", "info"], {}),
        ]
    return out


def measure(
    repeats: int, before: Path | None = None, instructions: bool = False
) -> tuple[dict[str, list[tuple[float, float]]], dict[str, int]]:
    """[s] the (wall, CPU) times of every command, ``repeats`` rounds of one run each, and
    (with ``instructions``) each command's instruction count."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    for name in ONE_THREAD:  # each command as a user's shell starts it
        env.pop(name, None)
    todo = commands(before)
    with tempfile.TemporaryDirectory(prefix="mobipulator-startup-") as cache:
        env["PYTHONPYCACHEPREFIX"] = cache
        for _, argv, extra in todo:
            time_once(argv, {**env, **extra})  # warm the file cache and write the bytecode
        times: dict[str, list[tuple[float, float]]] = {label: [] for label, _, _ in todo}
        for _ in range(repeats):
            for label, argv, extra in todo:
                times[label].append(time_once(argv, {**env, **extra}))
        counts = (
            {label: instructions_once(argv, {**env, **extra}) for label, argv, extra in todo}
            if instructions
            else {}
        )
    return times, counts


def table(times: dict[str, list[tuple[float, float]]], counts: dict[str, int]) -> str:
    """The Markdown table of medians and ratios (the instruction counts when measured)."""
    wall = {k: statistics.median(w for w, _ in v) for k, v in times.items()}
    cpu = {k: statistics.median(c for _, c in v) for k, v in times.items()}
    head = (
        "| command | median wall [ms] | median CPU [ms] | min CPU [ms] | CPU / python -c pass "
        "| CPU / import numpy | CPU / import numpy, one BLAS thread |"
    )
    rule = "|---|---|---|---|---|---|---|"
    if counts:
        head += " instructions [M] | instructions / import numpy, one BLAS thread |"
        rule += "---|---|"
    rows = [head, rule]
    for label, values in times.items():
        row = (
            f"| `{label}` | {wall[label] * 1000:.0f} | {cpu[label] * 1000:.0f} | "
            f"{min(c for _, c in values) * 1000:.0f} | {cpu[label] / cpu[BARE]:.1f} | "
            f"{cpu[label] / cpu[NUMPY]:.2f} | {cpu[label] / cpu[NUMPY_ONE]:.2f} |"
        )
        if counts:
            row += f" {counts[label] / 1e6:.0f} | {counts[label] / counts[NUMPY_ONE]:.2f} |"
        rows.append(row)
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    """Measure and print the table (and write it with ``--write``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--write", type=Path, default=None, help="also write the table here")
    ap.add_argument(
        "--before", type=Path, default=None, help="another tree's src/ to compare (the peer)"
    )
    ap.add_argument(
        "--instructions",
        action="store_true",
        help="also count each command's instructions under valgrind (load-independent)",
    )
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats {args.repeats}: expected a whole number >= 1")
    if args.instructions and shutil.which("valgrind") is None:
        ap.error("--instructions: valgrind not found (apt-get install valgrind)")
    load = os.getloadavg()[0]
    times, counts = measure(args.repeats, args.before, args.instructions)
    after = os.getloadavg()[0]
    text = (
        f"{table(times, counts)}\n\n({args.repeats} rounds; load average {load:.1f} before, "
        f"{after:.1f} after; nice {os.nice(0)})\n"
    )
    print(text)
    if args.write is not None:
        args.write.write_text("# Start-up time of the command line\n\n" + text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
