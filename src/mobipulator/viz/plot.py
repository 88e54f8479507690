"""Trajectory plot of a simulation result (matplotlib); takes results, computes no physics.

Every plot function of :mod:`mobipulator.viz` follows one template (as python-control's do):
``plot_x(result, ax=None, *, option=...) -> Axes``. It draws into ``ax`` (a new figure when None),
takes only keyword options, raises TypeError on an unknown one, and returns the Axes it drew in.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mobipulator import se2
from mobipulator.atomic import atomic_path
from mobipulator.errors import InvalidValueError
from mobipulator.robot import Robot
from mobipulator.sim.result import Event, SimResult
from mobipulator.viz import scene
from mobipulator.viz.scene import (
    DESK_FACE,
    EVENT_COLOUR,
    FOOT_COLOUR,
    GOAL_COLOUR,
    HAND_COLOUR,
    OBSTACLE_FACE,
    ROBOT_COLOUR,
    SHEET_EDGE,
    SHEET_FACE,
)

VIEWS = ("desk", "motion")


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend (imported when first drawn: the viz extra)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def new_axes(ax: Any, figsize: tuple[float, float]) -> Any:
    """``ax``, or the Axes of a new figure of ``figsize`` [inch] when ``ax`` is None."""
    if ax is not None:
        return ax
    plt = pyplot()
    _, ax = plt.subplots(figsize=figsize, layout="constrained")
    return ax


class RobotArtists:
    """The matplotlib artists of one drawn robot, movable without re-creating them."""

    def __init__(
        self, ax: Any, robot: Robot, T_desk_robot: ArrayLike, *, alpha: float = 1.0, label: bool
    ) -> None:
        from matplotlib.patches import Polygon

        self.robot = robot
        o = scene.robot_outline(robot, T_desk_robot)
        self.footprint = Polygon(
            o.footprint, closed=True, fc="white", ec=ROBOT_COLOUR, lw=1.0, alpha=0.6 * alpha
        )
        self.footprint.set_fill(alpha >= 1.0)
        ax.add_patch(self.footprint)
        self.wheels = []
        for k in range(4):
            hand = k < 2
            lab = None
            if label and k in (0, 2):
                lab = "hands (wheels 1, 2)" if hand else "feet (wheels 3, 4)"
            patch = Polygon(
                o.wheels[k],
                closed=True,
                fc=HAND_COLOUR if hand else FOOT_COLOUR,
                ec="black",
                lw=0.4,
                alpha=alpha,
                zorder=5,
                label=lab,
            )
            ax.add_patch(patch)
            self.wheels.append(patch)
        (self.nose,) = ax.plot(
            o.nose[:, 0], o.nose[:, 1], color=ROBOT_COLOUR, lw=1.2, alpha=alpha, zorder=5
        )

    @property
    def artists(self) -> list[Any]:
        return [self.footprint, *self.wheels, self.nose]

    def move(self, T_desk_robot: ArrayLike) -> None:
        o = scene.robot_outline(self.robot, T_desk_robot)
        self.footprint.set_xy(o.footprint)
        for k, patch in enumerate(self.wheels):
            patch.set_xy(o.wheels[k])
        self.nose.set_data(o.nose[:, 0], o.nose[:, 1])


class SheetArtists:
    """The sheet as a filled rectangle with a mark along its +x axis, movable."""

    def __init__(self, ax: Any, sheet_size: ArrayLike, T_desk_sheet: ArrayLike, **kw: Any) -> None:
        from matplotlib.patches import Polygon

        self.size = np.asarray(sheet_size, dtype=float)
        style = {"fc": SHEET_FACE, "ec": SHEET_EDGE, "lw": 1.2, "alpha": 0.55, **kw}
        self.patch = Polygon(scene.sheet_outline(self.size, T_desk_sheet), closed=True, **style)
        ax.add_patch(self.patch)
        self.mark = Polygon(
            scene.sheet_axis_mark(self.size, T_desk_sheet),
            closed=True,
            fc=style["ec"],
            ec="none",
            alpha=0.45,
        )
        ax.add_patch(self.mark)

    @property
    def artists(self) -> list[Any]:
        return [self.patch, self.mark]

    def move(self, T_desk_sheet: ArrayLike) -> None:
        self.patch.set_xy(scene.sheet_outline(self.size, T_desk_sheet))
        self.mark.set_xy(scene.sheet_axis_mark(self.size, T_desk_sheet))


def draw_robot(
    ax: Any, result: SimResult, T_desk_robot: np.ndarray, alpha: float = 1.0, label: bool = False
) -> RobotArtists:
    """Robot footprint with its hands (orange) and feet (blue) marked; returns its artists."""
    return RobotArtists(ax, result.plan.robot, T_desk_robot, alpha=alpha, label=label)


def draw_world(ax: Any, result: SimResult, *, ghosts: bool = True) -> None:
    """The static part of a scene: desk, obstacles and (with ``ghosts``) the sheet's start and
    goal and the robot's start."""
    from matplotlib.patches import Polygon, Rectangle

    sc = result.scenario
    world = sc.world
    W, D = world.desk_size
    ax.add_patch(Rectangle((0, 0), W, D, fc=DESK_FACE, ec="0.3", lw=1.5, label="desk", zorder=0))
    for i, ob in enumerate(world.obstacles):
        ax.add_patch(
            Polygon(
                ob,
                closed=True,
                fc=OBSTACLE_FACE,
                ec="0.2",
                hatch="//",
                alpha=0.8,
                label="obstacle" if i == 0 else None,
            )
        )
    if not ghosts:
        return
    ax.add_patch(
        Polygon(
            scene.sheet_outline(world.sheet_size, sc.sheet_start),
            closed=True,
            fill=False,
            ec="0.45",
            ls="--",
            lw=1.0,
            label="sheet start",
        )
    )
    ax.add_patch(
        Polygon(
            scene.sheet_outline(world.sheet_size, sc.sheet_goal),
            closed=True,
            fc=GOAL_COLOUR,
            alpha=0.15,
            ec=GOAL_COLOUR,
            lw=1.2,
            label="sheet goal",
        )
    )
    start = scene.robot_outline(result.plan.robot, sc.robot_start)
    ax.add_patch(Polygon(start.footprint, closed=True, fill=False, ec="0.45", ls=":", lw=1.0))


