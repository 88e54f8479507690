"""Timelines of a simulation result: wheel speeds with segment labels, clearances per constraint.

Both follow the template of :mod:`mobipulator.viz.plot` (``plot_x(result, ax=None, *, ...)``).
The wheel speeds come from the plan's segments, the clearances from the samples the simulator
recorded (``result.trajectory.clearances``, columns in CONSTRAINT_NAMES order); nothing here is
recomputed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator.constraints import CONSTRAINT_NAMES
from mobipulator.errors import InvalidValueError
from mobipulator.sim.result import SimResult
from mobipulator.viz.plot import new_axes, pyplot, save_figure
from mobipulator.viz.scene import EVENT_COLOUR, FOOT_COLOUR, HAND_COLOUR

#: Line style of each wheel w1..w4: hands orange, feet blue, left solid, right dashed.
WHEEL_STYLES = (
    {"color": HAND_COLOUR, "ls": "-", "lw": 2.6, "alpha": 0.75},
    {"color": "#b35900", "ls": "--", "lw": 1.4},
    {"color": FOOT_COLOUR, "ls": "-", "lw": 2.6, "alpha": 0.75},
    {"color": "#0b3c61", "ls": "--", "lw": 1.4},
)
YSCALES = ("symlog", "linear")


@dataclass(frozen=True)
class Band:
    """Consecutive segments that share a label: times [s] and segment indices (inclusive)."""

    start: float
    end: float
    label: str
    first: int
    last: int


def segment_starts(result: SimResult) -> np.ndarray:
    """Start time [s] of every segment of the plan, plus the plan's end: shape (n + 1,)."""
    return np.concatenate([[0.0], np.cumsum(result.plan.durations())])


def segment_bands(result: SimResult) -> list[Band]:
    """The plan's segments grouped into runs of equal labels."""
    edges = segment_starts(result)
    bands: list[Band] = []
    for i, seg in enumerate(result.plan.segments):
        if bands and bands[-1].label == seg.label:
            b = bands[-1]
            bands[-1] = Band(b.start, float(edges[i + 1]), b.label, b.first, i)
        else:
            bands.append(Band(float(edges[i]), float(edges[i + 1]), seg.label, i, i))
    return bands


def _write_band_labels(ax: Any, bands: list[Band], y: float) -> None:
    """Each band's label centred in it, shortened with an ellipsis until it fits (measured)."""
    fig = ax.figure
    fig.draw_without_rendering()  # the final layout, so that widths in pixels are right
    renderer = fig.canvas.get_renderer()
    for band in bands:
        x = ax.transData.transform([[band.start, 0.0], [band.end, 0.0]])[:, 0]
        room = (x[1] - x[0]) - 4.0
        text = band.label
        art = ax.text(
            0.5 * (band.start + band.end),
            y,
            text,
            ha="center",
            va="center",
            fontsize=7.5,
            color="0.25",
            clip_on=True,
        )
        while text and art.get_window_extent(renderer).width > room:
            text = text[:-1]
            art.set_text(text.rstrip() + "…" if len(text) >= 3 else "")
            if len(text) < 3:
                text = ""
        if not art.get_text():
            art.remove()


#: Events named one by one in a legend; beyond this many the rest are counted.
MAX_EVENT_LABELS = 5


def _mark_events(ax: Any, result: SimResult, label: bool, *, each: bool = True) -> None:
    """Dotted lines at the events; ``each`` names them in the legend (up to MAX_EVENT_LABELS),
    else one entry stands for all."""
    n = len(result.events)
    for j, e in enumerate(result.events):
        text = None
        if label and each and j < MAX_EVENT_LABELS:
            text = f"event: {e.constraint} at {e.time:.3f} s"
        elif label and not each and j == 0:
            text = "constraint event" + ("s" if n > 1 else "")
        ax.axvline(e.time, color=EVENT_COLOUR, ls=":", lw=1.3, label=text, zorder=1)
    if label and each and n > MAX_EVENT_LABELS:
        ax.plot(
            [], [], color=EVENT_COLOUR, ls=":", lw=1.3, label=f"... {n - MAX_EVENT_LABELS} more"
        )
    if label and n and result.end_time < result.plan.duration:
        ax.axvspan(
            result.end_time,
            result.plan.duration,
            color="0.85",
            alpha=0.6,
            lw=0,
            label="not run (stopped at the event)",
            zorder=0,
        )


