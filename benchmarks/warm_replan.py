"""Benchmark: warm-started replans (rejoin the plan being followed) against cold ones.

Run: .venv/bin/python benchmarks/warm_replan.py [--runs 22] [--physics friction|mismatch]
     [--budgets 0.1 0.3 3] [--workers 2] [--write benchmarks/results-warm-replan.md]

1. Paired, per replan: the seeded closed-loop runs of benchmarks/closed_loop.py (the same
   worlds: servo gains, offsets, mu from the seed) run with the executor's defaults (cold
   replans); every replan they ask for is kept (the estimated start, the margins in effect,
   the plan being followed and how far along it the robot was). Each of those problems is then
   planned twice in the same process, cold (the search planner from scratch) and warm
   (:func:`mobipulator.planning.warm.warm_replan`), under each budget, alternating which goes
   first. Reported: CPU time per replan (one process, so CPU time is the planner's own: the
   machine's load does not enter), the share that gave a usable plan, and the share whose plan
   the exact simulator runs from the start without a violation to within the scenario's
   tolerance; for warm, the share that rejoined.
2. End to end: the same seeds closed loop with ``warm_start`` off and on: runs within 2 mm /
   1 deg and within the scenario's tolerance, replans, planning time.
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import closed_loop as cl
from mobipulator import __version__, se2
from mobipulator.control.executor import (
    ExecutorOptions,
    planner_options,
    planning_scenario,
    run_closed_loop,
)
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.planning.base import PlanningStatus
from mobipulator.planning.search import SearchPlanner
from mobipulator.planning.warm import PreviousPlan, plan_is_exact_valid, warm_replan
from mobipulator.state import State

USABLE = (PlanningStatus.EXACT, PlanningStatus.APPROXIMATE, PlanningStatus.TIMEOUT)


def _options(warm: bool, tube: float | None) -> ExecutorOptions:
    o = ExecutorOptions(warm_start=warm)
    return o if tube is None else replace(o, tube_position_m=tube)


def _closed(job: tuple[str, int, str, bool, float | None]) -> tuple[dict[str, Any], Any, Any]:
    name, seed, physics, warm, tube = job
    sc = cl.run_scenario(name, seed)
    world = cl.make_world(sc, physics, cl.draw(seed), seed)
    t = time.process_time()
    r = run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing), _options(warm, tube))
    row = {
        "scenario": name,
        "seed": seed,
        "warm": warm,
        "mm": r.goal_error[0] * 1000,
        "deg": math.degrees(r.goal_error[1]),
        "status": r.status.value,
        "replans": r.replans,
        "rejoined": sum(e.data.get("warm_start") == "rejoin" for e in r.events),
        "planning_s": r.planning_time_s,
        "cpu_s": time.process_time() - t,
        "time_s": r.time_s,
    }
    return row, r, sc


def replan_problems(result: Any, sc: Any) -> list[dict[str, Any]]:
    """Every replan of ``result`` as a problem: the planning scenario and the previous plan."""
    out: list[dict[str, Any]] = []
    k = 0  # plans made so far
    for e in result.events:
        if e.kind in ("plan", "replan"):
            if e.kind == "replan":
                start = result.plan_starts[k]
                prev = PreviousPlan(
                    result.plans[k - 1][1], result.plan_starts[k - 1], e.data["progress_s"]
                )
                out.append({"start": start, "margin": e.data["margin_m"], "previous": prev})
            k += 1
        elif e.kind == "plan-failed" and e.data.get("replan"):
            T = np.asarray(e.data["start_robot"], dtype=float)
            P = np.asarray(e.data["start_sheet"], dtype=float)
            start = State(T, se2.compose(se2.inverse(P), T))
            prev = PreviousPlan(
                result.plans[k - 1][1], result.plan_starts[k - 1], e.data["progress_s"]
            )
            # the margins of the executor's last attempt
            out.append({"start": start, "margin": e.data["margin_m"], "previous": prev})
    for p in out:
        p["scenario"] = planning_scenario(sc, p["start"], p["margin"])
    return out


def _paired(job: tuple[str, int, str, float | None, tuple[float, ...]]) -> list[dict[str, Any]]:
    """The replans of one cold run, each planned cold and warm under every budget."""
    name, seed, physics, tube, budgets = job
    _, result, sc = _closed((name, seed, physics, False, tube))
    opts = planner_options(_options(False, tube))
    rows = []
    for i, prob in enumerate(replan_problems(result, sc)):
        psc = prob["scenario"]
        for b in budgets:
            order = ("cold", "warm") if (i + seed) % 2 == 0 else ("warm", "cold")
            row: dict[str, Any] = {"scenario": name, "seed": seed, "replan": i, "budget": b}
            for how in order:
                t = time.process_time()
                if how == "cold":
                    res = SearchPlanner(**opts).plan(psc, time_budget=b)
                else:
                    res = warm_replan(psc, prob["previous"], b, opts)
                cpu = time.process_time() - t
                usable = res.status in USABLE and bool(res.plan.segments)
                row[f"{how}_cpu"] = cpu
                row[f"{how}_usable"] = usable
                row[f"{how}_valid"] = usable and plan_is_exact_valid(psc, res.plan)
                row[f"{how}_duration"] = res.plan.duration if usable else math.nan
                if how == "warm":
                    row["rejoined"] = res.stats.get("warm_start") == "rejoin"
            rows.append(row)
    return rows


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(xs, q)) if xs else math.nan


def paired_table(rows: list[dict[str, Any]], budgets: tuple[float, ...]) -> list[str]:
    out = [
        "| budget [s] | replans | cold: usable / valid | warm: usable / valid | warm rejoined | "
        "cold CPU median / p90 [s] | warm CPU median / p90 [s] | plan duration cold / warm, "
        "median [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for b in budgets:
        rs = [r for r in rows if r["budget"] == b]
        n = len(rs)
        if not n:
            continue

        def share(key: str, rs: list[dict[str, Any]] = rs) -> str:
            return f"{sum(bool(r[key]) for r in rs)}"

        cc = [r["cold_cpu"] for r in rs]
        wc = [r["warm_cpu"] for r in rs]
        cd = [r["cold_duration"] for r in rs if r["cold_usable"]]
        wd = [r["warm_duration"] for r in rs if r["warm_usable"]]
        out.append(
            f"| {b:g} | {n} | {share('cold_usable')} / {share('cold_valid')} | "
            f"{share('warm_usable')} / {share('warm_valid')} | {share('rejoined')} | "
            f"{_pct(cc, 50):.3f} / {_pct(cc, 90):.3f} | {_pct(wc, 50):.3f} / {_pct(wc, 90):.3f} "
            f"| {_pct(cd, 50):.1f} / {_pct(wd, 50):.1f} |"
        )
    return out


def end_to_end_table(rows: list[dict[str, Any]]) -> list[str]:
    out = [
        "| replans | runs | within 2 mm / 1 deg | within tolerance | median error [mm] | "
        "replans (median / total) | rejoined | planning wall time per run, median [s] | "
        "median world time [s] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for warm in (False, True):
        rs = [r for r in rows if r["warm"] is warm]
        if not rs:
            continue
        n = len(rs)
        ok = sum(r["mm"] <= 2.0 and r["deg"] <= 1.0 for r in rs)
        exact = sum(r["status"] == "exact" for r in rs)
        out.append(
            f"| {'warm' if warm else 'cold'} | {n} | {ok} | {exact} | "
            f"{statistics.median(r['mm'] for r in rs):.2f} | "
            f"{statistics.median(r['replans'] for r in rs):.0f} / {sum(r['replans'] for r in rs)}"
            f" | {sum(r['rejoined'] for r in rs)} | "
            f"{statistics.median(r['planning_s'] for r in rs):.2f} | "
            f"{statistics.median(r['time_s'] for r in rs):.1f} |"
        )
    return out


def differing_runs(rows: list[dict[str, Any]]) -> list[str]:
    """The runs whose outcome (within the tolerance or not) differs, cold against warm."""
    by = {(r["scenario"], r["seed"], r["warm"]): r for r in rows}
    out = []
    for (name, seed, warm), w in sorted(by.items()):
        c = by.get((name, seed, False))
        if not warm or c is None or (c["status"] == "exact") == (w["status"] == "exact"):
            continue
        out.append(
            f"- {name} seed {seed}: cold {c['status']} {c['mm']:.2f} mm, {c['replans']} replans; "
            f"warm {w['status']} {w['mm']:.2f} mm, {w['replans']} replans "
            f"({w['rejoined']} rejoined)"
        )
    return out or ["- none"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=22)
    ap.add_argument("--physics", choices=("friction", "mismatch"), default="friction")
    ap.add_argument("--scenarios", nargs="*", default=cl.SCENARIOS)
    ap.add_argument("--budgets", type=float, nargs="*", default=[0.1, 0.3, 3.0])
    ap.add_argument(
        "--tube", type=float, help="tube_position_m of the runs (default the executor's)"
    )
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--no-end-to-end", action="store_true")
    ap.add_argument("--no-paired", action="store_true")
    ap.add_argument("--write", type=Path)
    args = ap.parse_args(argv)
    budgets = tuple(args.budgets)
    seeds = [(args.scenarios[i % len(args.scenarios)], i) for i in range(args.runs)]
    t0 = time.perf_counter()
    paired: list[dict[str, Any]] = []
    e2e: list[dict[str, Any]] = []
    jobs_p = [] if args.no_paired else [(n, s, args.physics, args.tube, budgets) for n, s in seeds]
    jobs_e = [(n, s, args.physics, w, args.tube) for n, s in seeds for w in (False, True)]
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as pool:
            for rows in pool.map(_paired, jobs_p):
                paired += rows
            if not args.no_end_to_end:
                e2e = [row for row, _, _ in pool.map(_closed, jobs_e)]
    else:
        for j in jobs_p:
            paired += _paired(j)
        if not args.no_end_to_end:
            e2e = [_closed(j)[0] for j in jobs_e]
    wall = time.perf_counter() - t0
    tube = f" --tube {args.tube:g}" if args.tube else ""
    lines = [
        f"# Warm-started replans against cold ones ({args.physics})",
        "",
        f"mobipulator {__version__}, Python {platform.python_version()}, {platform.machine()}; "
        f"{len(seeds)} seeded runs, {wall:.0f} s wall with {args.workers} worker(s).",
        "",
        f"    .venv/bin/python benchmarks/warm_replan.py --runs {args.runs} --physics "
        f"{args.physics} --budgets {' '.join(f'{b:g}' for b in budgets)}{tube} "
        f"--workers {args.workers}",
        "",
        "Paired: every replan of the cold runs, planned cold and warm in the same process "
        "(valid: the exact simulator runs the plan from the start without a violation and ends "
        "the sheet within the scenario's tolerance).",
        "",
        *paired_table(paired, budgets),
    ]
    if e2e:
        lines += ["", "End to end, the same seeds closed loop:", "", *end_to_end_table(e2e)]
        lines += ["", "Runs that end differently:", "", *differing_runs(e2e)]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        args.write.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
