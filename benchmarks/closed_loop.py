"""Benchmark: the true final sheet error open loop against closed loop, over seeded runs.

Run: .venv/bin/python benchmarks/closed_loop.py [--runs 110] [--physics friction|mismatch]
     [--workers 2] [--write benchmarks/results-closed-loop.md] [--plots docs/images]

``--plots`` also draws one run (the one that replanned most among those that reached the goal,
or ``--picture SCENARIO:SEED``; ``--replay FILE.html`` writes its replay page too). The picture
of docs/closed-loop.md: ``--runs 0 --physics friction --picture a4-corner:1 --picture-file
docs/images/closed-loop-run.png``.

Each run takes one of the project's scenarios (in turn) and draws, from its seed, each wheel's
speed gain in [0.9, 1.1] and offset in [-0.2, 0.2] rad/s, and (friction) the friction
coefficients within +-25 % of the scenario's. The same world is run twice: the plan streamed open
loop, and the closed loop through the simulated camera of the scenario's [sensing] table (camera
seed = run seed). Reported: the distribution of the TRUE final sheet error of both, the share of
runs within 2 mm and 1 deg (the issue's goal: >= 95 % closed loop), the replans, and the world
time the closed loop added over the open loop (median). ``mismatch`` is the ideal kinematics
with the servo mismatch alone (no slip); ``friction`` the friction simulator (slip and servos).
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator import __version__
from mobipulator.control.executor import run_closed_loop, run_open_loop
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.physics import Physics
from mobipulator.scenario import Scenario, load_scenario
from mobipulator.sim import KinematicPhysics
from mobipulator.sim.servo_mismatch import ServoMismatchPhysics
from mobipulator.state import State

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted(p.stem for p in (ROOT / "scenarios").glob("*.toml"))
GOAL = (0.002, math.radians(1.0))


def draw(seed: int) -> dict[str, Any]:
    """The run's servo errors and friction scale from its seed."""
    rng = np.random.default_rng(seed)
    return {
        "gain": rng.uniform(0.9, 1.1, 4),
        "offset": rng.uniform(-0.2, 0.2, 4),
        "mu_scale": rng.uniform(0.75, 1.25, 3),
    }


def make_world(sc: Scenario, physics: str, params: dict[str, Any], seed: int) -> Physics:
    start = State(np.asarray(sc.robot_start, float).copy(), sc.shape_start)
    if physics == "mismatch":
        return ServoMismatchPhysics(
            KinematicPhysics(sc.robot, start), params["gain"], params["offset"]
        )
    from mobipulator.sim.factory import physics_for  # the friction simulator

    p = sc.physics.with_model("friction")  # type: ignore[attr-defined]
    mu = params["mu_scale"]
    p = replace(
        p,
        mu_wheel_desk=p.mu_wheel_desk * mu[0],
        mu_wheel_sheet=p.mu_wheel_sheet * mu[1],
        mu_sheet_desk=p.mu_sheet_desk * mu[2],
        wheel_speed_gain=tuple(float(v) for v in params["gain"]),
        wheel_speed_offset=tuple(float(v) for v in params["offset"]),
        seed=seed,
    )
    return physics_for(replace(sc, physics=p), rng=np.random.default_rng(seed))  # type: ignore[call-arg]


def run_scenario(name: str, seed: int) -> Scenario:
    sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    return replace(sc, sensing=replace(sc.sensing, seed=seed))


def picture(row: dict[str, Any], physics: str, path: Path, replay: Path | None = None) -> Path:
    """Run the row's closed loop again and draw it (true path, estimate, replans); with
    ``replay``, write its replay page there too."""
    from mobipulator.viz.run_plot import save_run_plot

    sc = run_scenario(row["scenario"], row["seed"])
    world = make_world(sc, physics, draw(row["seed"]), row["seed"])
    result = run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing))
    if replay is not None:
        from mobipulator.viz.run_replay import save_run_replay

        save_run_replay(result, sc, replay)
    return save_run_plot(result, sc, path)


def picture_arg(text: str) -> dict[str, Any]:
    """``SCENARIO:SEED`` of --picture."""
    name, _, seed = text.rpartition(":")
    if name not in SCENARIOS or not seed.isdigit():
        raise argparse.ArgumentTypeError(f"{text!r}: expected SCENARIO:SEED, e.g. a4-corner:1")
    return {"scenario": name, "seed": int(seed)}


