"""The ``mobipulator`` command line.

Exit status: 0 success, 1 the run found a problem (a constraint violation, a plan that failed),
2 bad input (a malformed file, a flag out of range).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from mobipulator.cli.common import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_OK, EXIT_PROBLEM
from mobipulator.errors import MobipulatorError

__all__ = ["EXIT_BAD_INPUT", "EXIT_INTERRUPTED", "EXIT_OK", "EXIT_PROBLEM", "build_parser", "main"]

# Each module defines ``register(subparsers)`` adding its sub-commands; a sub-command's handler
# takes the parsed arguments and returns an exit status.
COMMAND_MODULES = [
    "mobipulator.cli.core",
    "mobipulator.cli.firmware",
    "mobipulator.cli.robot",
    "mobipulator.cli.view",
    "mobipulator.cli.plan",
    "mobipulator.cli.campaign",
    "mobipulator.cli.run",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mobipulator",
        description="Model, plan, simulate, see and drive a robot that moves a sheet of paper.",
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def _version() -> str:
    from mobipulator import __version__

    return f"mobipulator {__version__}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args))
    except MobipulatorError as exc:
        print(f"mobipulator {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # output piped into a pager that quit early
        return EXIT_OK
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
