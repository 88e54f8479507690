"""How long `mobipulator demo` takes, whole and by part, and the GIF renderer against its peer.

Run: .venv/bin/python benchmarks/demo.py [--repeats 3]

Prints a table of medians over ``--repeats`` runs:
- the whole `mobipulator demo` as a subprocess (start-up, planning or plan loading, simulation,
  every picture), the target being under 30 s on 2 cores;
- its parts in-process on the demo's own result: simulate, the two PNGs, the GIF, the HTML page;
- the same parts for a ~22 s plan (the example plans in a row), where the GIF should take under
  ~8 s;
- the peer for the GIF: matplotlib's own FuncAnimation (blit=True) saved through PillowWriter,
  drawing the same scene at the same size and frame count.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")


from mobipulator.scenario import default_scenario
from mobipulator.schedule import Plan, load_plan
from mobipulator.sim import SimResult, simulate
from mobipulator.viz import scene
from mobipulator.viz.animation import animation_spec, frame_times, save_animation
from mobipulator.viz.plot import (
    RobotArtists,
    SheetArtists,
    draw_world,
    save_trajectory_plot,
    set_view,
)
from mobipulator.viz.replay import save_replay
from mobipulator.viz.timeline import save_timeline_plot

ROOT = Path(__file__).resolve().parent.parent


def median_time(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    times = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def demo_command() -> list[str]:
    exe = Path(sys.executable).with_name("mobipulator")
    if exe.exists():
        return [str(exe), "demo"]
    return [
        sys.executable,
        "-c",
        "import sys; from mobipulator.cli import main; sys.exit(main())",
        "demo",
    ]


def run_demo(out: Path) -> None:
    proc = subprocess.run([*demo_command(), "-o", str(out)], capture_output=True, text=True)
    if proc.returncode not in (0, 1):
        raise SystemExit(f"mobipulator demo failed ({proc.returncode}):\n{proc.stderr}")


def peer_gif(result: SimResult, path: Path) -> Path:
    """The same scene through matplotlib.animation.FuncAnimation(blit=True) + PillowWriter."""
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    spec = animation_spec(result)
    w, h = spec.size
    fig = plt.figure(figsize=(w / 100, h / 100), dpi=100)
    ax = fig.add_axes((0.1, 0.2, 0.86, 0.7))
    traj = result.trajectory
    draw_world(ax, result)
    set_view(ax, result, spec.view)
    sheet = SheetArtists(ax, result.scenario.world.sheet_size, traj.T_desk_sheet[0])
    robot = RobotArtists(ax, result.plan.robot, traj.T_desk_robot[0], label=False)
    clock = fig.text(0.96, 0.95, "", ha="right")
    times = frame_times(result, spec.frames)

    def update(i: int) -> list[Any]:
        t = float(times[i])
        T, _S, P = scene.interpolate_state(traj.times, traj.T_desk_robot, traj.T_sheet_robot, t)
        sheet.move(P)
        robot.move(T)
        clock.set_text(f"t = {t:6.2f} s")
        return [*sheet.artists, *robot.artists, clock]

    anim = FuncAnimation(fig, update, frames=spec.frames, blit=True)
    anim.save(path, writer=PillowWriter(fps=spec.fps))
    plt.close(fig)
    return path


def long_plan() -> Plan:
    names = ["parallel-park", "sweep", "sheet-parallel-park"]
    segs = []
    for name in [*names, "carry-and-turn", *names]:
        segs += load_plan(ROOT / "plans" / f"{name}.json").segments
    return load_plan(ROOT / "plans" / "sweep.json").with_segments(segs)


def parts(
    name: str, plan: Plan, tmp: Path, repeats: int, rows: list[tuple[str, str, float, str]]
) -> None:
    sc = default_scenario()
    t_sim, result = median_time(lambda: simulate(sc, plan, stop_on_violation=False), repeats)
    rows.append(
        (
            name,
            "simulate",
            t_sim,
            f"{result.end_time:.1f} s simulated, {len(result.trajectory.times)} samples",
        )
    )
    t_png, _ = median_time(
        lambda: (
            save_trajectory_plot(result, tmp / "t.png"),
            save_timeline_plot(result, tmp / "tl.png"),
        ),
        repeats,
    )
    rows.append((name, "PNG (trajectory + timeline)", t_png, "120 dpi"))
    spec = animation_spec(result)
    t_gif, gif = median_time(lambda: save_animation(result, tmp / "a.gif", progress=False), repeats)
    rows.append(
        (
            name,
            "GIF, mobipulator (blit + pillow)",
            t_gif,
            f"{spec.frames} frames {spec.size[0]}x{spec.size[1]}, "
            f"{gif.stat().st_size / 1e6:.1f} MB",
        )
    )
    t_peer, _ = median_time(lambda: peer_gif(result, tmp / "peer.gif"), repeats)
    rows.append(
        (
            name,
            "GIF, peer: FuncAnimation + PillowWriter",
            t_peer,
            f"same frames; ratio peer/ours {t_peer / t_gif:.1f}x",
        )
    )
    t_html, page = median_time(lambda: save_replay(result, tmp / "r.html"), repeats)
    rows.append((name, "HTML replay", t_html, f"{page.stat().st_size / 1e3:.0f} kB"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="runs per measurement (median)")
    args = ap.parse_args()
    rows: list[tuple[str, str, float, str]] = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        t_demo, _ = median_time(lambda: run_demo(tmp / "demo"), args.repeats)
        rows.append(
            ("demo", "`mobipulator demo` (subprocess, whole)", t_demo, "target < 30 s on 2 cores")
        )
        # The demo writes its plan even when it exits 1; a demo that wrote none is a failure.
        demo_plan = load_plan(tmp / "demo" / "plan.json")
        parts("demo plan", demo_plan, tmp, args.repeats, rows)
        parts("22 s plan", long_plan(), tmp, args.repeats, rows)
    print(
        f"cores: {os.cpu_count()}, python {sys.version.split()[0]}, "
        f"matplotlib {matplotlib.__version__}, repeats {args.repeats} (medians)"
    )
    print()
    print("| case | part | median [s] | notes |")
    print("|---|---|---:|---|")
    for case, part, t, note in rows:
        print(f"| {case} | {part} | {t:.2f} | {note} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
