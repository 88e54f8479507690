"""``mobipulator robot run-closed``: the closed loop on the real robot, through a real camera.

The executor of ``mobipulator run`` over the robot link (mobipulator.hardware.robot_link): the
camera (``--device``, tracked with ``--layout``) gives the start and every measurement, the
servo calibration turns the executor's wheel speeds into pulse widths, sent one window at a time.

Exit status: 0 the sheet ended within the scenario's tolerance (as the camera saw it last);
1 it did not, the run stopped early (the reason is printed) or the robot/link/camera failed
(STOP confirmed, or the message says it could not be); 2 bad input (nothing opened: a missing
file, a flag out of range, a camera that does not open); 130 interrupted (after STOP was
confirmed).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mobipulator.atomic import check_output_file, json_text
from mobipulator.cli.common import (
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_PROBLEM,
    number_arg,
    scenario_arg,
)
from mobipulator.cli.log_flags import (
    add_log_flags,
    log_format,
    open_recorder,
    record_host_images,
)
from mobipulator.cli.robot_common import (
    READY_TIMEOUT,
    add_stop_band,
    calibration_from_args,
    connected,
    stop_band,
    stop_pulses,
)
from mobipulator.errors import HardwareError, InvalidValueError, ProtocolError
from mobipulator.scenario import Scenario
from mobipulator.schedule import Plan

if TYPE_CHECKING:
    from mobipulator.hardware.calibration import Calibration
    from mobipulator.hardware.robot_link import RobotRunOutcome, WindowOptions


def open_camera(args: argparse.Namespace, scenario: Scenario) -> tuple[Any, Callable[[], None]]:
    """The tracker on ``--device`` in its thread, feeding a clocked sensor whose measurement
    noise is the scenario's ``[sensing]`` position and angle noise; and what closes it. (A test
    replaces this function to put the simulated camera of a virtual world in the loop.)"""
    from mobipulator.hardware.robot_camera import TrackerCamera
    from mobipulator.hardware.robot_link import ClockedSensor
    from mobipulator.perception.layout import load_layout
    from mobipulator.perception.sources import open_source
    from mobipulator.perception.tracker import Tracker, TrackOptions

    layout = load_layout(args.layout)
    tracker = Tracker(layout, TrackOptions(detector=args.detector))
    source = open_source(device=args.device)
    feed = ClockedSensor(scenario.sensing.position_noise_m, scenario.sensing.angle_noise_rad)
    name = f"/dev/video{args.device}"
    camera = TrackerCamera(source, tracker, feed, name, args.camera_delay).start()
    return feed, camera.close


def _target(args: argparse.Namespace) -> tuple[Scenario, Plan | None]:
    """The scenario (a TOML), or a plan JSON and the scenario of ``--scenario`` for its desk."""
    from mobipulator.scenario import check_plan_robot
    from mobipulator.schedule import load_plan

    path = Path(args.target)
    if path.suffix.lower() == ".json":
        plan = load_plan(path)
        sc = scenario_arg(args.scenario)
        check_plan_robot(sc, plan.robot, str(path))
        return sc, plan
    if args.scenario is not None:
        raise InvalidValueError(
            "--scenario", args.scenario, "only with a plan JSON (a scenario has its own desk)"
        )
    return scenario_arg(args.target), None


@dataclass(frozen=True)
class _RunInputs:
    """What ``robot run-closed`` runs, checked before the camera and the port open (opening
    resets an Uno): the run log's format (``log_format``), the link's arguments (its frame log
    is ``--frame-log``), the scenario, the plan to track first (or None), the servo calibration
    and the windows."""

    log_kind: str | None
    link_args: argparse.Namespace
    scenario: Scenario
    plan: Plan | None
    calibration: Calibration
    window: WindowOptions


def _window_options(args: argparse.Namespace) -> WindowOptions:
    """The windows of ``--window-s`` and ``--watchdog-ms`` (a value out of range names its
    flag)."""
    from mobipulator.hardware.robot_link import WindowOptions

    try:
        return WindowOptions(
            control_step_s=args.window_s, watchdog_ms=args.watchdog_ms, stop_band_us=stop_band(args)
        )
    except InvalidValueError as exc:
        flag = {"control_step_s": "--window-s", "watchdog_ms": "--watchdog-ms"}
        raise InvalidValueError(flag.get(exc.field, exc.field), exc.value, exc.accepted) from None


def _checked_inputs(args: argparse.Namespace) -> _RunInputs:
    """Every flag and file checked, nothing opened yet (:class:`InvalidValueError`: exit 2)."""
    log_kind = log_format(args)
    # The link's frame log is --frame-log here (--log is the run's).
    link_args = argparse.Namespace(**{**vars(args), "log": args.frame_log})
    if args.frame_log:
        check_output_file(args.frame_log, "--frame-log")
    if args.device < 0:
        raise InvalidValueError("--device", args.device, "a V4L2 device number >= 0")
    scenario, plan = _target(args)
    calibration = calibration_from_args(args)
    stop_pulses(args, calibration)
    window = _window_options(args)
    if plan is not None:
        from mobipulator.hardware.driver import plan_to_wire_segments

        plan_to_wire_segments(plan, calibration)  # a speed beyond the calibration: exit 2
    if not Path(args.layout).is_file():
        raise InvalidValueError("--layout", args.layout, "an existing camera layout TOML")
    return _RunInputs(log_kind, link_args, scenario, plan, calibration, window)


def cmd_robot_run_closed(args: argparse.Namespace) -> int:
    from mobipulator.hardware.robot_link import RunLog, run_robot_closed_loop

    run = _checked_inputs(args)
    scenario, plan = run.scenario, run.plan
    sensor, close_camera = open_camera(args, scenario)
    outcome = None
    log = RunLog.open(args.log) if run.log_kind == "jsonl" else None
    recorder = open_recorder(args, scenario, None, mode="closed", physics_name="robot", robot=True)
    if args.log_images and recorder is not None:
        record_host_images(recorder, sensor)
    try:
        with connected(run.link_args) as link:
            outcome = run_robot_closed_loop(
                scenario,
                link,
                run.calibration,
                sensor,
                window=run.window,
                plan=plan,
                camera_timeout_s=args.camera_wait,
                log=log,
                goal_from_plan=plan is not None,
                observer=recorder,
                time_limit_s=args.time_limit,
            )
    except KeyboardInterrupt:
        print("mobipulator robot run-closed: interrupted; STOP confirmed", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (HardwareError, ProtocolError) as exc:
        print(f"mobipulator robot run-closed: error: {exc}", file=sys.stderr)
        return EXIT_PROBLEM
    finally:
        close_camera()
        if log is not None:
            log.close()
        if recorder is not None and outcome is None:
            recorder.close()
    if recorder is not None:
        recorder.finish(outcome.result, outcome.result.time_s, {"scenario": scenario.name})
        recorder.close(outcome.result)
    return _report(args, outcome, scenario, run.window)


def _report(
    args: argparse.Namespace, outcome: RobotRunOutcome, scenario: Scenario, window: WindowOptions
) -> int:
    """Print the run's result (``--json``: as JSON) and return the exit status."""
    from mobipulator.cli.run import print_run
    from mobipulator.control.result import RunStatus

    result = outcome.result
    st = outcome.stop_status
    if args.json:
        doc = result.to_dict()
        doc["scenario"] = scenario.name
        doc["robot"] = {
            "windows": outcome.windows,
            "restarts": outcome.restarts,
            "saturated": outcome.saturated,
            "two_deep": outcome.deep_windows,
            "window_s": window.control_step_s,
            "stop_confirmed": True,
            "stop_pulses_us": list(st.pulse_us),
        }
        print(json_text(doc, indent=2))
    else:
        print_run(result)
        print(
            f"  {outcome.windows} windows of {window.control_step_s:g} s "
            f"({outcome.restarts} after the queue ran empty); stopped, pulses "
            f"{', '.join(str(x) for x in st.pulse_us)} us (STOP confirmed)"
        )
        if args.log:
            print(f"run log: {args.log}")
    return EXIT_OK if result.status is RunStatus.EXACT else EXIT_PROBLEM


