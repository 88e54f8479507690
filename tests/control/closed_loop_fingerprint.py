"""Seeded fingerprints of closed-loop runs: everything a run produces except wall-clock times.

``python tests/control/closed_loop_fingerprint.py OUT.json [CASE ...]`` writes them; the
golden test (test_closed_loop_golden.py) runs the same cases in this code and in a reference
tree and compares. A fingerprint holds the result's JSON document (wall-clock planning times
removed), the plans' segments, and a SHA-256 of every trace array (true and estimated poses,
covariances, commands, measurements and their fates), so two runs agree only when they agree
to the last bit.
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parents[1] / "benchmarks"))

from control_support import (  # noqa: E402
    GAIN,
    OFFSET,
    benchmark_friction_config,
    mismatched_world,
    scenario,
    start_of,
)

from mobipulator.control.executor import ExecutorOptions, run_closed_loop  # noqa: E402
from mobipulator.control.sensor import SimulatedCamera  # noqa: E402
from mobipulator.sim import KinematicPhysics  # noqa: E402

WALL_KEYS = ("planning_time_s",)


def _strip(doc: Any) -> Any:
    if isinstance(doc, dict):
        return {k: _strip(v) for k, v in doc.items() if k not in WALL_KEYS}
    if isinstance(doc, list):
        return [_strip(v) for v in doc]
    return doc


def fingerprint(result: Any) -> dict[str, Any]:
    """The bit-exact record of ``result`` (a RunResult), without wall-clock times."""
    tr = result.trace
    arrays = {
        name: getattr(tr, name)
        for name in (
            "times",
            "true_robot",
            "true_sheet",
            "est_robot",
            "est_sheet",
            "est_cov_robot",
            "est_cov_sheet",
            "commands",
            "measurements",
            "measurement_fates",
            "lost_frames",
        )
    }
    digests = {
        k: hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest() + f" {v.shape}"
        for k, v in arrays.items()
    }
    plans = [
        [t, [[*map(float, s.wheel_speeds), float(s.duration)] for s in p.segments]]
        for t, p in result.plans
    ]
    return {"result": _strip(result.to_dict()), "plans": plans, "trace": digests}


def _ideal() -> Any:
    sc = scenario("a5-open")
    world = KinematicPhysics(sc.robot, start_of(sc))
    return run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing))


def _mismatch(**options: Any) -> Callable[[], Any]:
    def run() -> Any:
        sc = scenario("a5-open")
        world = mismatched_world(sc, GAIN, OFFSET)
        opts = ExecutorOptions(**options)
        return run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing), opts)

    return run


def _friction(name: str, seed: int, **options: Any) -> Callable[[], Any]:
    """benchmarks/closed_loop.py's friction world ``seed`` (servos and friction drawn)."""

    def run() -> Any:
        from mobipulator.sim.factory import physics_for

        sc = scenario(name)
        sc = replace(sc, sensing=replace(sc.sensing, seed=seed))
        p = benchmark_friction_config(sc, seed)
        world = physics_for(replace(sc, physics=p), rng=np.random.default_rng(seed))
        opts = ExecutorOptions(**options)
        return run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing), opts)

    return run


def _unknown(seed: int, kind: str) -> Callable[[], Any]:
    def run() -> Any:
        import unknown_world

        sc = scenario("a5-open")
        d = unknown_world.draw_world(seed, kind)
        world = unknown_world.UnknownWorld(sc.robot, start_of(sc), d)
        return run_closed_loop(sc, world, unknown_world.UnknownCamera(world, d.camera, seed))

    return run


def _recovery() -> Any:
    """The hands 3 mm behind the sheet's edge at the start (test_recovery.py)."""
    sc = scenario("a5-open")
    sc = replace(sc, sheet_start=np.asarray(sc.sheet_start) + np.array([0.025, 0.0, 0.0]))
    world = KinematicPhysics(sc.robot, start_of(sc))
    return run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing))


def _retreat() -> Any:
    """Bumped 6 cm mid-run with no replans allowed: the run stops and retreats
    (test_retreat.py)."""
    from test_retreat import Bumped

    sc = scenario("a5-open")
    sc = sc.with_goal(np.asarray(sc.sheet_start) + np.array([0.03, 0.0, 0.0]))
    world = Bumped(KinematicPhysics(sc.robot, start_of(sc)), 1.0, (-0.06, 0.02))
    opts = ExecutorOptions(max_replans=0, max_total_replans=0)
    return run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing), opts)


def _bumped_replans() -> Any:
    """Bumped 2 cm mid-run: the estimate leaves the tube and the run replans, warm first."""
    from test_retreat import Bumped

    sc = scenario("a5-open")
    world = Bumped(KinematicPhysics(sc.robot, start_of(sc)), 1.0, (-0.02, 0.01))
    opts = ExecutorOptions(warm_start=True)
    return run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing), opts)


def _open_loop() -> Any:
    from mobipulator.control.executor import run_open_loop

    sc = scenario("a5-open")
    return run_open_loop(sc, mismatched_world(sc, GAIN, OFFSET))


#: name -> a seeded run (closed loop but one). "quick" cases are what the golden test runs.
CASES: dict[str, Callable[[], Any]] = {
    "ideal": _ideal,
    "mismatch": _mismatch(),
    "mismatch-four-wheel-warm": _mismatch(
        correction_moves="four-wheel", warm_start=True, tube_position_m=0.0025
    ),
    "friction-a5-3": _friction("a5-open", 3),
    "friction-fig5-29": _friction("fig5-parallel-park", 29),
    "unknown-harsh-0": _unknown(0, "harsh"),
    "recovery": _recovery,
    "retreat": _retreat,
    "bumped-replans": _bumped_replans,
    "open-mismatch": _open_loop,
}
QUICK = ("mismatch", "friction-a5-3")


def main(argv: list[str]) -> int:
    out = Path(argv[0])
    names = argv[1:] or list(CASES)
    doc = {name: fingerprint(CASES[name]()) for name in names}
    out.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
