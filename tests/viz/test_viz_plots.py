"""The static plots: one template, and what they draw equals what the result holds."""

from __future__ import annotations

import inspect
import re
from dataclasses import replace

import matplotlib

matplotlib.use("Agg")
import itertools

import matplotlib.pyplot as plt
import numpy as np
import pytest
from PIL import Image

from mobipulator import geometry
from mobipulator.constraints import CONSTRAINT_NAMES
from mobipulator.errors import InvalidValueError
from mobipulator.viz import (
    plot_clearances,
    plot_result,
    plot_timeline,
    plot_trajectory,
    plot_wheel_speeds,
    save_result_plot,
    save_timeline_plot,
    save_trajectory_plot,
    scene,
)
from mobipulator.viz.timeline import segment_bands

AXES_PLOTS = [plot_trajectory, plot_wheel_speeds, plot_clearances]


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.mark.parametrize("fn", [*AXES_PLOTS, plot_timeline], ids=lambda f: f.__name__)
def test_plot_functions_follow_one_template(fn, carry_result):
    params = list(inspect.signature(fn).parameters.values())
    assert [p.name for p in params[:2]] == ["result", "ax"]
    assert params[1].default is None
    doc = inspect.getdoc(fn) or ""
    for p in params:
        assert re.search(rf"^\s+{p.name}( \(|:|,)", doc, re.M), (
            f"{fn.__name__}: {p.name} undocumented"
        )
    assert "Returns:" in doc
    with pytest.raises(TypeError):
        fn(carry_result, None, no_such_option=1)


@pytest.mark.parametrize("fn", AXES_PLOTS, ids=lambda f: f.__name__)
def test_plot_functions_draw_into_the_given_axes(fn, carry_result):
    fig, ax = plt.subplots()
    assert fn(carry_result, ax) is ax
    assert ax.get_xlabel().endswith("]") and ax.get_ylabel().endswith("]")  # units
    assert ax.get_title()
    new = fn(carry_result)
    assert new is not ax and new.figure is not fig


def test_timeline_returns_its_pair(carry_result):
    _fig, axes = plt.subplots(2, 1)
    out = plot_timeline(carry_result, axes)
    assert list(out) == list(axes)
    with pytest.raises(InvalidValueError):
        plot_timeline(carry_result, axes[:1])


def _polygons(ax):
    from matplotlib.patches import Polygon

    return [p for p in ax.patches if isinstance(p, Polygon)]


def test_trajectory_plot_draws_the_result(obstacle_result):
    r = obstacle_result
    ax = plot_trajectory(r, footprints=4)
    assert ax.get_aspect() == 1.0
    labels = {t.get_text() for t in ax.get_legend().get_texts()}
    assert {"desk", "obstacle", "sheet start", "sheet goal", "sheet end"} <= labels
    assert {"hands (wheels 1, 2)", "feet (wheels 3, 4)"} <= labels
    assert any(lab.startswith("event: sheet_clear_of_obstacles at 3.043") for lab in labels)
    polys = {p.get_label(): p for p in _polygons(ax)}
    world = r.scenario.world
    np.testing.assert_allclose(
        polys["sheet end"].get_xy()[:4],
        scene.sheet_outline(world.sheet_size, r.final.T_desk_sheet),
        atol=1e-12,
    )
    np.testing.assert_allclose(
        polys["sheet goal"].get_xy()[:4],
        scene.sheet_outline(world.sheet_size, r.scenario.sheet_goal),
    )
    # four footprints at evenly spaced samples: the last one is opaque and is the final pose
    hands = [
        p
        for p in _polygons(ax)
        if p.get_facecolor()[:3] == matplotlib.colors.to_rgb(scene.HAND_COLOUR)
    ]
    assert len(hands) == 2 * 4
    last = scene.robot_outline(r.plan.robot, r.trajectory.T_desk_robot[-1])
    np.testing.assert_allclose(hands[-2].get_xy()[:4], last.wheels[0], atol=1e-12)
    # traces are the sampled centres
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    np.testing.assert_allclose(
        lines["sheet centre trace"].get_xydata(), r.trajectory.T_desk_sheet[:, :2]
    )
    np.testing.assert_allclose(
        lines["robot centre trace"].get_xydata(), r.trajectory.T_desk_robot[:, :2]
    )
    # the event's cross stands at its witness (the point of the sheet in the obstacle), which
    # is far from the robot centre
    ev = r.events[0]
    crosses = [c for c in ax.collections if c.get_label().startswith("event: ")]
    assert len(crosses) == len(r.events) == 1
    np.testing.assert_array_equal(np.asarray(crosses[0].get_offsets()), [ev.point_desk])
    assert np.hypot(*(ev.point_desk - ev.T_desk_robot[:2])) > 0.05
    ob = r.scenario.world.obstacles[ev.obstacle]
    assert abs(float(geometry.inside_polygon(ev.point_desk, ob))) <= world.margins.obstacles + 1e-6


