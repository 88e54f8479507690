"""Slip prediction: the nominal friction model run ahead on a short motion.

The executor's estimator predicts with the ideal kinematics (no slip). Before a corrective move
the executor asks :class:`SlipPredictor` what the friction model of docs/physics.md
(:class:`~mobipulator.sim.friction_physics.FrictionPhysics`, the scenario's [physics] friction
coefficients and masses, no servo error, no noise) makes of it, from the estimated state, and
with the friction coefficients scaled by each of ``mu_scales`` (the true coefficients are not
known): a move is reliable when every one of these worlds takes the sheet where the ideal
kinematics says. Moves of the hands alone (the feet still) are reliable in most states; a
turn of the robot that holds the sheet is not (its feet skid).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from mobipulator import se2
from mobipulator.physics import PhysicsParams
from mobipulator.robot import Robot
from mobipulator.se2 import FloatArray
from mobipulator.sim.friction import ContactBuilder, Geometry, ideal_unknowns
from mobipulator.sim.friction_physics import FrictionPhysics
from mobipulator.sim.friction_solvers import FrictionSolverError, Solution, solve_newton
from mobipulator.sim.kinematic_physics import KinematicPhysics
from mobipulator.state import State

#: Scales of (mu_wheel_desk, mu_wheel_sheet, mu_sheet_desk): the nominal values, and the two
#: corners of +-25 % that favour a skid of the feet (weak feet, a sheet that sticks to the desk)
#: and of the hands (weak hands on the sheet).
DEFAULT_MU_SCALES: tuple[tuple[float, float, float], ...] = (
    (1.0, 1.0, 1.0),
    (0.75, 1.0, 1.25),
    (1.0, 0.75, 1.25),
)


#: [m/s] smoothing of the twist solves (a sticking contact creeps at about this speed, 0.1 %
#: of a wheel's rim speed): far fewer Newton steps than the simulator's 1e-7.
SMOOTHING = 1e-5


class SlipPredictor:
    """Runs the nominal friction model (and its ``mu_scales`` variants) over wheel motions.

    Args:
        robot: the robot's dimensions.
        sheet_size: (2,) [m].
        params: the scenario's [physics] table (its model is not looked at).
        mu_scales: scales of the three friction coefficients, one world each.
        step_s: [s] the model's step (coarser than the control step: the model is
            quasi-static and the motions are short).
    """

    def __init__(
        self,
        robot: Robot,
        sheet_size: FloatArray,
        params: PhysicsParams,
        mu_scales: Sequence[tuple[float, float, float]] = DEFAULT_MU_SCALES,
        step_s: float = 0.04,
    ) -> None:
        self.robot = robot
        self.sheet_size = np.asarray(sheet_size, dtype=float)
        nominal = replace(
            params,
            model="friction",
            wheel_speed_gain=(1.0,) * 4,
            wheel_speed_offset=(0.0,) * 4,
            slip_noise=0.0,
            stall_torque=0.0,
        )
        self.params = [
            replace(
                nominal,
                mu_wheel_desk=nominal.mu_wheel_desk * s[0],
                mu_wheel_sheet=nominal.mu_wheel_sheet * s[1],
                mu_sheet_desk=nominal.mu_sheet_desk * s[2],
            )
            for s in mu_scales
        ]
        self.step_s = step_s
        self._builders = [
            ContactBuilder(Geometry.of(robot, self.sheet_size, p), p) for p in self.params
        ]
        self._warm: list[Solution | None] = [None] * len(self.params)

    def twist_offsets(
        self, T_sheet_robot: FloatArray, u: FloatArray, spread_share: float = 0.25
    ) -> tuple[FloatArray, FloatArray]:
        """What slip adds to the ideal kinematics' twists at the shape ``T_sheet_robot`` with
        the wheels turning at ``u`` (4,) [rad/s]: (6,) the nominal world's offsets of the
        robot's twist over the desk and of its twist over the sheet (both at R, robot axes,
        [m/s, m/s, rad/s]), and (6,) their uncertainty: the largest difference to another
        friction world plus ``spread_share`` of the offset (the true coefficients are not
        known). Zeros when the wheels stand still."""
        u = np.asarray(u, dtype=float)
        zero = np.zeros(6)
        if float(np.abs(u).max()) < 1e-9:
            return zero, zero.copy()
        roll = self.robot.c * u
        z_ideal = ideal_unknowns(self.robot, roll)
        z_list: list[FloatArray] = []
        for k, builder in enumerate(self._builders):
            contacts = builder.build(np.asarray(T_sheet_robot, dtype=float), roll)
            prev = self._warm[k]
            stuck = target = None
            if prev is not None and prev.slip is not None and len(prev.slip) == len(contacts.b):
                # The simulator's warm start: the contacts that stuck keep sticking.
                target = prev.slip
                stuck = np.hypot(target[:, 0], target[:, 1]) < 10 * SMOOTHING
            try:
                sol = solve_newton(
                    contacts,
                    None if prev is None else prev.z,
                    z_ideal,
                    stuck=stuck,
                    target=target,
                    eps=SMOOTHING,
                    tol=1e-8,
                )
            except FrictionSolverError:  # pragma: no cover - the solver falls back itself
                self._warm[k] = None
                z_list.append(z_ideal)
                continue
            self._warm[k] = sol
            z_list.append(sol.z)

        def twists(z: FloatArray) -> FloatArray:
            return np.concatenate([z[:3], z[:3] - z[3:]])

        ideal = twists(z_ideal)
        offs = [twists(z) - ideal for z in z_list]
        d = offs[0]
        spread = np.max(np.abs(np.stack(offs) - d), axis=0)
        return d, spread + spread_share * np.abs(d)

    def _run(
        self, physics: KinematicPhysics | FrictionPhysics, moves: Sequence[tuple[FloatArray, float]]
    ) -> State:
        for u, duration in moves:
            n = max(1, int(np.ceil(duration / self.step_s - 1e-9)))
            for _ in range(n):
                physics.step(np.asarray(u, dtype=float), duration / n)
        return physics.state

    def ideal(self, state: State, moves: Sequence[tuple[FloatArray, float]]) -> State:
        """The state after ``moves`` (wheel speeds the wheels turn at [rad/s], duration [s])
        in the ideal kinematics."""
        return self._run(KinematicPhysics(self.robot, state), moves)

    def friction(self, state: State, moves: Sequence[tuple[FloatArray, float]]) -> list[State]:
        """The states after ``moves`` in each friction world."""
        return [
            self._run(FrictionPhysics(self.robot, self.sheet_size, state, p), moves)
            for p in self.params
        ]

    def miss(self, state: State, moves: Sequence[tuple[FloatArray, float]]) -> tuple[float, float]:
        """The largest distance [m] and angle [rad], over the friction worlds, between where
        the sheet ends and where the ideal kinematics puts it."""
        want = self.ideal(state, moves).T_desk_sheet
        worst_p = worst_a = 0.0
        for got in self.friction(state, moves):
            dp, da = se2.distance(got.T_desk_sheet, want)
            worst_p, worst_a = max(worst_p, float(dp)), max(worst_a, float(da))
        return worst_p, worst_a
