"""The EKF: late frames equal frames on time, gating, reacquisition, servo errors, camera loss."""

from __future__ import annotations

import numpy as np
from control_support import GAIN, OFFSET, mismatched_world, scenario, start_of

from mobipulator.control.estimator import ROBOT, SHEET, EstimatorOptions, PoseEstimator
from mobipulator.control.sensor import Measurement, SimulatedCamera
from mobipulator.sensing import SensingConfig
from mobipulator.sim import KinematicPhysics

W = np.array([0.8, 1.1, 1.5, 1.2])


def _meas(t: float, robot: np.ndarray, sheet: np.ndarray) -> Measurement:
    return Measurement(t, robot, sheet, 0.0005, 0.005)


def test_a_late_frame_is_fused_at_its_time() -> None:
    """Fusing a frame stamped in the past (after predicting past it) gives the estimate a
    filter gets that fused the same frame at that time and then predicted on."""
    sc = scenario()
    truth = KinematicPhysics(sc.robot, start_of(sc))
    on_time = PoseEstimator(sc.robot, start_of(sc))
    late = PoseEstimator(sc.robot, start_of(sc))
    rng = np.random.default_rng(0)
    frames = []
    for k in range(60):
        truth.step(W, 0.02)
        for est in (on_time, late):
            est.predict(W, 0.02)
        if k % 5 == 2:
            s = truth.state
            m = _meas(
                truth.time,
                s.T_desk_robot + rng.normal(0, 5e-4, 3),
                s.T_desk_sheet + rng.normal(0, 5e-4, 3),
            )
            on_time.fuse(m)
            frames.append((k + 4, m))  # arrives four steps later
        for _due, m in [f for f in frames if f[0] == k]:
            late.fuse(m)
    for est in (on_time, late):
        for _ in range(4):
            est.predict(W, 0.02)
    for due, m in frames:
        if due >= 60:
            late.fuse(m)
    # The last frames were fused by `on_time` before its final predictions too.
    np.testing.assert_allclose(late.x, on_time.x, atol=1e-9)
    np.testing.assert_allclose(late.P, on_time.P, atol=1e-12)


def test_a_frame_inside_a_step_splits_it() -> None:
    """A frame taken in the middle of a step: the step is split there."""
    sc = scenario()
    at_01 = PoseEstimator(sc.robot, start_of(sc))
    at_01.predict(W, 0.1)
    m = _meas(0.1, at_01.x[ROBOT] + 0.001, at_01.x[SHEET] - 0.001)
    a = PoseEstimator(sc.robot, start_of(sc))
    a.predict(W, 0.1)
    a.fuse(m)
    a.predict(W, 0.1)
    b = PoseEstimator(sc.robot, start_of(sc))
    b.predict(W, 0.2)
    b.fuse(m)
    np.testing.assert_allclose(b.x, a.x, atol=1e-7)
    np.testing.assert_allclose(b.P, a.P, atol=1e-10)
    assert [s.t0 for s in b.history] == [0.0, 0.1]


def test_outliers_are_gated_then_reacquired() -> None:
    sc = scenario()
    opts = EstimatorOptions(reacquire_after=3)
    est = PoseEstimator(sc.robot, start_of(sc), opts)
    s = start_of(sc)
    for _k in range(10):  # settle on good frames
        est.predict(np.zeros(4), 0.1)
        est.fuse(_meas(est.time, s.T_desk_robot, s.T_desk_sheet))
    before = est.x.copy()
    jumped = s.T_desk_sheet + np.array([0.05, 0.0, 0.0])
    est.predict(np.zeros(4), 0.1)
    out = est.fuse(_meas(est.time, s.T_desk_robot, jumped))
    assert out.accepted == ("robot",)
    assert out.rejected[0][0] == "sheet" and out.rejected[0][1] > opts.gate_chi2
    assert abs(est.x[3] - before[3]) < 1e-3
    est.predict(np.zeros(4), 0.1)
    est.fuse(_meas(est.time, s.T_desk_robot, jumped))
    est.predict(np.zeros(4), 0.1)
    out = est.fuse(_meas(est.time, s.T_desk_robot, jumped))
    assert out.reacquired == ("sheet",)
    np.testing.assert_allclose(est.x[SHEET], jumped, atol=1e-9)


def test_servo_errors_are_learned_and_loss_grows_the_uncertainty() -> None:
    sc = scenario()
    world = mismatched_world(sc, GAIN, OFFSET)
    cam = SimulatedCamera(world, SensingConfig(seed=2))
    est = PoseEstimator(sc.robot, start_of(sc))
    rng = np.random.default_rng(1)
    w = np.zeros(4)
    for k in range(1500):  # 30 s of varied wheel speeds, back and forth
        if k % 50 == 0:
            w = rng.uniform(-2.0, 2.0, 4)
        world.step(w, 0.02)
        est.predict(w, 0.02)
        for m in cam.poll():
            est.fuse(m)
    effective = np.array(GAIN) * 1.0 + np.array(OFFSET)
    learned = est.gains * 1.0 + est.offsets
    np.testing.assert_allclose(learned, effective, atol=0.03)
    assert est.position_std(SHEET) < 0.001
    sigma = est.position_std(ROBOT)
    for _ in range(100):  # 2 s, camera gone: predict only
        est.predict(w, 0.02)
    assert est.position_std(ROBOT) > 2 * sigma


