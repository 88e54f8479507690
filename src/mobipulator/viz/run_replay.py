"""The replay page of one executor run (``mobipulator run ... --html FILE``).

The same page as :mod:`mobipulator.viz.replay` (one self-contained HTML file, no network), fed
from a :class:`~mobipulator.control.result.RunResult`: the TRUE robot and sheet of the world,
the ESTIMATED robot and sheet with the 2-sigma ellipses of their positions, the camera's
measurements (fused, refused by the gate, taken after repeated refusals, dropped as late; the
frames the camera lost are ticks on the timeline), the plans (the path the active plan predicts
from the estimate it started at, earlier plans faint) and the replans (markers on the timeline
and in the scene, with the reason). Every layer can be switched off.

``window.mobipulatorReplay.state().run`` on the page says what was drawn (see replay.js).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator import __version__, se2
from mobipulator.atomic import atomic_write_text
from mobipulator.constraints import CONSTRAINTS, clearance_matrix
from mobipulator.control.result import MEASUREMENT_FATES, RunResult
from mobipulator.control.tracking import PlanReference
from mobipulator.scenario import Scenario
from mobipulator.viz import scene
from mobipulator.viz.replay import (
    REPLAY_FORMAT,
    REPLAY_VERSION,
    page_html,
    scene_colours,
    scene_fields,
)

#: [s] spacing of the points of a plan's predicted path.
PLAN_PATH_STEP_S = 0.05

ESTIMATE_COLOUR = "#9467bd"
PLAN_COLOUR = "#17becf"
REPLAN_COLOUR = "#1f3fbf"
FATE_COLOURS = {
    "fused": "#d62728",
    "gated": "#000000",
    "reacquired": "#ff7f0e",
    "late": "#7f7f7f",
}


def _rows(A: Any) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(A, dtype=float)]


def _nan_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def replans_of(result: RunResult) -> list[dict[str, Any]]:
    """Every replan of the run, in order: time [s], the reason, whether a plan came of it, and
    the index of that plan in ``result.plans``. As many as ``result.replans``: a replan the run
    stopped in (before the planner ran) is the run's stop."""
    out: list[dict[str, Any]] = []
    k = 0  # plans seen
    for e in result.events:
        if e.kind in ("replan", "plan-failed") and e.data.get("retry") and out:
            out.pop()  # the same replan tried again with a longer budget
        if e.kind in ("plan", "replan"):
            if e.kind == "replan":
                how = e.data.get("warm_start")
                out.append(
                    {"time": e.time, "reason": e.detail, "planned": True, "plan": k, "how": how}
                )
            k += 1
        elif e.kind == "plan-failed" and e.data.get("replan"):
            out.append(
                {"time": e.time, "reason": e.detail, "planned": False, "plan": None, "how": None}
            )
    stops = [e for e in result.events if e.kind == "stop"]
    if len(out) < result.replans and stops:
        e = stops[-1]
        out.append(
            {"time": e.time, "reason": e.detail, "planned": False, "plan": None, "how": None}
        )
    return out


def _phases(result: RunResult, end: float) -> list[dict[str, Any]]:
    """Bands of the timeline: settling, each plan, each corrective move."""
    marks: list[tuple[float, str]] = [(0.0, "settle: the estimate takes the first frames")]
    n_plan = 0
    for e in result.events:
        if e.kind in ("plan", "replan"):
            n_plan += 1
            what = "plan 1" if e.kind == "plan" else f"plan {n_plan} (replan: {e.detail})"
            marks.append((e.time, what))
        elif e.kind == "correction":
            marks.append((e.time, e.detail))
    t0 = float(result.trace.times[0]) if len(result.trace.times) else 0.0
    marks[0] = (t0, marks[0][1])
    phases = []
    for i, (t, label) in enumerate(marks):
        t_end = marks[i + 1][0] if i + 1 < len(marks) else end
        if t_end < t:
            t_end = t
        phases.append({"start": float(t), "end": float(t_end), "label": label})
    return phases


