"""One run of a campaign, as a pure function: (scenario text, parameters, seed) -> result rows.

:func:`run_task` is what a worker executes, on this machine or another. It parses the scenario
text, applies the sampled parameters, plans, and runs the plan in each requested mode. It never
raises for a problem of the run itself: a scenario the parameters made invalid, a planner that
fails, a simulator that raises, all become rows with a status and the error text, so that one
bad run never ends a campaign. Its rows depend only on its inputs (apart from the wall times
``planning_time_s`` and ``wall_time_s``): the same task gives the same rows on any worker.

Plans are cached per process, keyed by the scenario data the planner sees (everything but the
``[physics]`` and ``[sensing]`` tables), the planner and its budget: runs that vary only the
physics or the camera re-use one plan. Planning is bounded by work, not by the wall clock
(:mod:`mobipulator.planning.budget`), so it is deterministic and the cache changes no result.

The run's own seed (``RunTask.seed``) seeds the Physics' slip noise and the simulated camera,
unless the spec varies ``physics.seed`` or ``sensing.seed`` itself.
"""

from __future__ import annotations

import enum
import hashlib
import json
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
from mobipulator.physics import SLIP_KINDS, Physics, PhysicsWrapper
from mobipulator.scenario import Scenario, scenario_from_dict
from mobipulator.schedule import Plan
from mobipulator.state import State


#: The status of a row.
#:   reached: the sheet ended within the scenario's tolerance of its goal, no constraint broke;
#:   missed: the run ended without breaking a constraint, away from the goal;
#:   violated: a constraint broke (the run stops there);
#:   plan-failed: the planner returned no plan (infeasible, timeout, stuck with nothing);
#:   invalid: the sampled parameters made the scenario invalid (start off the sheet, mu < 0);
#:   error: the run raised, or its worker died more often than the retries allow;
#:   timeout: the run did not finish within the campaign's per-run time limit.
class RowStatus(enum.StrEnum):
    """The status of a row (see above); stored in the table as its text."""

    REACHED = "reached"
    MISSED = "missed"
    VIOLATED = "violated"
    PLAN_FAILED = "plan-failed"
    INVALID = "invalid"
    ERROR = "error"
    TIMEOUT = "timeout"


STATUSES = tuple(s.value for s in RowStatus)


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
    """True for a choice among non-numbers (a column of text in the campaign table)."""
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
    ("replans", "int"),
    ("corrections", "int"),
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
#: [s] the wall-clock safety cap of a campaign's plan (its budget is work: time_budget's worth
#: of work units); far above what the work takes, so that only a stalled worker reaches it.
PLAN_WALL_CAP_S = 600.0


def _empty_result() -> dict[str, Any]:
    row: dict[str, Any] = {name: None for name, _ in RESULT_COLUMNS}
    row.update(status=RowStatus.ERROR.value, violation="", planning_status="", error="")
    return row


def error_rows(task: RunTask, message: str) -> list[dict[str, Any]]:
    """Rows (without parameter cells) recording that ``task`` could not be run at all;
    ``message`` names what happened (a worker's death, an exception).

    Raises:
        ValueError: ``message`` is empty or names no exception ("NoneType: None").
    """
    if not message.strip() or message.startswith("NoneType"):
        raise ValueError(f"an error row must name what happened, got {message!r}")
    rows = []
    for mode in task.modes:
        row = _bare_key(task, mode)
        row.update(_empty_result())
        row["error"] = message
        rows.append(row)
    return rows