def plot_wheel_speeds(
    result: SimResult,
    ax: Any = None,
    *,
    labels: bool = True,
    events: bool = True,
    legend: bool = True,
) -> Any:
    """Wheel speeds w1..w4 [rad/s] of the plan against time, with the segments' labels.

    Args:
        result: the simulation whose plan is shown.
        ax: matplotlib Axes to draw in; None makes a new figure.
        labels: write each run of equally labelled segments' label in its band (shortened to
            fit; the bands alternate in shade either way).
        events: mark the constraint events (and the part of the plan not run after a stop).
        legend: draw a legend to the right of the Axes.

    Returns:
        The matplotlib Axes.
    """
    ax = new_axes(ax, (10, 3.5))
    plan = result.plan
    edges = segment_starts(result)
    W = plan.wheel_speed_array()
    bands = segment_bands(result)
    for k, band in enumerate(bands):
        if k % 2:
            ax.axvspan(band.start, band.end, color="0.93", lw=0, zorder=0)
    if W.size:
        for j in range(4):
            ax.stairs(W[:, j], edges, baseline=None, label=f"w{j + 1}", **WHEEL_STYLES[j])
    limit = plan.robot.max_wheel_speed
    ax.axhline(0.0, color="0.5", lw=0.6)
    for s in (-limit, limit):
        ax.axhline(s, color="0.6", lw=0.8, ls=(0, (2, 3)))
    peak = max(limit, float(np.abs(W).max()) if W.size else 0.0)
    ax.set_ylim(-1.12 * peak, 1.45 * peak)
    span = max(float(edges[-1]), 1e-9)
    ax.set_xlim(0.0, span)
    if events:
        _mark_events(ax, result, legend, each=False)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("wheel speed [rad/s]")
    ax.set_title(f"wheel speeds: {len(plan.segments)} segments, {plan.duration:.2f} s")
    if legend and ax.get_legend_handles_labels()[1]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    if labels and bands:  # last: their room depends on the final layout
        _write_band_labels(ax, bands, 1.22 * peak)
    return ax


def _clearance_style(name: str) -> dict[str, Any]:
    """Colour by what a constraint concerns: hands orange, feet blue, desk grey, sheet olive."""
    cmap = {
        "hand_on_sheet_1": (HAND_COLOUR, "-"),
        "hand_on_sheet_2": (HAND_COLOUR, "--"),
        "foot_off_sheet_3": (FOOT_COLOUR, "-"),
        "foot_off_sheet_4": (FOOT_COLOUR, "--"),
        "wheel_on_desk_1": ("0.35", "-"),
        "wheel_on_desk_2": ("0.35", "--"),
        "wheel_on_desk_3": ("0.6", "-"),
        "wheel_on_desk_4": ("0.6", "--"),
        "sheet_on_desk": ("#808000", "-"),
        "robot_clear_of_obstacles": ("#9467bd", "-"),
        "sheet_clear_of_obstacles": ("#9467bd", "--"),
    }
    colour, ls = cmap.get(name, ("black", "-"))
    return {"color": colour, "ls": ls, "lw": 1.3}


def _draw_clearance_curves(ax: Any, t: np.ndarray, C: np.ndarray, yscale: str) -> None:
    """One curve per constraint (``C``: samples x constraints [m], drawn in mm) against ``t``
    [s], and the y range that holds them; a constraint at +inf throughout is only counted in
    the legend."""
    shown = []
    infinite = []
    for i, name in enumerate(CONSTRAINT_NAMES[: C.shape[1]]):
        col = C[:, i]
        if not np.isfinite(col).any():
            infinite.append(name)
            continue
        ax.plot(t, col * 1000.0, label=name, **_clearance_style(name))
        shown.append(col[np.isfinite(col)])
    if infinite:
        ax.plot([], [], " ", label=f"no obstacles: {len(infinite)} constraint(s) at +inf")
    finite = np.concatenate(shown) * 1000.0 if shown else np.zeros(1)
    lo = min(float(finite.min()), -1.0)
    hi = max(float(finite.max()), 1.0)
    if yscale == "symlog":
        ax.set_yscale("symlog", linthresh=10.0, linscale=1.0)
        ax.set_ylim(lo * (1.3 if lo < -10 else 1.0) - 2.0, hi * 1.5)
    else:
        pad = 0.05 * (hi - lo)
        ax.set_ylim(lo - pad, hi + pad)


