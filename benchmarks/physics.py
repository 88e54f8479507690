"""Benchmark of the friction simulator: speed against clarabel-per-step and the ideal model,
the two solvers' agreement, and the seed paper's slip observations reproduced.

Run: .venv/bin/python benchmarks/physics.py [--steps N] [--clarabel-steps N] [--states N]
     [--plots DIR] [--write FILE.md]

Measures, in one run:
1. steps per second (CPU time of this process, so other jobs on the machine count less) of
   FrictionPhysics with the warm-started Newton solver, with clarabel's SOCP at every step, and of
   the ideal KinematicPhysics, on a plan that repeats carries, turns, sheet turns, null-space
   slides and lateral patterns forward and back; and the whole ``simulate(..., physics=...)`` of
   a 30 s plan at 5 ms steps (6,000 steps, constraints checked) against the exact ideal
   ``simulate``. Goal: >= 3,000 steps/s, 30 s of plan in < 2 s;
2. agreement of the Newton solver with clarabel on seeded random states (random coefficients,
   masses, centres of mass, shapes, wheel speeds): largest twist difference, largest relative
   power difference, time per solve (cold, warm) against clarabel's;
3. the seed paper's observations: (a) turning while holding the sheet slips first as
   mu_wheel_desk / mu_sheet_desk falls: the onset ratio found by bisection against the hand
   calculation mu_wd N T > mu_sd N (d_1 + d_2); (b) moving robot and sheet together drifts more
   than moving the sheet alone (same sheet motion, error against the ideal model); (c) servo
   mismatch of a few percent over the seed policy's plan for its Fig. 5 (a parallel park, then
   the carry to the goal).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator import __version__
from mobipulator.physics import PhysicsParams
from mobipulator.scenario import Scenario, default_scenario
from mobipulator.schedule import Plan, Segment
from mobipulator.sim import FrictionPhysics, KinematicPhysics, State, simulate
from mobipulator.sim.friction import Geometry, build_contacts, ideal_unknowns
from mobipulator.sim.friction_solvers import solve_clarabel, solve_newton

ROOT = Path(__file__).resolve().parent.parent

#: One cycle (wheel speeds [rad/s], duration [s]), each motion forward and back so that robot
#: and sheet stay near the start: carry, sheet turn under the robot, pivot carrying the sheet,
#: null-space slide, lateral pattern.
CYCLE = [
    ((0, 0, 2, 2), 0.5),
    ((0, 0, -2, -2), 0.5),
    ((1, 0, 0, 0), 0.5),
    ((-1, 0, 0, 0), 0.5),
    ((0, 0, 0, 2), 0.5),
    ((0, 0, 0, -2), 0.5),
    ((2, 2, 2, 2), 0.25),
    ((-2, -2, -2, -2), 0.25),
    ((1, 0, 1, 0), 0.5),
    ((-1, 0, -1, 0), 0.5),
]


def cycle_plan(sc: Scenario, duration: float) -> Plan:
    segs: list[Segment] = []
    t = 0.0
    while t < duration - 1e-12:
        for w, d in CYCLE:
            d = min(d, duration - t)
            if d <= 0:
                break
            segs.append(Segment(np.array(w, dtype=float), d, "cycle"))
            t += d
    return Plan(sc.robot, tuple(segs))


def friction_scenario(**kw: Any) -> Scenario:
    sc = default_scenario()
    return dataclasses.replace(sc, physics=PhysicsParams(model="friction", **kw))


def start_of(sc: Scenario) -> State:
    return State(np.asarray(sc.robot_start, float), np.asarray(sc.shape_start, float))


def cpu(fn: Callable[[], Any]) -> tuple[float, Any]:
    t = time.process_time()
    out = fn()
    return time.process_time() - t, out


def step_rates(n_steps: int, n_clarabel: int, dt: float = 0.005) -> list[tuple[str, float]]:
    sc = friction_scenario()
    plan = cycle_plan(sc, n_steps * dt)
    speeds = [(np.asarray(s.wheel_speeds), s.duration) for s in plan.segments]

    def run(phys: Any, limit: int) -> int:
        n = 0
        for w, d in speeds:
            for _ in range(max(1, round(d / dt))):
                phys.step(w, dt)
                n += 1
                if n >= limit:
                    return n
        return n

    rows = []
    newton = FrictionPhysics(sc.robot, sc.world.sheet_size, start_of(sc), sc.physics)
    t, n = cpu(lambda: run(newton, n_steps))
    rows.append(("FrictionPhysics, Newton (warm-started)", n / t))
    clar = FrictionPhysics(
        sc.robot,
        sc.world.sheet_size,
        start_of(sc),
        dataclasses.replace(sc.physics, solver="clarabel"),
    )
    t, n = cpu(lambda: run(clar, n_clarabel))
    rows.append(("FrictionPhysics, clarabel SOCP every step", n / t))
    ideal = KinematicPhysics(sc.robot, start_of(sc))
    t, n = cpu(lambda: run(ideal, n_steps))
    rows.append(("KinematicPhysics (ideal)", n / t))
    return rows


def whole_runs(duration: float) -> list[tuple[str, float, str]]:
    sc = friction_scenario()
    plan = cycle_plan(sc, duration)
    out = []
    t, res = cpu(
        lambda: simulate(
            sc, plan, physics=FrictionPhysics(sc.robot, sc.world.sheet_size, start_of(sc))
        )
    )
    out.append((f"simulate, friction, {duration:g} s at 5 ms steps", t, res.status))
    t, res = cpu(lambda: simulate(sc, plan, physics=KinematicPhysics(sc.robot, start_of(sc))))
    out.append((f"simulate, ideal stepped, {duration:g} s at 5 ms", t, res.status))
    t, res = cpu(lambda: simulate(sc, plan))
    out.append((f"simulate, ideal exact, {duration:g} s", t, res.status))
    return out


def random_contacts(rng: np.random.Generator, sc: Scenario) -> tuple[Any, np.ndarray]:
    """The same random states as tests/sim/test_friction_physics.py."""
    params = PhysicsParams(
        model="friction",
        mu_wheel_desk=float(rng.uniform(0.05, 1.5)),
        mu_wheel_sheet=float(rng.uniform(0.0, 1.5)),
        mu_sheet_desk=float(rng.uniform(0.0, 0.8)),
        robot_mass=float(rng.uniform(0.1, 1.0)),
        robot_com=(float(rng.uniform(-0.02, 0.02)), float(rng.uniform(-0.015, 0.015))),
        sheet_mass=float(rng.uniform(0.002, 0.05)),
        sheet_grid=int(rng.integers(4, 11)),
    )
    geo = Geometry.of(sc.robot, sc.world.sheet_size, params)
    shape = np.asarray(sc.shape_start) + rng.normal(0.0, [0.04, 0.04, 0.6])
    roll = sc.robot.wheel_radius * rng.uniform(-4.5, 4.5, 4)
    roll[rng.random(4) < 0.2] = 0.0
    return build_contacts(geo, params, shape, roll), roll


def agreement(n_states: int, seed: int = 1) -> dict[str, float]:
    sc = default_scenario()
    rng = np.random.default_rng(seed)
    scale = np.array([1, 1, 0.1, 1, 1, 0.1])
    worst_z = worst_p = 0.0
    t_clar = t_cold = t_warm = 0.0
    cold_iters = 0
    for _ in range(n_states):
        contacts, roll = random_contacts(rng, sc)
        t0 = time.process_time()
        ref = solve_clarabel(contacts)
        t1 = time.process_time()
        fast = solve_newton(contacts, None, ideal_unknowns(sc.robot, roll))
        t2 = time.process_time()
        slip = contacts.slip(fast.z)
        stuck = np.hypot(*slip.T) < 1e-5
        solve_newton(contacts, fast.z, fast.z, stuck=stuck, target=slip)
        t3 = time.process_time()
        t_clar, t_cold, t_warm = t_clar + t1 - t0, t_cold + t2 - t1, t_warm + t3 - t2
        cold_iters += fast.iterations
        worst_z = max(worst_z, float(np.abs((fast.z - ref.z) * scale).max()))
        worst_p = max(worst_p, abs(fast.power - ref.power) / max(ref.power, 1e-12))
    return {
        "states": n_states,
        "max_twist_diff": worst_z,
        "max_power_rel_diff": worst_p,
        "clarabel_ms": 1e3 * t_clar / n_states,
        "newton_cold_ms": 1e3 * t_cold / n_states,
        "newton_cold_iterations": cold_iters / n_states,
        "newton_warm_ms": 1e3 * t_warm / n_states,
    }


# ---------------------------------------------------------------------------------------------
# The seed paper's observations


def turning_fraction(ratio: float, mu_sd: float = 0.3, solver: str = "newton") -> float:
    """Rotation rate of the robot turning in place while holding the sheet, over the ideal's."""
    sc = friction_scenario(mu_sheet_desk=mu_sd, mu_wheel_desk=ratio * mu_sd, solver=solver)
    phys = FrictionPhysics(sc.robot, sc.world.sheet_size, start_of(sc), sc.physics)
    w = np.array([0.0, 0.0, -2.0, 2.0])
    phys.step(w, 1e-4)
    assert phys.last_solution is not None
    ideal = ideal_unknowns(sc.robot, sc.robot.wheel_radius * w)
    return float(phys.last_solution.z[2] / ideal[2])


