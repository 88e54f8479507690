"""``--log FILE``, ``--log-images`` and ``--foxglove`` of the commands that run the closed loop.

The suffix of ``--log`` picks the format: ``.mcap`` the MCAP log of :mod:`mobipulator.logs`
(written as the run goes), ``.jsonl`` the JSON-lines run log of
:class:`~mobipulator.hardware.robot_link.RunLog`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from mobipulator.atomic import check_output_file
from mobipulator.errors import InvalidValueError

LOG_SUFFIXES = (".mcap", ".jsonl")


def add_log_flags(p: argparse.ArgumentParser, *, log: bool = True, images: bool = True) -> None:
    """Add ``--log`` (unless the command has its own), ``--log-images`` and ``--foxglove``."""
    if log:
        p.add_argument(
            "--log",
            metavar="FILE.mcap|FILE.jsonl",
            help="record the run: .mcap for Foxglove, Rerun and `mobipulator log`/`view --log` "
            "(poses true and estimated, covariance, wheel speeds, slip, events, plans, written "
            "as the run goes: docs/logs.md); .jsonl the JSON-lines run log",
        )
    if images:
        p.add_argument(
            "--log-images",
            action="store_true",
            help="with --log FILE.mcap: the camera's frames as JPEG (run: with --camera render)",
        )
    p.add_argument(
        "--foxglove",
        action="store_true",
        help="stream the run live to the Foxglove app (foxglove-sdk server on 127.0.0.1; a "
        "simulation is paced to real time)",
    )
    p.add_argument(
        "--foxglove-port",
        type=_port,
        default=8765,
        metavar="PORT",
        help="TCP port of --foxglove on 127.0.0.1 (default 8765; 0: any free port)",
    )


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: a TCP port 0..65535")
    return port


def log_format(args: argparse.Namespace) -> str | None:
    """``"mcap"``, ``"jsonl"`` or None (no ``--log``); checks the flags (bad input: exit 2)."""
    path = getattr(args, "log", None)
    images = getattr(args, "log_images", False)
    if not path:
        if images:
            raise InvalidValueError("--log-images", True, "only with --log FILE.mcap")
        return None
    suffix = Path(path).suffix.lower()
    if suffix not in LOG_SUFFIXES:
        raise InvalidValueError("--log", path, "a file name ending in .mcap or .jsonl")
    check_output_file(path, "--log")
    if suffix == ".mcap" or getattr(args, "foxglove", False):
        from mobipulator.logs import require_logs

        require_logs()
    if images and suffix != ".mcap":
        raise InvalidValueError("--log-images", True, "only with --log FILE.mcap")
    return suffix[1:]


def open_recorder(
    args: argparse.Namespace,
    scenario: Any,
    physics: Any,
    *,
    mode: str,
    physics_name: str,
    robot: bool = False,
) -> Any:
    """The :class:`~mobipulator.logs.recorder.RunRecorder` of ``--log FILE.mcap`` and/or
    ``--foxglove``, or None. ``robot``: stamp with the host's clock (else the world's)."""
    mcap = log_format(args) == "mcap"
    live_wanted = bool(getattr(args, "foxglove", False))
    if not (mcap or live_wanted):
        return None
    from mobipulator.logs.recorder import (
        HostTime,
        McapSink,
        RunRecorder,
        Sink,
        WorldTime,
        run_metadata,
    )

    clock = HostTime() if robot else WorldTime()
    sinks: list[Sink] = []
    if live_wanted:
        from mobipulator.logs.live import FoxgloveLive

        live = FoxgloveLive(args.foxglove_port, pace=not robot)
        print(f"foxglove: streaming on {live.url}", file=sys.stderr)
        sinks.append(live)
    if mcap:
        sinks.append(McapSink(args.log, run_metadata(scenario, mode, physics_name, clock.name)))
    return RunRecorder(sinks, scenario, physics, clock)


def _jpeg(image: Any) -> bytes | None:
    import cv2

    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 80])
    return data.tobytes() if ok else None


def record_images(recorder: Any, sensor: Any) -> None:
    """Log the frames of a rendered camera as JPEG (``--log-images``), at their world time."""

    def frame(t: float, image: Any) -> None:
        data = _jpeg(image)
        if data is not None:
            recorder.image(t, data)

    sensor.on_frame = frame


def record_host_images(recorder: Any, feed: Any) -> None:
    """Log the robot camera's frames as JPEG (``--log-images`` on the robot), stamped with the
    host's clock when they were taken; called from the camera's thread."""

    def frame(taken_s: float, image: Any) -> None:
        data = _jpeg(image)
        if data is not None:
            recorder.host_image(taken_s, data)

    feed.on_image = frame
