"""``mobipulator log info|convert``: look into a run log, turn a JSON-lines log into MCAP."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from mobipulator.atomic import check_output_file
from mobipulator.cli.common import EXIT_OK, scenario_arg
from mobipulator.errors import InvalidValueError


def _mcap_path(text: str) -> Path:
    if Path(text).suffix.lower() != ".mcap":
        raise argparse.ArgumentTypeError(f"{text!r}: a file name ending in .mcap")
    return Path(text)


def cmd_log_info(args: argparse.Namespace) -> int:
    from mobipulator.logs.reader import log_info, read_log

    info = log_info(read_log(args.file))
    if args.json:
        print(json.dumps(info.to_dict(), indent=2))
        return EXIT_OK
    run = info.run
    print(
        f"{args.file}: {run.get('mode', '?')} loop, scenario {run.get('scenario', '?')}, "
        f"physics {run.get('physics', '?')}, clock {run.get('clock', '?')}"
    )
    state = "complete" if info.complete else f"INCOMPLETE ({info.problem or 'no footer'})"
    print(f"  {state}; {info.duration_s:.3f} s from {info.start_s:.3f} s")
    for topic, (schema, count) in info.topics.items():
        print(f"  {topic:22s} {schema:26s} {count:7d}")
    out = info.outcome
    if out is None:
        print("  outcome: none (the run did not finish while this log was written)")
    else:
        print(f"  outcome: {out.get('status')} — {out.get('reason')}")
    return EXIT_OK


def cmd_log_convert(args: argparse.Namespace) -> int:
    from mobipulator.logs import require_logs
    from mobipulator.logs.convert import convert_run_log

    require_logs()
    if Path(args.file).suffix.lower() != ".jsonl":
        raise InvalidValueError("FILE", args.file, "a JSON-lines run log ending in .jsonl")
    check_output_file(args.output, "--output")
    sc = scenario_arg(args.scenario)
    counts = convert_run_log(args.file, args.output, sc)
    total = sum(counts.values())
    print(f"{args.output}: {total} messages on {len(counts)} topics from {args.file}")
    return EXIT_OK


def cmd_log_recover(args: argparse.Namespace) -> int:
    from mobipulator.logs.reader import recover_log

    if Path(args.output).resolve() == Path(args.file).resolve():
        raise InvalidValueError("--output", str(args.output), "another file than FILE")
    check_output_file(args.output, "--output")
    count, problem = recover_log(args.file, args.output)
    where = f"{args.file} {problem}" if problem else f"{args.file} was complete"
    print(f"{args.output}: {count} messages, with summary and index ({where})")
    return EXIT_OK


def register(sub: Any) -> None:
    p = sub.add_parser(
        "log",
        help="look into an MCAP run log, convert a JSON-lines log to MCAP, recover a cut-short one",
        description="Run logs: `info` summarises an MCAP log (also one still being written or "
        "cut short: it reads up to the last complete chunk); `convert` turns the JSON-lines "
        "log of `robot run-closed --log FILE.jsonl` into MCAP; `recover` copies what a log cut "
        "short holds into a complete file (for tools that need its index). docs/logs.md.",
    )
    ls = p.add_subparsers(dest="log_command", metavar="SUBCOMMAND")
    ls.required = True
    info = ls.add_parser(
        "info", help="topics, counts, duration and the run's outcome of an MCAP log"
    )
    info.add_argument("file", metavar="FILE.mcap")
    info.add_argument("--json", action="store_true", help="print the summary as JSON")
    info.set_defaults(handler=cmd_log_info)
    conv = ls.add_parser("convert", help="a JSON-lines run log to MCAP")
    conv.add_argument("file", metavar="FILE.jsonl")
    conv.add_argument("-o", "--output", type=_mcap_path, required=True, metavar="FILE.mcap")
    conv.add_argument(
        "--scenario",
        default=None,
        metavar="TOML",
        help="the scenario of the run: its desk, obstacles and goal go into the log "
        "(default: the default scenario)",
    )
    conv.set_defaults(handler=cmd_log_convert)
    rec = ls.add_parser(
        "recover",
        help="copy what a cut-short log holds into a complete MCAP file (summary and index)",
    )
    rec.add_argument("file", metavar="FILE.mcap")
    rec.add_argument("-o", "--output", type=_mcap_path, required=True, metavar="OUT.mcap")
    rec.set_defaults(handler=cmd_log_recover)
