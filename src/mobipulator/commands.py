"""Core sub-commands: validate, simulate, info, demo."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mobipulator import se2
from mobipulator.cli import EXIT_BAD_INPUT, EXIT_OK, EXIT_PROBLEM
from mobipulator.constraints import CONSTRAINTS, clearance_matrix
from mobipulator.errors import InvalidValueError
from mobipulator.kinematics import PATTERNS, sheet_twist_at_robot
from mobipulator.scenario import DEFAULT_SCENARIO_NAME, Scenario, default_scenario, load_scenario
from mobipulator.schedule import Plan, load_plan

if TYPE_CHECKING:
    from mobipulator.sim.result import Event


def scenario_arg(value: str | None) -> Scenario:
    """A scenario path, or ``default`` / nothing for the embedded default scenario."""
    if value in (None, "default", DEFAULT_SCENARIO_NAME) and not (value and Path(value).exists()):
        return default_scenario()
    return load_scenario(str(value))


def number_arg(accepted: str, low: float = 0.0, high: float = math.inf) -> Callable[[str], float]:
    """An argparse type: a finite number in (low, high], refused with ``expected <accepted>``."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (math.isfinite(v) and low < v <= high):
            raise argparse.ArgumentTypeError(f"{text!r}: expected {accepted}")
        return v

    return parse


positive_float = number_arg("a finite number > 0")


#: File types the trajectory plot can be written as (matplotlib back-ends without extras).
PLOT_SUFFIXES = (".png", ".svg", ".pdf")


def plot_path(text: str) -> Path:
    """A ``--plot`` file name: refuse, as an argument error, a suffix matplotlib cannot write."""
    p = Path(text)
    if p.suffix.lower() not in PLOT_SUFFIXES:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected a file name ending in {', '.join(PLOT_SUFFIXES)}"
        )
    return p


def save_plot(result: Any, path: Path) -> Path:
    """Write the trajectory plot; an unwritable path is bad input, not a crash."""
    from mobipulator.viz.plot import save_trajectory_plot

    try:
        return save_trajectory_plot(result, path)
    except OSError as exc:
        raise InvalidValueError(
            "--plot", str(path), f"a writable file path ({exc.strerror or exc})"
        ) from None


def check_same_robot(sc: Scenario, plan: Plan, plan_source: str) -> None:
    """Refuse a plan made for a robot of other dimensions than the scenario's.

    Wheel speeds only mean a motion for the robot they were computed for, and the scenario's start
    was checked with the scenario's robot.
    """
    for name in ("half_length", "half_width", "wheel_radius"):
        a, b = getattr(sc.robot, name), getattr(plan.robot, name)
        if not math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12):
            raise InvalidValueError(
                f"robot.{name}",
                b,
                f"the scenario's robot.{name} = {a} m (plan made for another robot)",
                plan_source,
            )


def _fmt_pose(T: np.ndarray) -> str:
    T = se2.wrap_pose(T)
    return f"({T[0]:.4f} m, {T[1]:.4f} m, {math.degrees(T[2]):.2f} deg)"


def cmd_validate(args: argparse.Namespace) -> int:
    sc = scenario_arg(args.scenario)
    M = clearance_matrix(sc.world, sc.robot, sc.robot_start, sc.shape_start)
    print(f"{sc.source}: ok — scenario {sc.name!r}")
    print(
        f"  desk {sc.world.desk_size[0]:.3f} x {sc.world.desk_size[1]:.3f} m, "
        f"sheet {sc.world.sheet_size[0]:.3f} x {sc.world.sheet_size[1]:.3f} m, "
        f"{len(sc.world.obstacles)} obstacle(s)"
    )
    print(
        f"  robot start {_fmt_pose(sc.robot_start)}; sheet start {_fmt_pose(sc.sheet_start)}, "
        f"goal {_fmt_pose(sc.sheet_goal)}"
    )
    worst = int(np.argmin(M))
    print(f"  smallest start clearance: {CONSTRAINTS[worst].name} {M[worst] * 1000:.1f} mm")
    if args.plan:
        plan = load_plan(args.plan)
        plan.check_speed_limit()
        print(f"{args.plan}: ok — {len(plan.segments)} segments, {plan.duration:.3f} s")
    return EXIT_OK


