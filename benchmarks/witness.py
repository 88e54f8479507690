"""Benchmark: what the events' witness points cost the exact simulator.

Run: .venv/bin/python benchmarks/witness.py [--repeats N] [--write FILE.md]

The simulator computes one witness per event (constraints.witness) and none on the event-search
grid or the samples. Measured in one run, medians over repeats:
1. simulate() with --keep-going of a plan that carries the sheet into the desk's edge (or an
   obstacle) and then back and forth across it 100 times: 100 events; the whole run, the
   events' witness calls alone, and their share of the run;
2. one witness call against one clearance_matrix call at a single state, per constraint kind.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator import __version__, se2
from mobipulator.constraints import CONSTRAINT_INDEX, clearance_matrix, witness
from mobipulator.robot import Robot
from mobipulator.scenario import Scenario, default_scenario
from mobipulator.schedule import Plan, Segment
from mobipulator.sim import simulate


def median_time(fn: Callable[[], Any], repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def shuttle(robot: Robot, t_in: float, n: int = 100) -> Plan:
    """Carry forward for t_in [s] (past the edge), then n times back and forth by 0.2 s."""
    segs = [Segment(np.array([0.0, 0.0, 4.0, 4.0]), t_in, "in")]
    for _ in range(n):
        segs.append(Segment(np.array([0.0, 0.0, -4.0, -4.0]), 0.2, "back"))
        segs.append(Segment(np.array([0.0, 0.0, 4.0, 4.0]), 0.2, "in"))
    return Plan(robot, tuple(segs))


def _with_wall() -> Scenario:
    """The default scenario with a wall in the sheet's path 10 cm before the desk's edge."""
    sc = default_scenario()
    wall = np.array([[0.70, 0.25], [0.75, 0.25], [0.75, 0.35], [0.70, 0.35]])
    return replace(sc, world=replace(sc.world, obstacles=(wall,)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15, help="repeats of each timing (median)")
    ap.add_argument("--write", metavar="FILE.md", help="also write the tables as Markdown")
    args = ap.parse_args()
    lines = ["# Benchmark: witness points of constraint events", ""]
    lines.append("Command: `python benchmarks/witness.py --write benchmarks/results-witness.md`")
    lines += ["", "### simulate() with --keep-going, 100 events", ""]
    lines.append(
        "| scenario | events | simulate [ms] | the events' witnesses [ms] | share of the run |"
    )
    lines.append("|---|---|---|---|---|")
    base = default_scenario()
    scenarios = [
        ("a4-carry, desk edge", base, 7.0),
        ("a4-carry + a wall obstacle", _with_wall(), 5.0),
    ]
    for name, sc, t_in in scenarios:
        plan = shuttle(sc.robot, t_in)
        res = simulate(sc, plan, stop_on_violation=False)
        # The state at each event: T_sheet_robot = inverse(T_desk_sheet) * T_desk_robot.
        states = [
            (
                e.T_desk_robot,
                se2.relative(e.T_desk_sheet, e.T_desk_robot),
                CONSTRAINT_INDEX[e.constraint],
            )
            for e in res.events
        ]
        t_sim = median_time(
            lambda sc=sc, plan=plan: simulate(sc, plan, stop_on_violation=False), args.repeats
        )
        t_wit = median_time(
            lambda sc=sc, states=states: [
                witness(sc.world, sc.robot, T, S, i) for T, S, i in states
            ],
            args.repeats,
        )
        lines.append(
            f"| {name} | {len(res.events)} | {t_sim * 1e3:.1f} | {t_wit * 1e3:.2f} | "
            f"{100 * t_wit / t_sim:.1f} % |"
        )
    lines += ["", "### One call at one state, a4-carry + the wall (one obstacle) [us]", ""]
    lines.append(
        "| constraint | witness | clearance_matrix (all 11) | witness / clearance_matrix |"
    )
    lines.append("|---|---|---|---|")
    sc = scenarios[1][1]
    T, S = np.asarray(sc.robot_start, float), sc.shape_start
    n = 200
    t_cm = (
        median_time(
            lambda: [clearance_matrix(sc.world, sc.robot, T, S) for _ in range(n)], args.repeats
        )
        / n
    )
    for cname in (
        "hand_on_sheet_1",
        "wheel_on_desk_3",
        "sheet_on_desk",
        "robot_clear_of_obstacles",
        "sheet_clear_of_obstacles",
    ):
        i = CONSTRAINT_INDEX[cname]
        t_w = (
            median_time(
                lambda i=i: [witness(sc.world, sc.robot, T, S, i) for _ in range(n)], args.repeats
            )
            / n
        )
        lines.append(f"| {cname} | {t_w * 1e6:.0f} | {t_cm * 1e6:.0f} | {t_w / t_cm:.2f}x |")
    lines += [
        "",
        f"mobipulator {__version__}, Python {platform.python_version()}, numpy {np.__version__}, "
        f"{platform.machine()} {platform.system()}; medians of {args.repeats} repeats.",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        Path(args.write).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
