"""Picture of one executor run: true path, estimate with its uncertainty ellipses, replans.

Takes a :class:`~mobipulator.control.result.RunResult` (and its scenario for the desk); computes
no physics. Two panels: the desk with the sheet's and the robot's true paths, the estimated
sheet path with 2-sigma ellipses of its position, the camera's sheet measurements, the start,
goal and final sheet outlines and a mark at every replan; and the true sheet error from its goal
over time (log scale) with the replans and corrective moves marked.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.control.result import RunResult
from mobipulator.scenario import Scenario
from mobipulator.se2 import FloatArray
from mobipulator.viz.plot import _matplotlib, save_figure
from mobipulator.viz.scene import sheet_outline


def ellipse_points(mean: FloatArray, cov: FloatArray, sigmas: float = 2.0, n: int = 40) -> Any:
    """(n, 2) points of the ``sigmas`` ellipse of a 2-D Gaussian."""
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    radii = sigmas * np.sqrt(np.maximum(vals, 0.0))
    t = np.linspace(0.0, 2.0 * math.pi, n)
    circle = np.stack([np.cos(t) * radii[0], np.sin(t) * radii[1]], -1)
    return mean + circle @ vecs.T


def plot_run(
    result: RunResult, scenario: Scenario, axes: Any = None, ellipse_every_s: float = 1.0
) -> Any:
    """Draw the two panels on ``axes`` (a pair) or a new figure; returns the figure."""
    plt = _matplotlib()
    if axes is None:
        fig, axes = plt.subplots(
            1, 2, figsize=(13, 5.5), layout="constrained", gridspec_kw={"width_ratios": [1.6, 1]}
        )
    else:
        fig = axes[0].figure
    ax, ax_err = axes
    tr = result.trace
    W, D = scenario.world.desk_size
    ax.add_patch(plt.Rectangle((0, 0), W, D, fill=False, lw=1.5, color="0.3"))
    for ob in scenario.world.obstacles:
        ax.add_patch(plt.Polygon(ob, closed=True, color="0.6", alpha=0.6))
    size = scenario.world.sheet_size
    for pose, style, label in (
        (scenario.sheet_start, dict(color="0.5", ls=":"), "sheet start"),
        (scenario.sheet_goal, dict(color="tab:green", ls="--"), "sheet goal"),
        (result.final.T_desk_sheet, dict(color="tab:blue", ls="-"), "sheet final (true)"),
    ):
        c = sheet_outline(size, pose)
        ax.plot(*np.vstack([c, c[:1]]).T, lw=1.2, label=label, **style)
    if len(tr.times):
        ax.plot(
            tr.true_sheet[:, 0],
            tr.true_sheet[:, 1],
            color="tab:blue",
            lw=1.5,
            label="sheet centre, true",
        )
        ax.plot(
            tr.true_robot[:, 0],
            tr.true_robot[:, 1],
            color="tab:orange",
            lw=1.0,
            label="robot centre, true",
        )
        ax.plot(
            tr.est_sheet[:, 0],
            tr.est_sheet[:, 1],
            color="tab:purple",
            lw=0.8,
            ls="--",
            label="sheet centre, estimate",
        )
        step = max(1, round(ellipse_every_s / max(float(np.median(np.diff(tr.times))), 1e-6)))
        for k in range(0, len(tr.times), step):
            e = ellipse_points(tr.est_sheet[k, :2], tr.est_cov_sheet[k], 2.0)
            ax.plot(e[:, 0], e[:, 1], color="tab:purple", lw=0.6, alpha=0.8)
    m = tr.measurements
    if len(m):
        ax.plot(m[:, 4], m[:, 5], ".", ms=2, color="tab:red", alpha=0.5, label="camera (sheet)")
    replans = [e for e in result.events if e.kind == "replan"]
    for i, e in enumerate(replans):
        k = int(np.searchsorted(tr.times, e.time)) if len(tr.times) else 0
        k = min(k, len(tr.times) - 1)
        if k >= 0 and len(tr.times):
            ax.plot(
                *tr.true_sheet[k, :2], "*", ms=11, color="black", label="replan" if i == 0 else None
            )
    ax.set_aspect("equal")
    ax.set_xlabel("desk x [m]")
    ax.set_ylabel("desk y [m]")
    ep, ea = result.goal_error
    ax.set_title(
        f"{scenario.name}, {result.mode} loop: {result.status.value}, "
        f"{ep * 1000:.2f} mm / {math.degrees(ea):.2f} deg, {result.replans} replan(s)",
        fontsize=10,
    )
    ax.legend(fontsize=7, loc="best")
    if len(tr.times):
        goal = np.asarray(scenario.sheet_goal, dtype=float)
        dp, da = se2.distance(tr.true_sheet, goal)
        ax_err.semilogy(tr.times, np.maximum(dp, 1e-5) * 1000, label="true position error [mm]")
        ax_err.semilogy(tr.times, np.maximum(np.degrees(da), 1e-4), label="true angle error [deg]")
        edp, _ = se2.distance(tr.est_sheet, tr.true_sheet)
        ax_err.semilogy(
            tr.times, np.maximum(edp, 1e-5) * 1000, lw=0.7, label="estimate's position error [mm]"
        )
        for e in result.events:
            if e.kind in ("replan", "correction"):
                ax_err.axvline(e.time, color="black" if e.kind == "replan" else "0.7", lw=0.6)
        tp, ta = result.tolerance
        ax_err.axhline(tp * 1000, color="tab:blue", ls=":", lw=0.8)
        ax_err.axhline(math.degrees(ta), color="tab:orange", ls=":", lw=0.8)
    ax_err.set_xlabel("world time [s] (black: replan, grey: corrective move)")
    ax_err.set_title("sheet error from its goal (dotted: tolerance)", fontsize=10)
    ax_err.legend(fontsize=7)
    return fig


def save_run_plot(result: RunResult, scenario: Scenario, path: str | Path) -> Path:
    """Write :func:`plot_run` to ``path`` (PNG, SVG or PDF by extension)."""
    plt = _matplotlib()
    fig = plot_run(result, scenario)
    try:
        return save_figure(fig, path)
    except BaseException:
        plt.close(fig)
        raise
