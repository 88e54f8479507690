"""Viewers of results: plots, an animation and an interactive HTML replay.

They take result objects (:class:`mobipulator.sim.SimResult`) and compute no physics: what they
show between samples is geometry on the poses the simulator recorded
(:mod:`mobipulator.viz.scene`). Plot functions follow one template,
``plot_x(result, ax=None, *, option=...) -> Axes``.

Modules: :mod:`.plot` (trajectory), :mod:`.timeline` (wheel speeds, clearances),
:mod:`.overview` (both), :mod:`.animation` (GIF, MP4), :mod:`.replay` (the HTML replay),
:mod:`.scene` (what is drawn, as arrays), :mod:`.outputs` (every picture into a folder),
:mod:`.run_plot` and :mod:`.run_replay` (an executor run), :mod:`.calibration_plot`.
"""

from mobipulator.viz.animation import save_animation
from mobipulator.viz.outputs import write_visuals
from mobipulator.viz.overview import plot_result, save_result_plot
from mobipulator.viz.plot import plot_trajectory, save_trajectory_plot
from mobipulator.viz.replay import replay_html, save_replay
from mobipulator.viz.timeline import (
    plot_clearances,
    plot_timeline,
    plot_wheel_speeds,
    save_timeline_plot,
)

__all__ = [
    "plot_clearances",
    "plot_result",
    "plot_timeline",
    "plot_trajectory",
    "plot_wheel_speeds",
    "replay_html",
    "save_animation",
    "save_replay",
    "save_result_plot",
    "save_timeline_plot",
    "save_trajectory_plot",
    "write_visuals",
]
