"""The friction simulator: limit cases, equilibrium, the two solvers against each other."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mobipulator import se2
from mobipulator.errors import InvalidValueError
from mobipulator.physics import Physics, PhysicsParams
from mobipulator.scenario import Scenario, default_scenario
from mobipulator.schedule import Plan, segment
from mobipulator.sim import FrictionPhysics, KinematicPhysics, State, physics_for, simulate
from mobipulator.sim.friction import Geometry, build_contacts, ideal_unknowns, wheel_loads
from mobipulator.sim.friction_solvers import solve_clarabel, solve_newton


def _scenario(**physics: object) -> Scenario:
    sc = default_scenario()
    return dataclasses.replace(sc, physics=PhysicsParams(model="friction", **physics))  # type: ignore[arg-type]


def _start(sc: Scenario) -> State:
    return State(np.asarray(sc.robot_start, float), np.asarray(sc.shape_start, float))


#: A plan that keeps the hands on the sheet and the feet off it on the default scenario: a
#: carry, a turn while holding, a pivot of the sheet under the robot, a slide.
CARRY = (
    segment([0, 0, 2.0, 2.5], 1.0, "carry arc"),
    segment([1.0, 0, 1.0, 0], 0.5, "lateral"),
    segment([0.5, 1.0, 0, 0], 0.5, "sheet turn"),
    segment([0, 0, -1.5, 1.5], 0.3, "turn"),
)


def _run(sc: Scenario, segments: tuple = CARRY, step: float = 0.005):  # type: ignore[no-untyped-def]
    plan = Plan(sc.robot, segments)
    return simulate(sc, plan, physics=physics_for(sc), step=step, check_constraints=False)


def _ideal(sc: Scenario, segments: tuple = CARRY):  # type: ignore[no-untyped-def]
    return simulate(sc, Plan(sc.robot, segments), check_constraints=False)


def test_friction_physics_is_a_physics_and_factory_picks_the_model() -> None:
    sc = _scenario()
    assert isinstance(physics_for(sc), FrictionPhysics)
    assert isinstance(physics_for(sc), Physics)
    assert isinstance(physics_for(sc, "ideal"), KinematicPhysics)


def test_wheel_loads_balance_the_weight_and_the_moment() -> None:
    sc = default_scenario()
    com = (0.02, -0.01)
    N = wheel_loads(sc.robot, 0.4, com)
    p = sc.robot.wheel_positions()
    assert N.sum() == pytest.approx(0.4 * 9.80665)
    np.testing.assert_allclose(N @ p, 0.4 * 9.80665 * np.array(com), atol=1e-12)
    assert np.all(N > 0)


# ---------------------------------------------------------------------------------------------
# Limit cases


@pytest.mark.parametrize("solver", ["newton", "clarabel"])
def test_frictionless_desk_gives_the_ideal_model(solver: str) -> None:
    sc = _scenario(mu_sheet_desk=0.0, solver=solver)
    real, ideal = _run(sc), _ideal(sc)
    np.testing.assert_allclose(real.final.T_desk_robot, ideal.final.T_desk_robot, atol=1e-6)
    np.testing.assert_allclose(real.final.T_desk_sheet, ideal.final.T_desk_sheet, atol=1e-6)
    assert real.slip["feet_on_desk"] < 1e-5 and real.slip["hands_on_sheet"] < 1e-5


def test_frictionless_hands_leave_the_sheet_still_and_drive_the_robot_by_its_feet() -> None:
    sc = _scenario(mu_wheel_sheet=0.0)
    real, ideal = _run(sc), _ideal(sc)
    assert np.abs(real.trajectory.T_desk_sheet - sc.sheet_start).max() < 1e-7
    # The rear differential drive alone moves T_desk_robot, as in the ideal model.
    np.testing.assert_allclose(real.final.T_desk_robot, ideal.final.T_desk_robot, atol=1e-6)


def test_wheels_that_grip_far_better_than_the_sheet_approach_the_ideal_model() -> None:
    sc = _scenario(mu_wheel_desk=50.0, mu_wheel_sheet=50.0, mu_sheet_desk=0.3)
    real, ideal = _run(sc), _ideal(sc)
    path = np.abs(np.diff(ideal.trajectory.T_desk_sheet[:, :2], axis=0)).sum()
    path += np.abs(np.diff(ideal.trajectory.T_desk_robot[:, :2], axis=0)).sum()
    err = np.linalg.norm(real.final.T_desk_sheet[:2] - ideal.final.T_desk_sheet[:2])
    err += np.linalg.norm(real.final.T_desk_robot[:2] - ideal.final.T_desk_robot[:2])
    assert err < 0.005 * path


def test_real_friction_slips_where_the_ideal_model_does_not() -> None:
    sc = _scenario()
    real, ideal = _run(sc), _ideal(sc)
    err = np.linalg.norm(real.final.T_desk_sheet[:2] - ideal.final.T_desk_sheet[:2])
    assert err > 0.002  # the turn while holding slips at the default coefficients
    assert real.slip["feet_on_desk"] > 0.002
    assert real.physics == "friction" and ideal.physics == "ideal"
    d = real.to_dict()
    assert d["physics"] == "friction" and set(d["slip"]) == set(real.slip)


# ---------------------------------------------------------------------------------------------
# Equilibrium and the solvers against each other, on seeded random states


def _random_contacts(rng: np.random.Generator, sc: Scenario):  # type: ignore[no-untyped-def]
    """Contacts of a random step: random coefficients, masses, shape and wheel speeds."""
    params = PhysicsParams(
        model="friction",
        mu_wheel_desk=float(rng.uniform(0.05, 1.5)),
        mu_wheel_sheet=float(rng.uniform(0.0, 1.5)),
        mu_sheet_desk=float(rng.uniform(0.0, 0.8)),
        robot_mass=float(rng.uniform(0.1, 1.0)),
        robot_com=(float(rng.uniform(-0.02, 0.02)), float(rng.uniform(-0.015, 0.015))),
        sheet_mass=float(rng.uniform(0.002, 0.05)),
        sheet_grid=int(rng.integers(4, 11)),
    )
    geo = Geometry.of(sc.robot, sc.world.sheet_size, params)
    # Shapes around the start, some with a foot on or a hand off the sheet.
    shape = np.asarray(sc.shape_start) + rng.normal(0.0, [0.04, 0.04, 0.6])
    roll = sc.robot.wheel_radius * rng.uniform(-4.5, 4.5, 4)
    roll[rng.random(4) < 0.2] = 0.0
    return build_contacts(geo, params, shape, roll), roll


def _check_equilibrium(contacts, sol, tol_force: float) -> None:  # type: ignore[no-untyped-def]
    """Friction forces balance on robot and sheet; stick inside the cone; slide at mu N."""
    r = contacts.slip(sol.z)
    f = sol.force
    w = contacts.weight
    net = np.einsum("kai,ka->i", contacts.A, f)  # generalised force on (robot, sheet)
    assert np.abs(net).max() < tol_force * max(w.sum(), 1e-9)
    mag = np.hypot(*f.T)
    assert np.all(mag <= w * (1 + 1e-6) + 1e-12)
    speed = np.hypot(*r.T)
    sliding = speed > 1e-4
    opposing = -(w[sliding, None] * r[sliding] / speed[sliding, None])
    np.testing.assert_allclose(f[sliding], opposing, atol=1e-4 * max(w.max(), 1e-9))


def test_both_solvers_agree_and_satisfy_equilibrium_on_seeded_random_states() -> None:
    sc = default_scenario()
    rng = np.random.default_rng(20261216)
    worst_z = worst_p = 0.0
    for _ in range(150):
        contacts, roll = _random_contacts(rng, sc)
        ref = solve_clarabel(contacts)
        fast = solve_newton(contacts, None, ideal_unknowns(sc.robot, roll))
        _check_equilibrium(contacts, ref, 1e-6)
        _check_equilibrium(contacts, fast, 1e-8)
        scale = np.array([1, 1, 0.1, 1, 1, 0.1])
        worst_z = max(worst_z, float(np.abs((fast.z - ref.z) * scale).max()))
        worst_p = max(worst_p, abs(fast.power - ref.power) / max(ref.power, 1e-9))
    assert worst_z < 2e-5  # [m/s]
    assert worst_p < 1e-4


def test_warm_start_gives_the_cold_solution() -> None:
    sc = default_scenario()
    rng = np.random.default_rng(7)
    contacts, roll = _random_contacts(rng, sc)
    cold = solve_newton(contacts, None, ideal_unknowns(sc.robot, roll))
    nudged = cold.z + rng.normal(0, 1e-4, 6)
    slip = contacts.slip(cold.z)
    stuck = np.hypot(*slip.T) < 1e-5
    warm = solve_newton(contacts, nudged, ideal_unknowns(sc.robot, roll), stuck=stuck, target=slip)
    np.testing.assert_allclose(warm.z, cold.z, atol=1e-7)
    assert warm.iterations < cold.iterations


# ---------------------------------------------------------------------------------------------
# Servo realism, noise, determinism


def test_servo_gain_mismatch_gives_centimetres_of_error() -> None:
    sc = _scenario(wheel_speed_gain=[1.0, 1.0, 0.97, 1.03], mu_wheel_desk=50.0)
    long = (segment([0, 0, 3.0, 3.0], 3.0, "straight"),)
    real, ideal = _run(sc, long), _ideal(sc, long)
    assert np.linalg.norm(real.final.T_desk_robot[:2] - ideal.final.T_desk_robot[:2]) > 0.005


def test_seeded_noise_is_reproducible() -> None:
    sc = _scenario(slip_noise=0.05, seed=3)
    a, b = _run(sc, CARRY[:1]), _run(sc, CARRY[:1])
    np.testing.assert_array_equal(a.final.T_desk_robot, b.final.T_desk_robot)
    c = _run(dataclasses.replace(sc, physics=dataclasses.replace(sc.physics, seed=4)), CARRY[:1])
    assert not np.array_equal(a.final.T_desk_robot, c.final.T_desk_robot)


def test_a_loaded_servo_turns_slower() -> None:
    sc = _scenario(stall_torque=0.05)
    phys = physics_for(sc)
    assert isinstance(phys, FrictionPhysics)
    for _ in range(3):
        phys.step([0, 0, -1.5, 1.5], 0.005)
    w = phys.last_wheel_speeds
    assert abs(w[2]) < 1.5 and abs(w[3]) < 1.5 and abs(w[2]) > 0.5


def test_slip_report_per_wheel() -> None:
    sc = _scenario()
    phys = physics_for(sc)
    phys.step([0, 0, -1.5, 1.5], 0.01)  # turning while holding: the feet slip
    s = phys.slip()
    assert s.wheel_surface == ("sheet", "sheet", "desk", "desk")
    assert s.wheel_friction_use is not None and s.wheel_friction_use[2] == pytest.approx(1.0)
    assert s.distance["feet_on_desk"] == pytest.approx(
        (s.wheel_slip_speed[2] + s.wheel_slip_speed[3]) * 0.01
    )
    # every contact: 4 wheels, the 10 x 10 grid, the two hands' load points
    assert s.contact_slip is not None and s.contact_friction_use is not None
    assert s.contact_slip.shape == (106, 2) and s.contact_friction_use.shape == (106,)
    np.testing.assert_allclose(np.hypot(*s.contact_slip[:4].T), s.wheel_slip_speed)
    assert np.all((s.contact_friction_use >= 0) & (s.contact_friction_use <= 1))
    sliding = np.hypot(*s.contact_slip.T) > 1e-4
    np.testing.assert_allclose(s.contact_friction_use[sliding], 1.0, atol=1e-6)


# ---------------------------------------------------------------------------------------------
# The stepped simulation path


def test_stepped_ideal_model_finds_the_exact_event() -> None:
    sc = default_scenario()
    plan = Plan(sc.robot, (segment([0, 0, 2, 2.2], 0.4, "a"), segment([2, 2, 0, 0], 20.0, "b")))
    exact = simulate(sc, plan)
    stepped = simulate(sc, plan, physics=KinematicPhysics(sc.robot, _start(sc)), step=0.01)
    assert exact.status == stepped.status == "violated"
    assert stepped.events[0].constraint == exact.events[0].constraint
    assert stepped.events[0].time == pytest.approx(exact.events[0].time, abs=1e-8)
    np.testing.assert_allclose(stepped.final.T_desk_sheet, exact.final.T_desk_sheet, atol=1e-8)
    assert stepped.trajectory.slip_speed is not None
    assert stepped.trajectory.times[-1] == pytest.approx(stepped.end_time)


def test_stepped_run_keeps_going_through_violations() -> None:
    sc = default_scenario()
    plan = Plan(sc.robot, (segment([2, 2, 0, 0], 8.0, "b"),))
    exact = simulate(sc, plan, stop_on_violation=False)
    stepped = simulate(
        sc, plan, physics=physics_for(sc, "ideal"), step=0.02, stop_on_violation=False
    )
    assert [e.constraint for e in stepped.events] == [e.constraint for e in exact.events]
    assert stepped.end_time == pytest.approx(8.0)


@pytest.mark.parametrize("step", [0.0, -1.0, float("nan"), 0.5])
def test_bad_step_is_refused(step: float) -> None:
    sc = default_scenario()
    plan = Plan(sc.robot, CARRY)
    with pytest.raises(InvalidValueError, match="step"):
        simulate(sc, plan, physics=physics_for(sc, "ideal"), step=step)


def test_segment_ends_are_kept_exactly() -> None:
    sc = _scenario()
    res = _run(sc, CARRY, step=0.007)
    ends = np.cumsum([s.duration for s in CARRY])
    for t in ends:
        assert np.min(np.abs(res.trajectory.times - t)) < 1e-12
    assert se2.distance(res.final.T_desk_robot, res.trajectory.T_desk_robot[-1])[0] == 0.0


def test_equilibrium_holds_at_every_step_of_a_run_and_feet_may_cross_onto_the_sheet() -> None:
    sc = _scenario()
    phys = physics_for(sc)
    assert isinstance(phys, FrictionPhysics)
    surfaces = set()
    # Slide the sheet back under the robot until the feet stand on it (constraints ignored).
    for w, n in (([0, 0, -1.5, 1.5], 20), ([2.0, 2.0, 0, 0], 200)):
        for _ in range(n):
            phys.step(w, 0.02)
            assert phys.last_contacts is not None and phys.last_solution is not None
            _check_equilibrium(phys.last_contacts, phys.last_solution, 1e-8)
            surfaces.add(phys.slip().wheel_surface)
    assert ("sheet", "sheet", "desk", "desk") in surfaces
    assert any(s[2] == "sheet" for s in surfaces)  # a foot pressed the sheet
