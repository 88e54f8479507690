"""One figure with everything about a result: the trajectory beside its two timelines."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mobipulator.sim.result import SimResult
from mobipulator.viz.plot import plot_trajectory, pyplot, save_figure
from mobipulator.viz.timeline import plot_clearances, plot_wheel_speeds


def plot_result(result: SimResult, fig: Any = None, *, view: str = "desk") -> Any:
    """The SimResult-level plot: trajectory (left), wheel speeds and clearances (right).

    Args:
        result: the simulation to show.
        fig: matplotlib Figure to draw in (it should be empty); None makes a new one.
        view: of the trajectory, "desk" or "motion" (see :func:`plot_trajectory`).

    Returns:
        The Figure; its Axes are (trajectory, wheel speeds, clearances).
    """
    if fig is None:
        fig = pyplot().figure(figsize=(16, 7), layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=(1.15, 1.0))
    ax_traj = fig.add_subplot(grid[:, 0])
    ax_w = fig.add_subplot(grid[0, 1])
    ax_c = fig.add_subplot(grid[1, 1], sharex=ax_w)
    plot_trajectory(result, ax_traj, view=view)
    plot_clearances(result, ax_c)  # first: the wheel-speed labels fit the final layout
    plot_wheel_speeds(result, ax_w)
    ax_w.set_xlabel("")
    return fig


def save_result_plot(result: SimResult, path: str | Path, **kw: Any) -> Path:
    """Write :func:`plot_result` to ``path`` (PNG, SVG or PDF by extension)."""
    fig = pyplot().figure(figsize=(16, 7), layout="constrained")
    try:
        plot_result(result, fig, **kw)
    except BaseException:
        pyplot().close(fig)
        raise
    return save_figure(fig, path)