def one_run(job: tuple[str, int, str]) -> dict[str, Any]:
    """Open and closed loop of one scenario and seed; a row of plain numbers."""
    name, seed, physics = job
    sc = run_scenario(name, seed)
    params = draw(seed)
    row: dict[str, Any] = {"scenario": name, "seed": seed}
    t = time.perf_counter()
    op = run_open_loop(sc, make_world(sc, physics, params, seed))
    row["open_wall_s"] = time.perf_counter() - t
    world = make_world(sc, physics, params, seed)
    t = time.perf_counter()
    cl = run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing))
    row["closed_wall_s"] = time.perf_counter() - t
    for tag, r in (("open", op), ("closed", cl)):
        row[f"{tag}_status"] = r.status.value
        row[f"{tag}_mm"] = r.goal_error[0] * 1000
        row[f"{tag}_deg"] = math.degrees(r.goal_error[1])
        row[f"{tag}_time_s"] = r.time_s
    row["replans"] = cl.replans
    row["corrections"] = cl.corrections
    row["reason"] = cl.reason
    return row


def within_goal(mm: float, deg: float) -> bool:
    return mm <= GOAL[0] * 1000 and deg <= math.degrees(GOAL[1])


def pct(values: list[float], q: float) -> float:
    """The ``q`` th percentile of the values that are numbers (NaN without any)."""
    vals = [v for v in values if not math.isnan(v)]
    return float(np.percentile(vals, q)) if vals else math.nan


def share_text(n: int, total: int) -> str:
    """``"n / total (x %)"`` of a table cell."""
    return f"{n} / {total} ({100 * n / total:.1f} %)"


def run_all(
    one: Callable[[Any], dict[str, Any]],
    jobs: list[Any],
    workers: int,
    progress: Callable[[dict[str, Any]], str],
) -> tuple[list[dict[str, Any]], float]:
    """(the rows of ``one(job)`` for every job, in the order they end; the wall time [s]),
    on ``workers`` processes; ``progress(row)`` is printed to stderr as each ends."""
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []

    def done(row: dict[str, Any]) -> None:
        rows.append(row)
        print(f"[{len(rows)}/{len(jobs)}] {progress(row)}", file=sys.stderr, flush=True)

    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            for row in pool.map(one, jobs):
                done(row)
    else:
        for j in jobs:
            done(one(j))
    return rows, time.perf_counter() - t0


def header(title: str, runs: int, wall_s: float, workers: int, command: str) -> list[str]:
    """The first lines of a results file: the title, the versions, the runs and the command."""
    return [
        f"# {title}",
        "",
        f"mobipulator {__version__}, Python {platform.python_version()}, "
        f"{platform.machine()}; {runs} runs in {wall_s:.0f} s wall with {workers} "
        "worker(s).",
        "",
        f"    {command}",
    ]


def summary(rows: list[dict[str, Any]]) -> list[str]:
    out = [
        "| | open loop | closed loop |",
        "|---|---|---|",
    ]
    for label, fn in (
        ("runs within 2 mm and 1 deg", lambda t: _share(rows, t)),
        ("runs within the scenario's tolerance", lambda t: status_share(rows, t)),
        ("median position error [mm]", lambda t: f"{pct([r[f'{t}_mm'] for r in rows], 50):.2f}"),
        (
            "95th percentile position error [mm]",
            lambda t: f"{pct([r[f'{t}_mm'] for r in rows], 95):.2f}",
        ),
        ("max position error [mm]", lambda t: f"{max(r[f'{t}_mm'] for r in rows):.2f}"),
        ("median angle error [deg]", lambda t: f"{pct([r[f'{t}_deg'] for r in rows], 50):.2f}"),
        (
            "95th percentile angle error [deg]",
            lambda t: f"{pct([r[f'{t}_deg'] for r in rows], 95):.2f}",
        ),
        ("median world time [s]", lambda t: f"{pct([r[f'{t}_time_s'] for r in rows], 50):.1f}"),
        (
            "median wall time per run [s]",
            lambda t: f"{pct([r[f'{t}_wall_s'] for r in rows], 50):.2f}",
        ),
    ):
        out.append(f"| {label} | {fn('open')} | {fn('closed')} |")
    added = [r["closed_time_s"] - r["open_time_s"] for r in rows]
    replans = [r["replans"] for r in rows]
    moves = [r["corrections"] for r in rows]
    out.append("")
    out.append(
        f"Closed loop adds a median {statistics.median(added):.1f} s of world time over the open "
        f"loop (95th percentile {pct(added, 95):.1f} s); replans per run: median "
        f"{statistics.median(replans):.0f}, max {max(replans)}; "
        f"corrective moves: median {statistics.median(moves):.0f}, max {max(moves)}."
    )
    return out


def _share(rows: list[dict[str, Any]], tag: str) -> str:
    return share_text(sum(within_goal(r[f"{tag}_mm"], r[f"{tag}_deg"]) for r in rows), len(rows))


def status_share(rows: list[dict[str, Any]], tag: str) -> str:
    """The runs of ``tag`` that ended within the scenario's tolerance (status exact)."""
    return share_text(sum(r[f"{tag}_status"] == "exact" for r in rows), len(rows))


