"""Picture of one executor run: true path, estimate with its uncertainty ellipses, replans.

Takes a :class:`~mobipulator.control.result.RunResult` (and its scenario for the desk); computes
no physics. Two panels: the desk with the sheet's and the robot's true paths, their estimated
paths with 2-sigma ellipses of the estimated positions (enlarged by a round factor the legend
states: a millimetre does not show on a desk), the camera's sheet measurements (the poses the
estimator's gate refused, and those it took after repeated refusals, marked), the start, goal
and final sheet outlines and a numbered star at every replan (at the estimated sheet it planned
from); and the true sheet error from its goal over time (log scale) with the estimate's error
and standard deviation, the numbered replans, the corrective moves and the lost camera frames.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.control.result import MEASUREMENT_FATES, RunResult, RunTrace
from mobipulator.scenario import Scenario
from mobipulator.se2 import FloatArray
from mobipulator.viz.plot import pyplot, save_figure
from mobipulator.viz.run_replay import replans_of
from mobipulator.viz.scene import sheet_outline


def ellipse_points(mean: FloatArray, cov: FloatArray, sigmas: float = 2.0, n: int = 40) -> Any:
    """(n, 2) points of the ``sigmas`` ellipse of a 2-D Gaussian."""
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    radii = sigmas * np.sqrt(np.maximum(vals, 0.0))
    t = np.linspace(0.0, 2.0 * math.pi, n)
    circle = np.stack([np.cos(t) * radii[0], np.sin(t) * radii[1]], -1)
    return mean + circle @ vecs.T


def ellipse_scale(result: RunResult, span: float, target: float = 0.05) -> float:
    """A round factor (1, 2, 5, 10, ...) that draws the median 2-sigma sheet ellipse about
    ``target`` of ``span`` [m] wide: a camera's millimetre is invisible on a desk."""
    cov = np.asarray(result.trace.est_cov_sheet)
    if not len(cov):
        return 1.0
    major = 2.0 * np.sqrt(np.maximum(np.linalg.eigvalsh(cov)[:, -1], 0.0))
    med = float(np.median(major))
    if med <= 0:
        return 1.0
    want = target * span / med
    steps = [1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0]
    return max([v for v in steps if v <= want] or [1.0])


def plot_run(
    result: RunResult,
    scenario: Scenario,
    axes: Any = None,
    ellipse_every_s: float = 1.0,
    ellipse_factor: float | None = None,
) -> Any:
    """Draw the two panels on ``axes`` (a pair) or a new figure; returns the figure.

    The ellipses are drawn ``ellipse_factor`` times their size (None: :func:`ellipse_scale`),
    said in the legend."""
    plt = pyplot()
    if axes is None:
        fig, axes = plt.subplots(
            1, 2, figsize=(13, 5.5), layout="constrained", gridspec_kw={"width_ratios": [1.6, 1]}
        )
    else:
        fig = axes[0].figure
    ax, ax_err = axes
    replans = replans_of(result)
    _draw_desk(ax, result, scenario)
    if len(result.trace.times):
        _draw_paths(ax, result.trace)
        _draw_ellipses(ax, result, ellipse_every_s, ellipse_factor)
    _draw_measurements(ax, result.trace)
    _draw_replan_stars(ax, result, replans)
    ax.set_aspect("equal")
    ax.set_xlabel("desk x [m]")
    ax.set_ylabel("desk y [m]")
    ep, ea = result.goal_error
    ax.set_title(
        f"{scenario.name}, {result.mode} loop: {result.status.value}, "
        f"{ep * 1000:.2f} mm / {math.degrees(ea):.2f} deg, {result.replans} replan(s)",
        fontsize=10,
    )
    ax.legend(fontsize=6.5, loc="best")
    if len(result.trace.times):
        _draw_errors(ax_err, result, scenario, replans)
    ax_err.set_xlabel("world time [s] (black: replan n, grey: corrective move)")
    ax_err.set_title("sheet error from its goal (dotted: tolerance)", fontsize=10)
    ax_err.legend(fontsize=7)
    return fig


def _draw_desk(ax: Any, result: RunResult, scenario: Scenario) -> None:
    """The desk, its obstacles and the sheet's start, goal and true final outlines."""
    plt = pyplot()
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


def _draw_paths(ax: Any, tr: RunTrace) -> None:
    """The true and the estimated paths of the sheet's and the robot's centres (desk frame)."""
    for xy, colour, lw, ls, label in (  # ls None: the default line style
        (tr.true_sheet, "tab:blue", 1.5, None, "sheet centre, true"),
        (tr.true_robot, "tab:orange", 1.0, None, "robot centre, true"),
        (tr.est_sheet, "tab:purple", 0.8, "--", "sheet centre, estimate"),
        (tr.est_robot, "tab:brown", 0.7, "--", "robot centre, estimate"),
    ):
        ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=lw, ls=ls, label=label)


