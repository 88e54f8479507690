"""Benchmark: the closed loop in worlds the software does not know (benchmarks/unknown_world.py).

Run: nice -n 10 .venv/bin/python benchmarks/closed_loop_unknown.py [--runs 30] [--kind nominal]
     [--workers 2] [--write benchmarks/results-closed-loop-unknown.md]

Each run takes one of the project's scenarios (``--tasks scenarios``, the default), one of the
generated open, edge, corner and rotation tasks (``--tasks generated``:
:func:`mobipulator.planning.search_tasks.random_task` of the run's seed, the categories in turn)
or both in turn (``--tasks all``), and draws a world from its seed
(``unknown_world.draw_world``: servos with a lag, a dead band, gains, offsets and wheel radii
off; a sheet held viscously to the desk, more in some places; a late camera that drops frames
and now and then reports a pose 2 cm off). The same world is run three times in one process:

- ``open``: the plan streamed open loop;
- ``today``: the closed loop with the options the executor had before online identification,
  honest finish and frame gating (:func:`today_options`);
- ``closed``: the closed loop with the executor's defaults;
- ``robot`` (only when asked for, ``--variants ... robot``): the robot path, ``robot
  run-closed``'s :func:`~mobipulator.hardware.robot_link.run_robot_closed_loop` against the
  real firmware in libsimavr (``robot sim``'s :class:`~mobipulator.hardware.virtual_world.
  VirtualWorld`) whose model servos' gains are 10 % off the calibration, driving the same
  drawn world (its servos' lag, dead band, gains and offsets on top) in wall time, seen by the
  simulated camera with the draw's latency and dropout (no outliers), in windows of 0.1 s.
  It needs the firmware toolchain (``make system-deps``) and takes the plan's time in wall
  time.

Reported per variant: the share of runs within 2 mm and 1 deg AND the scenario's tolerance,
the medians of the true final error, the world time over the plan's duration, the runs that
claimed arrival (a "done" event) with the true sheet outside the tolerance (the goal: zero),
and the runs that ended farther from the goal than they started (position plus 0.1 m per
radian).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import unknown_world
from closed_loop import GOAL, ROOT, SCENARIOS, header, pct, run_all, share_text, status_share
from mobipulator.control.estimator import EstimatorOptions
from mobipulator.control.executor import (
    ExecutorOptions,
    run_closed_loop,
    run_open_loop,
)
from mobipulator.control.result import RunResult, sheet_goal_error
from mobipulator.scenario import Scenario, load_scenario
from mobipulator.state import State

#: The generated task categories the benchmark runs (random_task's, without obstacles).
GENERATED = ("open", "edge", "corner", "rotate")
#: What ``--tasks`` picks from.
TASK_SETS = ("scenarios", "generated", "all")
VARIANTS = ("open", "today", "closed", "robot")
#: The variants run unless asked otherwise (the robot path needs the firmware toolchain).
DEFAULT_VARIANTS = ("open", "today", "closed")


def today_options() -> ExecutorOptions:
    """The executor as it was before this benchmark's work: no online identification of the
    servos' lag and dead band, no sheet-follow factor, the finish judged on the estimate alone,
    no frame gating beyond the Mahalanobis gate, no fading of poses the gate refuses, a fixed
    settle before each corrective move, the camera's first poses awaited for one settle only."""
    return ExecutorOptions(**_TODAY)


#: The options that turn the newer measures off (filled in as they land).
_TODAY: dict[str, Any] = {
    "identify_servos": False,
    "gate_frames": False,
    "honest_finish": False,
    "estimator": EstimatorOptions(estimate_sheet_follow=False, adapt_after=0),
    "still_waits": 0,
    "first_sight_s": 0.4,
}


def scenario_for(name: str) -> Scenario:
    """A scenario of scenarios/ by its stem, or a generated task named ``CATEGORY-SEED``
    (``rotate-7``: :func:`~mobipulator.planning.search_tasks.random_task` (7, "rotate"))."""
    category, _, seed = name.rpartition("-")
    if category in GENERATED and seed.isdigit():
        from mobipulator.planning.search_tasks import random_task

        return random_task(int(seed), category).scenario
    return load_scenario(ROOT / "scenarios" / f"{name}.toml")


