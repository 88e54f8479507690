"""Trajectory plot of a simulation result (matplotlib); takes results, computes no physics."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mobipulator import geometry, se2
from mobipulator.sim.result import SimResult

HAND_COLOUR = "tab:orange"
FOOT_COLOUR = "tab:blue"


def _matplotlib() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _draw_rect(ax: Any, T: np.ndarray, size: np.ndarray, **kw: Any) -> None:
    from matplotlib.patches import Polygon

    ax.add_patch(Polygon(geometry.rectangle_corners(T, size), closed=True, **kw))


def draw_robot(
    ax: Any, result: SimResult, T_desk_robot: np.ndarray, alpha: float = 1.0, label: bool = False
) -> None:
    """Robot footprint with its hands (orange) and feet (blue) marked."""
    from matplotlib.patches import Polygon

    robot = result.plan.robot
    foot = se2.apply(T_desk_robot, robot.footprint())
    ax.add_patch(Polygon(foot, closed=True, fill=False, ec="0.2", lw=1.0, alpha=alpha))
    wheels = se2.apply(T_desk_robot, robot.wheel_positions())
    ax.scatter(
        wheels[:2, 0],
        wheels[:2, 1],
        s=18,
        c=HAND_COLOUR,
        zorder=5,
        alpha=alpha,
        label="hands (wheels 1, 2)" if label else None,
    )
    ax.scatter(
        wheels[2:, 0],
        wheels[2:, 1],
        s=18,
        c=FOOT_COLOUR,
        zorder=5,
        alpha=alpha,
        label="feet (wheels 3, 4)" if label else None,
    )
    nose = se2.apply(T_desk_robot, np.array([[0.0, 0.0], [robot.a + robot.c, 0.0]]))
    ax.plot(nose[:, 0], nose[:, 1], color="0.2", lw=1.0, alpha=alpha)


def plot_trajectory(
    result: SimResult, ax: Any = None, footprints: int = 6, title: str | None = None
) -> Any:
    """Desk, sheet at start/goal/end, robot footprints, traces and constraint events.

    Returns the matplotlib Axes.
    """
    plt = _matplotlib()
    if ax is None:
        _, ax = plt.subplots(figsize=(8, 6.5), constrained_layout=True)
    sc = result.scenario
    world = sc.world
    W, D = world.desk_size
    ax.add_patch(plt.Rectangle((0, 0), W, D, fc="0.96", ec="0.3", lw=1.5, label="desk"))
    for ob in world.obstacles:
        from matplotlib.patches import Polygon

        ax.add_patch(Polygon(ob, closed=True, fc="0.55", ec="0.2", hatch="//", alpha=0.8))
    traj = result.trajectory
    _draw_rect(
        ax,
        sc.sheet_start,
        world.sheet_size,
        fill=False,
        ec="0.5",
        ls="--",
        lw=1.0,
        label="sheet start",
    )
    _draw_rect(
        ax,
        sc.sheet_goal,
        world.sheet_size,
        fc="tab:green",
        alpha=0.12,
        ec="tab:green",
        lw=1.2,
        label="sheet goal",
    )
    _draw_rect(
        ax,
        result.final.T_desk_sheet,
        world.sheet_size,
        fc="khaki",
        alpha=0.45,
        ec="olive",
        lw=1.2,
        label="sheet end",
    )
    ax.plot(
        traj.T_desk_sheet[:, 0],
        traj.T_desk_sheet[:, 1],
        color="olive",
        lw=1.2,
        label="sheet centre trace",
    )
    ax.plot(
        traj.T_desk_robot[:, 0],
        traj.T_desk_robot[:, 1],
        color="0.2",
        lw=1.0,
        label="robot centre trace",
    )
    n = len(traj.times)
    for j, i in enumerate(np.unique(np.linspace(0, n - 1, max(2, footprints)).astype(int))):
        draw_robot(
            ax, result, traj.T_desk_robot[i], alpha=0.35 + 0.65 * (i == n - 1), label=(j == 0)
        )
    for e in result.events:
        ax.scatter(
            [e.T_desk_robot[0]],
            [e.T_desk_robot[1]],
            marker="x",
            s=80,
            c="red",
            zorder=6,
            label=f"event: {e.constraint} at {e.time:.3f} s",
        )
    ax.set_aspect("equal")
    ax.set_xlim(-0.02 * W, 1.02 * W)
    ax.set_ylim(-0.02 * D, 1.02 * D)
    ax.set_xlabel("desk x [m]")
    ax.set_ylabel("desk y [m]")
    dpos, dth = result.goal_error()
    ax.set_title(
        title
        or f"{sc.name}: {result.status}, sheet error {dpos * 1000:.1f} mm, "
        f"{np.degrees(dth):.1f} deg, {result.end_time:.2f} s"
    )
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    return ax


def save_trajectory_plot(result: SimResult, path: str | Path, **kw: Any) -> Path:
    """Write the trajectory plot to ``path`` (PNG, SVG or PDF by extension)."""
    plt = _matplotlib()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(10, 6), constrained_layout=True)
    plot_trajectory(result, ax=ax, **kw)
    fig.savefig(p, dpi=120)
    plt.close(fig)
    return p