def test_event_without_a_witness_is_drawn_at_the_robot(obstacle_result):
    bare = replace(obstacle_result.events[0], point_desk=None, boundary_desk=None)
    ax = plot_trajectory(replace(obstacle_result, events=(bare,)))
    crosses = [c for c in ax.collections if c.get_label().startswith("event: ")]
    np.testing.assert_array_equal(np.asarray(crosses[0].get_offsets()), [bare.T_desk_robot[:2]])


def test_trajectory_views(carry_result):
    desk = plot_trajectory(carry_result, view="desk")
    motion = plot_trajectory(carry_result, view="motion")
    W, _D = carry_result.scenario.world.desk_size
    assert desk.get_xlim() == pytest.approx((-0.02 * W, 1.02 * W))
    x0, x1 = motion.get_xlim()
    sheets = scene.sheet_outline(
        carry_result.scenario.world.sheet_size, carry_result.trajectory.T_desk_sheet
    )
    assert x0 <= sheets[..., 0].min() and x1 >= sheets[..., 0].max()
    assert x1 - x0 < 1.04 * W
    with pytest.raises(InvalidValueError):
        plot_trajectory(carry_result, view="sky")
    with pytest.raises(InvalidValueError):
        plot_trajectory(carry_result, footprints=1)


def test_wheel_speed_plot_shows_the_plan_and_its_labels(carry_result):
    ax = plot_wheel_speeds(carry_result)
    from matplotlib.patches import StepPatch

    steps = [p for p in ax.patches if isinstance(p, StepPatch)]
    assert [s.get_label() for s in steps] == ["w1", "w2", "w3", "w4"]
    W = carry_result.plan.wheel_speed_array()
    edges = np.concatenate([[0], np.cumsum(carry_result.plan.durations())])
    for j, s in enumerate(steps):
        np.testing.assert_array_equal(s.get_data().values, W[:, j])
        np.testing.assert_allclose(s.get_data().edges, edges)
    texts = [t.get_text() for t in ax.texts]
    assert texts == [b.label for b in segment_bands(carry_result)]
    assert texts == ["carry", "carry and turn left", "centre", "carry"]


def test_equal_labels_merge_into_one_band(long_result):
    bands = segment_bands(long_result)
    labels = [s.label for s in long_result.plan.segments]
    assert len(bands) == sum(1 for i, lab in enumerate(labels) if i == 0 or lab != labels[i - 1])
    assert bands[0].start == 0 and bands[-1].end == pytest.approx(long_result.plan.duration)
    for a, b in itertools.pairwise(bands):
        assert a.end == b.start and a.last + 1 == b.first


def test_long_labels_are_shortened_to_their_band(long_result):
    ax = plot_wheel_speeds(long_result)
    fig = ax.figure
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for t in ax.texts:
        assert t.get_text()
        # no label spills far beyond its band
        bb = t.get_window_extent(renderer)
        x_mid = t.get_position()[0]
        band = next(b for b in segment_bands(long_result) if b.start <= x_mid <= b.end)
        px = ax.transData.transform([[band.start, 0], [band.end, 0]])[:, 0]
        assert bb.width <= (px[1] - px[0]) * 1.15 + 2