def _plan_path(result: RunResult, i: int) -> dict[str, Any]:
    t, plan = result.plans[i]
    start = result.plan_starts[i]
    ref = PlanReference(plan, start)
    states = ref.sampled(PLAN_PATH_STEP_S)
    return {
        "time": float(t),
        "duration": float(ref.duration),
        "segments": len(ref.segments),
        "robot": _rows([s.T_desk_robot for s in states]),
        "sheet": _rows([s.T_desk_sheet for s in states]),
    }


def run_replay_data(result: RunResult, scenario: Scenario) -> dict[str, Any]:
    """Everything the page draws for ``result`` (a run of ``scenario``), JSON-ready (SI units)."""
    sc = scenario
    tr = result.trace
    if len(tr.times) == 0:
        raise ValueError("the run has no samples to replay")
    times = np.asarray(tr.times, dtype=float)
    T = np.asarray(tr.true_robot, dtype=float)
    P = np.asarray(tr.true_sheet, dtype=float)
    shape = se2.compose(se2.inverse(P), T)  # T_sheet_robot
    clear = clearance_matrix(sc.world, sc.robot, T, shape)
    end = float(times[-1])
    phases = _phases(result, end)
    starts = np.array([p["start"] for p in phases])
    seg_of = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(phases) - 1)
    ep, ea = result.goal_error
    return {
        "format": REPLAY_FORMAT,
        "version": REPLAY_VERSION,
        "generator": f"mobipulator {__version__}",
        "scenario": {"name": sc.name, "description": sc.description},
        "status": result.status.value,
        "end_time": end,
        "plan_duration": float(result.plans[0][1].duration) if result.plans else 0.0,
        "checked": True,
        **scene_fields(sc, sc.robot, _view_box(result, sc)),
        "samples": {
            "t": [float(v) for v in times],
            "robot": _rows(T),
            "shape": _rows(shape),
            "sheet": _rows(P),
            "segment": [int(k) for k in seg_of],
            "clearances": [[_nan_none(v) for v in row] for row in clear],
        },
        "constraints": [
            {"name": c.name, "wheel": c.wheel, "description": c.description}
            for c in CONSTRAINTS[: clear.shape[1]]
        ],
        "segments": [
            {
                "start": p["start"],
                "duration": p["end"] - p["start"],
                "label": p["label"],
                "wheel_speeds": None,
            }
            for p in phases
        ],
        "bands": [
            {"start": p["start"], "end": p["end"], "label": p["label"], "first": i, "last": i}
            for i, p in enumerate(phases)
        ],
        "events": [],  # constraint violations of a simulated plan: a run reports its own events
        "goal_error": {"position_m": ep, "angle_rad": ea},
        "physics": "run",
        "ideal": None,
        "slip": None,
        "colours": {
            **scene_colours(),
            "estimate": ESTIMATE_COLOUR,
            "plan": PLAN_COLOUR,
            "replan": REPLAN_COLOUR,
            "fates": FATE_COLOURS,
        },
        "run": _run_fields(result),
    }


def _view_box(result: RunResult, sc: Scenario) -> Any:
    """(x0, x1, y0, y1) [m] of the page's view: what the true and estimated sheet, the goal and
    the robot's footprint cover, and a margin of the desk."""
    tr = result.trace
    W, D = (float(v) for v in sc.world.desk_size)
    P = np.asarray(tr.true_sheet, dtype=float)
    T = np.asarray(tr.true_robot, dtype=float)
    covered = [
        scene.sheet_outline(
            sc.world.sheet_size, np.vstack([P, tr.est_sheet, np.asarray(sc.sheet_goal)[None]])
        ),
        se2.apply(T[:, None, :], sc.robot.footprint()),
    ]
    return scene.motion_bounds(
        np.concatenate([c.reshape(-1, 2) for c in covered]),
        0.03,
        (-0.02 * W, 1.02 * W, -0.02 * D, 1.02 * D),
    )


