"""Animation of a simulation result: GIF through pillow, MP4 through ffmpeg when it is on PATH.

Frames are rendered by blitting: the desk, obstacles and start/goal ghosts are drawn once, and
each frame restores that background and draws only the moving artists (robot, sheet, traces,
text). The poses of a frame come from the result's samples along SE(2) geodesics
(:func:`mobipulator.viz.scene.interpolate_state`), which is what the simulator computed.
"""

from __future__ import annotations

import math
import shutil
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from mobipulator.atomic import atomic_path
from mobipulator.constraints import CONSTRAINT_NAMES
from mobipulator.errors import InvalidValueError, is_finite_number
from mobipulator.progress import ProgressBar
from mobipulator.sim.result import SimResult
from mobipulator.viz import scene
from mobipulator.viz.plot import (
    RobotArtists,
    SheetArtists,
    draw_world,
    event_point,
    pyplot,
    set_view,
)
from mobipulator.viz.scene import EVENT_COLOUR, ROBOT_COLOUR, SHEET_EDGE

FORMATS = ("gif", "mp4")
#: Longest default animation [s]: a longer simulation is played faster to fit.
DEFAULT_MAX_LENGTH = 20.0
DEFAULT_FPS = 15.0
DEFAULT_SIZE = (640, 480)
#: Frame rates accepted [1/s]: a GIF frame cannot show longer than 655 s, and below 1 frame
#: per second an animation is a slide show.
FPS_RANGE = (1.0, 60.0)
#: Longest playback [s] of an animation.
MAX_LENGTH = 600.0
#: Most pixels over all frames: the GIF writer keeps every frame (one byte a pixel) until it
#: writes the file, so this bounds its memory to about 550 MB (1,800 frames of 640 x 480).
MAX_TOTAL_PIXELS = 640 * 480 * 1800


@dataclass(frozen=True)
class AnimationSpec:
    """How a result is turned into frames.

    Attributes:
        fps: frames per second of playback.
        frames: number of frames (>= 2); the first shows time 0, the last the end of the result.
        size: (width, height) [pixels].
        view: "motion" (the region robot and sheet cover) or "desk".
    """

    fps: float
    frames: int
    size: tuple[int, int]
    view: str = "motion"

    @property
    def length(self) -> float:
        """Playback length [s]."""
        return self.frames / self.fps


def animation_spec(
    result: SimResult,
    *,
    fps: float = DEFAULT_FPS,
    length: float | None = None,
    max_frames: int | None = None,
    size: tuple[int, int] = DEFAULT_SIZE,
    view: str = "motion",
) -> AnimationSpec:
    """Check the options and fix the number of frames.

    Args:
        result: the simulation to animate.
        fps: frames per second, in FPS_RANGE.
        length: playback length [s], at most MAX_LENGTH; None plays the simulation in real
            time, but at most DEFAULT_MAX_LENGTH seconds (a longer one is played faster).
        max_frames: upper bound on the number of frames (>= 2); the length shrinks to fit.
        size: (width, height) [pixels], each 64..4096.
        view: "motion" or "desk".

    Returns:
        The spec with ``frames = round(fps * length)`` (at least 2, at most ``max_frames``).

    Raises:
        InvalidValueError: an option out of range, or more frames than MAX_TOTAL_PIXELS allows.
    """
    lo, hi = FPS_RANGE
    if not is_finite_number(fps) or not lo <= fps <= hi:
        raise InvalidValueError("fps", fps, f"a number of frames per second in [{lo:g}, {hi:g}]")
    if length is not None and (not is_finite_number(length) or not 0 < length <= MAX_LENGTH):
        raise InvalidValueError("length", length, f"a playback length in (0, {MAX_LENGTH:g}] s")
    if max_frames is not None and (
        isinstance(max_frames, bool) or not isinstance(max_frames, int) or max_frames < 2
    ):
        raise InvalidValueError("max_frames", max_frames, "an integer >= 2")
    ok_size = (
        isinstance(size, (tuple, list))
        and len(size) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) and 64 <= v <= 4096 for v in size)
    )
    if not ok_size:
        raise InvalidValueError("size", size, "(width, height) in pixels, each 64..4096")
    if view not in ("motion", "desk"):
        raise InvalidValueError("view", view, "'motion' or 'desk'")
    if length is None:
        length = min(max(float(result.end_time), 1.0), DEFAULT_MAX_LENGTH)
    frames = max(2, round(fps * length))
    if max_frames is not None:
        frames = min(frames, max_frames)
    most = MAX_TOTAL_PIXELS // (int(size[0]) * int(size[1]))
    if frames > most:
        raise InvalidValueError(
            "frames",
            frames,
            f"at most {most} frames of {size[0]}x{size[1]} pixels (lower the length, the frame "
            "rate or the size, or give max_frames)",
        )
    return AnimationSpec(float(fps), frames, (int(size[0]), int(size[1])), view)