def onset_ratio(iterations: int) -> tuple[float, float]:
    """(simulated onset of mu_wd / mu_sd below which turning slips, the hand calculation)."""
    lo, hi = 0.5, 10.0  # slips at lo, sticks at hi
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if turning_fraction(mid, solver="clarabel") > 1 - 1e-6:
            hi = mid
        else:
            lo = mid
    r = default_scenario().robot
    d = math.hypot(2 * r.half_length, r.half_width)  # hand to the rear axle's centre
    return 0.5 * (lo + hi), (d + d) / (2 * r.half_width)


def sheet_error(sc: Scenario, segs: tuple[Segment, ...]) -> tuple[float, float]:
    """Sheet pose error (position [m], angle [rad]) of the friction run against the ideal."""
    plan = Plan(sc.robot, segs)
    real = simulate(
        sc,
        plan,
        physics=FrictionPhysics(sc.robot, sc.world.sheet_size, start_of(sc), sc.physics),
        check_constraints=False,
    )
    ideal = simulate(sc, plan, check_constraints=False)
    dp = float(np.linalg.norm(real.final.T_desk_sheet[:2] - ideal.final.T_desk_sheet[:2]))
    return dp, abs(float(real.final.T_desk_sheet[2] - ideal.final.T_desk_sheet[2]))