def _run_fields(result: RunResult) -> dict[str, Any]:
    """What only a run has: its figures, the estimate with its covariances [m^2], the commands,
    the camera's measurements with their fates, the plans and the replans."""
    tr = result.trace
    plans = [_plan_path(result, i) for i in range(min(len(result.plans), len(result.plan_starts)))]
    return {
        "mode": result.mode,
        "reason": result.reason,
        "replans": result.replans,
        "corrections": result.corrections,
        "time_s": result.time_s,
        "planning_time_s": result.planning_time_s,
        "tolerance": [float(v) for v in result.tolerance],
        "estimate": {
            "robot": _rows(tr.est_robot),
            "sheet": _rows(tr.est_sheet),
            # [m^2] (xx, xy, yy) of each sample's position covariance
            "cov_robot": _rows(np.asarray(tr.est_cov_robot)[:, [0, 0, 1], [0, 1, 1]]),
            "cov_sheet": _rows(np.asarray(tr.est_cov_sheet)[:, [0, 0, 1], [0, 1, 1]]),
        },
        "commands": _rows(tr.commands),
        "measurements": _measurements(result),
        "lost_frames": [float(v) for v in np.asarray(tr.lost_frames, dtype=float)],
        "plans": plans,
        "replan_list": _placed_replans(result),
        "events": [
            {"time": float(e.time), "kind": e.kind, "detail": e.detail} for e in result.events
        ],
        "sigmas": 2.0,
        "ellipse_scale": 10.0,
    }


def _measurements(result: RunResult) -> dict[str, Any]:
    """The camera's measurements: time [s], robot and sheet poses (None: not seen) and what
    the estimator did with each (:data:`MEASUREMENT_FATES`)."""
    tr = result.trace
    m = np.asarray(tr.measurements, dtype=float).reshape(-1, 7)
    fates = np.asarray(tr.measurement_fates, dtype=int).reshape(-1, 2)
    if len(fates) != len(m):  # a trace made without fates: every seen pose counts as fused
        fates = np.where(np.isnan(m[:, [1, 4]]), 0, 1)
    return {
        "t": [float(v) for v in m[:, 0]],
        "robot": [None if math.isnan(r[1]) else [float(v) for v in r[1:4]] for r in m],
        "sheet": [None if math.isnan(r[4]) else [float(v) for v in r[4:7]] for r in m],
        "fate_robot": [MEASUREMENT_FATES[int(f)] for f in fates[:, 0]],
        "fate_sheet": [MEASUREMENT_FATES[int(f)] for f in fates[:, 1]],
    }


def _placed_replans(result: RunResult) -> list[dict[str, Any]]:
    """:func:`replans_of` with where each replan planned from: the start of the plan it made,
    else the estimate at its time."""
    tr = result.trace
    times = np.asarray(tr.times, dtype=float)
    replans = replans_of(result)
    for r in replans:
        k = min(int(np.searchsorted(times, r["time"] - 1e-12)), len(times) - 1)
        if r["plan"] is not None and r["plan"] < len(result.plan_starts):
            st = result.plan_starts[r["plan"]]
            r["robot"] = [float(v) for v in st.T_desk_robot]
            r["sheet"] = [float(v) for v in st.T_desk_sheet]
        else:
            r["robot"] = [float(v) for v in tr.est_robot[k]]
            r["sheet"] = [float(v) for v in tr.est_sheet[k]]
    return replans


def run_replay_html(result: RunResult, scenario: Scenario, *, title: str | None = None) -> str:
    """The replay page of ``result`` as one HTML string (no external resources)."""
    name = title or f"mobipulator run replay: {scenario.name}"
    return page_html(run_replay_data(result, scenario), name)


def save_run_replay(
    result: RunResult, scenario: Scenario, path: str | Path, *, title: str | None = None
) -> Path:
    """Write the replay page of ``result`` to ``path`` (creating folders)."""
    return atomic_write_text(path, run_replay_html(result, scenario, title=title))
