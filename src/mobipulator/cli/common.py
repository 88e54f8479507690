"""What every sub-command shares: exit codes, argument types, scenario and simulation options.

Exit status: 0 success, 1 the run found a problem (a constraint violation, a plan that failed),
2 bad input (a malformed file, a flag out of range), 130 interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mobipulator import se2
from mobipulator.errors import InvalidValueError
from mobipulator.physics import PHYSICS_MODELS
from mobipulator.scenario import (
    DEFAULT_SCENARIO_NAME,
    TIME_BUDGET_RANGE,
    Scenario,
    check_plan_robot,
    default_scenario,
    load_scenario,
)

if TYPE_CHECKING:
    from mobipulator.schedule import Plan
    from mobipulator.sim.result import Event

from mobipulator.cli.status import EXIT_BAD_INPUT as EXIT_BAD_INPUT
from mobipulator.cli.status import EXIT_INTERRUPTED as EXIT_INTERRUPTED
from mobipulator.cli.status import EXIT_OK as EXIT_OK
from mobipulator.cli.status import EXIT_PROBLEM as EXIT_PROBLEM


def scenario_arg(value: str | None) -> Scenario:
    """A scenario path, or ``default`` / nothing for the embedded default scenario."""
    if value in (None, "default", DEFAULT_SCENARIO_NAME) and not (value and Path(value).exists()):
        return default_scenario()
    return load_scenario(str(value))


def number_arg(accepted: str, low: float = 0.0, high: float = math.inf) -> Callable[[str], float]:
    """An argparse type: a finite number in (low, high], refused with ``expected <accepted>``."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (math.isfinite(v) and low < v <= high):
            raise argparse.ArgumentTypeError(f"{text!r}: expected {accepted}")
        return v

    return parse


positive_float = number_arg("a finite number > 0")
#: --sample-step [s]: below 0.1 ms a sample shows nothing new; the simulator also caps the
#: samples kept (mobipulator.sim.exact.MAX_SAMPLES).
SAMPLE_STEP = number_arg("a step in [0.0001, 3600] s", low=1e-4 * (1 - 1e-12), high=3600.0)


#: File types the trajectory plot can be written as (matplotlib back-ends without extras).
PLOT_SUFFIXES = (".png", ".svg", ".pdf")


#: --time-budget: bounded like the scenario's planner.time_budget.
TIME_BUDGET = number_arg(
    f"seconds in [{TIME_BUDGET_RANGE[0]:g}, {TIME_BUDGET_RANGE[1]:g}]",
    low=TIME_BUDGET_RANGE[0] * (1 - 1e-12),
    high=TIME_BUDGET_RANGE[1],
)


def plot_path(text: str) -> Path:
    """A ``--plot`` file name: refuse, as an argument error, a suffix matplotlib cannot write."""
    p = Path(text)
    if p.suffix.lower() not in PLOT_SUFFIXES:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected a file name ending in {', '.join(PLOT_SUFFIXES)}"
        )
    return p


def html_path(text: str) -> Path:
    """An ``--html`` file name (a replay page): refuse, as an argument error, another suffix."""
    p = Path(text)
    if p.suffix.lower() not in (".html", ".htm"):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a file name ending in .html")
    return p


def save_plot(result: Any, path: Path) -> Path:
    """Write the trajectory plot; an unwritable path is bad input, not a crash."""
    from mobipulator.viz.plot import save_trajectory_plot

    try:
        return save_trajectory_plot(result, path)
    except OSError as exc:
        raise InvalidValueError(
            "--plot", str(path), f"a writable file path ({exc.strerror or exc})"
        ) from None


def check_plan_for_scenario(sc: Scenario, plan: Plan, plan_source: str | None) -> None:
    """What every command that runs a plan in a scenario checks first, with the same messages:
    the plan was made for the scenario's robot, and keeps within the scenario's speed limit."""
    check_plan_robot(sc, plan.robot, plan_source)
    plan.check_speed_limit(sc.robot, plan_source, f"the scenario {sc.source or sc.name}")


def fmt_pose(T: np.ndarray) -> str:
    T = se2.wrap_pose(T)
    return f"({T[0]:.4f} m, {T[1]:.4f} m, {math.degrees(T[2]):.2f} deg)"


