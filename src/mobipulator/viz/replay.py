"""Interactive replay: one self-contained HTML file (canvas drawing, controls, inline data).

The page needs no network: its script and style are inline (package files ``replay.html`` and
``replay.js``), the result is inline JSON, and a Content-Security-Policy forbids every fetch.
It draws the poses the simulator sampled and, between samples, moves along SE(2) geodesics
exactly as :func:`mobipulator.viz.scene.interpolate_state` does (the JS is a twin of it).

``window.mobipulatorReplay`` on the page gives ``setTime(t)``, ``time()``, ``play()``,
``pause()``, ``setSpeed(x)``, ``state()`` (the drawn robot, shape and sheet poses, outlines,
segment, wheel speeds and clearances), ``view()``, ``toScreen([x, y])`` and ``toWorld([px, py])``.
"""

from __future__ import annotations

import html
import json
import math
import re
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator import __version__, se2
from mobipulator.atomic import atomic_write_text
from mobipulator.constraints import CONSTRAINTS
from mobipulator.sim.result import Event, SimResult
from mobipulator.viz import scene
from mobipulator.viz.plot import covered_points, event_point
from mobipulator.viz.timeline import segment_bands, segment_starts

REPLAY_FORMAT = "mobipulator-replay"
REPLAY_VERSION = 1
_MARKER = re.compile(r"__(?:TITLE|VERSION|SCRIPT|DATA)__")


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _poses(P: np.ndarray) -> list[list[float]]:
    return [[float(x) for x in row] for row in np.asarray(P, dtype=float)]


def scene_fields(sc: Any, robot: Any, box: Any) -> dict[str, Any]:
    """The page's still scene: desk, sheet size, obstacles, view box, robot, start and goal."""
    world = sc.world
    return {
        "desk": [float(v) for v in world.desk_size],
        "sheet_size": [float(v) for v in world.sheet_size],
        "obstacles": [_poses(ob) for ob in world.obstacles],
        "view_box": [float(v) for v in box],
        "robot": {
            "half_length": robot.a,
            "half_width": robot.b,
            "wheel_radius": robot.c,
            "wheel_width": robot.wheel_width,
            "footprint": _poses(robot.footprint()),
            "wheels": _poses(robot.wheel_positions()),
        },
        "start": {
            "robot": [float(v) for v in sc.robot_start],
            "sheet": [float(v) for v in sc.sheet_start],
        },
        "goal": {
            "sheet": [float(v) for v in sc.sheet_goal],
            "robot": None if sc.robot_goal is None else [float(v) for v in sc.robot_goal],
        },
    }


def scene_colours() -> dict[str, str]:
    """The colours the page draws the scene with (the pictures' own, :mod:`~.scene`)."""
    return {
        "hand": scene.HAND_COLOUR,
        "foot": scene.FOOT_COLOUR,
        "robot": scene.ROBOT_COLOUR,
        "sheet_edge": scene.SHEET_EDGE,
        "goal": scene.GOAL_COLOUR,
        "event": scene.EVENT_COLOUR,
        "desk": scene.DESK_FACE,
        "obstacle": scene.OBSTACLE_FACE,
        "ideal": scene.IDEAL_GHOST_COLOUR,
    }


def replay_data(result: SimResult) -> dict[str, Any]:
    """Everything the page draws, as JSON-ready values (SI units; +inf clearances as None).

    Angles of the samples are kept continuous (as the simulator gives them), so the page can
    interpolate between neighbours without unwrapping.
    """
    sc = result.scenario
    world = sc.world
    traj = result.trajectory
    W, D = (float(v) for v in world.desk_size)
    box = scene.motion_bounds(
        covered_points(result), 0.03, (-0.02 * W, 1.02 * W, -0.02 * D, 1.02 * D)
    )
    dpos, dth = result.goal_error()
    return {
        "format": REPLAY_FORMAT,
        "version": REPLAY_VERSION,
        "generator": f"mobipulator {__version__}",
        "scenario": {"name": sc.name, "description": sc.description},
        "status": result.status,
        "end_time": float(result.end_time),
        "plan_duration": float(result.plan.duration),
        "checked": bool(result.checked),
        **scene_fields(sc, result.plan.robot, box),
        "samples": _samples(result),
        "constraints": [
            {"name": c.name, "wheel": c.wheel, "description": c.description}
            for c in CONSTRAINTS[: traj.clearances.shape[1]]
        ],
        "segments": _segments(result),
        "bands": [
            {"start": b.start, "end": b.end, "label": b.label, "first": b.first, "last": b.last}
            for b in segment_bands(result)
        ],
        "events": [_event(e) for e in result.events],
        "goal_error": {"position_m": dpos, "angle_rad": dth},
        # A run of another model than the ideal one: the ideal ghost and the wheels' slip.
        "physics": result.physics,
        "ideal": _ideal(result),
        "slip": _slip(result),
        "colours": scene_colours(),
    }


