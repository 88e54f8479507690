"""``mobipulator console``: the browser console (see docs/console.md).

Exit status: 0 after Ctrl-C (whatever ran was stopped first); 2 bad input (a malformed
scenario, a flag out of range, a port in use, a non-loopback host with a bad token).
"""

from __future__ import annotations

import argparse
import math
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mobipulator.atomic import clear_stop
from mobipulator.cli.common import EXIT_OK, add_world_flags, number_arg
from mobipulator.cli.plan import TIME_BUDGET
from mobipulator.cli.robot_common import add_stop_band
from mobipulator.console import BURST_SECONDS, RATE_LIMIT_RANGE, RATE_PER_S
from mobipulator.errors import InvalidValueError, MissingDependencyError
from mobipulator.scenario import (
    DEFAULT_SCENARIO_NAME,
    SCENARIO_FILE,
    default_scenario_text,
    scenario_from_dict,
)

#: --speed: world seconds per wall second in simulation.
SPEED = number_arg("a speed-up in (0, 1000] (1: real time)", high=1000.0)
#: --rate-limit: requests a second per client.
RATE_LIMIT = number_arg(
    f"requests a second per client in [{RATE_LIMIT_RANGE[0]:g}, {RATE_LIMIT_RANGE[1]:g}]",
    low=RATE_LIMIT_RANGE[0] * (1 - 1e-12),
    high=RATE_LIMIT_RANGE[1],
)