def run_simulation(sc: Scenario, plan: Plan, args: argparse.Namespace) -> Any:
    from mobipulator.sim import simulate

    check_plan_for_scenario(sc, plan, getattr(args, "plan", None))
    # --physics overrides the scenario's [physics] model; the ideal model runs on the exact
    # event-finding simulator, any other on its Physics at the scenario's fixed step.
    model = getattr(args, "physics", None) or sc.physics.model
    physics = None
    if model != "ideal":
        from mobipulator.sim import physics_for

        physics = physics_for(sc, model, robot=sc.robot)
    return simulate(
        sc,
        plan,
        sample_step=args.sample_step,
        check_constraints=not args.ignore_constraints,
        stop_on_violation=not args.keep_going,
        physics=physics,
    )


def print_result(result: Any, out: Any = None) -> None:
    # sys.stdout is looked up at call time: a default bound at import time would keep writing to
    # a stream that contextlib.redirect_stdout or a test harness has since replaced.
    out = sys.stdout if out is None else out
    dpos, dth = result.goal_error()
    print(f"status: {result.status}", file=out)
    print(
        f"simulated: {result.end_time:.3f} s of {result.plan.duration:.3f} s "
        f"({len(result.plan.segments)} segments)",
        file=out,
    )
    print(f"final robot {fmt_pose(result.final.T_desk_robot)}", file=out)
    print(
        f"final sheet {fmt_pose(result.final.T_desk_sheet)}; goal error "
        f"{dpos * 1000:.1f} mm, {math.degrees(dth):.2f} deg "
        f"({'within' if result.goal_reached else 'outside'} the goal's tolerance)",
        file=out,
    )
    if result.physics != "ideal":
        slip = ", ".join(f"{k} {v * 1000:.1f} mm" for k, v in result.slip.items())
        print(f"physics: {result.physics}; slip: {slip}", file=out)
    for e in result.events:
        wheel = f" (wheel {e.wheel})" if e.wheel else ""
        print(
            f"event at {e.time:.9f} s in segment {e.segment}: {e.constraint}{wheel} — "
            f"{e.description} no longer holds{_where(e)}",
            file=out,
        )


def _where(e: Event) -> str:
    """Where an event happened, for the text report: its witness point and obstacle."""
    if e.point_desk is None:
        return ""
    obstacle = "" if e.obstacle is None else f", obstacle {e.obstacle}"
    corner = "" if e.corner is None else f", sheet corner {e.corner}"
    x, y = e.point_desk
    return f" (at desk x={x:.4f} m, y={y:.4f} m{corner}{obstacle})"


def add_sample_step_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--sample-step",
        type=SAMPLE_STEP,
        default=0.02,
        metavar="S",
        help="spacing of the sampled trajectory [s] in [0.0001, 3600] (default 0.02)",
    )


def add_simulation_options(p: argparse.ArgumentParser) -> None:
    """--physics, --sample-step, --ignore-constraints and --keep-going (see
    :func:`run_simulation`)."""
    p.add_argument(
        "--physics",
        choices=PHYSICS_MODELS,
        default=None,
        help="the model: ideal (exact, no slip) or friction (Coulomb friction, slip); "
        "default the scenario's [physics] model",
    )
    p.add_argument(
        "--ignore-constraints",
        action="store_true",
        help="run the kinematics alone, without checking constraints",
    )
    p.add_argument(
        "--keep-going",
        action="store_true",
        help="do not stop at the first violation; report every one",
    )
    add_sample_step_option(p)


def add_world_flags(parser: argparse.ArgumentParser, camera_help: str) -> None:
    """``--physics`` and ``--camera`` of a simulated run, their choices read from the physics
    and sensor registries (``run`` and ``console`` share them)."""
    from mobipulator.control.registry import SENSORS

    parser.add_argument(
        "--physics",
        choices=PHYSICS_MODELS,
        default=None,
        help="the simulated world (default the scenario's [physics] model): "
        + PHYSICS_MODELS.summary(),
    )
    parser.add_argument(
        "--camera",
        choices=SENSORS,
        default="sim",
        help=f"{camera_help} (default sim): " + SENSORS.summary(),
    )
