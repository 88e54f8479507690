"""One control step of the closed loop, and what every role of the loop shares.

:class:`Drive` owns the world (the Physics and the Sensor), what the loop knows of it (the
pose estimator, the servos' identified lag and dead band, the frame gate), the run's record
(:class:`~mobipulator.control.recorder.Recorder`) and the safety filter
(:class:`SafetyFilter`). Its :meth:`Drive.tick` is the only place the world is stepped: it
records the sample, steps the Physics, predicts the estimate, fuses what the camera delivered
(through the frame gate), watches the camera and updates the servo fit. The tracker, the
corrector and the replanner drive the robot only through it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from mobipulator import se2
from mobipulator.constraints import CONSTRAINTS, clearance_matrix
from mobipulator.control.estimator import ROBOT, SHEET, PoseEstimator, predict_mean
from mobipulator.control.gating import FrameGate
from mobipulator.control.identification import ServoDynamics, ServoIdentifier
from mobipulator.control.observer import RunObserver
from mobipulator.control.options import ExecutorOptions
from mobipulator.control.recorder import Recorder
from mobipulator.control.sensor import Measurement, Sensor
from mobipulator.control.slip import SlipPredictor
from mobipulator.control.tracking import limit_speeds, tracking_wheel_speeds
from mobipulator.physics import Physics, physics_model
from mobipulator.robot import Robot
from mobipulator.scenario import Scenario
from mobipulator.se2 import FloatArray
from mobipulator.state import State
from mobipulator.world import World

#: The share of a dead band fitted with the hands' data that the commands and the prediction
#: use: an over-read dead band makes every small command overshoot (a4-obstacle-course,
#: unknown world 203: 0.25 rad/s read for 0.14-0.18, hand moves 8-16 mm off), an under-read
#: one only leaves part of the creep.
HANDS_SHARE = 0.5


class RunStopped(Exception):
    """The run must stop now; the message is the reason.

    The executor raises it itself (camera lost, no plan, time limit); a Physics or a Sensor may
    raise it too (the robot link when the board resets or the link fails, a camera that is
    gone): the run then ends like any other safe stop, with a FAILED result that names it.
    """


class SafetyFilter:
    """Refuses a command the constraints forbid at the estimate plus its uncertainty: every
    clearance predicted after the command must exceed ``safety_sigmas`` standard deviations of
    the estimate, or at least not shrink."""

    def __init__(
        self,
        robot: Robot,
        world: World,
        est: PoseEstimator,
        servo: ServoDynamics,
        dt: float,
        sigmas: float,
    ) -> None:
        self.robot, self.world, self.est, self.servo = robot, world, est, servo
        self.dt, self.sigmas = dt, sigmas

    def clearances(
        self, w: FloatArray, duration: float, start: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Clearances at the estimate (C,), their minimum (C,) over the states predicted from it
        under ``w`` held for ``duration`` (sampled at most every control step), and (C,) [m]
        what the estimate cannot resolve of each: ``safety_sigmas`` standard deviations, by
        linearising the clearance in the estimated poses. One batched evaluation. ``start``:
        a state predicted from the estimate to start from instead (its uncertainty is taken as
        the estimate's)."""
        x = self.est.x if start is None else start
        n = max(1, math.ceil(duration / self.dt - 1e-9))
        h = 1e-6
        xs = [x[:6] + h * e for e in np.eye(6)]
        xi = x
        wt = self.servo.target(w)  # through the identified dead band (the lag left out)
        for _ in range(n):
            xi = predict_mean(self.robot, xi, wt, duration / n)
            xs.append(xi[:6])
        X = np.vstack([x[None, :6], np.stack(xs)])
        T = X[:, 0:3]
        S = se2.compose(se2.inverse(X[:, 3:6]), T)
        M = clearance_matrix(self.world, self.robot, T, S)
        now = M[0]
        finite = np.where(np.isfinite(M[:7]), M[:7], 0.0)  # no obstacles: +inf, no uncertainty
        J = ((finite[1:7] - finite[0]) / h).T  # (C, 6)
        var = np.einsum("ci,ij,cj->c", J, self.est.P[:6, :6], J)
        margin = self.sigmas * np.sqrt(np.maximum(var, 0.0))
        return now, M[7:].min(0), margin

    def forbidden(
        self, w: FloatArray, duration: float, start: FloatArray | None = None
    ) -> str | None:
        """The constraint a command would break at the estimate plus its uncertainty, or None."""
        now, ahead, margin = self.clearances(w, duration, start)
        bad = (ahead < margin) & (ahead < now - 1e-9)
        if not bad.any():
            return None
        i = int(np.argmin(np.where(bad, ahead, np.inf)))
        return CONSTRAINTS[i].name

    def predict(self, w: FloatArray, duration: float, x: FloatArray | None = None) -> FloatArray:
        """The estimate (or ``x``) predicted under command ``w`` held for ``duration`` [s], in
        whole control steps."""
        x = self.est.x if x is None else x
        n = max(1, round(duration / self.dt))
        wt = self.servo.target(w)
        for _ in range(n):
            x = predict_mean(self.robot, x, wt, duration / n)
        return x


