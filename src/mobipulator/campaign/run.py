"""One run of a campaign, as a pure function: (scenario text, parameters, seed) -> result rows.

:func:`run_task` is what a worker executes, on this machine or another. It parses the scenario
text, applies the sampled parameters, plans, and runs the plan in each requested mode. It never
raises for a problem of the run itself: a scenario the parameters made invalid, a planner that
fails, a simulator that raises, all become rows with a status and the error text, so that one
bad run never ends a campaign. Its rows depend only on its inputs (apart from the wall times
``planning_time_s`` and ``wall_time_s``): the same task gives the same rows on any worker.

Plans are cached per process, keyed by the scenario data the planner sees (everything but the
``[physics]`` table), the planner and its budget: runs that vary only the physics re-use one plan.
Planning is deterministic when it finishes within its budget, so the cache changes no result.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
import tomllib
import traceback
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.campaign.spec import CampaignSpec, Distribution, apply_parameters
from mobipulator.constraints import CONSTRAINTS, clearance_matrix
from mobipulator.errors import MobipulatorError
from mobipulator.physics import SLIP_KINDS, Physics
from mobipulator.scenario import Scenario, scenario_from_dict
from mobipulator.schedule import Plan
from mobipulator.state import State

#: The status of a row.
#:   reached: the sheet ended within the scenario's tolerance of its goal, no constraint broke;
#:   missed: the run ended without breaking a constraint, away from the goal;
#:   violated: a constraint broke (the run stops there);
#:   plan-failed: the planner returned no plan (infeasible, timeout, stuck with nothing);
#:   invalid: the sampled parameters made the scenario invalid (start off the sheet, mu < 0);
#:   error: the run raised, or its worker died more often than the retries allow.
STATUSES = ("reached", "missed", "violated", "plan-failed", "invalid", "error")

#: Step [s] of the open-loop run through a Physics when the scenario's [physics] gives none.
DEFAULT_PHYSICS_STEP = 0.005


@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run (pickled to it): nothing refers to files.

    Attributes:
        scenario_index, run_index: the run's place in the campaign (its parameters' seed).
        scenario: the scenario's label in the table.
        scenario_text: the scenario's TOML text.
        parameters: (key, kind, value) for each varied key, in the spec's order (jitter: the
            offset added to the scenario's value).
        seed: the run's own seed, for a Physics with noise.
        planner, time_budget: the planner and its budget [s].
        modes: the modes to run the plan in.
    """

    scenario_index: int
    run_index: int
    scenario: str
    scenario_text: str
    parameters: tuple[tuple[str, str, Any], ...]
    seed: int
    planner: str
    time_budget: float
    modes: tuple[str, ...]

    @property
    def key(self) -> tuple[int, int]:
        return (self.scenario_index, self.run_index)


def make_task(spec: CampaignSpec, scenario_index: int, run_index: int) -> RunTask:
    """The task of run ``run_index`` of scenario ``scenario_index``.

    Its parameters are drawn from ``numpy.random.default_rng([spec.seed, scenario_index,
    run_index])``, one distribution after the other in the spec's (sorted) key order, then the
    run's own seed: the same whatever the backend or the number of workers.
    """
    rng = np.random.default_rng([spec.seed, scenario_index, run_index])
    params = tuple((d.key, d.kind, d.sample(rng)) for d in spec.vary)
    run_seed = int(rng.integers(0, 2**62))
    sc = spec.scenarios[scenario_index]
    return RunTask(
        scenario_index,
        run_index,
        sc.label,
        sc.text,
        params,
        run_seed,
        spec.planner,
        spec.time_budget,
        spec.modes,
    )


def all_tasks(spec: CampaignSpec) -> list[RunTask]:
    """Every task of the campaign, scenario by scenario, run by run."""
    return [make_task(spec, i, j) for i in range(len(spec.scenarios)) for j in range(spec.runs)]


# ------------------------------------------------------------------------------------------
# Parameter columns


def parameter_columns(d: Distribution) -> list[str]:
    """The table columns of one varied key: one per number (``robot.start[0]``, ...).

    A jitter's columns hold the offset and are named ``jitter(key)``; a choice of anything but
    numbers is one text column holding the chosen value as JSON.
    """
    name = f"jitter({d.key})" if d.kind == "jitter" else d.key
    n = _width(d)
    return [name] if n is None else [f"{name}[{i}]" for i in range(n)]


def parameter_is_text(d: Distribution) -> bool:
    return d.kind == "choice" and _width(d) is None and not all(_is_num(v) for v in d.args)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _width(d: Distribution) -> int | None:
    if d.kind in ("uniform", "normal"):
        return d.size
    if d.kind == "jitter":
        return None if len(d.args) == 1 else len(d.args)
    lists = [v for v in d.args if isinstance(v, list)]
    if len(lists) == len(d.args):
        n = len(lists[0])
        if all(len(v) == n and all(_is_num(x) for x in v) for v in lists):
            return n
    return None