def run_simulation(sc: Scenario, plan: Plan, args: argparse.Namespace) -> Any:
    from mobipulator.sim import simulate

    plan.check_speed_limit()
    check_same_robot(sc, plan, str(getattr(args, "plan", None) or "plan"))
    return simulate(
        sc,
        plan,
        sample_step=args.sample_step,
        check_constraints=not args.ignore_constraints,
        stop_on_violation=not args.keep_going,
    )


def print_result(result: Any, out: Any = None) -> None:
    # sys.stdout is looked up at call time: a default bound at import time would keep writing to
    # a stream that contextlib.redirect_stdout or a test harness has since replaced.
    out = sys.stdout if out is None else out
    dpos, dth = result.goal_error()
    print(f"status: {result.status}", file=out)
    print(
        f"simulated: {result.end_time:.3f} s of {result.plan.duration:.3f} s "
        f"({len(result.plan.segments)} segments)",
        file=out,
    )
    print(f"final robot {_fmt_pose(result.final.T_desk_robot)}", file=out)
    print(
        f"final sheet {_fmt_pose(result.final.T_desk_sheet)}; goal error "
        f"{dpos * 1000:.1f} mm, {math.degrees(dth):.2f} deg",
        file=out,
    )
    for e in result.events:
        wheel = f" (wheel {e.wheel})" if e.wheel else ""
        print(
            f"event at {e.time:.9f} s in segment {e.segment}: {e.constraint}{wheel} — "
            f"{e.description} no longer holds{_where(e)}",
            file=out,
        )


def _where(e: Event) -> str:
    """Where an event happened, for the text report: its witness point and obstacle."""
    if e.point_desk is None:
        return ""
    obstacle = "" if e.obstacle is None else f", obstacle {e.obstacle}"
    corner = "" if e.corner is None else f", sheet corner {e.corner}"
    x, y = e.point_desk
    return f" (at desk x={x:.4f} m, y={y:.4f} m{corner}{obstacle})"


def cmd_simulate(args: argparse.Namespace) -> int:
    sc = scenario_arg(args.scenario)
    plan = load_plan(args.plan)
    result = run_simulation(sc, plan, args)
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
    else:
        print_result(result)
    if args.plot:
        p = save_plot(result, args.plot)
        if not args.json:
            print(f"plot: {p}")
    return EXIT_OK if result.ok else EXIT_PROBLEM


def cmd_info(args: argparse.Namespace) -> int:
    from mobipulator import __version__

    sc = scenario_arg(args.scenario)
    r = sc.robot
    print(f"mobipulator {__version__}")
    print(f"scenario {sc.name!r} from {sc.source}")
    print(
        f"robot: a = {r.a} m, b = {r.b} m, c = {r.c} m, wheel width {r.wheel_width} m, "
        f"max wheel speed {r.max_wheel_speed} rad/s "
        f"({r.max_wheel_speed * r.c * 1000:.0f} mm/s at the rim)"
    )
    print("wheel patterns W (unit speed), sheet twist at R in robot axes:")
    for name, pat in PATTERNS.items():
        v = sheet_twist_at_robot(r, pat)
        print(
            f"  {name:18s} {tuple(int(x) for x in pat)}  "
            f"VRx {v[0] * 1000:+7.2f} mm/s  VRy {v[1] * 1000:+7.2f} mm/s  "
            f"Om {v[2]:+.4f} rad/s"
        )
    print("constraints (signed clearances, metres):")
    M = clearance_matrix(sc.world, r, sc.robot_start, sc.shape_start)
    for c, v in zip(CONSTRAINTS, M, strict=True):
        shown = "inf" if not np.isfinite(v) else f"{v * 1000:.1f} mm"
        print(f"  {c.name:26s} {shown:>10s}   {c.description}")
    return EXIT_OK