def set_view(ax: Any, result: SimResult, view: str) -> None:
    """Limits of a scene's axes: the whole desk, or the region the motion covers."""
    if view not in VIEWS:
        raise InvalidValueError("view", view, f"one of {list(VIEWS)}")
    W, D = (float(v) for v in result.scenario.world.desk_size)
    if view == "desk":
        box = np.array([-0.02 * W, 1.02 * W, -0.02 * D, 1.02 * D])
    else:
        box = scene.motion_bounds(
            covered_points(result), 0.03, (-0.02 * W, 1.02 * W, -0.02 * D, 1.02 * D)
        )
    ax.set_aspect("equal")
    ax.set_xlim(box[0], box[1])
    ax.set_ylim(box[2], box[3])
    ax.set_xlabel("desk x [m]")
    ax.set_ylabel("desk y [m]")


def covered_points(result: SimResult) -> np.ndarray:
    """Every sheet corner and footprint corner at the samples, the start and the goal (and the
    ideal ghost's sheet) [m]."""
    sc = result.scenario
    traj = result.trajectory
    size = sc.world.sheet_size
    poses = [traj.T_desk_sheet, sc.sheet_goal[None]]
    if result.ideal is not None:
        poses.append(result.ideal.T_desk_sheet)  # the ideal ghost stays in view too
    sheets = scene.sheet_outline(size, np.vstack(poses))
    foot = se2.apply(traj.T_desk_robot[:, None, :], result.plan.robot.footprint())
    return np.concatenate([sheets.reshape(-1, 2), foot.reshape(-1, 2)])


def event_point(event: Event) -> tuple[float, float]:
    """Where an event is drawn [m], desk frame: its witness point (the wheel contact, the sheet
    corner, the point in the obstacle), or the robot centre for an event that carries none."""
    p = event.T_desk_robot[:2] if event.point_desk is None else event.point_desk
    return float(p[0]), float(p[1])