def _port_number(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a TCP port in [0, 65535] (0: free)")
    return v


def scenario_table(value: str | None) -> tuple[dict[str, Any], str]:
    """The scenario table of SCENARIO (a TOML file, or 'default'), read by the scenario reader
    as `mobipulator validate` reads it; and its source name."""
    from mobipulator.errors import ScenarioError
    from mobipulator.inputs import load_toml

    if value in (None, "default", DEFAULT_SCENARIO_NAME) and not (value and Path(value).exists()):
        source = f"<embedded {DEFAULT_SCENARIO_NAME}.toml>"
        data = tomllib.loads(default_scenario_text())
    else:
        source = str(value)
        data = load_toml(source, SCENARIO_FILE, ScenarioError)
    scenario_from_dict(data, source)
    return data, source


def cmd_console(args: argparse.Namespace) -> int:
    try:
        import starlette  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError:
        raise MissingDependencyError(
            "mobipulator console needs its extra: pip install 'mobipulator[console]'"
        ) from None
    from mobipulator.console.server import serve
    from mobipulator.console.session import Console, ConsoleConfig

    if args.fast and args.speed is not None:
        raise InvalidValueError("--fast", True, "either --fast or --speed X, not both")
    data, source = scenario_table(args.scenario)
    robot, close_robot = _robot_world(args, data, source)
    config = ConsoleConfig(
        robot=robot,
        physics=args.physics,
        speed=math.inf if args.speed is None and args.fast else (args.speed or 1.0),
        planner=args.planner,
        time_budget=args.time_budget,
        open_loop=args.open_loop,
        camera=args.camera,
    )
    console = Console(data, source, config)
    try:
        serve(
            console,
            host=args.host,
            port=args.http_port,
            token=args.token,
            rate_per_s=args.rate_limit,
        )
    except KeyboardInterrupt:
        # uvicorn shuts down on the first Ctrl-C (the console stops what runs), then raises
        # it again: the normal end of a server, not an interrupted command (the console
        # writes no file that a stop could leave half-done), so exit 0, not 130.
        clear_stop()
    finally:
        ended = console.shutdown()
        close_robot()
    if ended is not None:
        print(f"console: the run under way was stopped first ({ended})", flush=True)
    print("console: stopped", flush=True)
    return EXIT_OK


def _robot_world(
    args: argparse.Namespace, data: dict[str, Any], source: str
) -> tuple[Any, Callable[[], None]]:
    """The robot behind ``--port`` with the camera of ``--layout``/``--device`` (everything
    checked before the port opens, as `robot run-closed` does), or None for simulation."""
    if args.port is None:
        for flag in ("calibration", "layout", "device"):
            if getattr(args, flag) is not None:
                raise InvalidValueError(f"--{flag}", getattr(args, flag), "only with --port")
        return None, lambda: None
    if args.sim:
        raise InvalidValueError("--sim", True, "either --sim or --port, not both")
    camera = args.layout is not None or args.device is not None
    if camera and (args.layout is None or args.device is None):
        raise InvalidValueError(
            "--port", args.port, "--layout CAMERA.toml and --device N together (the camera)"
        )
    if not camera and not args.open_loop:
        raise InvalidValueError(
            "--port",
            args.port,
            "--layout CAMERA.toml and --device N with it (the camera of a closed-loop run; "
            "--open-loop runs without one)",
        )
    if camera and args.device < 0:
        raise InvalidValueError("--device", args.device, "a V4L2 device number >= 0")
    if camera and not Path(args.layout).is_file():
        raise InvalidValueError("--layout", args.layout, "an existing camera layout TOML")
    from mobipulator.cli.robot_closed import open_camera
    from mobipulator.cli.robot_common import (
        calibration_from_args,
        connected,
        stop_band,
        stop_pulses,
    )
    from mobipulator.console.robot import RobotWorld
    from mobipulator.hardware.driver import RunSettings

    calibration = calibration_from_args(args)
    stop_pulses(args, calibration)
    scenario = scenario_from_dict(data, source)
    args.detector, args.camera_delay, args.log = "opencv", 0.0, None
    sensor, close_camera = open_camera(args, scenario) if camera else (None, lambda: None)
    connection = connected(args)
    try:
        link = connection.__enter__()
    except BaseException:
        close_camera()
        raise
    world = RobotWorld(
        link,
        calibration,
        sensor,
        port=args.port,
        drive=RunSettings(stop_band_us=stop_band(args)),
    )

    def close() -> None:
        close_camera()
        connection.__exit__(None, None, None)

    return world, close


def register(sub: Any) -> None:
    """Add ``mobipulator console`` to ``sub``: the task, the robot and the server flags."""
    p = sub.add_parser(
        "console",
        help="the browser console: see the desk, drag the goal, plan, Go, Stop",
        description="Serve the console: a page (and a JSON API) that shows the desk, lets you "
        "drag the sheet's goal, plans, runs the task in simulation and shows it live, and "
        "stops it at any time (the Stop button, Space or Escape). The first line printed is "
        "'console: URL'. It binds 127.0.0.1 unless --host says otherwise; any other address "
        "needs the access token printed in the URL. Ctrl-C stops what runs, then the server. "
        "See docs/console.md.",
    )
    p.add_argument(
        "scenario", nargs="?", default=None, help="scenario TOML file (default: the embedded one)"
    )
    p.add_argument(
        "--sim",
        action="store_true",
        help="run in simulation (the default): the --physics world seen by the simulated camera",
    )
    _add_task_flags(p)
    _add_robot_flags(p)
    _add_server_flags(p)
    p.set_defaults(handler=cmd_console)


def _add_task_flags(p: argparse.ArgumentParser) -> None:
    """The simulated world and its pace, the planner of the Plan button, open or closed loop."""
    from mobipulator.planning.base import PLANNERS

    add_world_flags(p, "the simulated camera of a closed-loop run")
    p.add_argument(
        "--speed",
        type=SPEED,
        default=None,
        metavar="X",
        help="world seconds per wall-clock second in simulation (default 1: real time)",
    )
    p.add_argument(
        "--fast",
        action="store_true",
        help="run the simulation as fast as it computes (no pacing; instead of --speed)",
    )
    p.add_argument(
        "--planner",
        choices=sorted(PLANNERS),
        default=None,
        help="the planner of the Plan button (default the scenario's planner.name, else search)",
    )
    p.add_argument(
        "--time-budget",
        type=TIME_BUDGET,
        default=None,
        metavar="S",
        help="planning budget [s] (default the scenario's planner.time_budget, else 5)",
    )
    p.add_argument(
        "--open-loop",
        action="store_true",
        help="stream the plan without feedback (default: closed loop through the camera); on "
        "the robot through `robot run`'s driver, the camera (--layout, --device) optional",
    )


def _add_robot_flags(p: argparse.ArgumentParser) -> None:
    """The real robot instead of the simulation: its port, calibration and camera."""
    p.add_argument(
        "--port",
        default=None,
        help="drive the robot on this serial port (closed loop through the camera of --layout "
        "and --device) instead of simulating",
    )
    p.add_argument("--calibration", metavar="TOML", help="servo calibration (with --port)")
    p.add_argument("--layout", metavar="TOML", help="camera layout (with --port; docs/camera.md)")
    p.add_argument("--device", type=int, metavar="N", help="camera /dev/videoN (with --port)")
    p.add_argument(
        "--ready-timeout",
        type=number_arg("seconds in (0, 60]", high=60.0),
        default=3.0,
        metavar="S",
        help="with --port: how long to wait for the board's READY banner, s (default 3)",
    )
    add_stop_band(p)


def _add_server_flags(p: argparse.ArgumentParser) -> None:
    """Where the server listens, how often a client may ask, and the access token."""
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to bind (default 127.0.0.1; any other needs the access token)",
    )
    p.add_argument(
        "--http-port",
        type=_port_number,
        default=8765,
        metavar="PORT",
        help="TCP port (default 8765; 0: a free one, printed in the URL)",
    )
    p.add_argument(
        "--rate-limit",
        type=RATE_LIMIT,
        default=RATE_PER_S,
        metavar="N",
        help=f"requests a second one client may send, in bursts of {BURST_SECONDS:g} s' worth "
        f"(default {RATE_PER_S:g}; more get 400 until it slows down)",
    )
    p.add_argument(
        "--token",
        default=None,
        help="the access token (default: generated when --host is not a loopback address)",
    )
