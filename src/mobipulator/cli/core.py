"""Core sub-commands: validate, simulate, info, demo."""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from mobipulator.atomic import (
    atomic_directory,
    atomic_write_text,
    check_output_dir,
    check_output_file,
    json_text,
)
from mobipulator.cli.common import (
    EXIT_OK,
    EXIT_PROBLEM,
    TIME_BUDGET,
    add_sample_step_option,
    add_simulation_options,
    check_plan_for_scenario,
    fmt_pose,
    plot_path,
    print_result,
    run_simulation,
    save_plot,
    scenario_arg,
)
from mobipulator.constraints import CONSTRAINTS, clearance_matrix
from mobipulator.errors import InvalidValueError
from mobipulator.kinematics import PATTERNS, sheet_twist_at_robot
from mobipulator.scenario import default_scenario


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
        f"  robot start {fmt_pose(sc.robot_start)}; sheet start {fmt_pose(sc.sheet_start)}, "
        f"goal {fmt_pose(sc.sheet_goal)}"
    )
    worst = int(np.argmin(M))
    print(f"  smallest start clearance: {CONSTRAINTS[worst].name} {M[worst] * 1000:.1f} mm")
    if args.plan:
        from mobipulator.schedule import load_plan  # the plan format only when there is a plan

        plan = load_plan(args.plan)
        check_plan_for_scenario(sc, plan, args.plan)
        print(f"{args.plan}: ok — {len(plan.segments)} segments, {plan.duration:.3f} s")
    return EXIT_OK


def cmd_simulate(args: argparse.Namespace) -> int:
    if args.plot:
        check_output_file(args.plot, "--plot")
    sc = scenario_arg(args.scenario)
    from mobipulator.schedule import load_plan

    plan = load_plan(args.plan)
    result = run_simulation(sc, plan, args)
    if args.json:
        print(json_text(result.to_dict(), indent=2))
    else:
        print_result(result)
    if args.plot:
        p = save_plot(result, args.plot)
        if not args.json:
            print(f"plot: {p}")
    if not result.ok:
        return EXIT_PROBLEM
    return EXIT_OK if args.no_goal or result.goal_reached else EXIT_PROBLEM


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
    print_registries()
    return EXIT_OK


def print_registries() -> None:
    """The registered planners, physics models, friction solvers and sensors, each with its
    state: available, or unavailable with the install hint."""
    from mobipulator.control.registry import SENSORS
    from mobipulator.physics import FRICTION_SOLVERS, PHYSICS_MODELS
    from mobipulator.planning.registry import PLANNERS

    for title, reg in (
        ("planners", PLANNERS),
        ("physics models", PHYSICS_MODELS),
        ("friction solvers", FRICTION_SOLVERS),
        ("sensors", SENSORS),
    ):
        print(f"{title}:")
        for name, text, state in reg.describe():
            print(f"  {name:10s} {text} ({state})")


def cmd_demo(args: argparse.Namespace) -> int:
    from mobipulator.viz.outputs import format_visuals, write_visuals

    out = check_output_dir(args.output, "--output")
    sc = default_scenario()
    from mobipulator.cli.plan import format_rows, run_planner, summary_rows

    planning = run_planner(sc, "search", args.time_budget)
    plan = planning.plan
    args.ignore_constraints = False
    args.keep_going = False
    result = run_simulation(sc, plan, args)
    print(f"planned {sc.name!r} with the search planner: {planning.reason}")
    print(format_rows(summary_rows(planning, sc, result)))
    from mobipulator.schedule import save_plan

    # Plan, result and pictures are rendered apart and moved in together: an interrupted demo
    # leaves the previous run's files as they were.
    try:
        with atomic_directory(out) as stage:
            save_plan(plan, stage / "plan.json")
            atomic_write_text(stage / "result.json", json_text(result.to_dict(), indent=2) + "\n")
            staged = write_visuals(result, stage)
    except OSError as exc:
        raise InvalidValueError(
            "--output", str(out), f"a writable folder ({exc.strerror or exc})"
        ) from None
    plan_path = out / "plan.json"
    visuals = {kind: out / p.name for kind, p in staged.items()}
    print_result(result, sys.stdout)
    print(f"plan: {plan_path}\nresult: {out / 'result.json'}\n{format_visuals(visuals)}")
    # A plan that does not reach the goal is a problem even when it breaks no constraint.
    return EXIT_OK if result.ok and planning.succeeded else EXIT_PROBLEM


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
        help="run a plan in the exact simulator or the friction simulator",
        description="Run a plan from a scenario's start with the exact no-slip model "
        "(or, with --physics friction, the friction model at the scenario's fixed step); "
        "stop at the first constraint violation (exit 1). A plan that leaves the sheet "
        "outside the goal's tolerance exits 1 as well (see --no-goal).",
    )
    p.add_argument("scenario", help="scenario TOML file, or 'default'")
    p.add_argument("plan", help="plan JSON file")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument(
        "--no-goal",
        action="store_true",
        help="exit 0 when no constraint is violated, wherever the sheet ends (a maneuver, not a "
        "task); by default a plan that leaves the sheet outside the goal's tolerance exits 1",
    )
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
        type=TIME_BUDGET,
        default=5.0,
        metavar="S",
        help="planning budget [s] (default 5)",
    )
    add_sample_step_option(p)
    p.set_defaults(handler=cmd_demo)