def plot_trajectory(
    result: SimResult,
    ax: Any = None,
    footprints: int = 6,
    title: str | None = None,
    *,
    view: str = "desk",
    legend: bool = True,
) -> Any:
    """Desk, sheet at start/goal/end, robot footprints, traces and constraint events.

    Args:
        result: the simulation to show.
        ax: matplotlib Axes to draw in; None makes a new figure.
        footprints: how many robot footprints to draw, evenly spaced in time (>= 2: the start
            and the end are always drawn).
        title: the Axes title; None gives the scenario, the status and the final sheet error.
        view: "desk" shows the whole desk, "motion" the region robot and sheet cover.
        legend: draw a legend to the right of the Axes.

    Returns:
        The matplotlib Axes.
    """
    if isinstance(footprints, bool) or not isinstance(footprints, int) or footprints < 2:
        raise InvalidValueError("footprints", footprints, "an integer >= 2")
    ax = new_axes(ax, (10, 6))
    sc = result.scenario
    world = sc.world
    traj = result.trajectory
    draw_world(ax, result)
    SheetArtists(ax, world.sheet_size, result.final.T_desk_sheet, label="sheet end")
    ax.plot(
        traj.T_desk_sheet[:, 0],
        traj.T_desk_sheet[:, 1],
        color=SHEET_EDGE,
        lw=1.2,
        label="sheet centre trace",
    )
    ax.plot(
        traj.T_desk_robot[:, 0],
        traj.T_desk_robot[:, 1],
        color=ROBOT_COLOUR,
        lw=1.0,
        ls="-.",
        label="robot centre trace",
    )
    _draw_ideal_and_slip(ax, result)
    n = len(traj.times)
    picks = np.unique(np.linspace(0, n - 1, footprints).round().astype(int))
    for i in picks:
        last = i == n - 1
        draw_robot(ax, result, traj.T_desk_robot[i], alpha=1.0 if last else 0.35, label=last)
    for e in result.events:
        x, y = event_point(e)
        ax.scatter(
            [x],
            [y],
            marker="X",
            s=90,
            c=EVENT_COLOUR,
            ec="white",
            zorder=7,
            label=f"event: {e.constraint} at {e.time:.3f} s",
        )
    set_view(ax, result, view)
    dpos, dth = result.goal_error()
    ax.set_title(
        title
        or f"{sc.name}: {result.status}, sheet error {dpos * 1000:.1f} mm, "
        f"{np.degrees(dth):.1f} deg, {result.end_time:.2f} s"
    )
    if legend:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    return ax


def _draw_ideal_and_slip(ax: Any, result: SimResult) -> None:
    """For a run of a model other than the ideal one: the ideal model's traces and final sheet
    (the ghost) and the wheels' slip marks coloured by slip speed."""
    from matplotlib.patches import Polygon

    ideal = result.ideal
    if ideal is not None and len(ideal.times):
        ax.plot(
            ideal.T_desk_sheet[:, 0],
            ideal.T_desk_sheet[:, 1],
            color=scene.IDEAL_GHOST_COLOUR,
            lw=1.0,
            ls="--",
            label="ideal model: sheet centre",
        )
        ax.plot(
            ideal.T_desk_robot[:, 0],
            ideal.T_desk_robot[:, 1],
            color=scene.IDEAL_GHOST_COLOUR,
            lw=0.8,
            ls=":",
            label="ideal model: robot centre",
        )
        ax.add_patch(
            Polygon(
                scene.sheet_outline(result.scenario.world.sheet_size, ideal.T_desk_sheet[-1]),
                closed=True,
                fill=False,
                ec=scene.IDEAL_GHOST_COLOUR,
                ls="--",
                lw=1.2,
                label="ideal model: sheet end",
            )
        )
    marks = scene.slip_marks(
        result.plan.robot, result.trajectory.T_desk_robot, result.trajectory.slip_speed
    )
    if len(marks):
        sc = ax.scatter(
            marks[:, 0],
            marks[:, 1],
            c=1000 * marks[:, 2],
            s=10,
            cmap="plasma",
            vmin=0.0,
            vmax=1000 * scene.SLIP_MARK_MAX,
            zorder=6,
            label=f"wheel slip > {1000 * scene.SLIP_MARK_MIN:g} mm/s",
        )
        ax.figure.colorbar(sc, ax=ax, shrink=0.6, pad=0.01, label="wheel slip speed [mm/s]")


def save_figure(fig: Any, path: str | Path, dpi: int = 120) -> Path:
    """Write ``fig`` to ``path`` (PNG, SVG or PDF by extension), creating folders, and close it."""
    plt = pyplot()
    p = Path(path)
    try:
        with atomic_path(p) as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)
    return p


def save_trajectory_plot(result: SimResult, path: str | Path, **kw: Any) -> Path:
    """Write the trajectory plot to ``path`` (PNG, SVG or PDF by extension).

    Keyword arguments go to :func:`plot_trajectory`.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(10, 6), layout="constrained")
    try:
        plot_trajectory(result, ax=ax, **kw)
    except BaseException:
        plt.close(fig)
        raise
    return save_figure(fig, path)