def _draw_ellipses(ax: Any, result: RunResult, every_s: float, factor: float | None) -> None:
    """The 2-sigma ellipses of the estimated sheet and robot positions every ``every_s``
    seconds from the first plan on, ``factor`` times their size (None: :func:`ellipse_scale`
    of the paths' span)."""
    tr = result.trace
    pts = np.concatenate([tr.true_sheet[:, :2], tr.true_robot[:, :2]])
    span = float(max(np.ptp(pts[:, 0]), np.ptp(pts[:, 1]), 0.05))
    k_scale = factor if factor is not None else ellipse_scale(result, span)
    step = max(1, round(every_s / max(float(np.median(np.diff(tr.times))), 1e-6)))
    # From the first plan on: the settling before it starts from the prior (centimetres).
    first = next((e.time for e in result.events if e.kind == "plan"), float(tr.times[0]))
    k0 = min(int(np.searchsorted(tr.times, first - 1e-12)), len(tr.times) - 1)
    for j, k in enumerate(range(k0, len(tr.times), step)):
        for mean, cov, colour, what in (
            (tr.est_sheet[k, :2], tr.est_cov_sheet[k], "tab:purple", "sheet"),
            (tr.est_robot[k, :2], tr.est_cov_robot[k], "tab:brown", "robot"),
        ):
            e = ellipse_points(mean, cov * k_scale**2, 2.0)
            name: str | None = None
            if j == 0:
                times = "" if k_scale == 1 else f", drawn x{k_scale:g}"
                name = f"{what} estimate's 2-sigma ellipse{times}"
            ax.plot(e[:, 0], e[:, 1], color=colour, lw=0.6, alpha=0.8, label=name)


def _draw_measurements(ax: Any, tr: RunTrace) -> None:
    """The camera's sheet positions the estimator fused, and the poses (robot or sheet) its
    gate refused or took again after repeated refusals, marked."""
    m = tr.measurements
    if not len(m):
        return
    fates = np.asarray(tr.measurement_fates, dtype=int).reshape(-1, 2)
    if len(fates) != len(m):
        fates = np.ones((len(m), 2), dtype=int)
    sheet_fate = fates[:, 1]
    fused = sheet_fate == MEASUREMENT_FATES.index("fused")
    ax.plot(m[fused, 4], m[fused, 5], ".", ms=2, color="tab:red", alpha=0.5, label="camera (sheet)")
    for fate, marker, colour in (("gated", "x", "black"), ("reacquired", "o", "tab:orange")):
        sel = (fates == MEASUREMENT_FATES.index(fate)).any(axis=1)
        if sel.any():
            robot_sel = fates[:, 0] == MEASUREMENT_FATES.index(fate)
            xs = np.concatenate([m[sel & ~robot_sel, 4], m[robot_sel, 1]])
            ys = np.concatenate([m[sel & ~robot_sel, 5], m[robot_sel, 2]])
            ax.plot(
                xs,
                ys,
                marker,
                ms=5,
                mfc="none",
                color=colour,
                label=f"camera pose {'refused by the gate' if fate == 'gated' else fate}",
            )


def _draw_replan_stars(ax: Any, result: RunResult, replans: list[dict[str, Any]]) -> None:
    """A numbered star at every replan: the sheet of the plan it made, else the estimate at
    its time."""
    tr = result.trace
    for i, r in enumerate(replans):
        if r["plan"] is not None and r["plan"] < len(result.plan_starts):
            xy = np.asarray(result.plan_starts[r["plan"]].T_desk_sheet[:2], dtype=float)
        elif len(tr.times):
            k = min(int(np.searchsorted(tr.times, r["time"] - 1e-12)), len(tr.times) - 1)
            xy = tr.est_sheet[k, :2]
        else:
            continue
        ax.plot(*xy, "*", ms=12, color="black", label="replan (number)" if i == 0 else None)
        ax.annotate(
            str(i + 1), xy, xytext=(5, 4), textcoords="offset points", fontsize=8, weight="bold"
        )


def _draw_errors(
    ax_err: Any, result: RunResult, scenario: Scenario, replans: list[dict[str, Any]]
) -> None:
    """The true sheet's error from its goal over time [mm, deg] (log scale), the estimate's
    error and standard deviation [mm], the corrective moves, the numbered replans, the lost
    camera frames and the tolerance."""
    tr = result.trace
    goal = np.asarray(scenario.sheet_goal, dtype=float)
    dp, da = se2.distance(tr.true_sheet, goal)
    ax_err.semilogy(tr.times, np.maximum(dp, 1e-5) * 1000, label="true position error [mm]")
    ax_err.semilogy(tr.times, np.maximum(np.degrees(da), 1e-4), label="true angle error [deg]")
    edp, _ = se2.distance(tr.est_sheet, tr.true_sheet)
    ax_err.semilogy(
        tr.times, np.maximum(edp, 1e-5) * 1000, lw=0.7, label="estimate's position error [mm]"
    )
    std = 1000 * np.sqrt(np.maximum(np.linalg.eigvalsh(tr.est_cov_sheet)[:, -1], 1e-16))
    ax_err.semilogy(tr.times, std, lw=0.7, ls="--", label="estimate's position std [mm]")
    for e in result.events:
        if e.kind == "correction":
            ax_err.axvline(e.time, color="0.7", lw=0.6)
    for i, r in enumerate(replans):
        ax_err.axvline(r["time"], color="black", lw=0.6)
        ax_err.annotate(
            str(i + 1),
            (r["time"], 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(2, -10),
            textcoords="offset points",
            fontsize=8,
            weight="bold",
        )
    lost = np.asarray(tr.lost_frames, dtype=float)
    if len(lost):
        ax_err.plot(
            lost,
            np.full(len(lost), 1.5e-4),
            "|",
            color="0.4",
            ms=6,
            label=f"camera frame lost ({len(lost)})",
        )
    tp, ta = result.tolerance
    ax_err.axhline(tp * 1000, color="tab:blue", ls=":", lw=0.8)
    ax_err.axhline(math.degrees(ta), color="tab:orange", ls=":", lw=0.8)


def save_run_plot(result: RunResult, scenario: Scenario, path: str | Path) -> Path:
    """Write :func:`plot_run` to ``path`` (PNG, SVG or PDF by extension)."""
    plt = pyplot()
    fig = plot_run(result, scenario)
    try:
        return save_figure(fig, path)
    except BaseException:
        plt.close(fig)
        raise