class Drive:
    """The world, the estimate of it and one control step (see the module docstring).

    ``on_sheet_pose(time, pose)`` is told every sheet pose the estimator accepted (the arrival
    judge keeps those taken since the robot stood still).
    """

    def __init__(
        self,
        scenario: Scenario,
        physics: Physics,
        sensor: Sensor,
        options: ExecutorOptions,
        observer: RunObserver | None = None,
    ) -> None:
        self.sc = scenario
        self.robot = scenario.robot
        self.physics = physics
        self.sensor = sensor
        self.o = options
        self.dt = options.control_step_s
        est_o = options.estimation
        start = State(np.asarray(scenario.robot_start, float), scenario.shape_start)
        mode = est_o.predict_slip
        if mode == "auto":
            told = (physics_model(physics), scenario.physics.model)
            mode = "friction" if "friction" in told else "none"
        self.slip = (
            SlipPredictor(self.robot, scenario.world.sheet_size, scenario.physics)
            if options.corrector.slip_check or mode == "friction"
            else None
        )
        slip = self.slip
        model = None
        if slip is not None and mode == "friction":

            def model(state: State, u: FloatArray) -> tuple[FloatArray, FloatArray]:
                return slip.twist_offsets(state.T_sheet_robot, u)

        estimator_options = est_o.estimator
        if model is not None:
            # The friction model's slip prediction already moves the sheet under the hands; a
            # learnt follow factor on top takes the feet's skid for the sheet's (fig5-parallel-
            # park seed 29 of the friction benchmark: 89 mm with it, 0.58 mm without).
            estimator_options = replace(estimator_options, estimate_sheet_follow=False)
        self.est = PoseEstimator(
            self.robot, start, estimator_options, time=physics.time, slip_model=model
        )
        # A camera that sees the sheet by its outline knows its heading only modulo a half
        # turn: it takes the candidate nearest the estimate.
        set_prior = getattr(sensor, "set_sheet_prior", None)
        if callable(set_prior):
            set_prior(lambda: self.est.x[SHEET].copy())
        self.rec = Recorder(observer)
        # The servos' lag and dead band, as the run's identification says (none until then).
        self.servo = ServoDynamics()
        self.ident = ServoIdentifier(self.robot, est_o.identification)
        self.gate = FrameGate(est_o.gate) if est_o.gate_frames else None
        self.safety = SafetyFilter(
            self.robot,
            scenario.world,
            self.est,
            self.servo,
            self.dt,
            options.safety.safety_sigmas,
        )
        self.deadline = math.inf
        self.t_begin = physics.time
        self.lost_reported = False
        self.seen = {"robot": False, "sheet": False}
        # Poses of each part fused or taken so far (the start waits for a few: one 2 cm
        # outlier alone drags the first estimate).
        self.poses = {"robot": 0, "sheet": 0}
        self.on_sheet_pose: Callable[[float, FloatArray], None] | None = None

    def tick(self, w: FloatArray) -> None:
        """One control step under command ``w`` [rad/s]."""
        if self.physics.time >= self.deadline:
            raise RunStopped(
                f"the world-time limit of {self.deadline - self.t_begin:.1f} s was reached"
            )
        identify = self.o.estimation.identify_servos
        w = np.asarray(w, dtype=float)
        self.rec.sample(self.physics.time, self.physics.state, self.est.x, self.est.P, w)
        t = self.physics.time
        self.physics.step(w, self.dt)
        self.est.predict(self.servo.advance(w, self.dt), self.dt)
        # The estimator's clock follows the world's (they may differ by rounding).
        self.est.time = self.physics.time
        if identify:
            self.ident.command(t, w, self.dt)
        for m, seen, dropped in self.gated(self.sensor.poll()):
            out = self.est.fuse(m)
            self.rec.measurement(seen, out, dropped)
            if "robot" in out.accepted and m.robot is not None:
                both = "sheet" in out.accepted and m.sheet is not None
                self.ident.frame(m.time, m.robot, m.sheet if both else None)
            if "sheet" in out.accepted and m.sheet is not None and self.on_sheet_pose is not None:
                self.on_sheet_pose(m.time, np.asarray(m.sheet, dtype=float))
            for name in out.accepted + out.reacquired:
                self.seen[name] = True
                self.poses[name] += 1
            for name, d2 in out.rejected:
                self.rec.event(m.time, "outlier", f"{name} pose rejected by the gate", d2=d2)
            for name in out.reacquired:
                self.rec.event(m.time, "reacquired", f"{name} estimate reset to the camera's pose")
            if out.dropped:
                self.rec.event(m.time, "frame-dropped", out.dropped)
        self.watch_camera()
        if identify:
            self.identify()

    def gated(
        self, frames: list[Measurement]
    ) -> list[tuple[Measurement, Measurement, tuple[str, ...]]]:
        """The frames through the frame gate (when on), its outliers and faults reported:
        (the measurement to fuse, the one the camera gave, the parts the gate dropped)."""
        if self.gate is None:
            return [(m, m, ()) for m in frames]
        ready: list[tuple[Measurement, Measurement, tuple[str, ...]]] = []
        # How fast a pose can have moved: the peak commanded wheel speed of the last second
        # (times 1.5 for the servos' errors, plus 1 cm/s of offsets and slip).
        recent = self.rec.commands[-round(1.0 / self.dt) :]
        peak = max((float(np.abs(w).max()) for w in recent), default=self.robot.max_wheel_speed)
        speed = 1.5 * peak * self.robot.c + 0.01
        rate = speed / self.robot.b
        for m in frames:
            g = self.gate.push(m, speed, rate)
            for t, part in g.outliers:
                self.rec.event(
                    t, "outlier", f"{part} pose jumped for one frame: dropped by the frame gate"
                )
            for t, part in g.faults:
                self.rec.event(
                    t,
                    "camera-fault",
                    f"the camera's {part} poses jumped {self.o.estimation.gate.fault_after} "
                    "frames in a row and disagree with each other: not used until they agree again",
                )
            for fuse, seen in zip(g.ready, g.originals, strict=True):
                dropped = tuple(
                    p
                    for p in ("robot", "sheet")
                    if getattr(fuse, p) is None and getattr(seen, p) is not None
                )
                ready.append((fuse, seen, dropped))
        return ready

    def identify(self) -> None:
        """Take the servos' newest lag, dead band and slew rate from the online fit."""
        before = self.ident.result
        fit = self.ident.maybe_fit(self.physics.time)
        if fit is None or fit is before:
            return
        sv = self.servo
        band = fit.dead_band * (HANDS_SHARE if fit.hand_intervals else 1.0)
        changed = (fit.lag_s, band, fit.slew_rad_s2) != (sv.lag_s, sv.dead_band, sv.slew_rad_s2)
        moved = abs(band - sv.dead_band)
        sv.lag_s, sv.dead_band, sv.slew_rad_s2 = fit.lag_s, band, fit.slew_rad_s2
        if moved > 0 and self.ident.o.fit_hands:
            # The offsets learnt so far took in part of the old dead band (a wheel turned one
            # way reads one as an offset): let the frames learn them again, or the new dead
            # band is compensated twice (a4-carry, unknown world 200 with the hands' fit: hand
            # moves 7-9 mm off). Only with fit_hands, the dead band's late change it serves.
            self.est.widen_offsets(self.est.gains * moved)
        if changed:
            # The slew rate is named (and recorded) only when one is seen.
            slew = math.isfinite(fit.slew_rad_s2)
            self.rec.event(
                self.physics.time,
                "identified",
                f"servo lag {fit.lag_s * 1000:.0f} ms, dead band {band:.2f} rad/s"
                + (f", slew {fit.slew_rad_s2:.0f} rad/s^2" if slew else ""),
                **({"slew_rad_s2": fit.slew_rad_s2} if slew else {}),
                lag_s=fit.lag_s,
                dead_band=band,
                residual_rad=fit.residual,
                plain_residual_rad=fit.plain_residual,
                intervals=fit.intervals,
            )

    def watch_camera(self) -> None:
        """Report the camera lost or back; stop when the estimate's uncertainty passes its
        bound."""
        so = self.o.safety
        now = self.physics.time
        silent = now - max(self.est.last_accepted_time, self.t_begin)
        if silent > so.camera_timeout_s:
            if not self.lost_reported:
                self.rec.event(
                    now, "camera-lost", f"no pose fused for {silent:.2f} s: predicting only"
                )
                self.lost_reported = True
        elif self.lost_reported:
            self.rec.event(now, "camera-back", "poses fused again")
            self.lost_reported = False
        e = self.est
        sp = max(e.position_std(ROBOT), e.position_std(SHEET))
        sa = max(e.angle_std(ROBOT), e.angle_std(SHEET))
        if sp > so.uncertainty_bound_m or sa > so.uncertainty_bound_rad:
            raise RunStopped(
                f"the estimate's uncertainty ({sp * 1000:.1f} mm, {math.degrees(sa):.1f} deg) "
                f"passed its bound ({so.uncertainty_bound_m * 1000:.1f} mm, "
                f"{math.degrees(so.uncertainty_bound_rad):.1f} deg)"
                + (": the camera stopped delivering frames" if self.lost_reported else "")
            )

    def invert(self, u: FloatArray) -> FloatArray:
        """The command that turns the wheels at ``u``: through the estimated gains, offsets
        and turn efficiencies, then the identified dead band."""
        return self.servo.compensate(self.est.command_for(u))

    def command(self, u: FloatArray) -> FloatArray:
        """The command that turns the wheels at ``u`` under the estimated servo errors."""
        return limit_speeds(self.invert(u), self.robot.max_wheel_speed)

    def stand_still(self, duration: float) -> None:
        """Hold the estimated pose for ``duration`` [s]: the servos' offsets make a wheel
        commanded 0 creep, so the feedback law holds robot and shape where they are."""
        hold = self.est.state
        gains = self.o.tracker.gains
        for _ in range(max(1, round(duration / self.dt))):
            u = tracking_wheel_speeds(self.robot, self.est.state, hold, np.zeros(4), gains)
            w = self.command(u)
            if self.safety.forbidden(w, self.dt) is not None:
                w = np.zeros(4)
            self.tick(w)

    def estimated_error(self) -> tuple[FloatArray, float, float]:
        """The estimated sheet's error to its goal: (dx, dy, dtheta) [m, m, rad], its position
        [m] and angle [rad] sizes."""
        P = self.est.x[SHEET]
        d = np.asarray(self.sc.sheet_goal, dtype=float) - P
        d[2] = float(se2.wrap_angle(d[2]))
        return d, float(np.hypot(d[0], d[1])), abs(float(d[2]))
