"""Benchmark of the exact simulator and the kinematics, against the obvious alternative.

Run: .venv/bin/python benchmarks/simulate.py [--repeats N] [--peer-repeats N] [--write FILE.md]

Measures, in one run:
1. time to simulate a 1,000-segment plan (50 s of motion) with constraint checking and without,
   on the default scenario and on one with obstacles (target: < 50 ms with checking);
2. the peer: a fixed-step RK4 integration at 1 ms with a constraint check after every step,
   the simulator a user would write first; its final-state error against the exact result;
3. kinematics calls per second, batched (one call on N states) vs scalar (N calls):
   robot_twist, step, clearance_matrix.
Medians over repeats; ratios are peer / ours or scalar / batched.
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator import __version__
from mobipulator.constraints import clearance_matrix
from mobipulator.kinematics import robot_twist, robot_twist_relative_to_sheet, step
from mobipulator.robot import DEFAULT_ROBOT, Robot
from mobipulator.scenario import Scenario, default_scenario, load_scenario
from mobipulator.schedule import Plan, Segment
from mobipulator.sim import simulate

ROOT = Path(__file__).resolve().parent.parent

#: One cycle of ten segments (wheel speeds [rad/s], duration [s]): carry, sheet turn, carry turn,
#: null-space slide and lateral pattern, each forward and back; the carry and the turns come back
#: a little short, so that over 100 cycles robot and sheet drift and turn (the peer's integration
#: error then shows in the final state).
CYCLE = [
    ((0, 0, 2, 2), 0.05),
    ((0, 0, -2, -2), 0.045),
    ((1, 0, 0, 0), 0.05),
    ((-1, 0, 0, 0), 0.045),
    ((0, 0, 0, 2), 0.05),
    ((0, 0, 0, -2), 0.045),
    ((2, 2, 2, 2), 0.05),
    ((-2, -2, -2, -2), 0.05),
    ((1, 0, 1, 0), 0.05),
    ((-1, 0, -1, 0), 0.05),
]


def thousand_segments(robot: Robot = DEFAULT_ROBOT) -> Plan:
    segs = tuple(
        Segment(np.array(w, dtype=float), d, f"c{i}") for i in range(100) for w, d in CYCLE
    )
    return Plan(robot, segs)


def median_time(fn: Callable[[], Any], repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def rk4_simulate(sc: Scenario, plan: Plan, dt: float = 1e-3) -> tuple[str, float, np.ndarray]:
    """The peer: fixed-step RK4 of dT/dt = T xi, dS/dt = S xr, constraints checked every step.

    Returns (status, end time [s], final T_desk_robot).
    """
    robot = plan.robot
    T = [float(v) for v in sc.robot_start]
    S = [float(v) for v in sc.shape_start]

    def f(X: list[float], tw: tuple[float, float, float]) -> tuple[float, float, float]:
        c, s = math.cos(X[2]), math.sin(X[2])
        return (tw[0] * c - tw[1] * s, tw[0] * s + tw[1] * c, tw[2])

    def rk4(X: list[float], tw: tuple[float, float, float], h: float) -> list[float]:
        k1 = f(X, tw)
        k2 = f([X[i] + 0.5 * h * k1[i] for i in range(3)], tw)
        k3 = f([X[i] + 0.5 * h * k2[i] for i in range(3)], tw)
        k4 = f([X[i] + h * k3[i] for i in range(3)], tw)
        return [X[i] + h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(3)]

    t = 0.0
    for seg in plan.segments:
        xi = tuple(float(v) for v in robot_twist(robot, seg.wheel_speeds))
        xr = tuple(float(v) for v in robot_twist_relative_to_sheet(robot, seg.wheel_speeds))
        n = math.ceil(seg.duration / dt - 1e-9)
        h = seg.duration / n if n else 0.0
        for _ in range(n):
            T = rk4(T, xi, h)  # type: ignore[arg-type]
            S = rk4(S, xr, h)  # type: ignore[arg-type]
            t += h
            if clearance_matrix(sc.world, robot, T, S).min() < 0:
                return "violated", t, np.array(T)
    return "ok", t, np.array(T)


def kinematics_rates(n_batch: int, n_scalar: int, repeats: int) -> list[tuple[str, float, float]]:
    rng = np.random.default_rng(0)
    sc = load_scenario(ROOT / "scenarios" / "a4-obstacle-course.toml")
    robot = sc.robot
    W = rng.uniform(-3, 3, (n_batch, 4))
    T = np.column_stack([rng.uniform(0.2, 0.8, (n_batch, 2)), rng.uniform(-3, 3, n_batch)])
    S = np.column_stack([rng.uniform(-0.2, 0.2, (n_batch, 2)), rng.uniform(-3, 3, n_batch)])
    t = rng.uniform(0, 1, n_batch)
    cases: list[tuple[str, Callable[[], Any], Callable[[], Any]]] = [
        (
            "robot_twist",
            lambda: robot_twist(robot, W),
            lambda: [robot_twist(robot, W[i]) for i in range(n_scalar)],
        ),
        (
            "step",
            lambda: step(robot, T, S, W, t),
            lambda: [step(robot, T[i], S[i], W[i], t[i]) for i in range(n_scalar)],
        ),
        (
            "clearance_matrix (3 obstacles)",
            lambda: clearance_matrix(sc.world, robot, T, S),
            lambda: [clearance_matrix(sc.world, robot, T[i], S[i]) for i in range(n_scalar)],
        ),
    ]
    out = []
    for name, batched, scalar in cases:
        tb = median_time(batched, repeats)
        ts = median_time(scalar, max(3, repeats // 3))
        out.append((name, n_batch / tb, n_scalar / ts))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=21, help="repeats of each timing (median)")
    ap.add_argument("--peer-repeats", type=int, default=3, help="repeats of the RK4 peer")
    ap.add_argument(
        "--quick", action="store_true", help="no obstacle scenario (the peer takes minutes there)"
    )
    ap.add_argument("--write", metavar="FILE.md", help="also write the tables as Markdown")
    args = ap.parse_args(argv)

    plan = thousand_segments()
    scenarios = {"a4-carry (no obstacles)": default_scenario()}
    if not args.quick:
        scenarios["a4-obstacle-course (3 obstacles)"] = load_scenario(
            ROOT / "scenarios" / "a4-obstacle-course.toml"
        )
    lines = [
        f"### Exact simulator: 1,000 segments, {plan.duration:.2f} s of motion",
        "",
        "| scenario | ours, checked [ms] | ours, --ignore-constraints [ms] | "
        "peer RK4 1 ms + checks [ms] | peer / ours | peer final error [m] |",
        "|---|---|---|---|---|---|",
    ]
    target_met = True
    for label, sc in scenarios.items():
        res = simulate(sc, plan)
        if res.status != "ok" or len(res.trajectory.times) < 1000:
            print(f"benchmark plan is not valid on {label}: {res.status}", file=sys.stderr)
            return 1
        t_checked = median_time(lambda sc=sc: simulate(sc, plan), args.repeats)
        t_free = median_time(
            lambda sc=sc: simulate(sc, plan, check_constraints=False), args.repeats
        )
        status, _, T_peer = rk4_simulate(sc, plan)
        if status != "ok":
            print(f"the RK4 peer found a violation on {label}", file=sys.stderr)
            return 1
        t_peer = median_time(lambda sc=sc: rk4_simulate(sc, plan), args.peer_repeats)
        err = float(np.hypot(*(T_peer[:2] - res.final.T_desk_robot[:2])))
        if not sc.world.obstacles:  # the target is for the default scenario
            target_met &= t_checked < 0.05
        lines.append(
            f"| {label} | {t_checked * 1e3:.1f} | {t_free * 1e3:.1f} | {t_peer * 1e3:.0f} | "
            f"{t_peer / t_checked:.0f}x | {err:.0e} |"
        )
    # Event location: a straight carry until the sheet's x+ edge reaches the desk's edge, at a
    # time known in closed form.
    sc = default_scenario()
    w = 4.0
    carry = Plan(DEFAULT_ROBOT, (Segment(np.array([0.0, 0.0, w, w]), 12.0, "carry"),))
    hx = 0.5 * float(sc.world.sheet_size[0])
    t_star = (float(sc.world.desk_size[0]) - sc.world.margins.sheet - sc.sheet_start[0] - hx) / (
        DEFAULT_ROBOT.c * w
    )
    ours = simulate(sc, carry)
    _, t_peer_event, _ = rk4_simulate(sc, carry)
    lines += [
        "",
        "| event time error, carry into the desk edge [s] | ours | peer |",
        "|---|---|---|",
        f"| t_event - t_exact (t_exact = {t_star:.9f} s) | {ours.events[0].time - t_star:.1e} | "
        f"{t_peer_event - t_star:.1e} |",
    ]
    lines += [
        "",
        f"Target < 50 ms with checking on the default scenario: "
        f"{'met' if target_met else 'MISSED'}. Ours locates events "
        "to 1e-9 s and misses no dip; the peer resolves events to 1 ms and misses dips "
        "shorter than a step.",
        "",
        "### Kinematics calls per second",
        "",
        "| function | batched (10,000 states / call) [1/s] | scalar [1/s] | batched / scalar |",
        "|---|---|---|---|",
    ]
    for name, rb, rs in kinematics_rates(10_000, 2_000, args.repeats):
        lines.append(f"| {name} | {rb:,.0f} | {rs:,.0f} | {rb / rs:.0f}x |")
    lines += [
        "",
        f"mobipulator {__version__}, Python {platform.python_version()}, numpy {np.__version__}, "
        f"{platform.machine()} {platform.system()}; medians of {args.repeats} repeats "
        f"(peer: {args.peer_repeats}).",
    ]
    text = "\n".join(lines)
    print(text)
    if args.write:
        cmd = " ".join(["python", "benchmarks/simulate.py", *(argv or sys.argv[1:])])
        header = f"# Benchmark: exact simulator and kinematics\n\nCommand: `{cmd}`\n\n"
        Path(args.write).write_text(header + text + "\n", encoding="utf-8")
    return 0 if target_met else 1


if __name__ == "__main__":
    sys.exit(main())