def parameter_values(
    spec_vary: Sequence[Distribution], parameters: Sequence[tuple[str, str, Any]]
) -> dict[str, Any]:
    """The sampled parameters as table cells (floats, or JSON text for a non-number choice)."""
    cells: dict[str, Any] = {}
    for d, (_, _, value) in zip(spec_vary, parameters, strict=True):
        cols = parameter_columns(d)
        if parameter_is_text(d):
            cells[cols[0]] = json.dumps(value)
        elif len(cols) == 1 and _width(d) is None:
            cells[cols[0]] = float(value)
        else:
            for c, v in zip(cols, value, strict=True):
                cells[c] = float(v)
    return cells


# ------------------------------------------------------------------------------------------
# The run


#: Columns every row has, in table order, with their kind (parameters come after ``mode``).
RESULT_COLUMNS: tuple[tuple[str, str], ...] = (
    ("status", "text"),
    ("position_error_m", "float"),
    ("angle_error_rad", "float"),
    ("violation", "text"),
    ("planning_status", "text"),
    ("planning_time_s", "float"),
    ("plan_duration_s", "float"),
    ("segments", "int"),
    ("switches", "int"),
    ("reversals", "int"),
    *((f"slip_{k}_m", "float") for k in SLIP_KINDS),
    ("wall_time_s", "float"),
    ("error", "text"),
)
KEY_COLUMNS: tuple[tuple[str, str], ...] = (
    ("scenario", "text"),
    ("scenario_index", "int"),
    ("run", "int"),
    ("mode", "text"),
    ("run_seed", "int"),
)
#: Columns that hold wall-clock times: the only ones that differ between two runs of a task.
WALL_TIME_COLUMNS = ("planning_time_s", "wall_time_s")

_plan_cache: OrderedDict[str, Any] = OrderedDict()
_PLAN_CACHE_SIZE = 32


def _empty_result() -> dict[str, Any]:
    row: dict[str, Any] = {name: None for name, _ in RESULT_COLUMNS}
    row.update(status="error", violation="", planning_status="", error="")
    return row


def error_rows(task: RunTask, message: str) -> list[dict[str, Any]]:
    """Rows (without parameter cells) recording that ``task`` could not be run at all."""
    rows = []
    for mode in task.modes:
        row = _bare_key(task, mode)
        row.update(_empty_result())
        row["error"] = message
        rows.append(row)
    return rows


def run_task(task: RunTask) -> list[dict[str, Any]]:
    """Run one task in each of its modes: one row per mode (without the parameter cells,
    which the caller adds from the task). Never raises for the run's sake."""
    t0 = time.perf_counter()
    try:
        results = _run_modes(task)
    except Exception as exc:  # a bug or a model that raised: a row, never the campaign's end
        results = [_error_result(exc) for _ in task.modes]
    wall = time.perf_counter() - t0
    rows = []
    for mode, res in zip(task.modes, results, strict=True):
        row = _bare_key(task, mode)
        row.update(res)
        row["wall_time_s"] = wall
        rows.append(row)
    return rows


def task_rows(
    task: RunTask, rows: list[dict[str, Any]], spec_vary: Sequence[Distribution]
) -> list[dict[str, Any]]:
    """``rows`` from :func:`run_task` completed with the task's parameter cells."""
    cells = parameter_values(spec_vary, task.parameters)
    return [{**row, **cells} for row in rows]


def _bare_key(task: RunTask, mode: str) -> dict[str, Any]:
    return {
        "scenario": task.scenario,
        "scenario_index": task.scenario_index,
        "run": task.run_index,
        "mode": mode,
        "run_seed": task.seed,
    }


def _error_result(exc: BaseException) -> dict[str, Any]:
    res = _empty_result()
    if isinstance(exc, MobipulatorError):
        res["error"] = f"{type(exc).__name__}: {exc}"
    else:
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" (at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
        res["error"] = f"{type(exc).__name__}: {exc}{where}"
    return res


def _run_modes(task: RunTask) -> list[dict[str, Any]]:
    from mobipulator.errors import InvalidValueError
    from mobipulator.planning.metrics import plan_metrics

    data = tomllib.loads(task.scenario_text)
    try:
        data = apply_parameters(data, task.parameters)
        scenario = scenario_from_dict(data, source=f"{task.scenario} run {task.run_index}")
    except InvalidValueError as exc:
        res = _empty_result()
        res.update(status="invalid", error=f"{exc.field} = {exc.value!r}: expected {exc.accepted}")
        return [dict(res) for _ in task.modes]

    planning = _plan(task, data, scenario)
    common = _empty_result()
    common.update(
        planning_status=planning.status.value,
        planning_time_s=planning.planning_time,
        segments=len(planning.plan.segments),
    )
    plan = planning.plan
    start = State(np.asarray(scenario.robot_start, float), scenario.shape_start)
    m = plan_metrics(plan, start.T_desk_robot, start.T_sheet_robot)
    common.update(plan_duration_s=float(m.duration), switches=m.switches, reversals=m.reversals)
    if not plan.segments and not _at_goal(scenario, start)[0]:
        common.update(status="plan-failed", error=planning.reason)
        return [dict(common) for _ in task.modes]

    out = []
    for mode in task.modes:
        res = dict(common)
        final, violation, slip = _execute(mode, task, data, scenario, plan, start)
        reached, dpos, dth = _at_goal(scenario, final)
        res.update(position_error_m=dpos, angle_error_rad=dth, violation=violation or "")
        res.update({f"slip_{k}_m": slip.get(k, 0.0) for k in SLIP_KINDS})
        res["status"] = "violated" if violation else "reached" if reached else "missed"
        out.append(res)
    return out


