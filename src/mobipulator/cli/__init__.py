"""The ``mobipulator`` command line.

Exit status: 0 success, 1 the run found a problem (a constraint violation, a plan that failed),
2 bad input (a malformed file, a flag out of range).

Modules, one per group of commands (:data:`COMMANDS` maps each command to its module, which is
imported only when the command runs): :mod:`.core` (validate, simulate, info, demo),
:mod:`.plan`, :mod:`.run`, :mod:`.view`, :mod:`.campaign`, :mod:`.camera` (track, markers,
camera), :mod:`.firmware`, :mod:`.robot` (calibrate, robot) with :mod:`.robot_closed` (robot
run-closed) and :mod:`.robot_common` (their shared flags); :mod:`.console` (the browser
console); :mod:`.log` (log info, convert, recover) with :mod:`.log_flags` (``--log``,
``--log-images``, ``--foxglove`` of run and robot run-closed); :mod:`.common` (what every command
shares), :mod:`.status` (exit statuses), :mod:`.__main__` (``python -m mobipulator.cli``).
"""

from __future__ import annotations

import argparse
import contextlib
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
from mobipulator.cli.status import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_OK, EXIT_PROBLEM
from mobipulator.errors import MobipulatorError

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_PROBLEM",
    "build_parser",
    "main",
    "run",
]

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
    "mobipulator.cli.console",
    "mobipulator.cli.log",
]


#: The thread-count variables of the BLAS and OpenMP runtimes numpy may be built with.
MATH_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def default_math_threads() -> bool:
    """Run numpy's BLAS on one thread unless the user chose otherwise; True when it was set.

    The package's matrices are small (3x3 poses, a dozen constraints, a friction solve per
    step) and gain nothing from threads, but OpenBLAS starts one thread per core when numpy is
    imported, which spins for a while: on an idle 2-core machine ``import numpy`` took 0.14 s
    of CPU with them and 0.07 s without, a busy machine makes the start wait for them, and
    every worker of a process pool (a campaign's) would start as many again. So when none of
    :data:`MATH_THREAD_VARIABLES` is set, each is set to 1 (inherited by the processes the
    command starts). A variable set by the user is left as it is, and so is everything once
    numpy has been imported (a program calling :func:`main`): the setting only takes effect
    before that import."""
    if "numpy" in sys.modules or any(name in os.environ for name in MATH_THREAD_VARIABLES):
        return False
    for name in MATH_THREAD_VARIABLES:
        os.environ[name] = "1"
    return True


def _terminal_columns() -> int:
    """``shutil.get_terminal_size().columns``, the width argparse formats help for, without
    importing shutil (and bz2, lzma and fnmatch with it: argparse builds a help formatter for
    every ``add_argument``, and shutil was a twentieth of what ``mobipulator info`` adds to
    numpy's import)."""
    try:
        columns = int(os.environ["COLUMNS"])
    except (KeyError, ValueError):
        columns = 0
    if columns > 0:
        return columns
    try:
        columns = os.get_terminal_size(sys.__stdout__.fileno()).columns  # type: ignore[union-attr]
    except (AttributeError, ValueError, OSError):
        columns = 0
    return columns or 80


class _HelpFormatter(argparse.HelpFormatter):
    """argparse's help formatter at the terminal's width found by :func:`_terminal_columns`."""

    def __init__(
        self,
        prog: str,
        indent_increment: int = 2,
        max_help_position: int = 24,
        width: int | None = None,
    ) -> None:
        if width is None:
            width = _terminal_columns() - 2  # as argparse: two columns of margin
        super().__init__(prog, indent_increment, max_help_position, width)


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (argparse prints the usage first)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