def test_clearance_plot_draws_the_sampled_clearances(obstacle_result, carry_result):
    for r in (obstacle_result, carry_result):
        ax = plot_clearances(r)
        lines = {ln.get_label(): ln for ln in ax.get_lines()}
        C = r.trajectory.clearances
        for i, name in enumerate(CONSTRAINT_NAMES):
            if np.isfinite(C[:, i]).any():
                np.testing.assert_allclose(lines[name].get_ydata(), C[:, i] * 1000)
                np.testing.assert_allclose(lines[name].get_xdata(), r.trajectory.times)
            else:
                assert name not in lines
        assert ax.get_yscale() == "symlog"
        lo, hi = ax.get_ylim()
        finite = C[np.isfinite(C)] * 1000
        assert lo <= finite.min() and hi >= finite.max()
    # no obstacles: the two obstacle clearances are +inf, named in the legend instead
    ax = plot_clearances(carry_result)
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "no obstacles: 2 constraint(s) at +inf" in legend
    assert "robot_clear_of_obstacles" not in legend
    # with the obstacle every constraint is drawn, and the event is marked at its time
    ax = plot_clearances(obstacle_result)
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert set(CONSTRAINT_NAMES) <= set(legend)
    ev = obstacle_result.events[0]
    vlines = [ln for ln in ax.get_lines() if ln.get_label().startswith("event:")]
    assert len(vlines) == 1 and vlines[0].get_xdata()[0] == ev.time
    assert "-0.0" not in ax.get_title()


def test_clearance_plot_without_constraints(unchecked_result):
    ax = plot_clearances(unchecked_result, yscale="linear")
    assert any("not checked" in t.get_text() for t in ax.texts)
    with pytest.raises(InvalidValueError):
        plot_clearances(unchecked_result, yscale="log")


def test_result_plot_has_the_three_views(obstacle_result):
    fig = plot_result(obstacle_result)
    titles = [a.get_title() for a in fig.axes]
    assert len(fig.axes) == 3
    assert titles[0].startswith("a4-carry: violated")
    assert titles[1].startswith("wheel speeds") and titles[2].startswith("clearances")


def _not_blank(path, size):
    img = np.asarray(Image.open(path).convert("RGB"), dtype=float)
    assert img.shape[1::-1] == size
    assert img.std() > 20  # more than a flat background
    packed = img.astype(np.int64) @ np.array([65536, 256, 1])
    colours = len(np.unique(packed))
    assert colours > 50
    return img


def test_saved_pngs_are_pictures(tmp_path, obstacle_result):
    p = save_trajectory_plot(obstacle_result, tmp_path / "a" / "t.png")
    img = _not_blank(p, (1200, 720))
    hand = np.array(matplotlib.colors.to_rgb(scene.HAND_COLOUR)) * 255
    assert (np.abs(img - hand).max(-1) < 8).sum() > 50  # the hands are there, in their colour
    _not_blank(save_timeline_plot(obstacle_result, tmp_path / "tl.png"), (1200, 780))
    _not_blank(save_result_plot(obstacle_result, tmp_path / "all.png"), (1920, 840))
    assert not plt.get_fignums()  # the save functions close their figures


def test_friction_run_plot_shows_the_ideal_ghost_and_slip_marks(friction_result):
    from mobipulator.viz import scene

    ax = plot_trajectory(friction_result)
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    ideal = friction_result.ideal
    assert ideal is not None
    np.testing.assert_array_equal(
        lines["ideal model: sheet centre"].get_xydata(), ideal.T_desk_sheet[:, :2]
    )
    marks = scene.slip_marks(
        friction_result.plan.robot,
        friction_result.trajectory.T_desk_robot,
        friction_result.trajectory.slip_speed,
    )
    assert len(marks) > 10  # the turns slip at the default coefficients
    scat = [c for c in ax.collections if c.get_label().startswith("wheel slip")]
    assert len(scat) == 1
    np.testing.assert_allclose(scat[0].get_offsets(), marks[:, :2])
    np.testing.assert_allclose(scat[0].get_array(), 1000 * marks[:, 2])
    plt.close(ax.figure)
