"""Sub-commands that talk to the robot: ``calibrate`` and ``robot run|stop|status|jog|set-stop``,
and ``robot sim``, the virtual robot to run them against.

Exit status: 0 success; 1 the robot or link failed (the message says whether STOP was confirmed);
2 bad input (a malformed file, a flag out of range); 130 interrupted (after STOP was confirmed).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO

from mobipulator.atomic import atomic_path, check_output_file
from mobipulator.cli.common import EXIT_INTERRUPTED, EXIT_OK, EXIT_PROBLEM, number_arg, plot_path
from mobipulator.cli.robot_common import (
    READY_TIMEOUT,
    add_stop_band,
    calibration_from_args,
    check_log,
    connected,
    stop_band,
    stop_pulses,
)
from mobipulator.errors import HardwareError, InvalidValueError, ProtocolError
from mobipulator.hardware import protocol as p
from mobipulator.hardware.calibration import (
    WHEELS,
    Calibration,
    load_calibration,
    nominal_calibration,
    save_calibration,
)
from mobipulator.hardware.calibration_fit import (
    CalibrationFit,
    Measurement,
    fit_calibration,
    read_measurements_csv,
    write_measurements_csv,
)
from mobipulator.hardware.calibration_procedure import (
    CalibrationAborted,
    ProcedureSettings,
    run_calibration_procedure,
)
from mobipulator.hardware.driver import (
    JOG_MAX_S,
    DriveStatus,
    RunProgress,
    RunSettings,
    check_stop_pulses,
    jog_wheel,
    run_plan,
    stop_and_confirm,
    store_stop_pulses,
)
from mobipulator.hardware.link_pulse_output import LinkPulseOutput
from mobipulator.progress import ProgressBar


class TextProgressBar:
    """A run's progress on the shared bar (mobipulator.progress):
    ``robot [#####.....]  52% segment 3/7 carry  1.2/2.4 s``."""

    def __init__(self, stream: TextIO | None = None, width: int = 30) -> None:
        self.bar = ProgressBar(1, "robot", stream=stream, width=width, interval=0.0)

    def __call__(self, pr: RunProgress) -> None:
        seg = f"{pr.segment + 1}/{pr.segments}" if pr.segment >= 0 else f"0/{pr.segments}"
        self.bar.show(
            pr.fraction,
            f"segment {seg} {pr.label[:16]:16s} {pr.elapsed_s:6.1f}/{pr.total_s:.1f} s",
        )

    def close(self) -> None:
        self.bar.close()


def _int_list(text: str, name: str, count: int | None = None) -> list[int]:
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        raise InvalidValueError(name, text, "comma-separated integers") from None
    if count is not None and len(values) != count:
        raise InvalidValueError(name, text, f"{count} comma-separated integers")
    return values


def _float_list(text: str, name: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise InvalidValueError(name, text, "comma-separated numbers") from None


def _mounting(text: str) -> dict[int, int]:
    signs = _int_list(text, "--mounting", 4)
    if any(s not in (1, -1) for s in signs):
        raise InvalidValueError("--mounting", text, "four signs 1 or -1, wheels 1..4")
    return dict(zip(WHEELS, signs, strict=True))


def _problem(command: str, exc: Exception) -> int:
    print(f"mobipulator {command}: error: {exc}", file=sys.stderr)
    return EXIT_PROBLEM


def _print_fit(fit: CalibrationFit, out: Callable[[str], None]) -> None:
    out(fit.report())
    worst = max(fit.rms_rad_s().values())
    out(f"largest RMS residual: {worst:.4f} rad/s (measured minus fitted wheel speed)")


# --------------------------------------------------------------------------- calibrate


def _say(message: str) -> None:
    print(message, file=sys.stderr)


def _stop_state(output: LinkPulseOutput | None, watchdog_ms: int) -> str:
    """What the calibration dialog left the servos doing, for its last message."""
    if output is None or not output.driven:
        return "no servo was driven"
    if output.confirmed is not None:
        return "every servo at its stop pulse (STOP confirmed)"
    return (
        f"STOP not confirmed: the board's link watchdog stops every servo within {watchdog_ms} ms"
    )


def cmd_calibrate(
    args: argparse.Namespace,
    *,
    ask: Callable[[str], str] = input,
    clock: Callable[[], float] = time.monotonic,
    say: Callable[[str], None] = _say,
) -> int:
    """``mobipulator calibrate``: the interactive dialog (``--port``) or a fit of ``--from-csv``.

    ``ask``, ``clock`` and ``say`` are the person's side of the dialog (see
    ``calibration_procedure``): the terminal and the monotonic clock by default; a test gives a
    simulated operator and the simulator's clock.
    """
    mounting = _mounting(args.mounting)
    # Every output is checked before the dialog starts or the fit runs.
    check_output_file(args.output, "--output")
    if args.plot:
        check_output_file(args.plot, "--plot")
    if args.save_measurements:
        check_output_file(args.save_measurements, "--save-measurements")
    check_log(args)
    if args.from_csv:
        measurements: Sequence[Measurement] = read_measurements_csv(args.from_csv)
        fit = fit_calibration(
            measurements, mounting_signs=mounting, source=f"fit of {args.from_csv}"
        )
    else:
        settings = _procedure_settings(args)
        say(
            "Lift the robot so that no wheel touches anything. Put a mark on each wheel and a "
            "pointer on the chassis.\nAnswer s (still), f (forward: the top of the wheel moves "
            "towards the robot's front) or b (backward); q quits."
        )
        output: LinkPulseOutput | None = None
        try:
            with connected(args) as link, link.keepalive() as check:
                link.ack(p.SetWatchdog(args.watchdog_ms))
                output = LinkPulseOutput(link, check)
                # Ends with every servo at its stop pulse, STOP confirmed, however it ends.
                result = run_calibration_procedure(output, settings, ask=ask, clock=clock, say=say)
                if result.fit is not None and not args.no_store:
                    stops = [int(x) for x in result.fit.calibration.stop_pulses_us]
                    store_stop_pulses(link, stops, stop_band(args))
                    say(
                        f"stop pulses {', '.join(map(str, stops))} us kept in the board's EEPROM: "
                        "it outputs them from its first servo frame after any reset"
                    )
        except (CalibrationAborted, KeyboardInterrupt) as exc:
            why = str(exc) if isinstance(exc, CalibrationAborted) else "interrupted"
            say(
                f"mobipulator calibrate: {why}; {_stop_state(output, args.watchdog_ms)}; "
                "nothing written"
            )
            return EXIT_INTERRUPTED
        except (HardwareError, ProtocolError) as exc:
            say(f"mobipulator calibrate: {_stop_state(output, args.watchdog_ms)}")
            return _problem("calibrate", exc)
        if args.save_measurements:
            write_measurements_csv(result.measurements, args.save_measurements)
            print(f"measurements written to {args.save_measurements}", file=sys.stderr)
        if result.fit is None:  # pragma: no cover - all four wheels are required above
            return EXIT_PROBLEM
        fit = result.fit
        measurements = result.measurements
    _print_fit(fit, print)
    _write_calibration(args, fit.calibration, measurements)
    return EXIT_OK


def _procedure_settings(args: argparse.Namespace) -> ProcedureSettings:
    """The dialog's settings from ``calibrate``'s flags (each checked, named on error)."""
    low, high = _int_list(args.search_range_us, "--search-range-us", 2)
    return ProcedureSettings(
        search_low_us=low,
        search_high_us=high,
        offsets_us=_float_list(args.offsets_us, "--offsets-us"),
        angles_deg=_float_list(args.angles_deg, "--angles-deg"),
        repeats=args.repeats,
    )


def _write_calibration(
    args: argparse.Namespace, calibration: Calibration, measured: Sequence[Measurement]
) -> None:
    """Write ``--output`` (and ``--plot`` of ``measured``) and say so.

    The calibration and its plot are moved into place together, after the plot (the slow
    part) is complete: a Ctrl-C or SIGTERM while it renders leaves both old files as they were.
    """
    with contextlib.ExitStack() as outputs:
        save_calibration(calibration, outputs.enter_context(atomic_path(args.output)))
        if args.plot:
            from mobipulator.viz.calibration_plot import plot_calibration

            plot_calibration(calibration, measured, outputs.enter_context(atomic_path(args.plot)))
    print(f"calibration written to {args.output}")
    if args.plot:
        print(f"curves plotted to {args.plot}")


# --------------------------------------------------------------------------- robot


def cmd_robot_run(args: argparse.Namespace) -> int:
    from mobipulator.hardware.driver import plan_to_wire_segments
    from mobipulator.schedule import load_plan

    # --log FILE.mcap: the run's MCAP log (frames included); any other name: the frame log.
    mcap = bool(args.log) and Path(args.log).suffix.lower() == ".mcap"
    if mcap:
        from mobipulator.cli.log_flags import log_format

        log_format(args)
    else:
        check_log(args)
        if args.scenario is not None:
            raise InvalidValueError("--scenario", args.scenario, "only with --log FILE.mcap")
    plan = load_plan(args.plan)
    calibration = calibration_from_args(args)
    settings = RunSettings(
        window=args.window, watchdog_ms=args.watchdog_ms, stop_band_us=stop_band(args)
    )
    # Refuse an out-of-range plan or stop pulse before opening the port (it resets a real Uno).
    plan_to_wire_segments(plan, calibration)
    stop_pulses(args, calibration)
    run_log = _open_plan_run_log(args, plan, calibration) if mcap else None
    link_args = argparse.Namespace(**{**vars(args), "log": None}) if mcap else args
    bar = TextProgressBar() if not args.no_progress else None
    result = None
    try:
        with connected(link_args, run_log.frames if run_log else None) as link:
            try:
                result = run_plan(
                    link,
                    plan,
                    calibration,
                    settings=settings,
                    progress=bar,
                    on_segment=run_log.on_segment if run_log else None,
                )
            finally:
                if bar is not None:
                    bar.close()
    except (HardwareError, ProtocolError) as exc:
        if run_log is not None:
            run_log.finish({"status": "failed", "reason": str(exc), "plan": str(args.plan)})
        return _problem("robot run", exc)
    finally:
        if run_log is not None and result is None:
            run_log.close()  # interrupted before the run: the summary, no outcome
    st = result.final_status
    print(
        f"{result.status}: {result.started} of {result.wire_segments} segments run; stopped "
        f"(pulses {', '.join(str(x) for x in st.pulse_us)} us; link frames ok {st.frames_ok}, "
        f"bad {st.frames_bad})"
    )
    if run_log is not None:
        run_log.finish_run(result, str(args.plan))
        print(f"run log: {args.log}")
    elif args.log:
        print(f"frame log: {args.log}")
    return EXIT_OK if result.status is DriveStatus.COMPLETED else EXIT_INTERRUPTED


def _open_plan_run_log(args: argparse.Namespace, plan: Any, calibration: Any) -> Any:
    """The MCAP log of ``robot run --log FILE.mcap`` (:mod:`mobipulator.logs.plan_run`)."""
    from mobipulator.cli.common import scenario_arg
    from mobipulator.logs.plan_run import PlanRunLog
    from mobipulator.scenario import check_plan_robot

    scenario = scenario_arg(args.scenario)
    check_plan_robot(scenario, plan.robot, str(args.plan))
    return PlanRunLog(args.log, scenario, plan, calibration)


def cmd_robot_stop(args: argparse.Namespace) -> int:
    calibration = calibration_from_args(args) if args.calibration else nominal_calibration()
    stops = stop_pulses(args, calibration)
    try:
        with connected(args) as link:
            st = stop_and_confirm(link, stops)
    except (HardwareError, ProtocolError) as exc:
        return _problem("robot stop", exc)
    print(f"stopped: every servo at its stop pulse ({', '.join(map(str, st.pulse_us))} us)")
    return EXIT_OK


def format_status(hello: p.HelloReply | None, st: p.Status) -> str:
    """Human-readable STATUS_REPLY (and HELLO) for ``robot status``."""
    state = {0: "idle", 1: "running", 2: "start pending"}.get(st.state, str(st.state))
    flags = [
        name
        for bit, name in (
            (p.FLAG_WATCHDOG_TRIPPED, "watchdog tripped"),
            (p.FLAG_QUEUE_UNDERRUN, "queue ran empty"),
            (p.FLAG_WATCHDOG_ARMED, "watchdog armed"),
        )
        if st.flags & bit
    ]
    if st.outputs_off:
        flags.append("outputs off (no stop pulses since the reset)")
    if st.stops_from_eeprom:
        flags.append("stop pulses from EEPROM")
    lines = []
    if hello is not None:
        lines.append(
            f"protocol {hello.protocol_version}, firmware {hello.firmware_version}, "
            f"{hello.channels} channels, queue capacity {hello.queue_capacity}, reset cause "
            f"0x{hello.reset_cause:02X} ({p.reset_cause_text(hello.reset_cause)}), stop-pulse "
            f"band {hello.stop_min_us}..{hello.stop_max_us} us"
        )
    lines += [
        f"state: {state}; flags: {', '.join(flags) or 'none'}",
        f"queue: {st.queue_depth} waiting, {st.queue_free} free; segment seq "
        f"{'none' if st.seq == p.NO_SEQ else st.seq}",
        "pulses: none (outputs off until stop pulses are set)"
        if st.outputs_off
        else f"pulses: {', '.join(map(str, st.pulse_us))} us (wheels 1..4)",
        f"firmware time: {st.time_ms / 1000:.3f} s; watchdog {st.watchdog_ms} ms",
        f"frames: {st.frames_ok} ok, {st.frames_bad} bad, {st.tx_dropped} replies dropped",
    ]
    return "\n".join(lines)


def cmd_robot_status(args: argparse.Namespace) -> int:
    try:
        with connected(args) as link:
            st = link.status()
            print(format_status(link.hello, st))
    except (HardwareError, ProtocolError) as exc:
        return _problem("robot status", exc)
    return EXIT_OK


def cmd_robot_jog(args: argparse.Namespace) -> int:
    from mobipulator.hardware.calibration import wheel_speeds_to_pulses

    calibration = (
        calibration_from_args(args) if args.calibration or args.speed is not None else None
    )
    stops = stop_pulses(args, calibration or nominal_calibration())
    if args.wheel not in WHEELS:
        raise InvalidValueError("--wheel", args.wheel, "1, 2, 3 or 4")
    if args.pulse_us is not None:
        pulse = args.pulse_us
        what = f"{pulse} us"
    else:
        speeds = [0.0, 0.0, 0.0, 0.0]
        speeds[args.wheel - 1] = args.speed
        assert calibration is not None
        pulse = int(wheel_speeds_to_pulses(calibration, [speeds])[0][args.wheel - 1])
        what = f"{args.speed:g} rad/s ({pulse} us)"
    if not 0 < args.duration <= JOG_MAX_S:
        raise InvalidValueError("--for", args.duration, f"a time in (0, {JOG_MAX_S:g}] s")
    names = {1: "front-left", 2: "front-right", 3: "rear-left", 4: "rear-right"}
    try:
        with connected(args) as link:
            print(
                f"wheel {args.wheel} ({names[args.wheel]}) at {what} for {args.duration:g} s; "
                "the others at their stop pulses",
                file=sys.stderr,
            )
            result = jog_wheel(link, args.wheel, pulse, args.duration, stops, band=stop_band(args))
    except (HardwareError, ProtocolError) as exc:
        return _problem("robot jog", exc)
    st = result.final_status
    print(
        f"{'interrupted' if result.interrupted else 'done'}: wheel {args.wheel} at {what}; "
        f"stopped (pulses {', '.join(map(str, st.pulse_us))} us)"
    )
    return EXIT_INTERRUPTED if result.interrupted else EXIT_OK


def cmd_robot_set_stop(args: argparse.Namespace) -> int:
    if args.pulses is not None:
        stops = _int_list(args.pulses, "--pulses", 4)
        source = "--pulses"
    else:
        calibration = load_calibration(args.calibration)
        stops = [int(x) for x in calibration.stop_pulses_us]
        source = str(args.calibration)
    stops = list(check_stop_pulses(stops, stop_band(args), source=source))
    try:
        with connected(args) as link:
            st = store_stop_pulses(link, stops, stop_band(args), source)
    except (HardwareError, ProtocolError) as exc:
        return _problem("robot set-stop", exc)
    print(
        f"stop pulses {', '.join(map(str, st.pulse_us))} us set and kept in the board's EEPROM "
        "(used from the first servo frame after every reset)"
    )
    return EXIT_OK


def cmd_robot_sim(args: argparse.Namespace) -> int:
    import signal
    import threading

    from mobipulator.hardware.virtual_robot import (
        ServoModelSettings,
        VirtualRobotOptions,
        fault_list,
        parse_four,
        run_virtual_robot,
    )

    if args.trace is not None:
        check_output_file(args.trace, "--trace")
    servos = ServoModelSettings(
        gains=parse_four(args.servo_gains, "--servo-gains"),
        stops_us=parse_four(args.servo_stops, "--servo-stops"),
    )
    options = VirtualRobotOptions(
        build_dir=args.build_dir,
        faults=fault_list(
            [
                ("reset", args.reset_after),
                ("cut-link", args.cut_link_after),
                ("brownout", args.brownout_after),
                ("garbage", args.garbage_after),
            ]
        ),
        servos=servos,
        eeprom_path=args.eeprom,
        trace_path=args.trace,
    )
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        run_virtual_robot(options, sys.stdout, stop)
    except HardwareError as exc:
        return _problem("robot sim", exc)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    print("virtual robot stopped", file=sys.stderr)
    return EXIT_OK


# --------------------------------------------------------------------------- registration


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a time >= 0 s")
    return v


def _add_port(parser: argparse.ArgumentParser, required: bool = True) -> None:
    parser.add_argument("--port", required=required, help="serial port, e.g. /dev/ttyACM0")
    parser.add_argument(
        "--ready-timeout",
        type=READY_TIMEOUT,
        default=3.0,
        metavar="S",
        help="seconds to wait for the firmware's READY banner after opening (default 3)",
    )


def register(sub: Any) -> None:
    """The commands ``calibrate`` and ``robot ACTION`` (one function below per subcommand)."""
    _register_calibrate(sub)
    r = sub.add_parser("robot", help="drive the real robot over its serial link")
    rs = r.add_subparsers(dest="robot_command", metavar="ACTION")
    rs.required = True
    _register_run(rs)
    _register_stop(rs)
    _register_status(rs)
    _register_jog(rs)
    _register_set_stop(rs)
    _register_sim(rs)
    from mobipulator.cli.robot_closed import register_run_closed

    register_run_closed(rs)


def _register_calibrate(sub: Any) -> None:
    """``mobipulator calibrate``: interactive (--port) or offline (--from-csv)."""
    c = sub.add_parser(
        "calibrate",
        help="calibrate the four servos (interactive with --port, or fit --from-csv)",
        description="Find each servo's stop pulse and fit its speed curves. Interactive: "
        "prompts while the robot drives one wheel at a time (--port). Offline: fit timed "
        "rotations from a CSV (--from-csv). Format of both files: docs/calibration.md.",
    )
    src = c.add_mutually_exclusive_group(required=True)
    src.add_argument("--port", help="serial port of the robot (interactive calibration)")
    src.add_argument("--from-csv", metavar="CSV", help="fit measurements from this CSV")
    c.add_argument("-o", "--output", required=True, help="calibration TOML to write")
    c.add_argument(
        "--plot",
        type=plot_path,
        metavar="PNG",
        help="plot the fitted curves and measurements (.png, .svg or .pdf)",
    )
    c.add_argument(
        "--mounting",
        default="1,-1,1,-1",
        help="mounting signs of wheels 1..4 for --from-csv "
        "(default 1,-1,1,-1: right side mirrored); the dialog measures them",
    )
    c.add_argument(
        "--ready-timeout",
        type=READY_TIMEOUT,
        default=3.0,
        metavar="S",
        help="seconds to wait for the READY banner (default 3)",
    )
    c.add_argument(
        "--search-range-us",
        default="1300,1700",
        help="pulse range in which to seek the stop pulse (default 1300,1700)",
    )
    c.add_argument(
        "--offsets-us",
        default="15,30,50,80,120,200",
        help="offsets from the stop pulse to time, us (default 15,30,50,80,120,200)",
    )
    c.add_argument(
        "--angles-deg",
        default="360",
        help="rotation angles to time at each offset (default 360; e.g. 90,180,360 "
        "with a protractor disc)",
    )
    c.add_argument("--repeats", type=int, default=2, help="timings per offset and angle")
    c.add_argument(
        "--watchdog-ms",
        type=int,
        default=500,
        help="link watchdog during the dialog, ms (default 500)",
    )
    c.add_argument(
        "--save-measurements",
        metavar="CSV",
        help="also write the dialog's raw measurements to this CSV",
    )
    c.add_argument("--log", metavar="JSONL", help="write every frame to this JSON-lines log")
    c.add_argument(
        "--no-store",
        action="store_true",
        help="do not keep the found stop pulses in the board's EEPROM (kept by default)",
    )
    add_stop_band(c)
    c.set_defaults(handler=cmd_calibrate)


def _register_run(rs: Any) -> None:
    """``robot run PLAN``: stream a plan to the robot."""
    run = rs.add_parser(
        "run",
        help="run a plan JSON on the robot",
        description="Stream a plan to the robot; Ctrl-C stops it.",
    )
    run.add_argument("plan", help="plan JSON (format: docs/plan-format.md)")
    _add_port(run)
    run.add_argument(
        "--calibration", metavar="TOML", help="servo calibration (default: the nominal one)"
    )
    run.add_argument(
        "--log",
        metavar="FILE.mcap|JSONL",
        help="FILE.mcap: record the run as MCAP (every link frame, the commanded wheel speeds, "
        "the plan, the outcome; host clock: docs/logs.md); any other name: every frame as "
        "JSON lines",
    )
    run.add_argument(
        "--scenario",
        metavar="TOML",
        default=None,
        help="with --log FILE.mcap: the scenario whose desk and start the plan is drawn from "
        "(default: the default scenario)",
    )
    run.add_argument("--window", type=int, default=8, help="segments queued ahead (default 8)")
    run.add_argument(
        "--watchdog-ms",
        type=int,
        default=250,
        help="link watchdog timeout on the board, ms (default 250)",
    )
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_stop_band(run)
    run.set_defaults(handler=cmd_robot_run)


def _register_stop(rs: Any) -> None:
    """``robot stop``: stop every servo and confirm it."""
    stop = rs.add_parser("stop", help="stop every servo and confirm it")
    _add_port(stop)
    stop.add_argument("--calibration", metavar="TOML", help="take the stop pulses from here")
    stop.add_argument("--log", metavar="JSONL", help="write every frame to this log")
    add_stop_band(stop)
    stop.set_defaults(handler=cmd_robot_stop)


def _register_status(rs: Any) -> None:
    """``robot status``: the firmware's version and the board's status."""
    status = rs.add_parser("status", help="print the firmware version and the board's status")
    _add_port(status)
    status.add_argument("--log", metavar="JSONL", help="write every frame to this log")
    status.set_defaults(handler=cmd_robot_status)


def _register_jog(rs: Any) -> None:
    """``robot jog``: turn one wheel for a few seconds."""
    jog = rs.add_parser(
        "jog",
        help="turn one wheel for a few seconds (check wiring and direction)",
        description="Turn one wheel at a wheel speed (through the calibration) or a raw pulse "
        "width, the others at their stop pulses; then STOP, confirmed. Lift the robot first.",
    )
    _add_port(jog)
    jog.add_argument("--wheel", type=int, required=True, help="wheel 1..4 (KINEMATICS.md)")
    how = jog.add_mutually_exclusive_group(required=True)
    how.add_argument(
        "--speed",
        type=number_arg("a finite wheel speed in rad/s", low=-math.inf),
        metavar="W",
        help="wheel speed, rad/s (forward > 0)",
    )
    how.add_argument("--pulse-us", type=int, metavar="P", help="raw pulse width, us")
    jog.add_argument(
        "--for",
        dest="duration",
        type=number_arg(f"seconds in (0, {JOG_MAX_S:g}]", high=JOG_MAX_S),
        default=2.0,
        metavar="S",
        help=f"seconds (default 2, at most {JOG_MAX_S:g})",
    )
    jog.add_argument(
        "--calibration", metavar="TOML", help="servo calibration (default: the nominal one)"
    )
    jog.add_argument("--log", metavar="JSONL", help="write every frame to this log")
    add_stop_band(jog)
    jog.set_defaults(handler=cmd_robot_jog)


def _register_set_stop(rs: Any) -> None:
    """``robot set-stop``: stop pulses kept in the board's EEPROM."""
    ss = rs.add_parser(
        "set-stop",
        help="keep stop pulses in the board's EEPROM (used after every reset)",
        description="Set the four stop pulses and keep them in the board's EEPROM (with a CRC "
        "and a layout version), so that after any reset (power-on, port open, brown-out) the "
        "board outputs them from its first servo frame. Without a record it outputs no pulse "
        "until the host sends stop pulses.",
    )
    _add_port(ss)
    src2 = ss.add_mutually_exclusive_group(required=True)
    src2.add_argument("--calibration", metavar="TOML", help="take the stop pulses from here")
    src2.add_argument("--pulses", metavar="P1,P2,P3,P4", help="the four stop pulses, us")
    ss.add_argument("--log", metavar="JSONL", help="write every frame to this log")
    add_stop_band(ss)
    ss.set_defaults(handler=cmd_robot_set_stop)


def _register_sim(rs: Any) -> None:
    """``robot sim``: the firmware in a simulator behind a pseudo-terminal."""
    from mobipulator.hardware.virtual_robot import DEFAULT_GAINS, DEFAULT_STOPS

    sim = rs.add_parser(
        "sim",
        help="a virtual robot: the firmware in a simulator behind a pseudo-terminal",
        description="Run the real firmware in libsimavr behind a pseudo-terminal until "
        "interrupted; prints 'port: PATH' first, then the model wheels' speeds and turns. "
        "Every robot command and calibrate --port work against PATH. Fault times count from "
        "the client's first START or SET_PULSES after it opened the port, once per opening.",
    )
    sim.add_argument(
        "--reset-after", type=_seconds, metavar="S", help="reset the board (reset button)"
    )
    sim.add_argument(
        "--cut-link-after",
        type=_seconds,
        metavar="S",
        help="cut the serial link (both ways) until the client closes the port",
    )
    sim.add_argument(
        "--brownout-after", type=_seconds, metavar="S", help="reset by a brown-out (MCUSR BORF)"
    )
    sim.add_argument(
        "--garbage-after",
        type=_seconds,
        metavar="S",
        help="line noise: 48 random bytes each way (the protocol must shrug them off)",
    )
    sim.add_argument(
        "--servo-gains",
        default=",".join(f"{g:g}" for g in DEFAULT_GAINS),
        metavar="G1,G2,G3,G4",
        help="model servo gains, rad/s per us past the dead band; negative = mirrored "
        f"(default {','.join(f'{g:g}' for g in DEFAULT_GAINS)})",
    )
    sim.add_argument(
        "--servo-stops",
        default=",".join(f"{s:g}" for s in DEFAULT_STOPS),
        metavar="S1,S2,S3,S4",
        help="the model servos' true stop pulses, us "
        f"(default {','.join(f'{s:g}' for s in DEFAULT_STOPS)})",
    )
    sim.add_argument(
        "--eeprom", type=Path, metavar="FILE", help="keep the board's EEPROM in this file"
    )
    sim.add_argument(
        "--build-dir",
        type=Path,
        default=None,
        help="where to build the firmware and simulator (default ~/.cache/mobipulator/robot-sim)",
    )
    sim.add_argument(
        "--trace",
        type=Path,
        metavar="JSONL",
        help="write every input the board gets (bytes, resets) and every servo pin edge, with "
        "the simulator's cycle, to this file: the inputs replay the run exactly",
    )
    sim.set_defaults(handler=cmd_robot_sim)
