"""How fast the command line starts: `mobipulator --help` and `mobipulator info` against Python.

Run: .venv/bin/python benchmarks/startup.py [--repeats 15] [--before OTHER/src]
[--write benchmarks/results-startup.md]

Each command runs ``--repeats`` times as a fresh process, interleaved with its peers (so load
changes hit all alike); the table gives the median wall time of each and its ratio to the
bare interpreter (`python -c pass`) and to `python -c "import numpy"` measured in the same run.
The modules' bytecode is cached as in an installed package (pip compiles it; an editable
install writes it on first import), in a temporary folder (``PYTHONPYCACHEPREFIX``) even
where the environment sets ``PYTHONDONTWRITEBYTECODE``: without it every start compiles
every module of the package again (about 3x the package's import time).
Targets (idle machine): `--help` and `info` under 150 ms. The `--help` path imports no command
module and no numpy; `info` imports only its own (cli.core: numpy, the scenario, constraints).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: (label, argv after the interpreter): the measured commands and their peers.
COMMANDS = [
    ("python -c pass", ["-c", "pass"]),
    ('python -c "import numpy"', ["-c", "import numpy"]),
    ("mobipulator --help", ["-m", "mobipulator.cli", "--help"]),
    ("mobipulator info", ["-m", "mobipulator.cli", "info"]),
]


def time_once(argv: list[str], env: dict[str, str]) -> tuple[float, float]:
    """[s] wall time and CPU time (user + system) of one fresh ``python argv`` (its output
    discarded; it must succeed)."""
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


def measure(repeats: int, before: Path | None = None) -> dict[str, list[tuple[float, float]]]:
    """[s] the (wall, CPU) times of every command, ``repeats`` rounds of one run each; with
    ``before`` (another source tree's ``src``) its two mobipulator commands too."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    with tempfile.TemporaryDirectory(prefix="mobipulator-startup-") as cache:
        env["PYTHONPYCACHEPREFIX"] = cache
        return _measure(repeats, before, env)


def _measure(
    repeats: int, before: Path | None, env: dict[str, str]
) -> dict[str, list[tuple[float, float]]]:
    commands = list(COMMANDS)
    if before is not None:
        old = f"import sys; sys.path.insert(0, {str(before)!r}); from mobipulator.cli import main; "
        commands += [
            ("before: mobipulator --help", ["-c", old + "main(['--help'])"]),
            ("before: mobipulator info", ["-c", old + "raise SystemExit(main(['info']))"]),
        ]
    times: dict[str, list[tuple[float, float]]] = {label: [] for label, _ in commands}
    if repeats > 1:
        for _, argv in commands:
            time_once(argv, env)  # warm the file cache and write the bytecode once
    for _ in range(repeats):
        for label, argv in commands:
            times[label].append(time_once(argv, env))
    return times


def table(times: dict[str, list[tuple[float, float]]]) -> str:
    """The Markdown table of medians and ratios. The CPU time of a start-up (one thread) is
    what its wall time is on an idle machine, near enough: on a loaded one the wall time also
    counts the waits for a core."""
    wall = {k: statistics.median(w for w, _ in v) for k, v in times.items()}
    cpu = {k: statistics.median(c for _, c in v) for k, v in times.items()}
    bare, numpy = wall["python -c pass"], wall['python -c "import numpy"']
    numpy_cpu = cpu['python -c "import numpy"']
    rows = [
        "| command | median wall [ms] | min [ms] | / python -c pass | / import numpy "
        "| median CPU [ms] | CPU / import numpy |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, values in times.items():
        rows.append(
            f"| `{label}` | {wall[label] * 1000:.0f} | {min(w for w, _ in values) * 1000:.0f} | "
            f"{wall[label] / bare:.1f} | {wall[label] / numpy:.2f} | {cpu[label] * 1000:.0f} | "
            f"{cpu[label] / numpy_cpu:.2f} |"
        )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    """Measure and print the table (and write it with ``--write``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--write", type=Path, default=None, help="also write the table here")
    ap.add_argument(
        "--before", type=Path, default=None, help="another tree's src/ to compare (the peer)"
    )
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    result = table(measure(args.repeats, args.before))
    text = f"{result}\n\n({args.repeats} rounds; load average {load:.1f})\n"
    print(text)
    if args.write is not None:
        args.write.write_text("# Start-up time of the command line\n\n" + text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