def cmd_demo(args: argparse.Namespace) -> int:
    from mobipulator.viz.outputs import format_visuals, write_visuals

    out = Path(args.output)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidValueError(
            "--output", str(out), f"a folder that can be created ({exc.strerror or exc})"
        ) from None
    sc = default_scenario()
    from mobipulator.planning.planning_cli import format_rows, run_planner, summary_rows

    planning = run_planner(sc, "search", args.time_budget)
    plan = planning.plan
    args.ignore_constraints = False
    args.keep_going = False
    result = run_simulation(sc, plan, args)
    print(f"planned {sc.name!r} with the search planner: {planning.reason}")
    print(format_rows(summary_rows(planning, sc, result)))
    from mobipulator.schedule import save_plan

    plan_path = save_plan(plan, out / "plan.json")
    (out / "result.json").write_text(json.dumps(result.to_dict(), indent=2) + "\n")
    try:
        visuals = write_visuals(result, out)
    except OSError as exc:
        raise InvalidValueError(
            "--output", str(out), f"a writable folder ({exc.strerror or exc})"
        ) from None
    print_result(result, sys.stdout)
    print(f"plan: {plan_path}\nresult: {out / 'result.json'}\n{format_visuals(visuals)}")
    # A plan that does not reach the goal is a problem even when it breaks no constraint.
    return EXIT_OK if result.ok and planning.succeeded else EXIT_PROBLEM


def _add_sim_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--sample-step",
        type=positive_float,
        default=0.02,
        metavar="S",
        help="spacing of the sampled trajectory [s] (default 0.02)",
    )


def add_simulation_options(p: argparse.ArgumentParser) -> None:
    """--sample-step, --ignore-constraints and --keep-going (see :func:`run_simulation`)."""
    p.add_argument(
        "--ignore-constraints",
        action="store_true",
        help="run the kinematics alone, without checking constraints",
    )
    p.add_argument(
        "--keep-going",
        action="store_true",
        help="do not stop at the first violation; report every one",
    )
    _add_sim_options(p)


def register(sub: Any) -> None:
    p = sub.add_parser(
        "validate",
        help="check a scenario file (and a plan file)",
        description="Check a scenario file and, optionally, a plan file. Exit 0 "
        "when valid, 2 with a one-line reason when not.",
    )
    p.add_argument("scenario", help="scenario TOML file, or 'default' for the embedded one")
    p.add_argument("plan", nargs="?", help="plan JSON file")
    p.set_defaults(handler=cmd_validate)

    p = sub.add_parser(
        "simulate",
        help="run a plan in the exact simulator",
        description="Run a plan from a scenario's start with the exact no-slip "
        "model; stop at the first constraint violation (exit 1).",
    )
    p.add_argument("scenario", help="scenario TOML file, or 'default'")
    p.add_argument("plan", help="plan JSON file")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument(
        "--plot",
        type=plot_path,
        metavar="FILE.png",
        help="write a trajectory plot (.png, .svg or .pdf)",
    )
    add_simulation_options(p)
    p.set_defaults(handler=cmd_simulate)

    p = sub.add_parser("info", help="robot, wheel patterns and start clearances of a scenario")
    p.add_argument("scenario", nargs="?", default=None, help="scenario TOML (default: embedded)")
    p.set_defaults(handler=cmd_info)

    p = sub.add_parser(
        "demo",
        help="the main job on the embedded default scenario",
        description="Plan the embedded default scenario with the search planner, "
        "simulate the plan and write plan, result and pictures into --output.",
    )
    p.add_argument("--output", "-o", default="out/demo", help="output folder (default out/demo)")
    p.add_argument(
        "--time-budget",
        type=positive_float,
        default=5.0,
        metavar="S",
        help="planning budget [s] (default 5)",
    )
    _add_sim_options(p)
    p.set_defaults(handler=cmd_demo)


__all__ = ["EXIT_BAD_INPUT", "register"]
