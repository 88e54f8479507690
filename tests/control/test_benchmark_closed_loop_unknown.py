"""benchmarks/closed_loop_unknown.py runs (one run) and its table counts what it says; the
unknown worlds are drawn in the issue's ranges, seeded."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
import unknown_world  # noqa: E402


def _load():  # type: ignore[no-untyped-def]
    path = ROOT / "benchmarks/closed_loop_unknown.py"
    spec = importlib.util.spec_from_file_location("closed_loop_unknown", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["closed_loop_unknown"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_one_run_beside_open_loop(tmp_path: Path) -> None:
    out = tmp_path / "r.md"
    argv = ["--runs", "1", "--scenarios", "a5-open", "--variants", "open", "closed"]
    assert _load().main([*argv, "--write", str(out)]) == 0
    text = out.read_text()
    assert "| within 2 mm / 1 deg and the tolerance | 0 / 1 (0.0 %) | 1 / 1 (100.0 %) |" in text
    assert "| arrival claimed outside the tolerance | 0 / 1 (0.0 %) | 0 / 1 (0.0 %) |" in text


def test_draws_are_seeded_and_in_the_ranges() -> None:
    a, b = unknown_world.draw_world(5), unknown_world.draw_world(5)
    assert (a.servo.gain == b.servo.gain).all() and a.sheet.hold == b.sheet.hold
    for seed in range(40):
        d = unknown_world.draw_world(seed)
        assert 0.06 <= d.servo.lag_s <= 0.12
        assert (np.abs(d.servo.gain - 1) <= 0.2).all() and (np.abs(d.servo.offset) <= 0.2).all()
        assert (d.servo.dead_band <= 0.2).all() and (np.abs(d.servo.radius_error) <= 0.02).all()
        assert 0.10 <= d.camera.latency_s <= 0.15 and 0.10 <= d.camera.dropout <= 0.25
    h = unknown_world.draw_world(3, "harsh")
    assert h.servo.lag_s == 0.12 and h.camera.latency_s == 0.15 and h.camera.dropout == 0.25
    assert math.isclose(float(np.abs(h.servo.gain - 1).max()), 0.2, abs_tol=0.1)


def test_world_without_perturbations_is_the_ideal_kinematics() -> None:
    """With every law off the world moves as the project's ideal model (an independent
    implementation held against it)."""
    from dataclasses import replace

    from mobipulator.robot import Robot
    from mobipulator.sim import KinematicPhysics
    from mobipulator.state import State

    d = unknown_world.draw_world(1)
    servo = replace(
        d.servo,
        law="lag",
        gain=np.ones(4),
        offset=np.zeros(4),
        dead_band=np.zeros(4),
        lag_s=1e-5,
        radius_error=np.zeros(4),
    )
    d = replace(d, servo=servo, sheet=replace(d.sheet, hold=0.0, law="viscous"))
    start = State(np.array([0.3, 0.3, 0.2]), np.array([-0.1, 0.01, 0.1]))
    world, ideal = unknown_world.UnknownWorld(Robot(), start, d), KinematicPhysics(Robot(), start)
    rng = np.random.default_rng(0)
    for _ in range(50):
        w = rng.uniform(-3, 3, 4)
        world.step(w, 0.02)
        ideal.step(w, 0.02)
    assert np.allclose(world.state.T_desk_robot, ideal.state.T_desk_robot, atol=1e-6)
    assert np.allclose(world.state.T_desk_sheet, ideal.state.T_desk_sheet, atol=1e-6)


def test_the_sheet_lags_a_carry_in_the_viscous_world() -> None:
    from dataclasses import replace

    from mobipulator.robot import Robot
    from mobipulator.state import State

    d = unknown_world.draw_world(0)
    servo = replace(d.servo, law="lag", gain=np.ones(4), offset=np.zeros(4), dead_band=np.zeros(4))
    servo = replace(servo, lag_s=1e-5, radius_error=np.zeros(4))
    d = replace(d, servo=servo, sheet=replace(d.sheet, law="viscous"))
    world = unknown_world.UnknownWorld(Robot(), State(np.array([0.3, 0.3, 0.0]), np.zeros(3)), d)
    for _ in range(50):
        world.step([0.0, 0.0, 3.0, 3.0], 0.02)  # a straight carry, hands still
    S = world.state.T_sheet_robot
    hold = d.sheet.hold_at(0.3, 0.3)
    # The robot slid forward over the sheet by about hold / (1 + hold) of the carry (the
    # sheet made 1 / (1 + hold) of it); the hold varies over the desk, so within a factor 2.
    carry = 3.0 * Robot().wheel_radius * 1.0
    assert 0.5 * hold / (1 + hold) * carry < S[0] < 2.0 * hold / (1 + hold) * carry
    assert abs(S[1]) < 1e-9


def test_generated_tasks_in_turn() -> None:
    """--tasks generated runs random_task's open, edge, corner and rotation tasks in turn with
    the run's seed; --tasks all alternates them with the scenarios."""
    from mobipulator.planning.search_tasks import random_task

    mod = _load()
    names = mod.job_names("generated", ["a5-open"], 20, 5)
    assert names == ["open-20", "edge-21", "corner-22", "rotate-23", "open-24"]
    both = mod.job_names("all", ["a5-open", "a4-carry"], 0, 6)
    assert both == ["a5-open", "open-1", "a4-carry", "edge-3", "a5-open", "corner-5"]
    assert mod.job_names("scenarios", ["a5-open", "a4-carry"], 7, 3) == [
        "a5-open",
        "a4-carry",
        "a5-open",
    ]
    sc = mod.scenario_for("edge-21")
    ref = random_task(21, "edge").scenario
    assert sc.name == "edge-21" and np.allclose(sc.sheet_goal, ref.sheet_goal)
    assert mod.scenario_for("a5-open").name == "a5-open"