def _clearances_title(result: SimResult) -> str:
    """The plot's title: the smallest clearance [mm] and when [s] it was reached."""
    worst = min(result.min_clearance.items(), key=lambda kv: kv[1][0], default=None)
    if worst is None:
        return "clearances"
    name, (value, when) = worst
    # Rounded before printing, so that -5e-11 m shows as 0.0 mm rather than -0.0 mm.
    shown_mm = round(value * 1000, 1) + 0.0
    return f"clearances: smallest {name} {shown_mm:.1f} mm at {when:.2f} s"


def plot_clearances(
    result: SimResult,
    ax: Any = None,
    *,
    yscale: str = "symlog",
    events: bool = True,
    legend: bool = True,
) -> Any:
    """Clearance of every constraint [mm] against time, from the simulator's samples.

    Negative is violated. Constraints whose clearance is +inf throughout (the obstacle ones when
    there are no obstacles) are not drawn but named in the legend.

    Args:
        result: the simulation to show.
        ax: matplotlib Axes to draw in; None makes a new figure.
        yscale: "symlog" (linear within +-10 mm, logarithmic beyond, so that both near-misses and
            large clearances stay readable) or "linear".
        events: mark the constraint events.
        legend: draw a legend to the right of the Axes.

    Returns:
        The matplotlib Axes.
    """
    if yscale not in YSCALES:
        raise InvalidValueError("yscale", yscale, f"one of {list(YSCALES)}")
    ax = new_axes(ax, (10, 3.5))
    traj = result.trajectory
    C = np.asarray(traj.clearances, dtype=float)
    t = traj.times
    ax.set_xlim(0.0, max(float(result.plan.duration), float(t[-1]), 1e-9))
    ax.axhline(0.0, color="black", lw=0.8)
    ax.axhspan(-1e6, 0.0, color=EVENT_COLOUR, alpha=0.06, lw=0)
    if C.shape[1] == 0:
        ax.text(
            0.5,
            0.5,
            "constraints were not checked in this simulation",
            transform=ax.transAxes,
            ha="center",
            va="center",
            color="0.3",
        )
        ax.set_ylim(-10, 10)
    else:
        _draw_clearance_curves(ax, t, C, yscale)
    if events:
        _mark_events(ax, result, legend)
        for e in result.events:
            ax.plot([e.time], [0.0], marker="X", ms=8, color=EVENT_COLOUR, mec="white", zorder=6)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("clearance [mm]")
    ax.set_title(_clearances_title(result))
    if legend and ax.get_legend_handles_labels()[1]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7.5, frameon=False)
    return ax


def plot_timeline(result: SimResult, ax: Any = None, *, yscale: str = "symlog") -> Any:
    """Wheel speeds above clearances, sharing the time axis.

    Args:
        result: the simulation to show.
        ax: a pair of matplotlib Axes (top, bottom); None makes a new figure.
        yscale: of the clearance Axes, see :func:`plot_clearances`.

    Returns:
        The pair of Axes (wheel speeds, clearances) as a numpy array.
    """
    if ax is None:
        plt = pyplot()
        _, ax = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True, layout="constrained")
    axes = np.asarray(ax, dtype=object).reshape(-1)
    if axes.size != 2:
        raise InvalidValueError("ax", ax, "None or a pair of matplotlib Axes")
    # Clearances first: the wheel-speed labels are fitted to the final layout, legends included.
    plot_clearances(result, axes[1], yscale=yscale)
    plot_wheel_speeds(result, axes[0])
    axes[0].set_xlabel("")
    return axes


def save_timeline_plot(result: SimResult, path: str | Path, **kw: Any) -> Path:
    """Write :func:`plot_timeline` to ``path`` (PNG, SVG or PDF by extension)."""
    plt = pyplot()
    fig, ax = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True, layout="constrained")
    try:
        plot_timeline(result, ax, **kw)
    except BaseException:
        plt.close(fig)
        raise
    return save_figure(fig, path)