def register_run_closed(rs: Any) -> None:
    """Add ``run-closed`` to the ``robot`` sub-commands."""
    rc = rs.add_parser(
        "run-closed",
        help="bring the sheet to its goal on the robot, closed loop through a camera",
        description="Run the closed loop of `mobipulator run` on the robot: the camera "
        "(--device, tracked with --layout) gives the start and the measurements; the wheel "
        "speeds go out through the servo calibration in windows of --window-s, each queued "
        "behind the running one, so a correction acts within one window and a silent host "
        "stops the wheels within one (two of each once the host was late: two windows are "
        "then kept queued). STOP is confirmed however the run ends (end, error, "
        "camera lost, board reset, Ctrl-C). Exit 0 when the sheet ends within the scenario's "
        "tolerance as the camera sees it, 1 otherwise or on a failure, 2 bad input, 130 "
        "interrupted.",
    )
    _add_run_arguments(rc)
    _add_record_arguments(rc)
    _add_timing_arguments(rc)
    rc.add_argument("--json", action="store_true", help="print the result as JSON")
    add_stop_band(rc)
    add_log_flags(rc, log=False)
    rc.set_defaults(handler=cmd_robot_run_closed)


def _add_run_arguments(rc: argparse.ArgumentParser) -> None:
    """What runs, on which robot, and the camera that watches it."""
    rc.add_argument(
        "target",
        metavar="plan-or-scenario",
        help="scenario TOML (desk, goal, tolerance; 'default'), or a plan JSON tracked first "
        "(its goal: where it takes the sheet from the start the camera sees)",
    )
    rc.add_argument("--port", required=True, help="serial port, e.g. /dev/ttyACM0")
    rc.add_argument(
        "--ready-timeout",
        type=READY_TIMEOUT,
        default=3.0,
        metavar="S",
        help="how long to wait for the board's READY banner, s (default 3)",
    )
    rc.add_argument(
        "--calibration", metavar="TOML", help="servo calibration (default: the nominal one)"
    )
    rc.add_argument(
        "--layout", required=True, metavar="TOML", help="camera layout (docs/camera.md)"
    )
    rc.add_argument("--device", type=int, required=True, metavar="N", help="camera /dev/videoN")
    rc.add_argument(
        "--detector",
        choices=("opencv", "apriltag"),
        default="opencv",
        help="tag detector (default opencv)",
    )
    rc.add_argument(
        "--scenario",
        metavar="TOML",
        default=None,
        help="with a plan JSON: the scenario whose desk, obstacles and tolerance apply "
        "(default: the default scenario)",
    )


