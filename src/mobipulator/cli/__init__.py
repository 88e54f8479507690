"""The ``mobipulator`` command line.

Exit status: 0 success, 1 the run found a problem (a constraint violation, a plan that failed),
2 bad input (a malformed file, a flag out of range).
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import signal
import sys
import threading
from collections.abc import Sequence
from typing import Any, NoReturn

from mobipulator.atomic import (
    clear_stop,
    remove_temporaries,
    request_stop,
    stop_now,
    stop_requested,
)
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
    "mobipulator.cli.camera",
]


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (argparse prints the usage first)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The parser of every sub-command (sub-parsers are :class:`OneLineParser` too)."""
    parser = OneLineParser(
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


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's final flush cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def _stop(signum: int, frame: object) -> None:
    if stop_now():  # else raised when the temporary file at hand is created or removed
        raise KeyboardInterrupt


def _quiet_unraisable(unraisable: Any) -> None:
    """A KeyboardInterrupt that Python could not raise (the signal arrived in a finaliser or
    an import-lock callback, and Python printed "Exception ignored in ...") is kept as a stop
    request instead (atomic.request_stop): no output is moved into place after it, and the
    command ends with "interrupted", status 130."""
    if isinstance(unraisable.exc_value, KeyboardInterrupt):
        request_stop()
        return
    sys.__unraisablehook__(unraisable)


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; returns the exit status (see the module docstring).

    SIGINT (Ctrl-C) and SIGTERM (``kill``, a batch system's stop) stop the command: the
    output being written is dropped (its temporary file removed, the old file intact), one
    line "interrupted", status 130.
    """
    previous: dict[int, Any] = {}
    hook = sys.unraisablehook
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, _stop)
        sys.unraisablehook = _quiet_unraisable
    clear_stop()
    try:
        code = _main(argv)
        if stop_requested() and code != EXIT_INTERRUPTED:
            print("interrupted", file=sys.stderr)
            code = EXIT_INTERRUPTED
        return code
    finally:
        remove_temporaries()
        clear_stop()
        sys.unraisablehook = hook
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _main(argv: Sequence[str] | None) -> int:
    if sys.stderr is None:  # started with stderr closed (``2>&-``): messages go nowhere
        sys.stderr = open(os.devnull, "w")
    try:
        # Building the parser imports every command's modules (about half a second): Ctrl-C
        # there is as much an interruption as during the command.
        parser = build_parser()
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    name = str(args.command)
    try:
        code = int(args.handler(args))
        sys.stdout.flush()  # a full disk behind ``> file`` shows here, not at exit
        return code
    except MobipulatorError as exc:
        print(f"mobipulator {name}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # output piped into a pager that quit early
        _silence_stdout()
        return EXIT_OK
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as exc:
        # An output that filled up while being written (``> /dev/full``, a quota, ``ulimit -f``):
        # files are checked before the work and written atomically, so nothing is torn.
        if exc.errno not in _OUTPUT_ERRNOS:
            raise
        _silence_stdout()
        print(
            f"mobipulator {name}: error: cannot write the output: {exc.strerror}", file=sys.stderr
        )
        return EXIT_BAD_INPUT


_OUTPUT_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO}