def per_scenario(rows: list[dict[str, Any]]) -> list[str]:
    out = [
        "| scenario | runs | open median [mm] | closed median [mm] | closed max [mm] | "
        "closed max [deg] | within 2 mm / 1 deg | replans (max) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in sorted({r["scenario"] for r in rows}):
        rs = [r for r in rows if r["scenario"] == name]
        ok = sum(within_goal(r["closed_mm"], r["closed_deg"]) for r in rs)
        closed_mm = [r["closed_mm"] for r in rs]
        out.append(
            f"| {name} | {len(rs)} | {pct([r['open_mm'] for r in rs], 50):.1f} | "
            f"{pct(closed_mm, 50):.2f} | {max(closed_mm):.2f} | "
            f"{max(r['closed_deg'] for r in rs):.2f} | {ok} / {len(rs)} | "
            f"{max(r['replans'] for r in rs)} |"
        )
    return out


def plot(rows: list[dict[str, Any]], folder: Path, physics: str) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    for tag, colour in (("open", "tab:red"), ("closed", "tab:blue")):
        mm = np.sort([max(r[f"{tag}_mm"], 1e-3) for r in rows])
        deg = np.sort([max(r[f"{tag}_deg"], 1e-4) for r in rows])
        q = np.arange(1, len(mm) + 1) / len(mm)
        a1.step(mm, q, where="post", color=colour, label=f"{tag} loop")
        a2.step(deg, q, where="post", color=colour, label=f"{tag} loop")
    a1.axvline(2.0, color="0.4", ls=":", label="2 mm")
    a2.axvline(1.0, color="0.4", ls=":", label="1 deg")
    for ax, unit in ((a1, "true final sheet position error [mm]"), (a2, "angle error [deg]")):
        ax.set_xscale("log")
        ax.set_xlabel(unit)
        ax.set_ylabel("fraction of runs")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    mu = ", mu +-25 %" if physics == "friction" else ""
    fig.suptitle(
        f"{len(rows)} seeded runs ({physics}): servo gains +-10 %, offsets +-0.2 rad/s{mu}"
    )
    path = folder / f"closed-loop-errors-{physics}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=110)
    ap.add_argument("--physics", choices=("friction", "mismatch"), default="friction")
    ap.add_argument("--scenarios", nargs="*", default=SCENARIOS)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--write", type=Path, help="write the tables to this Markdown file")
    ap.add_argument("--plots", type=Path, help="write the error-distribution plot here")
    ap.add_argument(
        "--picture",
        type=picture_arg,
        metavar="SCENARIO:SEED",
        help="draw this run (instead of the one that replanned most); with --runs 0 only this",
    )
    ap.add_argument("--picture-file", type=Path, help="the run's picture (default in --plots)")
    ap.add_argument("--replay", type=Path, help="also write the drawn run's replay page here")
    args = ap.parse_args(argv)
    if args.runs == 0:
        if args.picture is None or args.picture_file is None:
            ap.error("--runs 0 needs --picture and --picture-file")
        p = picture(args.picture, args.physics, args.picture_file, args.replay)
        print(f"wrote {p}")
        return 0
    jobs = [(args.scenarios[i % len(args.scenarios)], i, args.physics) for i in range(args.runs)]
    rows, wall = run_all(
        one_run,
        jobs,
        args.workers,
        lambda row: (
            f"{row['scenario']} seed {row['seed']}: open {row['open_mm']:.1f} mm, "
            f"closed {row['closed_mm']:.2f} mm {row['closed_status']}"
        ),
    )
    lines = [
        *header(
            f"Closed loop against open loop ({args.physics})",
            len(rows),
            wall,
            args.workers,
            f".venv/bin/python benchmarks/closed_loop.py --runs {args.runs} --physics "
            f"{args.physics} --workers {args.workers}",
        ),
        "",
        *summary(rows),
        "",
        *per_scenario(rows),
    ]
    worst = sorted(rows, key=lambda r: -r["closed_mm"])[:3]
    lines += ["", "Worst closed-loop runs:", ""]
    lines += [
        f"- {r['scenario']} seed {r['seed']}: {r['closed_mm']:.2f} mm, {r['closed_deg']:.2f} deg, "
        f"{r['replans']} replans — {r['reason']}"
        for r in worst
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        args.write.write_text(text, encoding="utf-8")
    if args.plots:
        for p in plot(rows, args.plots, args.physics):
            print(f"wrote {p}")
        # The picture: the run that replanned most among those that reached the goal.
        good = [r for r in rows if r["closed_status"] == "exact"] or rows
        row = args.picture or max(good, key=lambda r: (r["replans"], r["corrections"], -r["seed"]))
        where = args.picture_file or args.plots / f"closed-loop-run-{args.physics}.png"
        p = picture(row, args.physics, where, args.replay)
        print(f"wrote {p} ({row['scenario']} seed {row['seed']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
