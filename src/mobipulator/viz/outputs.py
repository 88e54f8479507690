"""Every picture of a result into one folder: the files ``mobipulator demo`` and ``view`` write."""

from __future__ import annotations

from pathlib import Path
from typing import TextIO

from mobipulator.atomic import atomic_directory
from mobipulator.errors import InvalidValueError
from mobipulator.sim.result import SimResult
from mobipulator.viz.animation import (
    DEFAULT_FPS,
    DEFAULT_SIZE,
    ffmpeg_path,
    save_animation,
)
from mobipulator.viz.plot import save_trajectory_plot
from mobipulator.viz.replay import save_replay
from mobipulator.viz.timeline import save_timeline_plot

ANIMATION_FORMATS = ("gif", "mp4", "auto")


def animation_suffix(animation_format: str) -> str:
    """The file suffix for ``animation_format``: "auto" is MP4 when ffmpeg is on PATH, else GIF."""
    if animation_format not in ANIMATION_FORMATS:
        raise InvalidValueError("animation_format", animation_format, f"one of {ANIMATION_FORMATS}")
    if animation_format == "auto":
        return ".mp4" if ffmpeg_path() else ".gif"
    return f".{animation_format}"


def write_visuals(
    result: SimResult,
    out_dir: str | Path,
    *,
    gif: bool = True,
    html: bool = True,
    progress: bool = True,
    animation_format: str = "gif",
    fps: float = DEFAULT_FPS,
    length: float | None = None,
    max_frames: int | None = None,
    size: tuple[int, int] = DEFAULT_SIZE,
    stream: TextIO | None = None,
) -> dict[str, Path]:
    """Write trajectory.png, timeline.png, animation.gif (or .mp4) and replay.html.

    Args:
        result: the simulation to show.
        out_dir: folder to write into (created when missing). The files are rendered in a
            staging folder and moved in once all are complete (:func:`atomic_directory`).
        gif: write the animation.
        html: write the interactive replay page.
        progress: show a progress bar on ``stream`` (stderr) while the animation renders.
        animation_format: "gif" (default, pillow), "mp4" (needs ffmpeg on PATH) or "auto" (MP4
            when ffmpeg is on PATH, else GIF).
        fps, length, max_frames, size: of the animation, see
            :func:`mobipulator.viz.animation.animation_spec`.
        stream: where the progress bar goes.

    Returns:
        The written files by kind: "trajectory", "timeline", "animation", "replay".
    """
    out = Path(out_dir)
    suffix = animation_suffix(animation_format)
    with atomic_directory(out) as stage:
        staged = _render(
            result, stage, suffix, gif, html, progress, fps, length, max_frames, size, stream
        )
    return {kind: out / p.name for kind, p in staged.items()}


def _render(
    result: SimResult,
    out: Path,
    suffix: str,
    gif: bool,
    html: bool,
    progress: bool,
    fps: float,
    length: float | None,
    max_frames: int | None,
    size: tuple[int, int],
    stream: TextIO | None,
) -> dict[str, Path]:
    files: dict[str, Path] = {
        "trajectory": save_trajectory_plot(result, out / "trajectory.png"),
        "timeline": save_timeline_plot(result, out / "timeline.png"),
    }
    if gif:
        files["animation"] = save_animation(
            result,
            out / f"animation{suffix}",
            fps=fps,
            length=length,
            max_frames=max_frames,
            size=size,
            progress=progress,
            stream=stream,
        )
    if html:
        files["replay"] = save_replay(result, out / "replay.html")
    return files


def format_visuals(files: dict[str, Path]) -> str:
    """One ``kind: path`` line per written file."""
    return "\n".join(f"{kind}: {path}" for kind, path in files.items())
