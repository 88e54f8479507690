"""The ``mobipulator campaign`` sub-command: run a robustness campaign, or report on one.

    mobipulator campaign SPEC.toml -o results.parquet [--workers N | --serial | --dask ADDR|local]
    mobipulator campaign report results.parquet -o report/

Exit status: 0 the campaign is complete (failed runs are results, not failures of the command),
1 some rows are errors (a run raised, or its worker kept dying), 2 bad input (a malformed spec,
a results file of another spec without --force), 130 interrupted (finished rows are kept:
the same command resumes).
"""

from __future__ import annotations

import argparse
import signal
import sys
from typing import Any

from mobipulator.cli.common import (
    EXIT_BAD_INPUT,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_PROBLEM,
    number_arg,
)
from mobipulator.errors import InvalidValueError


def _workers(text: str) -> int:
    from mobipulator.campaign.backends import max_workers

    most = max_workers()
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected an integer 1..{most}") from None
    if not 1 <= n <= most:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected an integer 1..{most} (4 per CPU of this machine)"
        )
    return n


#: Schemes of a Dask scheduler address.
DASK_SCHEMES = ("tcp", "tls", "ws", "wss")
#: [s] to wait for a scheduler's port to answer before the campaign starts.
DASK_CONNECT_TIMEOUT_S = 3.0


def check_dask_address(address: str) -> None:
    """Refuse, in a few seconds at most, a --dask that is neither ``local`` nor a reachable
    scheduler: ``[tcp://]host:port``; a port that refuses the connection fails at once."""
    import socket
    from urllib.parse import urlsplit

    if address == "local":
        return
    accepted = "local, or a scheduler address such as tcp://host:8786"
    text = address if "://" in address else f"tcp://{address}"
    try:
        parts = urlsplit(text)
        host, port = parts.hostname, parts.port
    except ValueError:
        raise InvalidValueError("--dask", address, accepted) from None
    if parts.scheme not in DASK_SCHEMES or not host or parts.path not in ("", "/"):
        raise InvalidValueError("--dask", address, accepted)
    port = 8786 if port is None else port
    if not 1 <= port <= 65535:
        raise InvalidValueError("--dask", address, f"{accepted} (port 1..65535)")
    try:
        with socket.create_connection((host, port), timeout=DASK_CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        why = exc.strerror or str(exc) or type(exc).__name__
        raise InvalidValueError(
            "--dask", address, f"a running Dask scheduler at {host}:{port} ({why})"
        ) from None


def cmd_campaign(args: argparse.Namespace) -> int:
    if args.target == "report":
        return _report(args)
    if args.extra is not None:
        raise InvalidValueError(
            "campaign", args.extra, "one spec file (or: campaign report RESULTS -o FOLDER)"
        )
    from mobipulator.campaign import load_spec, make_backend, run_campaign
    from mobipulator.campaign.table import table_format

    if args.output is None:
        raise InvalidValueError("-o", None, "the results file to write (.parquet or .csv)")
    table_format(args.output)
    spec = load_spec(args.target)
    if args.dask is not None and args.serial:
        raise InvalidValueError("--serial", True, "either --serial or --dask, not both")
    if args.dask is not None:
        check_dask_address(args.dask)
    limit = spec.time_limit if args.time_limit is None else args.time_limit
    backend = make_backend(
        args.workers, args.dask, spec.retries, serial=args.serial, time_limit_s=limit
    )
    # A batch system stops a job with SIGTERM: treat it as Ctrl-C, so the rows are written.
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        summary = run_campaign(
            spec, args.output, backend, force=args.force, progress=not args.quiet
        )
    except KeyboardInterrupt:
        from mobipulator.campaign import load

        kept = load(args.output).num_rows if _exists(args.output) else 0
        print(
            f"interrupted: {kept} of {spec.total_runs} rows kept in {args.output}; "
            "run the same command again to resume",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(
        f"{summary.path}: {summary.resumed + summary.executed}/{summary.total} rows "
        f"({summary.resumed} kept, {summary.executed} run in {summary.elapsed:.1f} s on "
        f"{backend.name}); reached {summary.reached}, errors {summary.errors}"
    )
    return EXIT_PROBLEM if summary.errors else EXIT_OK


def _interrupt(signum: int, frame: Any) -> None:
    from mobipulator.atomic import request_stop, stop_now

    request_stop()
    if stop_now():  # else raised once the temporary file at hand is created or moved
        raise KeyboardInterrupt


def _exists(path: str) -> bool:
    from pathlib import Path

    return Path(path).exists()


def _report(args: argparse.Namespace) -> int:
    from mobipulator.campaign import load
    from mobipulator.campaign.report import write_report

    if args.extra is None:
        raise InvalidValueError("campaign report", None, "a results file (.parquet or .csv)")
    if args.output is None:
        raise InvalidValueError("-o", None, "the folder to write the report into")
    report = write_report(load(args.extra), args.output)
    for f in report.files:
        print(f)
    return EXIT_OK


def register(sub: Any) -> None:
    p = sub.add_parser(
        "campaign",
        help="run a seeded Monte Carlo campaign (pool or Dask), or report on one",
        description="Run every (scenario, run, mode) of a campaign spec (docs/campaigns.md) and "
        "write one row per run into -o (.parquet or .csv), incrementally; re-running the same "
        "command resumes. `campaign report RESULTS -o FOLDER` writes plots and summary.md. "
        "Exit 0 complete, 1 some rows are errors, 2 bad input, 130 interrupted.",
    )
    p.add_argument("target", metavar="SPEC.toml|report", help="campaign spec, or 'report'")
    p.add_argument("extra", nargs="?", metavar="RESULTS", help="(report) the results table")
    p.add_argument("-o", "--output", help="results file (.parquet/.csv), or the report folder")
    p.add_argument(
        "--workers",
        type=_workers,
        metavar="N",
        help="worker processes (default: the CPU count); with --dask local, its workers",
    )
    p.add_argument("--serial", action="store_true", help="run everything in this process")
    p.add_argument(
        "--time-limit",
        type=number_arg("seconds in (0, 86400]", high=86400.0),
        default=None,
        metavar="S",
        help="wall-clock limit of each run, s: a run still going is a 'timeout' row "
        "(default: the spec's time_limit, 600 s unless it says otherwise)",
    )
    p.add_argument(
        "--dask",
        metavar="ADDRESS|local",
        help="run on a Dask scheduler (tcp://host:8786) or a LocalCluster on this machine",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="discard an -o file written for another spec and start over",
    )
    p.add_argument("--quiet", "-q", action="store_true", help="no progress line on stderr")
    p.set_defaults(handler=cmd_campaign)


__all__ = ["EXIT_BAD_INPUT", "register"]
