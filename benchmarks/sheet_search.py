"""Sheet-space search alone: CPU per expansion of the compiled kernel against the numpy search.

Runs :func:`mobipulator.planning.sheet_search.sheet_search` from the start of seeded hard-suite
tasks (the planner's coarse or fine steps) under a work budget, once with the node work in the
compiled kernel (``_sheet_kernel``) and once in numpy (``sheet_track.KERNEL = False``, the
reference), alternating, and prints CPU milliseconds per expansion of each, their ratio, and
whether the two searches agree (expansions, states checked, end state and path, to the bit:
they must). A work budget fixes the expansions, so both sides do the same work.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from typing import Any

import numpy as np


def run_once(sc: Any, ctg: Any, units: int, fine: bool, kernel: bool) -> tuple[Any, int, float]:
    """(result, states checked, CPU seconds) of one search with the kernel or numpy."""
    from mobipulator.planning import sheet_search as ss
    from mobipulator.planning import sheet_track as st
    from mobipulator.planning.budget import SECONDS_PER_UNIT, Clock, now
    from mobipulator.planning.motion_check import MotionChecker
    from mobipulator.planning.search import SearchOptions

    st.KERNEL = kernel
    try:
        o = SearchOptions()
        checker = MotionChecker(sc.world, sc.robot, o.check_resolution)
        step = (0.005, math.radians(2.0)) if fine else (0.015, math.radians(6.0))
        c0 = time.process_time()
        with Clock(600.0, units).active():
            res = ss.sheet_search(
                sc.robot,
                sc.world,
                np.asarray(sc.robot_start, float),
                sc.shape_start,
                np.asarray(sc.sheet_goal, float),
                sc.tolerance,
                o.speed_fraction * sc.robot.max_wheel_speed,
                now() + units * SECONDS_PER_UNIT,
                checker,
                ctg=ctg,
                step_pos=step[0],
                step_ang=step[1],
            )
        return res, checker.states_checked, time.process_time() - c0
    finally:
        st.KERNEL = True


def _same(a: tuple[Any, int, float], b: tuple[Any, int, float]) -> bool:
    ra, rb = a[0], b[0]
    return (
        a[1] == b[1]
        and (ra.expansions, ra.reached, ra.closest) == (rb.expansions, rb.reached, rb.closest)
        and ra.T_desk_robot.tobytes() == rb.T_desk_robot.tobytes()
        and ra.T_sheet_robot.tobytes() == rb.T_sheet_robot.tobytes()
        and [(s.wheel_speeds.tobytes(), s.duration) for s in ra.segments]
        == [(s.wheel_speeds.tobytes(), s.duration) for s in rb.segments]
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--category", default="cramped-halfturn", help="hard-suite category")
    ap.add_argument("--seeds", default="0,5", help="comma-separated task seeds (0,5)")
    ap.add_argument("--units", type=int, default=3000, help="work budget per search (3000)")
    ap.add_argument("--repeats", type=int, default=3, help="alternating runs of each side (3)")
    ap.add_argument("--fine", action="store_true", help="the fine steps (5 mm, 2 degrees)")
    args = ap.parse_args(argv)
    from mobipulator.planning.hard_tasks import hard_task
    from mobipulator.planning.sheet_search import cost_to_go
    from mobipulator.planning.sheet_track import kernel_robot

    print(f"sheet-space search, {args.category}, {args.units} work units, CPU clock")
    print("| task | expansions | kernel ms/exp | numpy ms/exp | ratio | same |")
    print("|---|---|---|---|---|---|")
    ok = True
    for seed in [int(s) for s in args.seeds.split(",")]:
        sc = hard_task(seed, args.category).scenario
        if kernel_robot(sc.robot) is None:
            print(f"| {args.category}-{seed} | kernel not built or not bit-equal here | | | | |")
            ok = False
            continue
        ctg = cost_to_go(sc.world, np.asarray(sc.sheet_goal, float))
        kern: list[float] = []
        nump: list[float] = []
        same = True
        for _ in range(args.repeats):
            a = run_once(sc, ctg, args.units, args.fine, True)
            b = run_once(sc, ctg, args.units, args.fine, False)
            same = same and _same(a, b)
            kern.append(a[2])
            nump.append(b[2])
        n = max(a[0].expansions, 1)
        mk, mn = statistics.median(kern), statistics.median(nump)
        print(
            f"| {args.category}-{seed} | {a[0].expansions} | {1000 * mk / n:.4f} | "
            f"{1000 * mn / n:.4f} | {mn / max(mk, 1e-12):.1f}x | {'yes' if same else 'NO'} |"
        )
        ok = ok and same
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
