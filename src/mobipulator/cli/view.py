"""``mobipulator view SCENARIO PLAN -o DIR``: simulate a plan and write every picture of it;
``mobipulator view --log FILE.mcap -o DIR``: the replay page and the picture of a logged run."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from mobipulator.atomic import check_output_dir
from mobipulator.cli.common import (
    EXIT_OK,
    EXIT_PROBLEM,
    add_simulation_options,
    number_arg,
    print_result,
    run_simulation,
    scenario_arg,
)
from mobipulator.viz.animation import FPS_RANGE, MAX_LENGTH


def _frames(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 2:
        raise argparse.ArgumentTypeError(f"{text!r}: expected at least 2 frames")
    return v


def _size(text: str) -> tuple[int, int]:
    parts = text.lower().split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected WIDTHxHEIGHT in pixels, e.g. 640x480"
        ) from None
    if not (64 <= w <= 4096 and 64 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"{text!r}: width and height must be 64..4096 pixels")
    return w, h


def add_visual_options(p: argparse.ArgumentParser) -> None:
    """The animation and output options shared by commands that write visuals."""
    g = p.add_argument_group("pictures")
    g.add_argument("--no-animation", action="store_true", help="do not write the animation")
    g.add_argument("--no-html", action="store_true", help="do not write the replay page")
    g.add_argument(
        "--animation-format",
        choices=("gif", "mp4", "auto"),
        default="gif",
        help="gif (default), mp4 (needs ffmpeg on PATH) or auto (mp4 when ffmpeg is found)",
    )
    g.add_argument(
        "--fps",
        type=number_arg(
            f"frames per second in [{FPS_RANGE[0]:g}, {FPS_RANGE[1]:g}]",
            low=FPS_RANGE[0] * (1 - 1e-12),
            high=FPS_RANGE[1],
        ),
        default=15.0,
        metavar="N",
        help="animation frame rate (default 15)",
    )
    length = g.add_mutually_exclusive_group()
    length.add_argument(
        "--length",
        type=number_arg(f"a playback length in (0, {MAX_LENGTH:g}] s", high=MAX_LENGTH),
        metavar="S",
        help="animation length [s] (default: real time, at most 20 s)",
    )
    length.add_argument(
        "--max-frames", type=_frames, metavar="N", help="at most N frames (shortens the animation)"
    )
    g.add_argument(
        "--size",
        type=_size,
        default=(640, 480),
        metavar="WxH",
        help="animation size in pixels (default 640x480)",
    )
    g.add_argument("--quiet", action="store_true", help="no progress bar")


def write_from_args(result: Any, out: str, args: argparse.Namespace) -> dict[str, Any]:
    from mobipulator.viz.outputs import write_visuals

    return write_visuals(
        result,
        out,
        gif=not args.no_animation,
        html=not args.no_html,
        progress=not args.quiet,
        animation_format=args.animation_format,
        fps=args.fps,
        length=args.length,
        max_frames=args.max_frames,
        size=args.size,
    )


def cmd_view_log(args: argparse.Namespace) -> int:
    """The replay page and the run picture of an MCAP run log (``--log``)."""
    from pathlib import Path

    from mobipulator.cli.run import print_run
    from mobipulator.control.result import RunStatus
    from mobipulator.errors import InvalidValueError
    from mobipulator.logs.reader import read_log, run_from_log
    from mobipulator.viz.run_plot import save_run_plot
    from mobipulator.viz.run_replay import save_run_replay

    if args.scenario is not None or args.plan is not None:
        raise InvalidValueError(
            "--log", args.log, "either a log or a scenario and a plan, not both"
        )
    if Path(args.log).suffix.lower() != ".mcap":
        raise InvalidValueError("--log", args.log, "an MCAP run log ending in .mcap")
    contents = read_log(args.log)
    result, sc = run_from_log(contents)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "run.png"]
    save_run_plot(result, sc, written[0])
    if not args.no_html:
        written.append(out / "replay.html")
        save_run_replay(result, sc, written[-1], title=f"{sc.name}: {Path(args.log).name}")
    if not contents.complete:
        print(f"note: {args.log} is incomplete ({contents.problem}); shown up to its last chunk")
    print_run(result)
    print("wrote " + ", ".join(str(p) for p in written))
    return EXIT_OK if result.status is RunStatus.EXACT else EXIT_PROBLEM


def cmd_view(args: argparse.Namespace) -> int:
    from mobipulator.schedule import load_plan

    if args.log is not None:
        check_output_dir(args.output, "--output")
        return cmd_view_log(args)
    if args.scenario is None or args.plan is None:
        from mobipulator.errors import InvalidValueError

        raise InvalidValueError(
            "scenario, plan", None, "a scenario and a plan JSON, or --log FILE.mcap"
        )
    from mobipulator.viz.outputs import animation_suffix, format_visuals

    # Bad options are refused before the simulation runs.
    check_output_dir(args.output, "--output")
    animation_suffix(args.animation_format)
    if args.animation_format == "mp4" and not args.no_animation:
        from mobipulator.viz.animation import ffmpeg_path

        if ffmpeg_path() is None:
            from mobipulator.errors import InvalidValueError

            raise InvalidValueError(
                "--animation-format", "mp4", "gif or auto (ffmpeg is not on PATH)"
            )
    sc = scenario_arg(args.scenario)
    plan = load_plan(args.plan)
    result = run_simulation(sc, plan, args)
    files = write_from_args(result, args.output, args)
    print_result(result, sys.stdout)
    print(format_visuals(files))
    return EXIT_OK if result.ok else EXIT_PROBLEM


def register(sub: Any) -> None:
    p = sub.add_parser(
        "view",
        help="simulate a plan and write its plots, animation and replay page",
        description="Simulate a plan from a scenario's start (exact no-slip model) and write "
        "trajectory.png, timeline.png, animation.gif (or .mp4) and replay.html (one "
        "self-contained page: open it in any browser, no network needed) into --output. "
        "Exit 1 when the simulation hits a constraint violation (the pictures are written "
        "all the same), 2 on bad input. With --log FILE.mcap instead: run.png and replay.html "
        "of a recorded run (exit 1 when it did not reach its goal).",
    )
    p.add_argument(
        "scenario", nargs="?", help="scenario TOML file, or 'default' for the embedded one"
    )
    p.add_argument("plan", nargs="?", help="plan JSON file")
    p.add_argument(
        "--log",
        metavar="FILE.mcap",
        help="draw a recorded run (`run --log FILE.mcap`; also one cut short) instead of "
        "simulating a plan: run.png and replay.html",
    )
    p.add_argument("--output", "-o", default="out/view", help="output folder (default out/view)")
    add_simulation_options(p)
    add_visual_options(p)
    p.set_defaults(handler=cmd_view)
