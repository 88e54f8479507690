"""The closed loop in worlds written apart from the project's models (benchmarks/
unknown_world.py): it reaches the goal and says so only when it is sure; a camera fault is
reported and ridden out; a camera too noisy to be sure of says so instead of claiming arrival."""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from control_support import scenario, start_of

from mobipulator.control.executor import run_closed_loop
from mobipulator.control.identification import IdentificationOptions
from mobipulator.control.options import EstimationOptions, ExecutorOptions
from mobipulator.control.sensor import SimulatedCamera
from mobipulator.sim import KinematicPhysics

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import unknown_world


def _run(  # type: ignore[no-untyped-def]
    seed: int,
    kind: str = "nominal",
    fault: tuple[float, float] | None = None,
    options: ExecutorOptions | None = None,
):
    sc = scenario("a5-open")
    d = unknown_world.draw_world(seed, kind)
    if fault is not None:
        d = replace(d, camera=replace(d.camera, fault=fault))
    world = unknown_world.UnknownWorld(sc.robot, start_of(sc), d)
    camera = unknown_world.UnknownCamera(world, d.camera, seed)
    return sc, d, run_closed_loop(sc, world, camera, options)


def test_reaches_the_goal_in_a_harsh_unknown_world_and_identifies_its_servos() -> None:
    _, d, r = _run(0, "harsh")
    assert r.reached and r.arrival == "confirmed"
    assert r.goal_error[0] <= 0.002 and r.goal_error[1] <= math.radians(1.0)
    fits = [e for e in r.events if e.kind == "identified"]
    assert fits, "the servos' lag was never identified"
    assert abs(fits[-1].data["lag_s"] - d.servo.lag_s) <= 0.05


def test_with_fit_slew_the_loop_identifies_a_slew_limited_world() -> None:
    ident = IdentificationOptions(fit_slew=True)
    o = ExecutorOptions(estimation=EstimationOptions(identification=ident))
    _, d, r = _run(1, "harsh", options=o)  # seed 1: the "slew" law, 15 rad/s^2
    assert d.servo.law == "slew"
    assert r.reached  # within the tolerance (its arrival is "unconfirmed")
    fits = [e for e in r.events if e.kind == "identified"]
    assert fits and "slew" in fits[-1].detail
    assert d.servo.slew_rad_s2 / 1.3 <= fits[-1].data["slew_rad_s2"] <= d.servo.slew_rad_s2 * 1.3


def test_a_camera_fault_is_reported_and_ridden_out() -> None:
    _, _, r = _run(4, fault=(2.0, 2.5))
    assert r.camera_faults >= 1
    assert any(e.kind == "camera-fault" for e in r.events)
    assert r.reached and r.arrival == "confirmed"


def test_a_camera_too_noisy_to_be_sure_of_does_not_claim_arrival() -> None:
    sc = scenario("a5-open")
    sc = replace(sc, sensing=replace(sc.sensing, position_noise_m=0.004, seed=2))
    world = KinematicPhysics(sc.robot, start_of(sc))
    r = run_closed_loop(sc, world, SimulatedCamera(world, sc.sensing))
    assert r.arrival != "confirmed"
    assert not any(e.kind == "done" for e in r.events)
    assert "not confirmed" in r.reason or r.arrival == "none"
    assert np.isfinite(r.goal_error[0])