def timeout_rows(task: RunTask, limit_s: float) -> list[dict[str, Any]]:
    """Rows (without parameter cells) recording that ``task`` did not finish within its
    time limit ``limit_s`` [s] of wall clock (status ``timeout``)."""
    rows = error_rows(task, f"time limit: the run did not finish within {limit_s:g} s")
    for row in rows:
        row["status"] = RowStatus.TIMEOUT.value
        row["wall_time_s"] = float(limit_s)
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

    data = tomllib.loads(task.scenario_text)
    try:
        data = apply_parameters(data, task.parameters)
        scenario = scenario_from_dict(data, source=f"{task.scenario} run {task.run_index}")
    except InvalidValueError as exc:
        res = _empty_result()
        res.update(
            status=RowStatus.INVALID.value,
            error=f"{exc.field} = {exc.value!r}: expected {exc.accepted}",
        )
        return [dict(res) for _ in task.modes]

    start = State(np.asarray(scenario.robot_start, float), scenario.shape_start)
    varied = {key for key, _, _ in task.parameters}
    planned: tuple[dict[str, Any], Plan | None] | None = None
    out = []
    for mode in task.modes:
        if mode == "closed-loop":
            out.append(_closed_loop(task, scenario, start, varied))
            continue
        if planned is None:  # one plan for the ideal and the open-loop rows
            planned = _planned(task, data, scenario, start)
        common, plan = planned
        res = dict(common)
        if plan is not None:
            final, violation, slip = _execute(mode, task, scenario, plan, varied)
            reached, dpos, dth = _at_goal(scenario, final)
            res.update(position_error_m=dpos, angle_error_rad=dth, violation=violation or "")
            res.update({f"slip_{k}_m": slip.get(k, 0.0) for k in SLIP_KINDS})
            res["status"] = _judged(violation, reached)
        out.append(res)
    return out


def _planned(
    task: RunTask, data: dict[str, Any], scenario: Scenario, start: State
) -> tuple[dict[str, Any], Plan | None]:
    """The campaign's plan of this run and the row cells that describe it (None: no plan)."""
    planning = _plan(task, data, scenario)
    common = _empty_result()
    common.update(planning_status=planning.status.value, planning_time_s=planning.planning_time)
    common.update(_plan_cells(planning.plan, start))
    if not planning.plan.segments and not _at_goal(scenario, start)[0]:
        common.update(status=RowStatus.PLAN_FAILED.value, error=planning.reason)
        return common, None
    return common, planning.plan


def _plan_cells(plan: Plan, start: State) -> dict[str, Any]:
    from mobipulator.planning.metrics import plan_metrics

    m = plan_metrics(plan, start.T_desk_robot, start.T_sheet_robot)
    return {
        "segments": len(plan.segments),
        "plan_duration_s": float(m.duration),
        "switches": m.switches,
        "reversals": m.reversals,
    }


def _physics_rng(task: RunTask, varied: set[str]) -> np.random.Generator | None:
    """The slip-noise generator: the run's own seed, unless the spec varies physics.seed (then
    None: the Physics seeds itself from the scenario's physics.seed)."""
    return None if "physics.seed" in varied else np.random.default_rng([task.seed, 0])


def _judged(violation: str | None, reached: bool) -> str:
    """The status of a run that went to its end: violated, reached or missed."""
    if violation:
        return RowStatus.VIOLATED.value
    return (RowStatus.REACHED if reached else RowStatus.MISSED).value


def _at_goal(scenario: Scenario, state: State) -> tuple[bool, float, float]:
    dpos, dth = se2.distance(state.T_desk_sheet, scenario.sheet_goal)
    tol_pos, tol_ang = scenario.tolerance
    return bool(dpos <= tol_pos and dth <= tol_ang), float(dpos), float(dth)


def clear_plan_cache() -> None:
    """Forget the plans of this process (a forked worker starts cold, as a remote one does)."""
    _plan_cache.clear()


def _plan(task: RunTask, data: dict[str, Any], scenario: Scenario) -> Any:
    from mobipulator.planning.base import make_planner
    from mobipulator.planning.budget import SECONDS_PER_UNIT

    seen = {k: v for k, v in data.items() if k not in ("physics", "sensing")}
    blob = json.dumps([seen, task.planner, task.time_budget], sort_keys=True, default=str)
    key = hashlib.sha256(blob.encode()).hexdigest()
    hit = _plan_cache.get(key)
    if hit is not None:
        _plan_cache.move_to_end(key)
        return hit
    # A work budget: the same plan, hence the same row, on any worker at any load.
    work = max(1, round(task.time_budget / SECONDS_PER_UNIT))
    cap = max(PLAN_WALL_CAP_S, task.time_budget)
    result = make_planner(task.planner).plan(scenario, time_budget=cap, work_budget=work)
    _plan_cache[key] = result
    if len(_plan_cache) > _PLAN_CACHE_SIZE:
        _plan_cache.popitem(last=False)
    return result