def _at_goal(scenario: Scenario, state: State) -> tuple[bool, float, float]:
    dpos, dth = se2.distance(state.T_desk_sheet, scenario.sheet_goal)
    tol_pos, tol_ang = scenario.tolerance
    return bool(dpos <= tol_pos and dth <= tol_ang), float(dpos), float(dth)


def clear_plan_cache() -> None:
    """Forget the plans of this process (a forked worker starts cold, as a remote one does)."""
    _plan_cache.clear()


def _plan(task: RunTask, data: dict[str, Any], scenario: Scenario) -> Any:
    from mobipulator.planning.base import make_planner

    seen = {k: v for k, v in data.items() if k != "physics"}
    blob = json.dumps([seen, task.planner, task.time_budget], sort_keys=True, default=str)
    key = hashlib.sha256(blob.encode()).hexdigest()
    hit = _plan_cache.get(key)
    if hit is not None:
        _plan_cache.move_to_end(key)
        return hit
    result = make_planner(task.planner).plan(scenario, time_budget=task.time_budget)
    _plan_cache[key] = result
    if len(_plan_cache) > _PLAN_CACHE_SIZE:
        _plan_cache.popitem(last=False)
    return result


def _execute(
    mode: str, task: RunTask, data: dict[str, Any], scenario: Scenario, plan: Plan, start: State
) -> tuple[State, str | None, dict[str, float]]:
    """Run ``plan`` in ``mode``: (final state, first violated constraint or None, slip [m])."""
    if mode == "ideal":
        from mobipulator.sim import simulate

        sim = simulate(scenario, plan, sample_step=max(plan.duration, 1e-3))
        violation = sim.events[0].constraint if sim.events else None
        return sim.final, violation, dict.fromkeys(SLIP_KINDS, 0.0)
    if mode == "open-loop":
        physics, step = _physics(data, scenario, start, task.seed)
        return run_open_loop(physics, scenario, plan, step)
    raise MobipulatorError(f"mode {mode!r} is not available in this version")


def _physics(
    data: dict[str, Any], scenario: Scenario, start: State, seed: int
) -> tuple[Physics, float]:
    """The scenario's Physics, started at ``start``, and its step [s]."""
    from mobipulator.sim import KinematicPhysics

    table = data.get("physics", {})
    step = table.get("step", DEFAULT_PHYSICS_STEP) if isinstance(table, dict) else None
    step = float(step) if isinstance(step, (int, float)) and step > 0 else DEFAULT_PHYSICS_STEP
    del seed  # the ideal model has no noise
    return KinematicPhysics(scenario.robot, start), step


def run_open_loop(
    physics: Physics, scenario: Scenario, plan: Plan, step: float
) -> tuple[State, str | None, dict[str, float]]:
    """Hold each segment's wheel speeds on ``physics`` for its duration, in steps of ``step``.

    The constraints are checked after every step; the run stops at the first step that breaks
    one (the violation is located to the step). Returns the final state, the name of the
    constraint that broke (or None) and the total slip distance [m] of each kind.
    """
    slip = dict.fromkeys(SLIP_KINDS, 0.0)
    world, robot = scenario.world, scenario.robot
    for seg in plan.segments:
        n = max(1, math.ceil(seg.duration / step - 1e-9))
        dt = seg.duration / n
        T = np.empty((n, 3))
        S = np.empty((n, 3))
        D = np.zeros((n, len(SLIP_KINDS)))
        for i in range(n):
            st = physics.step(seg.wheel_speeds, dt)
            T[i], S[i] = st.T_desk_robot, st.T_sheet_robot
            d = physics.slip().distance
            D[i] = [float(d.get(k, 0.0)) for k in SLIP_KINDS]
        C = clearance_matrix(world, robot, T, S)
        bad = np.nonzero(C.min(axis=-1) < 0)[0]
        last = int(bad[0]) if bad.size else n - 1
        for k, total in zip(SLIP_KINDS, D[: last + 1].sum(axis=0), strict=True):
            slip[k] += float(total)
        if bad.size:
            ci = int(np.argmin(C[last]))
            return State(T[last].copy(), S[last].copy()), CONSTRAINTS[ci].name, slip
    return physics.state, None, slip
