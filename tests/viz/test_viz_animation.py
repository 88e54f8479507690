"""The animation: frame count, timing and size as asked, and each frame shows the simulation."""

from __future__ import annotations

import io
import itertools
import json
import shutil
import subprocess

import matplotlib
import numpy as np
import pytest
from PIL import Image
from viz_support import require_tool, state_at

from mobipulator.errors import InvalidValueError
from mobipulator.progress import ProgressBar
from mobipulator.viz import scene
from mobipulator.viz.animation import (
    FrameRenderer,
    animation_spec,
    frame_times,
    gif_durations_ms,
    save_animation,
)


def _rgb(hex_colour):
    return np.array(matplotlib.colors.to_rgb(hex_colour)) * 255


@pytest.mark.parametrize(("fps", "length"), [(10, 1.5), (15, 2.0), (12.5, 0.8)])
def test_gif_has_fps_times_length_frames(tmp_path, carry_result, fps, length):
    p = save_animation(
        carry_result, tmp_path / "a.gif", fps=fps, length=length, size=(160, 120), progress=False
    )
    with Image.open(p) as im:
        assert im.n_frames == round(fps * length)
        assert im.size == (160, 120)
        total = 0
        for i in range(im.n_frames):
            im.seek(i)
            total += im.info["duration"]
    assert total == pytest.approx(1000 * length, abs=10)


@pytest.mark.parametrize("still", [True, False])
def test_frame_count_holds_when_nothing_moves_between_frames(tmp_path, carry_result, still):
    """Pillow merges identical consecutive frames; the playback bar and clock prevent that."""
    from mobipulator.schedule import Segment
    from mobipulator.sim import simulate

    if still:  # no segment at all: the robot stands at its start for the whole animation
        plan = carry_result.plan.with_segments([])
    else:  # 0.2 s of motion in slow motion: 90 frames, 2.2 ms apart
        plan = carry_result.plan.with_segments([Segment(np.array([0.0, 0.0, 0.1, 0.1]), 0.2)])
    r = simulate(carry_result.scenario, plan)
    p = save_animation(r, tmp_path / "s.gif", fps=30, length=3.0, size=(128, 96), progress=False)
    with Image.open(p) as im:
        assert im.n_frames == 90


def test_max_frames_caps_the_length(tmp_path, carry_result):
    spec = animation_spec(carry_result, fps=10, max_frames=7)
    assert spec.frames == 7 and spec.length == pytest.approx(0.7)
    p = save_animation(
        carry_result, tmp_path / "a.gif", fps=10, max_frames=7, size=(96, 96), progress=False
    )
    with Image.open(p) as im:
        assert im.n_frames == 7


def test_default_length_is_real_time_up_to_a_limit(carry_result, long_result):
    assert animation_spec(carry_result).frames == round(15 * carry_result.end_time)
    assert long_result.end_time > 20
    assert animation_spec(long_result, fps=4).frames == 80  # 20 s at most, played faster


def test_gif_durations_spread_the_rounding():
    d = gif_durations_ms(15, 15)
    assert set(d) <= {60, 70} and sum(d) == 1000
    assert gif_durations_ms(4, 20) == [50, 50, 50, 50]


@pytest.mark.parametrize(
    "kw",
    [
        {"fps": 0},
        {"fps": 61},
        {"fps": True},
        {"length": -1.0},
        {"length": float("nan")},
        {"max_frames": 1},
        {"max_frames": 2.5},
        {"size": (10, 100)},
        {"size": (100,)},
        {"view": "sky"},
    ],
)
def test_bad_options_are_refused(carry_result, kw):
    with pytest.raises(InvalidValueError):
        animation_spec(carry_result, **kw)


def test_unknown_extension_is_refused(tmp_path, carry_result):
    with pytest.raises(InvalidValueError, match=r"gif or \.mp4"):
        save_animation(carry_result, tmp_path / "a.avi", progress=False)


def test_frames_show_the_robot_where_the_simulation_says(long_result):
    """At a few times, the pixel under each wheel centre has that wheel's colour."""
    spec = animation_spec(long_result, fps=10, length=2.0, size=(640, 480))
    r = FrameRenderer(long_result, spec)
    try:
        w, h = spec.size
        for t in (0.0, 3.3, 7.7, float(long_result.end_time)):
            img = np.asarray(r.render(t), dtype=float)
            assert img.shape == (h, w, 3)
            T_ref = state_at(long_result, t)[0]
            centres = scene.robot_outline(long_result.plan.robot, T_ref).wheels.mean(axis=1)
            px = r.ax.transData.transform(centres)
            for k, (x, y) in enumerate(px):
                colour = _rgb(scene.HAND_COLOUR if k < 2 else scene.FOOT_COLOUR)
                patch = img[
                    round(h - y) - 1 : round(h - y) + 2,
                    round(x) - 1 : round(x) + 2,
                ]
                assert np.abs(patch - colour).max(-1).min() < 40, (t, k)
    finally:
        r.close()