def frame_times(result: SimResult, frames: int) -> np.ndarray:
    """Simulated time [s] shown by each frame: evenly from 0 to the end of the result."""
    return np.linspace(0.0, float(result.trajectory.times[-1]), frames)


def gif_durations_ms(frames: int, fps: float) -> list[int]:
    """Per-frame display times [ms] whose sum is the playback length to the GIF's 10 ms grain.

    GIF stores delays in centiseconds; at 15 fps a constant 66 ms would play 10% fast, so the
    rounding error is spread over the frames instead.
    """
    edges = np.round(np.arange(frames + 1) * 100.0 / fps).astype(int)
    return [int(d) * 10 for d in np.diff(edges)]


def _font(family: str, size_px: int) -> Any:
    """A pillow font from the DejaVu files matplotlib ships (always present with matplotlib)."""
    from matplotlib import font_manager
    from PIL import ImageFont

    path = font_manager.findfont(
        font_manager.FontProperties(family=family), fallback_to_default=True
    )
    return ImageFont.truetype(path, size_px)


class FrameRenderer:
    """Renders frames of one result into RGB pillow images, reusing its artists.

    The scene is drawn by matplotlib (blitting the moving artists onto a cached background);
    the caption lines above and below it change every frame and are written by pillow, which is
    several times faster at text than a full matplotlib text draw.
    """

    def __init__(self, result: SimResult, spec: AnimationSpec) -> None:
        self.result = result
        self.spec = spec
        self.ax = self._new_figure()
        self._draw_still()
        self._add_moving()
        self.ghost = self._add_ideal_ghost()
        self._add_slip_marks()
        # Drawn in this order (draw_artist ignores zorder).
        self.dynamic = [
            *self.sheet.artists,
            *self.ghost,
            self.sheet_trace,
            self.robot_trace,
            self.slip_art,
            self.robot.footprint,
            *self.events,
            *self.robot.wheels,
            self.robot.nose,
        ]
        for a in self.dynamic:
            a.set_animated(True)
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(self.fig.bbox)
        self._prepare_captions()

    def _new_figure(self) -> Any:
        """The figure of ``spec.size`` pixels on an Agg canvas, and the scene's axes between
        the caption lines above and below it (``caption_px`` [pixels] high)."""
        plt = pyplot()
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        w, h = self.spec.size
        dpi = 100.0
        self.fig = plt.figure(figsize=(w / dpi, h / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        self.caption_px = max(12, min(16, h // 36))
        top = 1.0 - 1.9 * self.caption_px / h
        bottom = (4.6 * self.caption_px + 5) / h + 0.06
        return self.fig.add_axes((0.1, bottom, 0.86, top - bottom))

    def _draw_still(self) -> None:
        """The background: the world, the whole paths faint, the view and its tick labels."""
        ax, result = self.ax, self.result
        traj = result.trajectory
        draw_world(ax, result)
        ax.plot(
            traj.T_desk_sheet[:, 0], traj.T_desk_sheet[:, 1], color=SHEET_EDGE, lw=0.6, alpha=0.3
        )
        ax.plot(
            traj.T_desk_robot[:, 0], traj.T_desk_robot[:, 1], color=ROBOT_COLOUR, lw=0.6, alpha=0.3
        )
        set_view(ax, result, self.spec.view)
        ax.tick_params(labelsize=8)
        ax.xaxis.label.set_size(8)
        ax.yaxis.label.set_size(8)

    def _add_moving(self) -> None:
        """The sheet, the traces so far, the robot and the events' crosses (hidden until
        their time)."""
        ax, result = self.ax, self.result
        traj = result.trajectory
        self.sheet = SheetArtists(ax, result.scenario.world.sheet_size, traj.T_desk_sheet[0])
        (self.sheet_trace,) = ax.plot([], [], color=SHEET_EDGE, lw=1.3)
        (self.robot_trace,) = ax.plot([], [], color=ROBOT_COLOUR, lw=1.0, ls="-.")
        self.robot = RobotArtists(ax, result.plan.robot, traj.T_desk_robot[0], label=False)
        # Crosses at the events' witness points, drawn over the robot's (translucent) body but
        # under its wheels: a witness is often a wheel's contact point, and the wheel standing
        # there stays visible.
        self.events = [
            ax.scatter(*([v] for v in event_point(e)), marker="X", s=90, c=EVENT_COLOUR, zorder=4.5)
            for e in result.events
        ]

    def _add_ideal_ghost(self) -> list[Any]:
        """A run of another model than the ideal one: the ideal sheet's path (still) and the
        ideal sheet and footprint (moving outlines); none otherwise."""
        ax, result = self.ax, self.result
        ideal = result.ideal
        if ideal is None or not len(ideal.times):
            return []
        from matplotlib.patches import Polygon

        ax.plot(
            ideal.T_desk_sheet[:, 0],
            ideal.T_desk_sheet[:, 1],
            color=scene.IDEAL_GHOST_COLOUR,
            lw=0.8,
            ls="--",
            alpha=0.6,
        )
        size = result.scenario.world.sheet_size
        outline = scene.sheet_outline(size, ideal.T_desk_sheet[0])
        footprint = scene.robot_outline(result.plan.robot, ideal.T_desk_robot[0]).footprint
        ghost_colour = scene.IDEAL_GHOST_COLOUR
        return [
            ax.add_patch(
                Polygon(outline, closed=True, fill=False, ec=ghost_colour, lw=1.1, ls="--")
            ),
            ax.add_patch(
                Polygon(footprint, closed=True, fill=False, ec=ghost_colour, lw=1.1, ls=":")
            ),
        ]

    def _add_slip_marks(self) -> None:
        """The wheels' slip marks (coloured by slip speed [m/s]) with their times [s]: a frame
        shows those so far."""
        result = self.result
        traj = result.trajectory
        self.marks = scene.slip_marks(result.plan.robot, traj.T_desk_robot, traj.slip_speed)
        self.mark_times = (
            traj.times[np.nonzero(traj.slip_speed[:, :4] > scene.SLIP_MARK_MIN)[0]]
            if traj.slip_speed is not None
            else np.zeros(0)
        )
        self.slip_art = self.ax.scatter(
            self.marks[:, 0],
            self.marks[:, 1],
            c=self.marks[:, 2],
            s=8,
            cmap="plasma",
            vmin=0.0,
            vmax=scene.SLIP_MARK_MAX,
            zorder=4.4,
        )

    def _prepare_captions(self) -> None:
        """The segments' start times [s], the fonts, the title and the clock's decimals."""
        result = self.result
        traj = result.trajectory
        self.starts = np.concatenate([[0.0], np.cumsum(result.plan.durations())])[:-1]
        self.font = _font("DejaVu Sans", self.caption_px)
        self.mono = _font("DejaVu Sans Mono", self.caption_px - 2)
        self.title = f"{result.scenario.name}: {result.status}"
        # Enough decimals on the clock that consecutive frames never print the same time: pillow
        # merges identical consecutive GIF frames, which would change the frame count.
        step = float(traj.times[-1]) / max(self.spec.frames - 1, 1)
        self.decimals = 2 if step <= 0 else min(6, max(2, math.ceil(-math.log10(step))))

    def close(self) -> None:
        pyplot().close(self.fig)

    def captions(self, t: float) -> tuple[str, str, str, str]:
        """(clock, segment, wheel speeds, smallest clearance) lines shown at time ``t`` [s]."""
        traj = self.result.trajectory
        segs = self.result.plan.segments
        d = self.decimals
        clock = f"t = {t:.{d}f} s / {float(traj.times[-1]):.2f} s"
        if segs:
            k = scene.segment_at(self.starts, t)
            seg_text = f"segment {k + 1}/{len(segs)}: {segs[k].label}"
            if segs[k].mode != "dual":
                seg_text += f" [{segs[k].mode} mode]"
            # Adding 0.0 turns -0.0 into 0.0, which would otherwise print as "-0.00".
            speeds = " ".join(f"{v + 0.0:+5.2f}" for v in segs[k].wheel_speeds)
            wheels = f"wheel speeds w1..w4 [rad/s] {speeds}"
        else:
            seg_text, wheels = "no segments", ""
        clear = "constraints not checked"
        C = traj.clearances
        if C.shape[1]:
            now = scene.interpolate_values(traj.times, C, t)
            i = int(np.argmin(now))
            clear = f"smallest clearance {now[i] * 1000:+7.1f} mm  {CONSTRAINT_NAMES[i]}"
        return clock, seg_text, wheels, clear

    def render(self, t: float, played: float | None = None) -> Any:
        """The frame at simulated time ``t`` [s] as an RGB pillow image.

        ``played`` (0..1, default ``t`` over the end time) sets the playback bar along the
        bottom edge; it also keeps frames of a robot standing still distinct.
        """
        from PIL import Image, ImageDraw

        result = self.result
        traj = result.trajectory
        T, _S, P = scene.interpolate_state(traj.times, traj.T_desk_robot, traj.T_sheet_robot, t)
        self.sheet.move(P)
        self.robot.move(T)
        upto = int(np.searchsorted(traj.times, t, side="right"))
        self.sheet_trace.set_data(
            np.append(traj.T_desk_sheet[:upto, 0], P[0]),
            np.append(traj.T_desk_sheet[:upto, 1], P[1]),
        )
        self.robot_trace.set_data(
            np.append(traj.T_desk_robot[:upto, 0], T[0]),
            np.append(traj.T_desk_robot[:upto, 1], T[1]),
        )
        for e, art in zip(result.events, self.events, strict=True):
            art.set_visible(t >= e.time - 1e-12)
        if self.ghost:
            ideal = result.ideal
            assert ideal is not None
            G_sheet = scene.interpolate_poses(ideal.times, ideal.T_desk_sheet, t)
            G_robot = scene.interpolate_poses(ideal.times, ideal.T_desk_robot, t)
            self.ghost[0].set_xy(scene.sheet_outline(result.scenario.world.sheet_size, G_sheet))
            self.ghost[1].set_xy(scene.robot_outline(result.plan.robot, G_robot).footprint)
        shown = self.mark_times <= t + 1e-12
        self.slip_art.set_offsets(self.marks[shown, :2] if shown.any() else np.zeros((0, 2)))
        self.slip_art.set_array(self.marks[shown, 2])
        self.canvas.restore_region(self.background)
        for a in self.dynamic:
            self.fig.draw_artist(a)
        w, h = self.spec.size
        img = Image.frombuffer("RGBA", (w, h), self.canvas.buffer_rgba(), "raw", "RGBA", 0, 1)
        img = img.convert("RGB")
        clock, seg_text, wheels, clear = self.captions(t)
        draw = ImageDraw.Draw(img)
        px = self.caption_px
        x0 = int(0.1 * w)
        draw.text((x0, int(0.5 * px)), self.title, font=self.font, fill=(0, 0, 0))
        draw.text(
            (int(0.96 * w), int(0.5 * px)), clock, font=self.font, fill=(0, 0, 0), anchor="ra"
        )
        ink = (40, 40, 40)
        draw.text((x0, h - int(4.1 * px) - 5), seg_text, font=self.font, fill=ink)
        draw.text((x0, h - int(2.7 * px) - 5), wheels, font=self.mono, fill=ink)
        draw.text((x0, h - int(1.5 * px) - 5), clear, font=self.mono, fill=ink)
        end = float(traj.times[-1])
        if played is None:
            played = t / end if end > 0 else 1.0
        draw.rectangle((0, h - 4, w - 1, h - 1), fill=(225, 225, 225))
        filled = round(w * min(max(played, 0.0), 1.0))
        if filled > 0:
            draw.rectangle((0, h - 4, filled - 1, h - 1), fill=(90, 90, 90))
        return img


def iter_frames(
    result: SimResult, spec: AnimationSpec, *, progress: bool = False, stream: TextIO | None = None
) -> Iterator[np.ndarray]:
    """Yield the frames of ``spec`` in order, with a progress bar on ``stream`` (stderr)."""
    renderer = FrameRenderer(result, spec)
    try:
        with ProgressBar(spec.frames, "rendering", stream=stream, enabled=progress) as bar:
            times = frame_times(result, spec.frames)
            for i, t in enumerate(times):
                yield np.asarray(renderer.render(float(t), i / (len(times) - 1)))
                bar.update()
    finally:
        renderer.close()


def _palette(frames: list[np.ndarray]) -> Any:
    """One 256-colour palette for the whole GIF, from a few frames stacked."""
    from PIL import Image

    stack = Image.fromarray(np.concatenate(frames, axis=0))
    return stack.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)


def write_gif(
    result: SimResult, path: Path, spec: AnimationSpec, *, progress: bool, stream: TextIO | None
) -> Path:
    """Render the frames of ``spec`` and write them to ``path`` as a GIF (one palette)."""
    from PIL import Image

    # The palette comes from the first and last frames (every artist visible by then, the
    # events included), so that no colour appearing late is missing.
    renderer = FrameRenderer(result, spec)
    try:
        times = frame_times(result, spec.frames)
        ends = [
            np.asarray(renderer.render(float(times[0]), 0.0)),
            np.asarray(renderer.render(float(times[-1]), 1.0)),
        ]
        pal = _palette(ends)
        images = []
        with ProgressBar(spec.frames, "rendering GIF", stream=stream, enabled=progress) as bar:
            for i, t in enumerate(times):
                img = renderer.render(float(t), i / (len(times) - 1))
                images.append(img.quantize(palette=pal, dither=Image.Dither.NONE))
                bar.update()
    finally:
        renderer.close()
    images[0].save(
        path,
        save_all=True,
        append_images=images[1:],
        duration=gif_durations_ms(spec.frames, spec.fps),
        loop=0,
        optimize=False,
        disposal=1,
    )
    return path


def ffmpeg_path() -> str | None:
    """The ffmpeg executable on PATH, or None."""
    return shutil.which("ffmpeg")


def write_mp4(
    result: SimResult, path: Path, spec: AnimationSpec, *, progress: bool, stream: TextIO | None
) -> Path:
    """Render the frames of ``spec`` and pipe them to ffmpeg, which writes ``path`` (H.264)."""
    exe = ffmpeg_path()
    if exe is None:
        raise InvalidValueError("format", "mp4", "'gif' (ffmpeg is not on PATH, needed for MP4)")
    w, h = spec.size
    # H.264 in yuv420p needs even sizes; the frame is padded by one pixel when odd.
    cmd = [
        exe,
        "-y",
        "-loglevel",
        "error",
        "-f",
        "rawvideo",
        "-pix_fmt",
        "rgb24",
        "-s",
        f"{w}x{h}",
        "-r",
        f"{spec.fps:g}",
        "-i",
        "-",
        "-vf",
        "pad=ceil(iw/2)*2:ceil(ih/2)*2",
        "-c:v",
        "libx264",
        "-pix_fmt",
        "yuv420p",
        "-preset",
        "veryfast",
        "-movflags",
        "+faststart",
        str(path),
    ]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    stdin, stderr = proc.stdin, proc.stderr
    if stdin is None or stderr is None:  # pragma: no cover - Popen gives both with PIPE
        raise OSError("ffmpeg pipes were not opened")
    try:
        for frame in iter_frames(result, spec, progress=progress, stream=stream):
            stdin.write(frame.tobytes())
    finally:
        stdin.close()
        err = stderr.read().decode(errors="replace")
        code = proc.wait()
    if code != 0:
        from mobipulator.errors import MobipulatorError

        raise MobipulatorError(f"ffmpeg failed ({code}) writing {path}: {err.strip()}")
    return path


def save_animation(
    result: SimResult,
    path: str | Path,
    *,
    fps: float = DEFAULT_FPS,
    length: float | None = None,
    max_frames: int | None = None,
    size: tuple[int, int] = DEFAULT_SIZE,
    view: str = "motion",
    progress: bool = True,
    stream: TextIO | None = None,
) -> Path:
    """Write an animation of ``result``: GIF or MP4 by the extension of ``path``.

    Args:
        result: the simulation to animate.
        path: output file, ending in .gif or .mp4 (MP4 needs ffmpeg on PATH).
        fps, length, max_frames, size, view: see :func:`animation_spec`.
        progress: draw a progress bar on ``stream``.
        stream: where the progress bar goes (stderr when None).

    Returns:
        The path written.
    """
    p = Path(path)
    fmt = p.suffix.lower().lstrip(".")
    if fmt not in FORMATS:
        raise InvalidValueError("path", str(p), "a file name ending in .gif or .mp4")
    spec = animation_spec(
        result, fps=fps, length=length, max_frames=max_frames, size=size, view=view
    )
    # Rendered to a temporary file and renamed: Ctrl-C while rendering leaves no torn file.
    with atomic_path(p) as tmp:
        if fmt == "gif":
            write_gif(result, tmp, spec, progress=progress, stream=stream)
        else:
            write_mp4(result, tmp, spec, progress=progress, stream=stream)
    return p
