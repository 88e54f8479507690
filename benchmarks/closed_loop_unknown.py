"""Benchmark: the closed loop in worlds the software does not know (benchmarks/unknown_world.py).

Run: nice -n 10 .venv/bin/python benchmarks/closed_loop_unknown.py [--runs 30] [--kind nominal]
     [--workers 2] [--write benchmarks/results-closed-loop-unknown.md]

Each run takes one of the project's scenarios (in turn) and draws a world from its seed
(``unknown_world.draw_world``: servos with a lag, a dead band, gains, offsets and wheel radii
off; a sheet held viscously to the desk, more in some places; a late camera that drops frames
and now and then reports a pose 2 cm off). The same world is run three times in one process:

- ``open``: the plan streamed open loop;
- ``today``: the closed loop with the options the executor had before online identification,
  honest finish and frame gating (:func:`today_options`);
- ``closed``: the closed loop with the executor's defaults.

Reported per variant: the share of runs within 2 mm and 1 deg AND the scenario's tolerance,
the medians of the true final error, the world time over the plan's duration, the runs that
claimed arrival (a "done" event) with the true sheet outside the tolerance (the goal: zero),
and the runs that ended farther from the goal than they started (position plus 0.1 m per
radian).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import unknown_world
from closed_loop import GOAL, ROOT, SCENARIOS, header, pct, run_all, share_text, status_share
from mobipulator.control.estimator import EstimatorOptions
from mobipulator.control.executor import (
    ExecutorOptions,
    run_closed_loop,
    run_open_loop,
)
from mobipulator.control.result import RunResult, sheet_goal_error
from mobipulator.scenario import Scenario, load_scenario
from mobipulator.state import State

VARIANTS = ("open", "today", "closed")


def today_options() -> ExecutorOptions:
    """The executor as it was before this benchmark's work: no online identification of the
    servos' lag and dead band, the finish judged on the estimate alone, no frame gating beyond
    the Mahalanobis gate."""
    return ExecutorOptions(**_TODAY)


#: The options that turn the newer measures off (filled in as they land).
_TODAY: dict[str, Any] = {
    "identify_servos": False,
    "gate_frames": False,
    "honest_finish": False,
    "estimator": EstimatorOptions(estimate_sheet_follow=False),
}


def scenario_for(name: str) -> Scenario:
    return load_scenario(ROOT / "scenarios" / f"{name}.toml")


def start_of(sc: Scenario) -> State:
    return State(np.asarray(sc.robot_start, float).copy(), sc.shape_start)


def _row_of(tag: str, r: RunResult, sc: Scenario, plan_s: float) -> dict[str, Any]:
    err = r.goal_error
    start_err = sheet_goal_error(start_of(sc), sc.sheet_goal)
    tol = sc.tolerance
    within_tol = err[0] <= tol[0] and err[1] <= tol[1]
    claimed = any(e.kind == "done" for e in r.events)
    return {
        f"{tag}_status": r.status.value,
        f"{tag}_mm": err[0] * 1000,
        f"{tag}_deg": math.degrees(err[1]),
        f"{tag}_ok": within_tol and err[0] <= GOAL[0] and err[1] <= GOAL[1],
        f"{tag}_time_s": r.time_s,
        f"{tag}_extra_s": r.time_s - plan_s,
        f"{tag}_false_claim": claimed and not within_tol,
        f"{tag}_worse": err[0] + 0.1 * err[1] > start_err[0] + 0.1 * start_err[1],
        f"{tag}_replans": r.replans,
        f"{tag}_reason": r.reason,
    }


def one_run(job: tuple[str, int, str, tuple[str, ...]]) -> dict[str, Any]:
    """The variants of one scenario and seed in one drawn world; a row of plain values."""
    name, seed, kind, variants = job
    sc = scenario_for(name)
    row: dict[str, Any] = {"scenario": name, "seed": seed, "kind": kind}
    plan_s = math.nan
    for tag in variants:
        world, camera = unknown_world.make(sc.robot, start_of(sc), seed, kind)
        t = time.perf_counter()
        if tag == "open":
            r = run_open_loop(sc, world)
        else:
            opts = today_options() if tag == "today" else ExecutorOptions()
            r = run_closed_loop(sc, world, camera, opts)
        row[f"{tag}_wall_s"] = time.perf_counter() - t
        first = r.plans[0][1].duration if r.plans else math.nan
        plan_s = first if math.isnan(plan_s) else plan_s
        row.update(_row_of(tag, r, sc, first))
    row["plan_s"] = plan_s
    return row


def summary(rows: list[dict[str, Any]], variants: tuple[str, ...]) -> list[str]:
    out = ["| | " + " | ".join(variants) + " |", "|---|" + "---|" * len(variants)]

    def share(tag: str, key: str) -> str:
        return share_text(sum(bool(r[f"{tag}_{key}"]) for r in rows), len(rows))

    lines = (
        ("within 2 mm / 1 deg and the tolerance", lambda t: share(t, "ok")),
        ("within the scenario's tolerance", lambda t: status_share(rows, t)),
        ("median position error [mm]", lambda t: f"{pct([r[f'{t}_mm'] for r in rows], 50):.2f}"),
        ("max position error [mm]", lambda t: f"{max(r[f'{t}_mm'] for r in rows):.2f}"),
        ("median angle error [deg]", lambda t: f"{pct([r[f'{t}_deg'] for r in rows], 50):.2f}"),
        ("max angle error [deg]", lambda t: f"{max(r[f'{t}_deg'] for r in rows):.2f}"),
        (
            "median world time over the plan [s]",
            lambda t: f"{pct([r[f'{t}_extra_s'] for r in rows], 50):.1f}",
        ),
        ("arrival claimed outside the tolerance", lambda t: share(t, "false_claim")),
        ("ended farther from the goal than it started", lambda t: share(t, "worse")),
        ("median replans", lambda t: f"{pct([r[f'{t}_replans'] for r in rows], 50):.0f}"),
        (
            "median wall time per run [s]",
            lambda t: f"{pct([r[f'{t}_wall_s'] for r in rows], 50):.1f}",
        ),
    )
    for label, fn in lines:
        out.append(f"| {label} | " + " | ".join(fn(t) for t in variants) + " |")
    if "today" in variants and "closed" in variants:
        a = pct([r["closed_extra_s"] for r in rows], 50)
        b = pct([r["today_extra_s"] for r in rows], 50)
        out += ["", f"Median extra world time, closed over today: {a / b:.2f}x."]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--kind", choices=unknown_world.SETS, default="nominal")
    ap.add_argument("--scenarios", nargs="*", default=SCENARIOS)
    ap.add_argument("--variants", nargs="*", choices=VARIANTS, default=list(VARIANTS))
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--write", type=Path, help="write the tables to this Markdown file")
    args = ap.parse_args(argv)
    variants = tuple(args.variants)
    jobs = [
        (args.scenarios[i % len(args.scenarios)], args.first_seed + i, args.kind, variants)
        for i in range(args.runs)
    ]

    def progress(row: dict[str, Any]) -> str:
        parts = [f"{t} {row[f'{t}_mm']:.2f} mm {row[f'{t}_deg']:.2f} deg" for t in variants]
        return f"{row['scenario']} seed {row['seed']}: " + ", ".join(parts)

    rows, wall = run_all(one_run, jobs, args.workers, progress)
    lines = [
        *header(
            f"Closed loop in unknown worlds ({args.kind})",
            len(rows),
            wall,
            args.workers,
            f"nice -n 10 .venv/bin/python benchmarks/closed_loop_unknown.py --runs {args.runs} "
            f"--first-seed {args.first_seed} --kind {args.kind} --workers {args.workers}",
        ),
        "",
        *summary(rows, variants),
    ]
    closed = [t for t in variants if t != "open"]
    if closed:
        lines += ["", "Runs outside 2 mm / 1 deg or the tolerance:", ""]
        for r in sorted(rows, key=lambda r: (r["scenario"], r["seed"])):
            for t in closed:
                if not r[f"{t}_ok"]:
                    lines.append(
                        f"- {t}: {r['scenario']} seed {r['seed']}: {r[f'{t}_mm']:.2f} mm, "
                        f"{r[f'{t}_deg']:.2f} deg, {r[f'{t}_replans']} replans — "
                        f"{r[f'{t}_reason']}"
                    )
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        args.write.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
