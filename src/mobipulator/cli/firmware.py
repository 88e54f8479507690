"""``mobipulator firmware build`` and ``mobipulator firmware flash``."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from mobipulator.atomic import check_output_dir
from mobipulator.cli.common import EXIT_BAD_INPUT, EXIT_OK, EXIT_PROBLEM
from mobipulator.errors import HardwareError, InvalidValueError
from mobipulator.hardware import firmware


def register(subparsers: Any) -> None:
    """Add the ``firmware`` command and its ``build`` and ``flash`` sub-commands."""
    parser = subparsers.add_parser(
        "firmware",
        help="build the Arduino Uno firmware or flash it",
        description="Build the Uno firmware with Debian's avr-gcc and Arduino core, or flash it.",
    )
    sub = parser.add_subparsers(dest="firmware_command", metavar="ACTION")
    sub.required = True

    build = sub.add_parser("build", help="compile the firmware; prints the .hex and memory use")
    build.add_argument(
        "--output-dir",
        type=Path,
        default=None,
        help="build folder (default: firmware/build in the source tree)",
    )
    build.set_defaults(handler=_build)

    flash = sub.add_parser("flash", help="write the firmware to an Uno with avrdude")
    flash.add_argument("--port", required=True, help="serial port of the Uno, e.g. /dev/ttyACM0")
    flash.add_argument(
        "--hex", type=Path, default=None, help="Intel HEX file (default: build the firmware first)"
    )
    flash.add_argument(
        "--output-dir", type=Path, default=None, help="build folder when --hex is not given"
    )
    flash.add_argument(
        "--dry-run", action="store_true", help="print the avrdude command instead of running it"
    )
    flash.set_defaults(handler=_flash)


def _print_build(result: firmware.BuildResult) -> None:
    print(f"hex: {result.hex_path}")
    print(f"elf: {result.elf_path}")
    print(
        f"flash: {result.flash_bytes} of {firmware.FLASH_BYTES} bytes "
        f"({100 * result.flash_bytes / firmware.FLASH_BYTES:.1f}%)"
    )
    print(
        f"ram: {result.ram_bytes} of {firmware.RAM_BYTES} bytes static, "
        f"{result.ram_free_bytes} free for the stack"
    )


def _build(args: argparse.Namespace) -> int:
    if args.output_dir is not None:
        check_output_dir(args.output_dir, "--output-dir")
    try:
        result = firmware.build(args.output_dir)
    except HardwareError as exc:
        print(f"mobipulator firmware build: error: {exc}", file=sys.stderr)
        return EXIT_PROBLEM
    _print_build(result)
    return EXIT_OK


def _flash(args: argparse.Namespace) -> int:
    if args.hex is None and args.output_dir is not None:
        check_output_dir(args.output_dir, "--output-dir")
    try:
        hex_path = args.hex
        if hex_path is None:
            result = firmware.build(args.output_dir)
            _print_build(result)
            hex_path = result.hex_path
        cmd = firmware.flash(args.port, hex_path, dry_run=args.dry_run)
    except InvalidValueError as exc:
        print(f"mobipulator firmware flash: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except HardwareError as exc:
        print(f"mobipulator firmware flash: error: {exc}", file=sys.stderr)
        return EXIT_PROBLEM
    print(shlex.join(cmd) if args.dry_run else f"flashed {hex_path} to {args.port}")
    return EXIT_OK