def _execute(
    mode: str, task: RunTask, scenario: Scenario, plan: Plan, varied: set[str]
) -> tuple[State, str | None, dict[str, float]]:
    """Run ``plan`` in ``mode``: (final state, first violated constraint or None, slip [m])."""
    from mobipulator.sim import physics_for, simulate

    if mode == "ideal":
        sim = simulate(scenario, plan, sample_step=max(plan.duration, 1e-3))
    elif mode == "open-loop":
        physics = physics_for(scenario, robot=plan.robot, rng=_physics_rng(task, varied))
        sim = simulate(scenario, plan, sample_step=max(plan.duration, 1e-3), physics=physics)
    else:
        raise MobipulatorError(f"mode {mode!r} is not run from the campaign's plan")
    violation = sim.events[0].constraint if sim.events else None
    slip = {k: float(sim.slip.get(k, 0.0)) for k in SLIP_KINDS}
    return sim.final, violation, slip


def _closed_loop(
    task: RunTask, scenario: Scenario, start: State, varied: set[str]
) -> dict[str, Any]:
    """One closed-loop row: the executor plans for itself with the spec's planner and corrects
    from the simulated camera; the truth (the Physics' state) is judged, and checked against
    every constraint at every control step."""
    from dataclasses import replace

    from mobipulator.control.executor import ExecutorOptions, run_closed_loop
    from mobipulator.control.sensor import SimulatedCamera
    from mobipulator.sim import physics_for

    physics = _SlipTotals(physics_for(scenario, rng=_physics_rng(task, varied)))
    sensing = scenario.sensing
    if "sensing.seed" not in varied:
        sensing = replace(sensing, seed=task.seed)
    # The spec's planner, from the registry, for the first plan and every replan.
    options = ExecutorOptions(planner_name=task.planner)
    result = run_closed_loop(scenario, physics, SimulatedCamera(physics, sensing), options)
    res = _empty_result()
    res["planning_time_s"] = result.planning_time_s
    res.update({f"slip_{k}_m": v for k, v in physics.totals.items()})
    res["replans"] = result.replans
    res["corrections"] = result.corrections
    if not result.plans:
        res.update(status=RowStatus.PLAN_FAILED.value, error=result.reason)
        return res
    res.update(_plan_cells(result.plans[0][1], start))
    tr = result.trace
    violation = _first_violation(scenario, tr.true_robot, tr.true_sheet)
    reached, dpos, dth = _at_goal(scenario, result.final)
    res.update(position_error_m=dpos, angle_error_rad=dth, violation=violation or "")
    res["status"] = _judged(violation, reached)
    if res["status"] != "reached":
        res["error"] = result.reason
    return res


def _first_violation(
    scenario: Scenario, T_desk_robot: np.ndarray, T_desk_sheet: np.ndarray
) -> str | None:
    """The first constraint broken along true desk poses of robot and sheet, or None."""
    if not len(T_desk_robot):
        return None
    T_sheet_robot = se2.relative(T_desk_sheet, T_desk_robot)
    C = clearance_matrix(scenario.world, scenario.robot, T_desk_robot, T_sheet_robot)
    bad = np.nonzero(C.min(axis=-1) < 0)[0]
    return CONSTRAINTS[int(np.argmin(C[int(bad[0])]))].name if bad.size else None


class _SlipTotals(PhysicsWrapper):
    """A Physics that passes everything to ``inner`` and adds up its slip distances [m]."""

    def __init__(self, inner: Physics) -> None:
        super().__init__(inner)
        self.totals = dict.fromkeys(SLIP_KINDS, 0.0)

    def step(self, wheel_speeds: Any, dt: float) -> State:
        state = self.inner.step(wheel_speeds, dt)
        for k, v in self.inner.slip().distance.items():
            self.totals[k] = self.totals.get(k, 0.0) + float(v)
        return state