def drift_together_vs_alone() -> list[tuple[str, float, float]]:
    """Same sheet motion two ways: robot and sheet together, or the sheet alone."""
    sc = friction_scenario()
    r = sc.robot
    w = 2.0
    t_turn = 0.3 * 2 * r.half_width / (r.wheel_radius * w)  # turns the sheet by 0.3 rad
    t_move = 0.04 / (r.wheel_radius * w)  # moves it 4 cm
    cases = [
        ("turn 0.3 rad, together: (0,0,0,w) pivot", (Segment(np.array([0, 0, 0, w]), t_turn),)),
        ("turn 0.3 rad, sheet alone: (w,0,0,0)", (Segment(np.array([w, 0, 0, 0]), t_turn),)),
        ("move 4 cm, together: (0,0,-w,-w)", (Segment(np.array([0, 0, -w, -w]), t_move),)),
        ("move 4 cm, sheet alone: (w,w,0,0)", (Segment(np.array([w, w, 0, 0]), t_move),)),
    ]
    return [(name, *sheet_error(sc, segs)) for name, segs in cases]


def mismatch_errors(
    percents: list[float], n_segments: int, step: float = 0.005
) -> tuple[list[tuple[float, float, float]], float]:
    """Sheet position error [m] against the ideal model and against the goal after the seed
    policy's plan for its Fig. 5 (a parallel park, then the carry to the goal), with servo gains
    (1 + m, 1 - m, 1 + m, 1 - m) (left wheels fast, right slow) and wheels gripping perfectly
    (mu 50) to isolate the servos. Only the first ``n_segments`` segments when > 0. Returns the
    rows and the plan's duration."""
    from mobipulator.planning.base import make_planner
    from mobipulator.scenario import load_scenario

    base = load_scenario(ROOT / "scenarios" / "fig5-parallel-park.toml")
    plan = make_planner("seed").plan(base, time_budget=10.0).plan
    if n_segments > 0:
        plan = Plan(plan.robot, plan.segments[:n_segments])
    ideal = simulate(base, plan, check_constraints=False)
    out = []
    for m in percents:
        g = m / 100.0
        params = PhysicsParams(
            model="friction",
            mu_wheel_desk=50.0,
            mu_wheel_sheet=50.0,
            wheel_speed_gain=[1 + g, 1 - g, 1 + g, 1 - g],
            step=step,
        )
        sc = dataclasses.replace(base, physics=params)
        real = simulate(
            sc,
            plan,
            physics=FrictionPhysics(sc.robot, sc.world.sheet_size, start_of(sc), params),
            check_constraints=False,
        )
        e_i = float(np.linalg.norm(real.final.T_desk_sheet[:2] - ideal.final.T_desk_sheet[:2]))
        out.append((m, e_i, real.goal_error()[0]))
    return out, plan.duration


