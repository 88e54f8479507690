"""What the ``mobipulator robot`` commands share: the link's flags and the calibration's.

Used by :mod:`mobipulator.cli.robot` and :mod:`mobipulator.cli.robot_closed`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from mobipulator.atomic import check_output_file
from mobipulator.cli.common import number_arg
from mobipulator.errors import InvalidValueError
from mobipulator.hardware.calibration import Calibration, load_calibration, nominal_calibration
from mobipulator.hardware.driver import DEFAULT_STOP_BAND_US, check_stop_band, check_stop_pulses
from mobipulator.hardware.link import FrameLog, Link, LinkSettings, open_serial_port

#: --ready-timeout: an Uno's bootloader takes about 2 s; a minute covers any USB adapter.
READY_TIMEOUT = number_arg("seconds in (0, 60]", high=60.0)


def check_log(args: argparse.Namespace) -> None:
    """Refuse an unwritable ``--log`` before the port is opened (opening resets an Uno)."""
    if getattr(args, "log", None):
        if Path(args.log).suffix.lower() == ".mcap":
            raise InvalidValueError(
                "--log",
                args.log,
                "a JSON-lines frame log (an MCAP log of a run: `robot run --log FILE.mcap`, "
                "`robot run-closed --log FILE.mcap`, docs/logs.md)",
            )
        check_output_file(args.log, "--log")


@contextmanager
def connected(args: argparse.Namespace, frame_log: FrameLog | None = None) -> Iterator[Link]:
    """The link on ``--port``, connected; its frames to ``frame_log`` (an MCAP run log's) or
    else to the JSON lines of ``--log``."""
    check_log(args)
    own = frame_log is None and bool(getattr(args, "log", None))
    log = FrameLog.open(args.log) if own else frame_log
    port = open_serial_port(args.port)
    link = Link(port, settings=LinkSettings(ready_timeout_s=args.ready_timeout), log=log)
    try:
        hello = link.connect()
        print(
            f"connected to {args.port}: protocol {hello.protocol_version}, firmware "
            f"{hello.firmware_version}, queue {hello.queue_capacity} segments",
            file=sys.stderr,
        )
        yield link
    finally:
        link.close()
        if own and log is not None:
            log.close()


def calibration_from_args(args: argparse.Namespace) -> Calibration:
    if args.calibration:
        return load_calibration(args.calibration)
    print(
        "no --calibration given: using the nominal Futaba S3004 calibration "
        "(docs/calibration.md); wheel speeds will be approximate",
        file=sys.stderr,
    )
    return nominal_calibration()


def stop_band(args: argparse.Namespace) -> tuple[int, int]:
    return check_stop_band(args.stop_band, "--stop-band")


def stop_pulses(args: argparse.Namespace, calibration: Calibration) -> list[int]:
    """The calibration's stop pulses, refused (exit 2) outside --stop-band before any port opens."""
    stops = [int(x) for x in calibration.stop_pulses_us]
    return list(check_stop_pulses(stops, stop_band(args), source=calibration.source or None))


def stop_band_arg(text: str) -> tuple[int, int]:
    """An argparse type: ``LOW,HIGH`` stop pulses in us, checked like the board checks them."""
    try:
        low, high = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected LOW,HIGH in us") from None
    try:
        return check_stop_band((low, high), "--stop-band")
    except InvalidValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_stop_band(parser: argparse.ArgumentParser) -> None:
    lo, hi = DEFAULT_STOP_BAND_US
    parser.add_argument(
        "--stop-band",
        type=stop_band_arg,
        default=DEFAULT_STOP_BAND_US,
        metavar="LOW,HIGH",
        help=f"stop pulses accepted, us (default {lo},{hi}; the board also refuses any outside "
        "the band it was built with)",
    )
