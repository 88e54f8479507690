"""``mobipulator run``: bring the sheet to its goal in a simulated world, open or closed loop."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from mobipulator.atomic import check_output_file, json_text
from mobipulator.cli.common import (
    EXIT_OK,
    EXIT_PROBLEM,
    add_world_flags,
    fmt_pose,
    html_path,
    plot_path,
    scenario_arg,
)
from mobipulator.cli.log_flags import add_log_flags, log_format, open_recorder, record_images
from mobipulator.control.executor import ExecutorOptions, run_closed_loop, run_open_loop
from mobipulator.control.result import RunResult, RunStatus
from mobipulator.control.sensor import SENSORS, Sensor
from mobipulator.errors import InvalidValueError
from mobipulator.sim import physics_for


def print_run(result: RunResult, out: Any = None) -> None:
    out = out or sys.stdout
    ep, ea = result.goal_error
    tp, ta = result.tolerance
    print(f"status: {result.status.value} ({result.mode} loop) — {result.reason}", file=out)
    print(f"  true final robot {fmt_pose(result.final.T_desk_robot)}", file=out)
    print(f"  true final sheet {fmt_pose(result.final.T_desk_sheet)}", file=out)
    print(
        f"  goal error {ep * 1000:.2f} mm, {math.degrees(ea):.2f} deg "
        f"(tolerance {tp * 1000:.1f} mm, {math.degrees(ta):.1f} deg)",
        file=out,
    )
    print(
        f"  {result.replans} replan(s), {result.corrections} corrective move(s), "
        f"{result.time_s:.2f} s world time, {result.planning_time_s:.2f} s planning",
        file=out,
    )
    for e in result.events:
        print(f"  {e.time:8.2f} s  {e.kind:14s} {e.detail}", file=out)


def _execute(
    args: argparse.Namespace, sc: Any, physics: Any, options: ExecutorOptions, recorder: Any
) -> RunResult:
    """The run of ``mobipulator run``: open loop, or closed through the chosen camera."""
    if args.open_loop:
        return run_open_loop(sc, physics, options, observer=recorder)
    sensor: Sensor = SENSORS.load(args.camera)(sc, physics)
    if args.log_images and recorder is not None:
        record_images(recorder, sensor)
    return run_closed_loop(sc, physics, sensor, options, observer=recorder)


def cmd_run(args: argparse.Namespace) -> int:
    if args.plot is not None:
        check_output_file(args.plot, "--plot")
    if args.html is not None:
        check_output_file(args.html, "--html")
    log_kind = log_format(args)
    if args.log_images and (args.open_loop or args.camera != "render"):
        raise InvalidValueError("--log-images", True, "only with --camera render (closed loop)")
    sc = scenario_arg(args.scenario)
    model = args.physics or sc.physics.model
    physics = physics_for(sc, model)
    options = ExecutorOptions(warm_start=args.warm_replans)
    mode = "open" if args.open_loop else "closed"
    recorder = open_recorder(args, sc, physics, mode=mode, physics_name=model)
    try:
        result = _execute(args, sc, physics, options, recorder)
    except BaseException:
        # Ctrl-C or a crash: the log keeps what was recorded, closed (no outcome).
        if recorder is not None:
            recorder.close()
        raise
    extra = {
        "scenario": sc.name,
        "physics": model,
        "camera": None if args.open_loop else args.camera,
    }
    if recorder is not None:
        recorder.finish(result, physics.time, extra)
        recorder.close(result)
    if log_kind == "jsonl":
        from mobipulator.hardware.robot_link import RunLog, write_result_log

        run_log = RunLog.open(args.log)
        try:
            write_result_log(run_log, result)
        finally:
            run_log.close()
    if args.plot is not None:
        from mobipulator.viz.run_plot import save_run_plot

        try:
            save_run_plot(result, sc, args.plot)
        except OSError as exc:
            raise InvalidValueError(
                "--plot", str(args.plot), f"a writable file path ({exc.strerror or exc})"
            ) from None
    if args.html is not None:
        from mobipulator.viz.run_replay import save_run_replay

        try:
            save_run_replay(result, sc, args.html)
        except OSError as exc:
            raise InvalidValueError(
                "--html", str(args.html), f"a writable file path ({exc.strerror or exc})"
            ) from None
    if args.json:
        doc = result.to_dict()
        doc.update(extra)
        print(json_text(doc, indent=2))
    else:
        print_run(result)
    return EXIT_OK if result.status is RunStatus.EXACT else EXIT_PROBLEM


def register(sub: Any) -> None:
    p = sub.add_parser(
        "run",
        help="bring the sheet to its goal in a simulated world, closed loop through a camera",
        description="Plan and run a scenario in a simulated world. Closed loop (the default) "
        "the executor estimates robot and sheet from the simulated camera of the scenario's "
        "[sensing] table, re-plans when it leaves the plan and finishes with small corrective "
        "moves. Exit 0 when the TRUE sheet ends within the scenario's tolerance, 1 otherwise, "
        "2 bad input.",
    )
    p.add_argument("scenario", help="scenario TOML file, or 'default'")
    add_world_flags(p, "the sensor")
    p.add_argument("--open-loop", action="store_true", help="stream the plan without feedback")
    p.add_argument(
        "--warm-replans",
        action="store_true",
        help="a replan first tries to rejoin the plan being followed (faster replans; no better "
        "end result measured at the default budget, docs/closed-loop.md)",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument(
        "--plot",
        type=plot_path,
        metavar="FILE.png",
        help="picture of the run: true path, estimate with uncertainty ellipses, replans",
    )
    p.add_argument(
        "--html",
        type=html_path,
        metavar="FILE.html",
        help="replay page of the run (one self-contained file, open it in a browser): the true "
        "and the estimated robot and sheet with uncertainty ellipses, the camera's measurements, "
        "the plans and the replans, each layer switchable",
    )
    add_log_flags(p)
    p.set_defaults(handler=cmd_run)