def _add_record_arguments(rc: argparse.ArgumentParser) -> None:
    """The run's log and the link's frame log."""
    rc.add_argument(
        "--log",
        metavar="FILE.mcap|FILE.jsonl",
        help="record the run: .mcap as it goes, for Foxglove, Rerun and `mobipulator log` "
        "(docs/logs.md); .jsonl the JSON-lines log of commands, measurements, estimates, events",
    )
    rc.add_argument("--frame-log", dest="frame_log", metavar="JSONL", help="log every link frame")


def _add_timing_arguments(rc: argparse.ArgumentParser) -> None:
    """The windows, the board's watchdog, the camera's waits and the real-time limit."""
    rc.add_argument(
        "--window-s",
        type=number_arg("seconds in [0.02, 1]", low=0.0, high=1.0),
        default=0.1,
        metavar="S",
        help="one window of pulses: the executor's control step on the robot, s (default 0.1)",
    )
    rc.add_argument(
        "--watchdog-ms",
        type=int,
        default=250,
        help="link watchdog timeout on the board, ms; more than one window (default 250)",
    )
    rc.add_argument(
        "--camera-wait",
        type=number_arg("seconds in (0, 60]", high=60.0),
        default=3.0,
        metavar="S",
        help="how long to wait for a frame showing the robot and the sheet, s (default 3)",
    )
    rc.add_argument(
        "--camera-delay",
        type=number_arg("seconds in [0, 1]", low=-1e-12, high=1.0),
        default=0.0,
        metavar="S",
        help="the camera's own delay from exposure to frame, s: frames are stamped that much "
        "before they are read (default 0; a USB webcam: some tens of ms)",
    )
    rc.add_argument(
        "--time-limit",
        type=number_arg("seconds in (0, 86400]", high=86400.0),
        default=None,
        metavar="S",
        help="real-time limit of the whole run, s: past it the run is called off and STOP "
        "confirmed, exit 1 (default 600, or 3x the executor's world-time limit plus a minute "
        "if that is longer)",
    )
