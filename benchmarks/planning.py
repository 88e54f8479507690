"""Planning benchmark: the search planner against the seed paper's policy on generated tasks.

Tasks come from :func:`mobipulator.planning.search_tasks.random_task`: seeded, feasible by
construction (the goal is made by a random valid motion with the exact model), in the categories
open / edge / corner / rotate / obstacles, each with an A4, A5 or Letter sheet at random. Every
plan is run by the exact simulator; a run counts as a success when the planner says EXACT, the
simulator reports no violation, the sheet ends within the task's tolerance and the simulated final
state matches the planner's prediction to 1e-6.

Per planner and category (and per sheet): success rate, median and 95th-percentile planning time,
median plan duration, switches, reversals, and the sheet's path length over the Reeds-Shepp
length between its start and goal poses (turning radius 0.1 m; a rigid carry cannot beat it,
sideways patterns can). Tasks run in a process pool, one task per job, both planners in the job.

    python benchmarks/planning.py --per-category 40 --workers 2 --out benchmarks/results-planning.md
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from mobipulator.planning import reeds_shepp
from mobipulator.planning.base import PlanningStatus, make_planner
from mobipulator.planning.metrics import plan_metrics
from mobipulator.planning.search_tasks import CATEGORIES, random_task
from mobipulator.sim import simulate

PLANNERS = ("search", "seed")
RADIUS = 0.10


def run_job(job: tuple[str, int, float]) -> list[dict[str, Any]]:
    category, seed, budget = job
    task = random_task(seed, category)
    sc = task.scenario
    lower = reeds_shepp.shortest_path(sc.sheet_start, sc.sheet_goal, RADIUS).length
    rows = []
    for name in PLANNERS:
        planner = make_planner(name)
        t0 = time.perf_counter()
        res = planner.plan(sc, time_budget=budget)
        wall = time.perf_counter() - t0
        sim = simulate(sc, res.plan)
        dpos, dth = sim.goal_error()
        match = bool(
            np.abs(sim.final.T_desk_robot - res.predicted_final.T_desk_robot).max() < 1e-6
            and np.abs(sim.final.T_sheet_robot - res.predicted_final.T_sheet_robot).max() < 1e-6
        )
        ok = (
            res.status is PlanningStatus.EXACT
            and sim.ok
            and match
            and dpos <= sc.tolerance[0]
            and dth <= sc.tolerance[1]
        )
        m = plan_metrics(res.plan, np.asarray(sc.robot_start, float), sc.shape_start)
        rows.append(
            {
                "planner": name,
                "category": category,
                "sheet": task.sheet,
                "seed": seed,
                "status": res.status.value,
                "success": ok,
                "sim_ok": sim.ok,
                "prediction_matches": match,
                "time": wall,
                "duration": m.duration,
                "switches": m.switches,
                "reversals": m.reversals,
                "ratio": m.sheet_path_length / lower if lower > 1e-9 else float("nan"),
            }
        )
    return rows


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def summarise(rows: list[dict[str, Any]]) -> str:
    groups: list[tuple[str, str]] = [("category", c) for c in CATEGORIES]
    groups += [("sheet", s) for s in ("A4", "A5", "Letter")]
    groups.append(("all", "all"))
    head = (
        "| planner | group | n | success | median time [s] | p95 time [s] | median duration [s] "
        "| median switches | median reversals | median length / RS |"
    )
    lines = [head, "|" + "---|" * 10]
    for planner in PLANNERS:
        for key, value in groups:
            sel = [r for r in rows if r["planner"] == planner and (key == "all" or r[key] == value)]
            if not sel:
                continue
            times = [r["time"] for r in sel]
            good = [r for r in sel if r["success"]]

            def med(field: str, rs: list[dict[str, Any]] = good) -> str:
                vals = [float(r[field]) for r in rs if np.isfinite(r[field])]
                return f"{statistics.median(vals):.2f}" if vals else "-"

            lines.append(
                f"| {planner} | {value} | {len(sel)} | {100 * len(good) / len(sel):.1f} % "
                f"| {statistics.median(times):.3f} | {_pct(times, 95):.3f} | {med('duration')} "
                f"| {med('switches')} | {med('reversals')} | {med('ratio')} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--per-category", type=int, default=40, help="tasks per category (40)")
    ap.add_argument("--workers", type=int, default=2, help="processes (2)")
    ap.add_argument("--budget", type=float, default=5.0, help="time budget per plan [s] (5)")
    ap.add_argument("--out", help="write the results as markdown here")
    args = ap.parse_args(argv)
    jobs = [(c, s, args.budget) for c in CATEGORIES for s in range(args.per_category)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        rows = [r for part in pool.map(run_job, jobs, chunksize=1) for r in part]
    total = time.perf_counter() - t0
    table = summarise(rows)
    failures = [
        f"{r['planner']} {r['category']}-{r['seed']} ({r['sheet']}): {r['status']}"
        + ("" if r["sim_ok"] else ", simulator found a violation")
        + ("" if r["prediction_matches"] else ", prediction off")
        for r in rows
        if not r["success"] and r["planner"] == "search"
    ]
    invalid = sum(1 for r in rows if not (r["sim_ok"] and r["prediction_matches"]))
    cmd = "python benchmarks/planning.py " + " ".join(argv if argv is not None else sys.argv[1:])
    text = "\n".join(
        [
            "# Planning benchmark: search planner vs the seed paper's policy",
            "",
            f"Command: `{cmd.strip()}`",
            "",
            f"Machine: {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"{args.workers} worker processes, time budget {args.budget:g} s per plan; "
            f"{len(jobs)} tasks ({args.per_category} per category), wall time {total:.0f} s.",
            "",
            "Success: status EXACT, no violation in the exact simulator, sheet within the "
            "tolerance, simulated final state equal to the prediction to 1e-6. Times are wall "
            "clock per plan inside a worker; durations, switches, reversals and length ratios "
            "are medians over the successful plans. Length / RS: the sheet centre's path over the "
            f"Reeds-Shepp length (radius {RADIUS} m) from its start to its goal pose.",
            "",
            table,
            "",
            f"Plans (either planner) with a violation or a prediction off by more than 1e-6: "
            f"{invalid}.",
            "",
            "Search planner failures: " + ("; ".join(failures) if failures else "none") + ".",
            "",
        ]
    )
    print(text)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
