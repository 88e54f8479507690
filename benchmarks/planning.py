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

``--suite hard`` runs the categories of :mod:`mobipulator.planning.hard_tasks` instead (made the
hard way: corners 1-2 cm from two edges, 3-6 obstacles, 0.5 x 0.4 m desks, long turning carries,
and small-desk tasks proven feasible by a backward random walk of a wider move set).
``--baseline-src DIR`` also runs the search planner of another checkout (its ``src`` folder, for
example a git worktree of the commit before a change) on the same tasks, labelled ``search@base``:
each pool worker keeps a server process that imports only that checkout, and runs it on each task
right after the current search planner (so both see the same machine load); its plans are
simulated here like the others.

    python benchmarks/planning.py --suite hard --per-category 20 --workers 2 \
        --baseline-src ../wt-base/src --out benchmarks/results-planning-hard.md
"""

from __future__ import annotations

import argparse
import os
import pickle
import platform
import statistics
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

PLANNERS = ("search", "seed")
BASELINE = "search@base"
#: The search planner with the long reference budget (``--reference-budget``).
REFERENCE = "search@ref"
RADIUS = 0.10
SUITES = ("easy", "hard")


def categories(suite: str) -> tuple[str, ...]:
    if suite == "easy":
        from mobipulator.planning.search_tasks import CATEGORIES

        return CATEGORIES
    from mobipulator.planning.hard_tasks import HARD_CATEGORIES

    return HARD_CATEGORIES


def make_task(category: str, seed: int) -> tuple[Any, str]:
    """(scenario, sheet preset name) of a generated task of either suite."""
    from mobipulator.planning.search_tasks import CATEGORIES, random_task

    if category in CATEGORIES:
        t = random_task(seed, category)
        return t.scenario, t.sheet
    from mobipulator.planning.hard_tasks import hard_task

    h = hard_task(seed, category)
    return h.scenario, h.sheet


def evaluate(
    sc: Any,
    planner: str,
    status: str,
    segments: list[Any],
    predicted: Any,
    wall: float,
    work: tuple[int, float],
) -> dict[str, Any]:
    """Simulate a plan exactly and score it (one row of the table)."""
    from mobipulator.planning import reeds_shepp
    from mobipulator.planning.metrics import plan_metrics
    from mobipulator.schedule import Plan
    from mobipulator.sim import simulate

    plan = Plan(sc.robot, tuple(segments))
    lower = reeds_shepp.shortest_path(sc.sheet_start, sc.sheet_goal, RADIUS).length
    sim = simulate(sc, plan)
    dpos, dth = sim.goal_error()
    match = bool(
        np.abs(sim.final.T_desk_robot - predicted[0]).max() < 1e-6
        and np.abs(sim.final.T_sheet_robot - predicted[1]).max() < 1e-6
    )
    ok = (
        status == "exact"
        and sim.ok
        and match
        and dpos <= sc.tolerance[0]
        and dth <= sc.tolerance[1]
    )
    m = plan_metrics(plan, np.asarray(sc.robot_start, float), sc.shape_start)
    kinds = dict.fromkeys(KINDS, 0)
    for sg in segments:
        kinds[segment_kind(sg)] += 1
    return {
        "planner": planner,
        "status": status,
        "success": ok,
        "sim_ok": sim.ok,
        "prediction_matches": match,
        "time": wall,
        "expansions": work[0],
        "cpu": work[1],
        "duration": m.duration,
        "switches": m.switches,
        "reversals": m.reversals,
        "segments": len(segments),
        "kinds": kinds,
        "ratio": m.sheet_path_length / lower if lower > 1e-9 else float("nan"),
    }


#: What a segment moves, from its wheel speeds and mode alone (the same for every planner).
KINDS = ("carry", "regrasp", "four-wheel", "null-space", "side-drag")


def segment_kind(seg: Any) -> str:
    """``carry`` (hands still), ``regrasp`` (feet still), ``four-wheel`` (both: the sheet moves
    under and with the robot), ``null-space`` (four equal speeds) or ``side-drag`` (its mode)."""
    mode = getattr(seg, "mode", "dual")
    if mode == "side-drag":
        return "side-drag"
    w = np.asarray(seg.wheel_speeds, float)
    if mode == "null-space" or (w[0] != 0.0 and np.all(w == w[0])):
        return "null-space"
    hands, feet = bool(np.any(w[:2] != 0.0)), bool(np.any(w[2:] != 0.0))
    if hands and feet:
        return "four-wheel"
    return "carry" if feet else "regrasp"


def kinds_table(rows: list[dict[str, Any]], cats: tuple[str, ...], planners: list[str]) -> str:
    """Per planner and category: segments of the successful plans by kind (totals)."""
    out = [
        "Segments of the successful plans by kind (totals; kinds from the wheel speeds and "
        "mode: carry = hands still, regrasp = feet still, four-wheel = both):",
        "",
        "| planner | category | plans | " + " | ".join(KINDS) + " |",
        "|" + "---|" * (3 + len(KINDS)),
    ]
    for planner in planners:
        for c in cats:
            good = [r for r in rows if r["planner"] == planner and r["category"] == c]
            good = [r for r in good if r["success"]]
            if not good:
                continue
            tot = [sum(r["kinds"][k] for r in good) for k in KINDS]
            out.append(f"| {planner} | {c} | {len(good)} | " + " | ".join(map(str, tot)) + " |")
    return "\n".join(out)


def _plan(
    planner: str, sc: Any, budget: float
) -> tuple[str, list[Any], Any, float, tuple[int, float]]:
    from mobipulator.planning.base import make_planner

    t0, c0 = time.perf_counter(), time.process_time()
    res = make_planner(planner).plan(sc, time_budget=budget)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    pred = (res.predicted_final.T_desk_robot, res.predicted_final.T_sheet_robot)
    work = (int(res.stats.get("expansions", 0)), cpu)
    return res.status.value, list(res.plan.segments), pred, wall, work


#: Per pool worker: the baseline planner's server process (started on first use).
_SERVER: subprocess.Popen[bytes] | None = None


def _baseline_plan(
    src: str, sc: Any, budget: float
) -> tuple[str, list[Any], Any, float, tuple[int, float]]:
    """Plan with the baseline checkout's search planner, in this worker's server process."""
    from mobipulator.schedule import Segment

    global _SERVER
    if _SERVER is None:
        env = dict(os.environ, PYTHONPATH=os.path.abspath(src))
        cmd = [sys.executable, __file__, "--baseline-server"]
        if time.perf_counter is time.process_time:
            cmd.append("--cpu-clock")
        _SERVER = subprocess.Popen(cmd, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    assert _SERVER.stdin is not None and _SERVER.stdout is not None
    pickle.dump((plain_scenario(sc), budget), _SERVER.stdin)
    _SERVER.stdin.flush()
    status, segs, pred, wall, n_exp, module = pickle.load(_SERVER.stdout)
    _baseline_plan.module = module  # type: ignore[attr-defined]
    segments = [Segment(np.asarray(w, float), d, lab, mode) for w, d, lab, mode in segs]
    return status, segments, pred, wall, n_exp


def plain_scenario(sc: Any) -> dict[str, Any]:
    """The task as plain numbers and lists, readable by another checkout whatever its classes
    look like (pickles of the classes themselves break when modules move)."""
    m = sc.world.margins
    return {
        "name": sc.name,
        "robot": {
            k: float(getattr(sc.robot, k))
            for k in ("half_length", "half_width", "wheel_radius", "wheel_width", "max_wheel_speed")
        },
        "desk": [float(v) for v in sc.world.desk_size],
        "sheet": [float(v) for v in sc.world.sheet_size],
        "obstacles": [np.asarray(ob, float).tolist() for ob in sc.world.obstacles],
        "margins": {
            k: float(getattr(m, k)) for k in ("hands", "feet", "desk", "sheet", "obstacles")
        },
        "robot_start": np.asarray(sc.robot_start, float).tolist(),
        "sheet_start": np.asarray(sc.sheet_start, float).tolist(),
        "sheet_goal": np.asarray(sc.sheet_goal, float).tolist(),
        "tolerance": [float(v) for v in sc.tolerance],
        "robot_goal": None if sc.robot_goal is None else np.asarray(sc.robot_goal).tolist(),
    }


def scenario_from_plain(d: dict[str, Any]) -> Any:
    """The :class:`~mobipulator.scenario.Scenario` of :func:`plain_scenario`'s output, built
    with the classes of the checkout this process imports."""
    from mobipulator.robot import Robot
    from mobipulator.scenario import Scenario
    from mobipulator.world import Margins, World

    world = World(
        np.array(d["desk"]),
        np.array(d["sheet"]),
        tuple(np.array(ob) for ob in d["obstacles"]),
        Margins(**d["margins"]),
    )
    goal = d["robot_goal"]
    return Scenario(
        name=d["name"],
        robot=Robot(**d["robot"]),
        world=world,
        robot_start=np.array(d["robot_start"]),
        sheet_start=np.array(d["sheet_start"]),
        sheet_goal=np.array(d["sheet_goal"]),
        tolerance=tuple(d["tolerance"]),
        robot_goal=None if goal is None else np.array(goal),
    )


def use_cpu_clock() -> None:
    """Make this process's ``time.perf_counter`` (the planners' clock) count its CPU time."""
    time.perf_counter = time.process_time


def baseline_server() -> None:
    """Plan pickled (scenario, budget) pairs from stdin with whatever ``mobipulator`` this
    process imports (the baseline checkout, first on PYTHONPATH); plain results to stdout."""
    import mobipulator

    inp, out = sys.stdin.buffer, sys.stdout.buffer
    while True:
        try:
            plain, budget = pickle.load(inp)
        except EOFError:
            return
        sc = scenario_from_plain(plain)
        status, segs, pred, wall, n_exp = _plan("search", sc, budget)
        plain = [
            (sg.wheel_speeds.tolist(), float(sg.duration), sg.label, getattr(sg, "mode", "dual"))
            for sg in segs
        ]
        pickle.dump((status, plain, pred, wall, n_exp, mobipulator.__file__), out)
        out.flush()


def run_job(job: tuple[str, int, float, str | None, float | None]) -> list[dict[str, Any]]:
    """All planners on one task, back to back in one worker (so they share its load)."""
    category, seed, budget, baseline_src, reference_budget = job
    sc, sheet = make_task(category, seed)
    rows = []
    names = [PLANNERS[0]] + ([BASELINE] if baseline_src else []) + list(PLANNERS[1:])
    names += [REFERENCE] if reference_budget else []
    for name in names:
        if name == BASELINE:
            assert baseline_src is not None
            result = _baseline_plan(baseline_src, sc, budget)
        elif name == REFERENCE:
            assert reference_budget is not None
            result = _plan("search", sc, reference_budget)
        else:
            result = _plan(name, sc, budget)
        row = evaluate(sc, name, *result)
        row.update({"category": category, "sheet": sheet, "seed": seed})
        if name == BASELINE:
            row["module"] = _baseline_plan.module  # type: ignore[attr-defined]
        rows.append(row)
    return rows


def duration_ratios(rows: list[dict[str, Any]], cats: tuple[str, ...], ref_budget: float) -> str:
    """Per category, over the tasks both runs solved: the median and largest ratio of the plan
    duration at the benchmark's budget to the duration found with the reference budget, and
    the medians of reversals, control switches and segments of both."""
    out = [
        f"Plan duration at the budget over the duration found with {ref_budget:g} s "
        "(tasks both solved), and medians at the budget / with the reference budget:",
        "",
        "| category | n | median ratio | max ratio | reversals | switches | segments |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in (*cats, "all"):
        ref = {
            (r["category"], r["seed"]): r
            for r in rows
            if r["planner"] == REFERENCE and (c == "all" or r["category"] == c)
        }
        pairs = [
            (r, ref[(r["category"], r["seed"])])
            for r in rows
            if r["planner"] == "search" and (c == "all" or r["category"] == c) and r["success"]
            if (r["category"], r["seed"]) in ref
        ]
        pairs = [(r, q) for r, q in pairs if q["success"] and q["duration"] > 0]
        if not pairs:
            continue
        ratios = [r["duration"] / q["duration"] for r, q in pairs]

        def both(field: str, ps: list[tuple[dict[str, Any], dict[str, Any]]] = pairs) -> str:
            a = statistics.median(float(r[field]) for r, _ in ps)
            b = statistics.median(float(q[field]) for _, q in ps)
            return f"{a:g} / {b:g}"

        out.append(
            f"| {c} | {len(ratios)} | {statistics.median(ratios):.2f} | {max(ratios):.2f} "
            f"| {both('reversals')} | {both('switches')} | {both('segments')} |"
        )
    return "\n".join(out)


#: Certified plans that prove hard tasks feasible (found offline by a long randomized search over
#: a wide move set), named <category>-<seed>.plan.json; tests/planning/test_witnesses.py checks
#: them in the exact simulator.
WITNESSES = os.path.join(os.path.dirname(os.path.abspath(__file__)), "witnesses")


def witness_note(category: str, seed: int) -> str:
    """ ", feasible (witness plan: benchmarks/witnesses/NAME)" when a witness plan exists."""
    name = f"{category}-{seed}.plan.json"
    if os.path.exists(os.path.join(WITNESSES, name)):
        return f", feasible (witness plan: benchmarks/witnesses/{name})"
    return ""


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def summarise(rows: list[dict[str, Any]], cats: tuple[str, ...], planners: list[str]) -> str:
    groups: list[tuple[str, str]] = [("category", c) for c in cats]
    groups += [("sheet", s) for s in ("A4", "A5", "Letter")]
    groups.append(("all", "all"))
    head = (
        "| planner | group | n | success | proven infeasible | median time [s] | p95 time [s] "
        "| CPU ms / expansion | median duration [s] | median switches | median reversals "
        "| median segments | median length / RS |"
    )
    lines = [head, "|" + "---|" * 13]
    for planner in planners:
        for key, value in groups:
            sel = [r for r in rows if r["planner"] == planner and (key == "all" or r[key] == value)]
            if not sel:
                continue
            times = [r["time"] for r in sel]
            good = [r for r in sel if r["success"]]
            infeasible = sum(1 for r in sel if r["status"] == "infeasible")
            n_exp = sum(r["expansions"] for r in sel)
            per_exp = f"{1000 * sum(r['cpu'] for r in sel) / n_exp:.1f}" if n_exp else "-"

            def med(field: str, rs: list[dict[str, Any]] = good) -> str:
                vals = [float(r[field]) for r in rs if np.isfinite(r[field])]
                return f"{statistics.median(vals):.2f}" if vals else "-"

            lines.append(
                f"| {planner} | {value} | {len(sel)} | {100 * len(good) / len(sel):.1f} % "
                f"| {infeasible} | {statistics.median(times):.3f} | {_pct(times, 95):.3f} "
                f"| {per_exp} | {med('duration')} | {med('switches')} | {med('reversals')} "
                f"| {med('segments')} | {med('ratio')} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--per-category", type=int, default=40, help="tasks per category (40)")
    ap.add_argument("--workers", type=int, default=2, help="processes (2)")
    ap.add_argument("--budget", type=float, default=5.0, help="time budget per plan [s] (5)")
    ap.add_argument("--suite", choices=SUITES, default="easy", help="task suite (easy)")
    ap.add_argument("--categories", help="comma-separated subset of the suite's categories")
    ap.add_argument("--baseline-src", help="also run the search planner of this src folder")
    ap.add_argument(
        "--reference-budget",
        type=float,
        help="also run the search planner with this budget [s] and compare plan durations",
    )
    ap.add_argument(
        "--cpu-clock",
        action="store_true",
        help="budgets in CPU seconds of each planning process (factors out a shared machine's "
        "load; the planners' clock is time.process_time in the workers)",
    )
    ap.add_argument("--out", help="write the results as markdown here")
    ap.add_argument("--baseline-server", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.baseline_server:
        if args.cpu_clock:
            use_cpu_clock()
        baseline_server()
        return 0
    cats = categories(args.suite)
    if args.categories:
        unknown = sorted(set(args.categories.split(",")) - set(cats))
        if unknown:
            ap.error(f"--categories: {unknown[0]!r} is not one of {', '.join(cats)}")
        cats = tuple(c for c in cats if c in args.categories.split(","))
    jobs = [
        (c, s, args.budget, args.baseline_src, args.reference_budget)
        for c in cats
        for s in range(args.per_category)
    ]
    t0 = time.perf_counter()
    init = use_cpu_clock if args.cpu_clock else None
    with ProcessPoolExecutor(max_workers=args.workers, initializer=init) as pool:
        rows = [r for part in pool.map(run_job, jobs, chunksize=1) for r in part]
    planners = list(PLANNERS)
    base_note = ""
    if args.baseline_src:
        planners.insert(1, BASELINE)
        modules = sorted({r["module"] for r in rows if r["planner"] == BASELINE})
        base_note = f" `{BASELINE}`: the search planner imported from `{', '.join(modules)}`."
    ref_note = ""
    if args.reference_budget:
        planners.append(REFERENCE)
        ref_note = "\n\n" + duration_ratios(rows, cats, args.reference_budget)
    total = time.perf_counter() - t0
    table = summarise(rows, cats, planners) + ref_note + "\n\n" + kinds_table(rows, cats, planners)
    failures = [
        f"{r['planner']} {r['category']}-{r['seed']} ({r['sheet']}): {r['status']}"
        + ("" if r["sim_ok"] else ", simulator found a violation")
        + ("" if r["prediction_matches"] else ", prediction off")
        + witness_note(r["category"], r["seed"])
        for r in rows
        if not r["success"] and r["planner"] == "search"
    ]
    solved = {
        p: {(r["category"], r["seed"]) for r in rows if r["planner"] == p and r["success"]}
        for p in planners
    }
    lost = sorted(solved.get(BASELINE, set()) - solved["search"])
    seed_only = sorted(solved["seed"] - solved["search"])
    invalid = sum(1 for r in rows if not (r["sim_ok"] and r["prediction_matches"]))
    cmd = "python benchmarks/planning.py " + " ".join(argv if argv is not None else sys.argv[1:])
    text = "\n".join(
        [
            f"# Planning benchmark ({args.suite} suite): search planner vs the seed paper's policy",
            "",
            f"Command: `{cmd.strip()}`",
            "",
            f"Machine: {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"{args.workers} worker processes, time budget {args.budget:g} s per plan; "
            f"{len(jobs)} tasks ({args.per_category} per category), wall time {total:.0f} s."
            + (
                " Budgets and times in CPU seconds of each planning process (--cpu-clock)."
                if args.cpu_clock
                else ""
            )
            + base_note,
            "",
            "Success: status EXACT, no violation in the exact simulator, sheet within the "
            "tolerance, simulated final state equal to the prediction to 1e-6. Times are wall "
            "clock per plan inside a worker; durations, switches, reversals and length ratios "
            "are medians over the successful plans; CPU ms / expansion is the planning processes' "
            "CPU time over the expansions (search planners; less sensitive to the machine's load "
            "than wall time). Length / RS: the sheet centre's path "
            f"over the Reeds-Shepp length (radius {RADIUS} m) from its start to its goal pose. "
            "Proven infeasible: status INFEASIBLE (a proof, not a failure to find a plan).",
            "",
            table,
            "",
            f"Plans (any planner) with a violation or a prediction off by more than 1e-6: "
            f"{invalid}. Tasks the seed policy solved and the search planner did not: "
            f"{len(seed_only)}."
            + (
                f" Tasks the baseline solved and the search planner did not: {len(lost)}."
                if args.baseline_src
                else ""
            ),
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