def test_event_crosses_stand_at_the_witness_points(long_result):
    spec = animation_spec(long_result, fps=5, length=1.0, size=(320, 240))
    r = FrameRenderer(long_result, spec)
    try:
        assert len(r.events) == len(long_result.events) >= 2
        for e, art in zip(long_result.events, r.events, strict=True):
            np.testing.assert_array_equal(np.asarray(art.get_offsets()), [e.point_desk])
    finally:
        r.close()


def test_frames_differ_and_captions_follow_the_plan(long_result):
    spec = animation_spec(long_result, fps=5, length=1.0, size=(320, 240))
    r = FrameRenderer(long_result, spec)
    try:
        times = frame_times(long_result, spec.frames)
        frames = [np.asarray(r.render(float(t)), dtype=float) for t in times]
        for a, b in itertools.pairwise(frames):
            assert np.abs(a - b).max() > 50
        for f in frames:
            assert f.std() > 20
        t = float(times[2])
        clock, seg, wheels, clear = r.captions(t)
        k = scene.segment_at(np.concatenate([[0], np.cumsum(long_result.plan.durations())])[:-1], t)
        assert seg.endswith(long_result.plan.segments[k].label)
        assert f"{clock.split('/')[0].split('=')[1].strip()}" == f"{t:.2f} s"
        shown = [float(v) for v in wheels.split("]")[1].split()]
        np.testing.assert_allclose(shown, long_result.plan.segments[k].wheel_speeds, atol=0.005)
        assert "-0.00" not in wheels
        assert clear.startswith("smallest clearance")
    finally:
        r.close()


def test_progress_bar_reaches_the_end(tmp_path, carry_result):
    out = io.StringIO()
    save_animation(carry_result, tmp_path / "a.gif", fps=5, length=1.2, size=(96, 96), stream=out)
    text = out.getvalue()
    assert text.count("\n") == 1  # not a terminal: one final line
    assert "100%" in text and "6/6 frames" in text


def test_progress_bar_redraws_in_place_on_a_terminal():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    out = Tty()
    with ProgressBar(4, "work", stream=out, interval=0.0, width=8) as bar:
        for _ in range(4):
            bar.update()
    lines = out.getvalue().split("\r")
    assert lines[1].startswith("work [##......]  25%  1/4")
    assert lines[-1].startswith("work [########] 100%  4/4") and lines[-1].endswith("\n")
    quiet = io.StringIO()
    with ProgressBar(3, "x", stream=quiet, enabled=False) as bar:
        bar.update(3)
    assert quiet.getvalue() == ""


def test_mp4_through_ffmpeg(tmp_path, carry_result):
    # ffmpeg is optional for users; the test set-up (make test) installs it.
    require_tool(
        shutil.which("ffmpeg") is not None and shutil.which("ffprobe") is not None,
        "ffmpeg and ffprobe (Debian package ffmpeg)",
    )
    p = save_animation(
        carry_result, tmp_path / "a.mp4", fps=10, length=1.5, size=(161, 121), progress=False
    )
    probe = subprocess.run(
        [
            "ffprobe",
            "-v",
            "error",
            "-count_frames",
            "-show_entries",
            "stream=nb_read_frames,width,height,r_frame_rate",
            "-of",
            "json",
            str(p),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    s = json.loads(probe.stdout)["streams"][0]
    assert int(s["nb_read_frames"]) == 15
    assert (s["width"], s["height"]) == (162, 122)  # padded to even sizes for H.264
    assert s["r_frame_rate"] == "10/1"


def test_mp4_without_ffmpeg_is_refused(tmp_path, carry_result, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(InvalidValueError, match="ffmpeg"):
        save_animation(carry_result, tmp_path / "a.mp4", progress=False)


def test_friction_run_animates_the_ideal_ghost_and_the_slip_marks(friction_result):
    from mobipulator.viz import scene
    from mobipulator.viz.animation import AnimationSpec, FrameRenderer

    spec = AnimationSpec(frames=3, fps=10.0, size=(320, 240), view="motion")
    r = FrameRenderer(friction_result, spec)
    try:
        ideal = friction_result.ideal
        assert ideal is not None and len(r.ghost) == 2
        t = float(friction_result.trajectory.times[-1])
        r.render(t)
        G = scene.interpolate_poses(ideal.times, ideal.T_desk_sheet, t)
        np.testing.assert_allclose(
            r.ghost[0].get_xy()[:4],
            scene.sheet_outline(friction_result.scenario.world.sheet_size, G),
            atol=1e-12,
        )
        assert len(r.slip_art.get_offsets()) == len(r.marks) > 0
        r.render(0.0)
        assert len(r.slip_art.get_offsets()) == 0
    finally:
        r.close()