def plot_all(
    out_dir: Path,
    ratios: np.ndarray,
    fractions: np.ndarray,
    onset: tuple[float, float],
    drift: list[tuple[str, float, float]],
    mismatch: list[tuple[float, float, float]],
    mismatch_plan: float,
) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(ratios, fractions, "o-", ms=3, label="simulated (friction model)")
    ax.axvline(onset[0], color="C1", ls="--", label=f"simulated onset {onset[0]:.2f}")
    ax.axvline(onset[1], color="C2", ls=":", label=f"hand calculation {onset[1]:.2f}")
    ax.set_xlabel("mu_wheel_desk / mu_sheet_desk")
    ax.set_ylabel("robot turn rate / ideal")
    ax.set_title("Turning in place while holding the sheet")
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    paths.append(out_dir / "turn-onset.png")
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 3.5))
    names = [d[0] for d in drift]
    ax.barh(names, [1000 * d[1] for d in drift], color=["C3", "C0", "C3", "C0"])
    ax.set_xlabel("sheet position error against the ideal model [mm]")
    ax.set_title("Robot and sheet together (red) vs the sheet alone (blue)")
    ax.invert_yaxis()
    paths.append(out_dir / "drift.png")
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    m = [x[0] for x in mismatch]
    ax.plot(m, [1000 * x[1] for x in mismatch], "o-", label="against the ideal model")
    ax.plot(m, [1000 * x[2] for x in mismatch], "s-", label="against the goal")
    ax.set_xlabel("servo speed mismatch m [%] (gains 1+m, 1-m, 1+m, 1-m)")
    ax.set_ylabel("final sheet position error [mm]")
    ax.set_title(f"Seed policy, Fig. 5: parallel park + carry ({mismatch_plan:.0f} s)")
    ax.legend()
    ax.grid(alpha=0.3)
    paths.append(out_dir / "servo-mismatch.png")
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=6000, help="steps of the rate runs")
    ap.add_argument("--clarabel-steps", type=int, default=600, help="steps with clarabel")
    ap.add_argument("--duration", type=float, default=30.0, help="plan of the whole runs [s]")
    ap.add_argument("--states", type=int, default=2000, help="random states for agreement")
    ap.add_argument("--onset-iterations", type=int, default=20, help="bisection steps")
    ap.add_argument("--curve-points", type=int, default=40, help="points of the onset curve")
    ap.add_argument(
        "--mismatch-segments",
        type=int,
        default=0,
        help="first N segments of the Fig. 5 seed plan for the servo mismatch (0 = all)",
    )
    ap.add_argument(
        "--mismatch-step", type=float, default=0.005, help="step of the mismatch runs [s]"
    )
    ap.add_argument("--plots", metavar="DIR", help="write the three observation plots here")
    ap.add_argument("--write", metavar="FILE.md", help="also write the tables as Markdown")
    args = ap.parse_args(argv)

    lines = []
    rates = step_rates(args.steps, args.clarabel_steps)
    base = rates[0][1]
    lines += ["| Physics.step | steps/s (CPU) | vs Newton |", "|---|---|---|"]
    lines += [f"| {name} | {r:,.0f} | {r / base:.2f}x |" for name, r in rates]
    lines.append("")
    runs = whole_runs(args.duration)
    lines += ["| whole run | CPU time [s] | status |", "|---|---|---|"]
    lines += [f"| {name} | {t:.3f} | {status} |" for name, t, status in runs]
    lines.append("")
    ag = agreement(args.states)
    lines += [
        "| solver agreement on seeded random states | value |",
        "|---|---|",
        f"| states | {ag['states']} |",
        f"| largest twist difference, Newton vs clarabel [m/s; rad/s x 0.1 m] "
        f"| {ag['max_twist_diff']:.2e} |",
        f"| largest relative power difference | {ag['max_power_rel_diff']:.2e} |",
        f"| clarabel per solve [ms] | {ag['clarabel_ms']:.3f} |",
        f"| Newton cold (continuation) per solve [ms] | {ag['newton_cold_ms']:.3f} "
        f"({ag['newton_cold_iterations']:.1f} iterations) |",
        f"| Newton warm per solve [ms] | {ag['newton_warm_ms']:.3f} |",
        "",
    ]
    onset = onset_ratio(args.onset_iterations)
    ratios = np.linspace(0.5, 5.0, args.curve_points)
    fractions = np.array([turning_fraction(float(x)) for x in ratios])
    drift = drift_together_vs_alone()
    mismatch, mismatch_plan = mismatch_errors(
        [0.0, 1.0, 2.0, 3.0, 5.0], args.mismatch_segments, args.mismatch_step
    )
    lines += [
        "| seed observation | simulated | expected |",
        "|---|---|---|",
        f"| turning while holding slips below mu_wd / mu_sd = | {onset[0]:.3f} "
        f"| hand calculation (d_1 + d_2) / 2b = {onset[1]:.3f} |",
    ]
    for name, dp, dth in drift:
        lines.append(f"| {name}: sheet error | {1000 * dp:.2f} mm, {math.degrees(dth):.2f} deg | |")
    for m, e_i, e_g in mismatch:
        lines.append(
            f"| servo mismatch {m:g} %, seed plan for Fig. 5 ({mismatch_plan:.0f} s): sheet "
            f"error against the ideal model / the goal | {1000 * e_i:.1f} mm / "
            f"{1000 * e_g:.1f} mm | centimetres at a few % |"
        )
    text = "\n".join(lines)
    print(text)
    if args.plots:
        paths = plot_all(Path(args.plots), ratios, fractions, onset, drift, mismatch, mismatch_plan)
        for p in paths:
            print(f"plot: {p}")
    if args.write:
        header = (
            f"# Friction simulator benchmark\n\nmobipulator {__version__}, Python "
            f"{platform.python_version()}, numpy {np.__version__}, {platform.machine()}.\n"
            f"Command: `.venv/bin/python benchmarks/physics.py {' '.join(argv or sys.argv[1:])}`"
            "\n\n"
        )
        Path(args.write).write_text(header + text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