def job_names(tasks: str, scenarios: list[str], first_seed: int, runs: int) -> list[str]:
    """The task of each run: the scenarios in turn, the generated categories in turn (each
    with the run's seed), or both alternating."""
    names = []
    for i in range(runs):
        seed = first_seed + i
        if tasks == "scenarios":
            names.append(scenarios[i % len(scenarios)])
        elif tasks == "generated":
            names.append(f"{GENERATED[i % len(GENERATED)]}-{seed}")
        elif i % 2 == 0:
            names.append(scenarios[(i // 2) % len(scenarios)])
        else:
            names.append(f"{GENERATED[(i // 2) % len(GENERATED)]}-{seed}")
    return names


def start_of(sc: Scenario) -> State:
    return State(np.asarray(sc.robot_start, float).copy(), sc.shape_start)


def _row_of(tag: str, r: RunResult, sc: Scenario, plan_s: float) -> dict[str, Any]:
    err = r.goal_error
    start_err = sheet_goal_error(start_of(sc), sc.sheet_goal)
    tol = sc.tolerance
    within_tol = err[0] <= tol[0] and err[1] <= tol[1]
    claimed = any(e.kind == "done" for e in r.events)
    return {
        f"{tag}_status": r.status.value,
        f"{tag}_mm": err[0] * 1000,
        f"{tag}_deg": math.degrees(err[1]),
        f"{tag}_ok": within_tol and err[0] <= GOAL[0] and err[1] <= GOAL[1],
        f"{tag}_time_s": r.time_s,
        f"{tag}_extra_s": r.time_s - plan_s,
        f"{tag}_false_claim": claimed and not within_tol,
        f"{tag}_worse": err[0] + 0.1 * err[1] > start_err[0] + 0.1 * start_err[1],
        f"{tag}_replans": r.replans,
        f"{tag}_reason": r.reason,
    }


def one_run(job: tuple[str, int, str, tuple[str, ...]]) -> dict[str, Any]:
    """The variants of one scenario and seed in one drawn world; a row of plain values."""
    name, seed, kind, variants = job
    sc = scenario_for(name)
    row: dict[str, Any] = {"scenario": name, "seed": seed, "kind": kind}
    plan_s = math.nan
    for tag in variants:
        world, camera = unknown_world.make(sc.robot, start_of(sc), seed, kind)
        t = time.perf_counter()
        if tag == "open":
            r = run_open_loop(sc, world)
        elif tag == "robot":
            r = robot_run(sc, world, seed)
        else:
            opts = today_options() if tag == "today" else ExecutorOptions()
            r = run_closed_loop(sc, world, camera, opts)
        row[f"{tag}_wall_s"] = time.perf_counter() - t
        first = r.plans[0][1].duration if r.plans else math.nan
        plan_s = first if math.isnan(plan_s) else plan_s
        row.update(_row_of(tag, r, sc, first))
    row["plan_s"] = plan_s
    return row


_FIRMWARE: tuple[Path, Path] | None = None


def robot_run(sc: Scenario, world: unknown_world.UnknownWorld, seed: int) -> RunResult:
    """The robot path in ``world`` (see the module docstring): the firmware in libsimavr, its
    model servos 10 % off the nominal calibration the host uses, the closed loop of ``robot
    run-closed``; the result's errors are the world's truth."""
    import tempfile

    from mobipulator.hardware import firmware
    from mobipulator.hardware.link import Link, LinkSettings, open_serial_port
    from mobipulator.hardware.robot_link import run_robot_closed_loop
    from mobipulator.hardware.virtual_robot import ServoModelSettings, model_servo_calibration
    from mobipulator.hardware.virtual_world import VirtualWorld
    from mobipulator.sensing import SensingConfig

    global _FIRMWARE
    if _FIRMWARE is None:
        build = Path(tempfile.gettempdir()) / "mobipulator-bench-firmware"
        _FIRMWARE = (firmware.build(build).elf_path, firmware.build_simulator_library(build))
    nominal = ServoModelSettings()
    off = (1.1, 0.9, 1.1, 0.9)
    servos = ServoModelSettings(
        gains=tuple(g * f for g, f in zip(nominal.gains, off, strict=True))  # type: ignore[arg-type]
    )
    law = world.draw.camera
    sensing = SensingConfig(
        rate_hz=1.0 / law.period_s,
        latency_s=law.latency_s,
        position_noise_m=law.position_noise_m,
        angle_noise_rad=law.angle_noise_rad,
        dropout=law.dropout,
        seed=seed,
    )
    vw = VirtualWorld(*_FIRMWARE, sc, servos=servos, physics=world, sensing=sensing)
    vw.start()
    try:
        link = Link(open_serial_port(vw.port), settings=LinkSettings(ready_timeout_s=2.0))
        try:
            link.connect()
            calibration = model_servo_calibration(nominal)
            out = run_robot_closed_loop(sc, link, calibration, vw.feed, truth=vw.truth)
        finally:
            link.close()
    finally:
        vw.close()
    return out.result


def summary(rows: list[dict[str, Any]], variants: tuple[str, ...]) -> list[str]:
    out = ["| | " + " | ".join(variants) + " |", "|---|" + "---|" * len(variants)]

    def share(tag: str, key: str) -> str:
        return share_text(sum(bool(r[f"{tag}_{key}"]) for r in rows), len(rows))

    lines = (
        ("within 2 mm / 1 deg and the tolerance", lambda t: share(t, "ok")),
        ("within the scenario's tolerance", lambda t: status_share(rows, t)),
        ("median position error [mm]", lambda t: f"{pct([r[f'{t}_mm'] for r in rows], 50):.2f}"),
        ("max position error [mm]", lambda t: f"{max(r[f'{t}_mm'] for r in rows):.2f}"),
        ("median angle error [deg]", lambda t: f"{pct([r[f'{t}_deg'] for r in rows], 50):.2f}"),
        ("max angle error [deg]", lambda t: f"{max(r[f'{t}_deg'] for r in rows):.2f}"),
        (
            "median world time over the plan [s]",
            lambda t: f"{pct([r[f'{t}_extra_s'] for r in rows], 50):.1f}",
        ),
        ("arrival claimed outside the tolerance", lambda t: share(t, "false_claim")),
        ("ended farther from the goal than it started", lambda t: share(t, "worse")),
        ("median replans", lambda t: f"{pct([r[f'{t}_replans'] for r in rows], 50):.0f}"),
        (
            "median wall time per run [s]",
            lambda t: f"{pct([r[f'{t}_wall_s'] for r in rows], 50):.1f}",
        ),
    )
    for label, fn in lines:
        out.append(f"| {label} | " + " | ".join(fn(t) for t in variants) + " |")
    if "today" in variants and "closed" in variants:
        a = pct([r["closed_extra_s"] for r in rows], 50)
        b = pct([r["today_extra_s"] for r in rows], 50)
        out += ["", f"Median extra world time, closed over today: {a / b:.2f}x."]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--kind", choices=unknown_world.SETS, default="nominal")
    ap.add_argument("--scenarios", nargs="*", default=SCENARIOS)
    ap.add_argument("--tasks", choices=TASK_SETS, default="scenarios")
    ap.add_argument("--variants", nargs="*", choices=VARIANTS, default=list(DEFAULT_VARIANTS))
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--write", type=Path, help="write the tables to this Markdown file")
    args = ap.parse_args(argv)
    variants = tuple(args.variants)
    names = job_names(args.tasks, args.scenarios, args.first_seed, args.runs)
    jobs = [(n, args.first_seed + i, args.kind, variants) for i, n in enumerate(names)]

    def progress(row: dict[str, Any]) -> str:
        parts = [f"{t} {row[f'{t}_mm']:.2f} mm {row[f'{t}_deg']:.2f} deg" for t in variants]
        return f"{row['scenario']} seed {row['seed']}: " + ", ".join(parts)

    rows, wall = run_all(one_run, jobs, args.workers, progress)
    lines = [
        *header(
            f"Closed loop in unknown worlds ({args.kind})",
            len(rows),
            wall,
            args.workers,
            f"nice -n 10 .venv/bin/python benchmarks/closed_loop_unknown.py --runs {args.runs} "
            f"--first-seed {args.first_seed} --kind {args.kind} --tasks {args.tasks} "
            f"--workers {args.workers}",
        ),
        "",
        *summary(rows, variants),
    ]
    closed = [t for t in variants if t != "open"]
    if closed:
        lines += ["", "Runs outside 2 mm / 1 deg or the tolerance:", ""]
        for r in sorted(rows, key=lambda r: (r["scenario"], r["seed"])):
            for t in closed:
                if not r[f"{t}_ok"]:
                    lines.append(
                        f"- {t}: {r['scenario']} seed {r['seed']}: {r[f'{t}_mm']:.2f} mm, "
                        f"{r[f'{t}_deg']:.2f} deg, {r[f'{t}_replans']} replans — "
                        f"{r[f'{t}_reason']}"
                    )
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        args.write.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