def _samples(result: SimResult) -> dict[str, Any]:
    """The simulator's samples: time [s], the three poses, segment and clearances [m]."""
    traj = result.trajectory
    return {
        "t": [float(v) for v in traj.times],
        "robot": _poses(traj.T_desk_robot),
        "shape": _poses(traj.T_sheet_robot),
        "sheet": _poses(traj.T_desk_sheet),
        "segment": [int(k) for k in traj.segment],
        "clearances": [[_finite_or_none(v) for v in row] for row in traj.clearances],
    }


def _segments(result: SimResult) -> list[dict[str, Any]]:
    """The plan's segments: start and duration [s], label, wheel speeds [rad/s], mode."""
    starts = segment_starts(result)
    return [
        {
            "start": float(starts[i]),
            "duration": s.duration,
            "label": s.label,
            "wheel_speeds": [float(v) for v in s.wheel_speeds],
            "mode": s.mode,
        }
        for i, s in enumerate(result.plan.segments)
    ]


def _event(e: Event) -> dict[str, Any]:
    """One constraint violation: where (desk frame [m]), what, and by how much [m]."""
    return {
        "time": e.time,
        "segment": e.segment,
        "constraint": e.constraint,
        "wheel": e.wheel,
        "description": e.description,
        "robot": [float(v) for v in e.T_desk_robot],
        "sheet": [float(v) for v in se2.as_pose(e.T_desk_sheet)],
        "point_desk": list(event_point(e)),
        "boundary_desk": None if e.boundary_desk is None else [float(v) for v in e.boundary_desk],
        "obstacle": e.obstacle,
        "corner": e.corner,
        "clearance": e.clearance,
    }


def _ideal(result: SimResult) -> dict[str, Any] | None:
    """The ideal model's run of the same plan (the ghost), or None."""
    if result.ideal is None:
        return None
    return {
        "t": [float(v) for v in result.ideal.times],
        "robot": _poses(result.ideal.T_desk_robot),
        "sheet": _poses(result.ideal.T_desk_sheet),
    }


def _slip(result: SimResult) -> dict[str, Any] | None:
    """The wheels' slip speeds [m/s] and marks on the desk (with their times [s]), or None."""
    traj = result.trajectory
    if traj.slip_speed is None:
        return None
    robot = result.plan.robot
    return {
        "speed": _poses(traj.slip_speed),
        "marks": _poses(scene.slip_marks(robot, traj.T_desk_robot, traj.slip_speed)),
        # the time of each mark (row-major over samples and wheels, as slip_marks)
        "times": [
            float(traj.times[i])
            for i in np.nonzero(traj.slip_speed[:, :4] > scene.SLIP_MARK_MIN)[0]
        ],
        "max": scene.SLIP_MARK_MAX,
    }


def _package_text(name: str) -> str:
    return resources.files("mobipulator.viz").joinpath(name).read_text(encoding="utf-8")


def _inline_json(data: Any) -> str:
    """JSON safe inside a <script> element: "</" and "<!--" cannot end or confuse it."""
    text = json.dumps(data, allow_nan=False, separators=(",", ":"))
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def page_html(data: dict[str, Any], title: str) -> str:
    """The page around ``data`` (:func:`replay_data` or a run's) as one HTML string."""
    page = _package_text("replay.html")
    script = _package_text("replay.js")
    parts = {
        "__TITLE__": html.escape(title),
        "__VERSION__": html.escape(__version__),
        "__SCRIPT__": script,
        "__DATA__": _inline_json(data),
    }
    # One pass, so that a marker's text inside a substituted part (a title, a label in the
    # data) is left alone.
    return _MARKER.sub(lambda m: parts[m.group(0)], page)


def replay_html(result: SimResult, *, title: str | None = None) -> str:
    """The replay page for ``result`` as one HTML string (no external resources)."""
    return page_html(replay_data(result), title or f"mobipulator replay: {result.scenario.name}")


def save_replay(result: SimResult, path: str | Path, *, title: str | None = None) -> Path:
    """Write the replay page for ``result`` to ``path`` (creating folders)."""
    return atomic_write_text(path, replay_html(result, title=title))