#: Each command's module and one-line help: ``mobipulator --help`` lists them without importing
#: any, and ``mobipulator NAME ...`` imports only NAME's module (a fast start). A module of
#: COMMAND_MODULES none of whose commands is here is always imported. The tests check this
#: table against what the modules register.
COMMANDS: dict[str, tuple[str, str]] = {
    "validate": ("mobipulator.cli.core", "check a scenario file (and a plan file)"),
    "simulate": (
        "mobipulator.cli.core",
        "run a plan in the exact simulator or the friction simulator",
    ),
    "info": ("mobipulator.cli.core", "robot, wheel patterns and start clearances of a scenario"),
    "demo": ("mobipulator.cli.core", "the main job on the embedded default scenario"),
    "firmware": ("mobipulator.cli.firmware", "build the Arduino Uno firmware or flash it"),
    "calibrate": (
        "mobipulator.cli.robot",
        "calibrate the four servos (interactive with --port, or fit --from-csv)",
    ),
    "robot": ("mobipulator.cli.robot", "drive the real robot over its serial link"),
    "view": (
        "mobipulator.cli.view",
        "simulate a plan and write its plots, animation and replay page",
    ),
    "plan": ("mobipulator.cli.plan", "plan wheel commands that bring the sheet to its goal"),
    "campaign": (
        "mobipulator.cli.campaign",
        "run a seeded Monte Carlo campaign (pool or Dask), or report on one",
    ),
    "run": (
        "mobipulator.cli.run",
        "bring the sheet to its goal in a simulated world, closed loop through a camera",
    ),
    "track": (
        "mobipulator.cli.camera",
        "robot and sheet poses from an image, a video or a camera (JSON)",
    ),
    "markers": ("mobipulator.cli.camera", "printable tags of a camera layout"),
    "camera": ("mobipulator.cli.camera", "camera calibration from ChArUco photos"),
    "console": (
        "mobipulator.cli.console",
        "the browser console: see the desk, drag the goal, plan, Go, Stop",
    ),
    "log": (
        "mobipulator.cli.log",
        "look into an MCAP run log, convert a JSON-lines log to MCAP, recover a cut-short one",
    ),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of the sub-commands (sub-parsers are :class:`OneLineParser` too).

    Without ``command`` every command module is imported (the whole parser). With a command
    of :data:`COMMANDS`, only its module (and the modules :data:`COMMANDS` does not list), and
    the parser holds only their commands: nothing else is parsed. With ``""`` (``--help``,
    ``--version``) or a mistyped command, none: every command is there by name and help,
    enough for ``mobipulator --help`` and for the error naming the choices."""
    parser = OneLineParser(
        prog="mobipulator",
        description="Model, plan, simulate, see and drive a robot that moves a sheet of paper.",
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    tabled = {module for module, _ in COMMANDS.values()}
    wanted = COMMANDS[command][0] if command in COMMANDS else None
    for name in COMMAND_MODULES:
        if command is None or name == wanted or name not in tabled:
            importlib.import_module(name).register(sub)
    if command not in COMMANDS:
        # Only listed, never parsed: a parser each costs argparse's translation look-ups, a
        # sixth of a known command's start when they were built for it too.
        for name, (_, text) in COMMANDS.items():
            if name not in sub.choices:
                sub.add_parser(name, help=text, add_help=False)
    return parser


def _command_of(argv: Sequence[str]) -> str:
    """The command an argument list names ("" when it names none: ``--help``, ``--version``)."""
    for arg in argv:
        return "" if arg.startswith("-") else arg
    return ""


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
    # Noted first: native code may swallow the KeyboardInterrupt (matplotlib's C++ calls do,
    # or turn it into a TypeError); then no output is moved into place after it.
    request_stop()
    if stop_now():  # else raised when the temporary file at hand is created or removed
        raise KeyboardInterrupt


def _quiet_unraisable(unraisable: Any) -> None:
    """A KeyboardInterrupt that Python could not raise (the signal arrived in a finaliser or
    an import-lock callback, and Python printed "Exception ignored in ...") is not printed: the
    handler has noted the stop (atomic.request_stop), so no output is moved into place after
    it, and the command ends with "interrupted", status 130."""
    if isinstance(unraisable.exc_value, KeyboardInterrupt):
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
        try:
            code = _main(argv)
        except Exception:
            # A stop that native code turned into another exception (matplotlib's pybind11
            # calls do): the outputs are atomic, so this is an interruption, not a crash.
            if not stop_requested():
                raise
            print("interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        if stop_requested() and code != EXIT_INTERRUPTED:
            print("interrupted", file=sys.stderr)
            code = EXIT_INTERRUPTED
        return code
    finally:
        with contextlib.suppress(KeyboardInterrupt):  # a second Ctrl-C during the clean-up
            remove_temporaries()
        clear_stop()
        sys.unraisablehook = hook
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        _forget_handled_interrupts()


def run() -> int:
    """The ``mobipulator`` command (and ``python -m mobipulator.cli``): :func:`main`, and after an
    interruption the process ends at once with status 130.

    An interrupted command has removed its temporary files and left every old output as it was;
    nothing is left to do. A signal that landed inside native code (matplotlib's C++, OpenCV)
    can leave that library's state half-way, and the interpreter's finalisation then calls into
    it: seen once as "Fatal Python error: PyThreadState_Get" and status -6 after "interrupted".
    So an interrupted run flushes its output streams and ends without finalisation.
    """
    code = main()
    if code == EXIT_INTERRUPTED:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(code)
    return code


def _forget_handled_interrupts() -> None:
    """Clear CPython's "unhandled KeyboardInterrupt" mark: the stop was handled here.

    When a KeyboardInterrupt leaves code run by ``exec``/``eval`` of a string (dataclasses and
    namedtuple build their methods so; a signal landing there is common while the command's
    modules are imported), CPython marks it unhandled even though ``main`` catches it; under
    ``python -m`` the interpreter then ends by killing itself with SIGINT (status -2, 130 in a
    shell) instead of exiting with ``main``'s status. Running a string through ``exec`` resets
    that mark (``run_eval_code_obj`` clears it first, CPython 3.11 to 3.13), so the status is
    ``main``'s own.
    """
    exec("")  # an empty string: nothing runs, only the mark is cleared


def _main(argv: Sequence[str] | None) -> int:
    default_math_threads()
    if sys.stderr is None:  # started with stderr closed (``2>&-``): messages go nowhere
        sys.stderr = open(os.devnull, "w")
    try:
        # Building the parser imports the command's modules (numpy, the planners: a few tenths
        # of a second): Ctrl-C there is as much an interruption as during the command.
        args_list = list(sys.argv[1:] if argv is None else argv)
        parser = build_parser(_command_of(args_list))
        args = parser.parse_args(args_list)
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
