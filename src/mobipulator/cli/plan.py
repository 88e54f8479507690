"""The ``mobipulator plan`` sub-command, and the planning summary the demo prints.

Exit status: 0 when the plan reaches the goal (status exact), 1 for any other status, 2 for bad
input (a malformed scenario, a flag out of range).
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.atomic import check_output_file, json_text
from mobipulator.cli.common import EXIT_OK, EXIT_PROBLEM, TIME_BUDGET, scenario_arg
from mobipulator.errors import InvalidValueError
from mobipulator.planning.base import PLANNERS, PlanningResult, PlanningStatus, make_planner
from mobipulator.planning.metrics import CostWeights, plan_metrics
from mobipulator.scenario import Scenario

DEFAULT_TIME_BUDGET = 5.0
#: [s] the wall-clock safety cap of a plan bounded by --work-budget (when --time-budget is not
#: given): far above what the work takes, so that only a stalled machine reaches it.
DEFAULT_WORK_WALL_CAP = 600.0
#: --work-budget: the largest accepted (about 14 hours of an idle core).
MAX_WORK_BUDGET = 10**8


def work_budget_arg(text: str) -> int:
    """An argparse type: a whole number of work units in [1, MAX_WORK_BUDGET]."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 1 <= v <= MAX_WORK_BUDGET:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected a whole number of work units in [1, {MAX_WORK_BUDGET}]"
        )
    return v


def run_planner(
    scenario: Scenario,
    planner: str = "search",
    time_budget: float = DEFAULT_TIME_BUDGET,
    weights: str | None = None,
    work_budget: int | None = None,
) -> PlanningResult:
    """Plan ``scenario`` with a registered planner; ``weights`` only for the search planner.
    With ``work_budget`` the work bounds the plan and ``time_budget`` is the safety cap."""
    options: dict[str, Any] = {}
    if weights is not None:
        if planner != "search":
            raise InvalidValueError("--weights", weights, "cost weights with --planner search only")
        options["weights"] = CostWeights.parse(weights)
    return make_planner(planner, **options).plan(
        scenario, time_budget=time_budget, work_budget=work_budget
    )


def summary_rows(
    result: PlanningResult, scenario: Scenario, sim: Any = None
) -> list[tuple[str, str]]:
    """(name, value) rows: status, final sheet error, duration, switches, reversals, time.

    The final sheet error is the simulator's when ``sim`` (a SimResult) is given, else the
    planner's prediction.
    """
    if sim is not None:
        dpos, dth = sim.goal_error()
    else:
        d, a = se2.distance(result.predicted_final.T_desk_sheet, scenario.sheet_goal)
        dpos, dth = float(d), float(a)
    m = plan_metrics(result.plan, np.asarray(scenario.robot_start, float), scenario.shape_start)
    rows = [
        ("status", result.status.value),
        ("final sheet error", f"{dpos * 1000:.2f} mm, {math.degrees(dth):.2f} deg"),
        ("plan duration", f"{m.duration:.2f} s ({len(result.plan.segments)} segments)"),
        ("control switches", str(m.switches)),
        ("reversals", str(m.reversals)),
        ("planning time", f"{result.planning_time:.3f} s"),
    ]
    if result.budget is not None:
        b = result.budget
        rows.append(("work", f"{b.work_used} units, ended by: {b.ended_by.value}"))
    if sim is not None:
        rows.insert(1, ("simulation", sim.status))
    return rows


def format_rows(rows: list[tuple[str, str]]) -> str:
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)


def cmd_plan(args: argparse.Namespace) -> int:
    from mobipulator.schedule import save_plan

    if args.output:
        check_output_file(args.output, "--output")
    sc = scenario_arg(args.scenario)
    # The flags win; the scenario's [planner] table gives the defaults.
    planner = args.planner or sc.planner.get("name", "search")
    if args.work_budget is not None:
        budget = args.time_budget or DEFAULT_WORK_WALL_CAP
    else:
        budget = args.time_budget or sc.planner.get("time_budget", DEFAULT_TIME_BUDGET)
    args.planner = planner
    result = run_planner(sc, planner, budget, args.weights, args.work_budget)
    written = None
    # An empty plan is written when it is the answer (the sheet already at its goal).
    if args.output and (result.plan.segments or result.succeeded):
        written = save_plan(result.plan, args.output)
    if args.json:
        out = {
            "planner": args.planner,
            "status": result.status.value,
            "reason": result.reason,
            "planning_time": result.planning_time,
            "budget": result.budget.to_dict() if result.budget else None,
            "predicted_final": {
                "robot": se2.wrap_pose(result.predicted_final.T_desk_robot).tolist(),
                "sheet": se2.wrap_pose(result.predicted_final.T_desk_sheet).tolist(),
                "shape": se2.wrap_pose(result.predicted_final.T_sheet_robot).tolist(),
            },
            "metrics": plan_metrics(
                result.plan, np.asarray(sc.robot_start, float), sc.shape_start
            ).to_dict(),
            "segments": len(result.plan.segments),
            "plan_file": str(written) if written else None,
        }
        print(json_text(out, indent=2))
    else:
        print(f"{sc.source}: planner {args.planner}")
        print(format_rows(summary_rows(result, sc)))
        print(f"reason: {result.reason}")
        if written:
            print(f"plan: {written}")
        elif args.output:
            print(f"plan: not written ({args.output}): the plan is empty", file=sys.stderr)
    return EXIT_OK if result.status is PlanningStatus.EXACT else EXIT_PROBLEM


def register(sub: Any) -> None:
    p = sub.add_parser(
        "plan",
        help="plan wheel commands that bring the sheet to its goal",
        description="Plan a scenario and write the plan file. Exit 0 when the plan "
        "reaches the goal, 1 for any other status (approximate, timeout, infeasible, stuck), "
        "2 for bad input.",
    )
    p.add_argument("scenario", help="scenario TOML file, or 'default' for the embedded one")
    p.add_argument("-o", "--output", metavar="PLAN.json", help="write the plan here")
    p.add_argument(
        "--planner",
        choices=sorted(PLANNERS),
        default=None,
        help="the planner (default: the scenario's planner.name, else search): "
        + PLANNERS.summary(),
    )
    p.add_argument(
        "--time-budget",
        type=TIME_BUDGET,
        default=None,
        metavar="S",
        help=f"wall-clock budget [s] (default: the scenario's planner.time_budget, else "
        f"{DEFAULT_TIME_BUDGET:g}); with --work-budget the wall-clock safety cap (default "
        f"{DEFAULT_WORK_WALL_CAP:g})",
    )
    p.add_argument(
        "--work-budget",
        type=work_budget_arg,
        default=None,
        metavar="N",
        help="bound the plan by N work units instead of seconds (one per budget check of the "
        "planner's loops, about 0.5 ms of an idle core each): the same plan on any machine at "
        "any load",
    )
    names = ",".join(f"{k}={v:g}" for k, v in CostWeights().to_dict().items())
    p.add_argument(
        "--weights",
        metavar="NAME=VALUE,...",
        help=f"cost weights of the search planner (defaults {names})",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(handler=cmd_plan)
