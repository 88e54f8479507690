"""The same seeded closed-loop campaign on a quiet machine and beside CPU hogs: identical tables.

Run: .venv/bin/python benchmarks/identical_tables.py [--runs 3] [--hogs 2] [--mode closed-loop]
[--write benchmarks/results-identical-tables.md]

Plans are bounded by work, not by the wall clock (mobipulator.planning.budget), so a campaign's
table must not depend on how loaded the machine is. This runs one seeded campaign (two
scenarios, friction with servo mismatch, ``--runs`` runs each) serially twice: as the machine
is, then beside ``--hogs`` busy-looping processes (``nice -n 19``, so they take the CPU the
campaign does not). It prints both wall times, the share of rows that are equal apart from the
wall-clock columns, and the success rate of each table; exit 1 when the tables differ.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

SPEC = """
name = "identical-tables"
scenarios = ["{root}/scenarios/a5-open.toml", "{root}/scenarios/a4-corner.toml"]
runs = {runs}
seed = 21
planner = "search"
mode = ["{mode}"]
time_budget = 10.0

[vary]
"physics.model" = {{ choice = ["friction"] }}
"physics.wheel_speed_gain" = {{ normal = [1.0, 0.05], size = 4 }}
"physics.wheel_speed_offset" = {{ normal = [0.0, 0.1], size = 4 }}
"physics.mu_sheet_desk" = {{ uniform = [0.25, 0.4] }}
"""


def run(spec: Path, out: Path) -> float:
    """[s] wall time of ``mobipulator campaign spec --serial -o out`` (it must succeed)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "mobipulator.cli", "campaign", str(spec), "--serial", "-q"]
    subprocess.run([*cmd, "-o", str(out)], env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def rows(path: Path) -> list[dict[str, object]]:
    """The table's rows without the wall-clock columns, in run order."""
    from mobipulator.campaign import WALL_TIME_COLUMNS
    from mobipulator.campaign.table import load

    table = load(path).drop_columns(list(WALL_TIME_COLUMNS))
    out = table.to_pylist()
    return sorted(out, key=lambda r: (r["scenario_index"], r["run"], r["mode"]))


def main(argv: list[str] | None = None) -> int:
    """Run the campaign twice and compare (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--hogs", type=int, default=2)
    ap.add_argument("--mode", default="closed-loop", choices=["ideal", "open-loop", "closed-loop"])
    ap.add_argument("--write", type=Path, default=None)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "spec.toml"
        spec.write_text(SPEC.format(root=ROOT, runs=args.runs, mode=args.mode))
        load0 = os.getloadavg()[0]
        quiet = run(spec, Path(tmp) / "quiet.csv")
        hog = [sys.executable, "-c", "while True: pass"]
        hogs = [subprocess.Popen(["nice", "-n", "19", *hog]) for _ in range(args.hogs)]
        try:
            time.sleep(0.5)
            load1 = os.getloadavg()[0]
            loaded = run(spec, Path(tmp) / "loaded.csv")
        finally:
            for p in hogs:
                p.kill()
                p.wait()
        a, b = rows(Path(tmp) / "quiet.csv"), rows(Path(tmp) / "loaded.csv")
    same = sum(x == y for x, y in zip(a, b, strict=True)) if len(a) == len(b) else 0

    def ok(t: list[dict[str, object]]) -> str:
        good = sum(r["status"] == "reached" for r in t)
        return f"{good} / {len(t)}"

    text = "\n".join(
        [
            "| campaign | wall [s] | load average at start | rows reached | rows equal to the "
            "quiet run's |",
            "|---|---|---|---|---|",
            f"| as the machine is | {quiet:.1f} | {load0:.1f} | {ok(a)} | - |",
            f"| beside {args.hogs} CPU hogs (nice 19) | {loaded:.1f} | {load1:.1f} | {ok(b)} | "
            f"{same} / {len(a)} |",
        ]
    )
    print(text)
    if args.write is not None:
        args.write.write_text(
            "# The same campaign at two loads\n\n"
            f"`{' '.join(['benchmarks/identical_tables.py', *(argv or sys.argv[1:])])}`\n\n"
            + text
            + "\n"
        )
    return 0 if same == len(a) == len(b) else 1


if __name__ == "__main__":
    raise SystemExit(main())