def _skid_world(mu_scale: tuple[float, float, float]) -> tuple[object, object]:
    """A grasp near the sheet's end (where a seeded friction run's plan ended) in a friction
    world with the scenario's coefficients scaled by ``mu_scale``."""
    from dataclasses import replace

    from mobipulator.sim.friction_physics import FrictionPhysics
    from mobipulator.state import State

    sc = scenario("a4-obstacle-course")
    start = State(np.array([0.570094, 0.343655, 0.145961]), np.array([-0.150123, -0.0004, 0.007]))
    p = sc.physics
    p = replace(
        p,
        mu_wheel_desk=p.mu_wheel_desk * mu_scale[0],
        mu_wheel_sheet=p.mu_wheel_sheet * mu_scale[1],
        mu_sheet_desk=p.mu_sheet_desk * mu_scale[2],
    )
    return sc, (start, FrictionPhysics(sc.robot, sc.world.sheet_size, start, p))


def test_the_slip_model_predicts_a_skidding_turn_and_keeps_the_camera() -> None:
    """A held turn (carry arc of 0.1 m) skids its feet: the filter with the friction model's
    slip predicts most of the skid, and a frame of the truth after it passes the gate; the
    no-slip filter is centimetres off and gates the frame out."""
    from mobipulator.control.slip import SlipPredictor

    sc, (start, world) = _skid_world((0.9, 1.0, 1.2))
    slip = SlipPredictor(sc.robot, sc.world.sheet_size, sc.physics)
    with_slip = PoseEstimator(
        sc.robot,
        start,
        EstimatorOptions(estimate_servo_errors=False),
        slip_model=lambda s, u: slip.twist_offsets(s.T_sheet_robot, u),
    )
    without = PoseEstimator(sc.robot, start, EstimatorOptions(estimate_servo_errors=False))
    b, c, r, v = sc.robot.b, sc.robot.c, 0.1, 0.012
    w = np.array([0.0, 0.0, (v - b * v / r) / c, (v + b * v / r) / c])
    for _ in range(100):
        world.step(w, 0.02)
        with_slip.predict(w, 0.02)
        without.predict(w, 0.02)
    truth = world.state.T_desk_sheet
    err_slip = np.hypot(*(with_slip.x[SHEET] - truth)[:2])
    err_none = np.hypot(*(without.x[SHEET] - truth)[:2])
    assert err_none > 0.03 and err_slip < 0.4 * err_none  # measured 46 mm and 9.5 mm
    m = _meas(with_slip.time, world.state.T_desk_robot, truth)
    assert with_slip.fuse(m).accepted == ("robot", "sheet")
    assert "sheet" in [name for name, _ in without.fuse(m).rejected]


def _settled(opts: EstimatorOptions) -> tuple[PoseEstimator, np.ndarray, np.ndarray]:
    sc = scenario()
    est = PoseEstimator(sc.robot, start_of(sc), opts)
    s = start_of(sc)
    for _k in range(10):  # settle on good frames
        est.predict(np.zeros(4), 0.1)
        est.fuse(_meas(est.time, s.T_desk_robot, s.T_desk_sheet))
    return est, s.T_desk_robot, s.T_desk_sheet


def test_a_pose_off_by_millimetres_frame_after_frame_is_faded_in() -> None:
    """A sheet that moved 4 mm while the model says it stood still (it lagged the hands and
    caught up): the first frame is refused, the second is fused with the covariance faded
    (``adapt_after`` 2), pulling the estimate most of the way; without fading the frames are
    refused until the pose is taken as measured and the covariance reset."""
    moved = np.array([0.004, -0.001, 0.0])
    est, robot, sheet = _settled(EstimatorOptions())
    outs = []
    for _ in range(2):
        est.predict(np.zeros(4), 0.1)
        outs.append(est.fuse(_meas(est.time, robot, sheet + moved)))
    assert outs[0].rejected[0][0] == "sheet" and outs[0].adapted == ()
    assert outs[1].accepted == ("robot", "sheet") and outs[1].adapted == ("sheet",)
    np.testing.assert_allclose(est.x[SHEET][:2], (sheet + moved)[:2], atol=1e-3)
    # The correlation of sheet and robot is kept (not reset as by a reacquisition).
    assert est.position_std(SHEET) < 0.5 * EstimatorOptions().initial_position_std_m

    plain, robot, sheet = _settled(EstimatorOptions(adapt_after=0))
    fates = []
    for _ in range(5):
        plain.predict(np.zeros(4), 0.1)
        out = plain.fuse(_meas(plain.time, robot, sheet + moved))
        fates.append("reacquired" if out.reacquired else "sheet" in out.accepted)
    assert fates == [False, False, False, False, "reacquired"]


def test_a_far_jump_is_not_faded_in() -> None:
    """Fading is bounded (``adapt_max_scale``): a 5 cm jump stays refused until reacquired."""
    est, robot, sheet = _settled(EstimatorOptions(reacquire_after=4))
    jumped = sheet + np.array([0.05, 0.0, 0.0])
    outs = []
    for _ in range(4):
        est.predict(np.zeros(4), 0.1)
        outs.append(est.fuse(_meas(est.time, robot, jumped)))
    assert [o.adapted for o in outs] == [(), (), (), ()]
    assert outs[-1].reacquired == ("sheet",)
