"""The friction simulator behind the :class:`~mobipulator.physics.Physics` interface.

Each step: the wheels' actual speeds from the commanded ones (servo gain and offset, seeded
noise, the torque-speed curve with the previous step's torque), the contacts at the current
shape (mobipulator.sim.friction), the minimum-power twists of robot and sheet
(mobipulator.sim.friction_solvers), then both held for ``dt``: the robot over the desk and the
robot over the sheet each move by an SE(2) exponential, as in the ideal model, so with no slip
the step is the ideal model's exact step. The twists are solved at the start of the step; the
geometry's change within it is the (first-order) discretisation error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from mobipulator.physics import FRICTION_SOLVERS, PhysicsParams, StepSlip, no_slip
from mobipulator.robot import Robot
from mobipulator.se2 import FloatArray
from mobipulator.sim.friction import (
    ContactBuilder,
    Contacts,
    Geometry,
    ideal_unknowns,
)
from mobipulator.sim.friction_solvers import Solution
from mobipulator.sim.kinematic_physics import check_step_args, move_pose
from mobipulator.state import State

#: [m/s] a contact slipping slower than this counts as stuck (for the next step's warm start).
STICK_SPEED = 1e-5


@dataclass
class SolverStats:
    """Work done by the solver since the last reset: steps, cold starts, iterations."""

    steps: int = 0
    cold_starts: int = 0
    iterations: int = 0


class FrictionPhysics:
    """Quasi-static planar Coulomb friction between wheels, sheet and desk (docs/physics.md).

    Args:
        robot: dimensions (wheel positions, nominal wheel radius, top speed).
        sheet_size: (2,) [m] of the sheet.
        state: the start.
        params: the [physics] parameters (``params.model`` is not looked at).
        rng: the generator of the slip noise; default ``numpy.random.default_rng(params.seed)``.
    """

    model = "friction"

    def __init__(
        self,
        robot: Robot,
        sheet_size: ArrayLike,
        state: State,
        params: PhysicsParams | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.robot = robot
        self.params = params or PhysicsParams(model="friction")
        self.params.check_robot(robot.half_length, robot.half_width)
        self.geometry = Geometry.of(robot, np.asarray(sheet_size, float), self.params)
        self._builder = ContactBuilder(self.geometry, self.params)
        self.rng = rng if rng is not None else np.random.default_rng(self.params.seed)
        p = self.params
        self._radius = np.asarray(
            p.wheel_radius if p.wheel_radius is not None else (robot.wheel_radius,) * 4, float
        )
        self._gain = np.asarray(p.wheel_speed_gain, float)
        self._offset = np.asarray(p.wheel_speed_offset, float)
        self.stats = SolverStats()
        self.reset(state)

    # -- the Physics interface ------------------------------------------------------------

    def reset(self, state: State) -> None:
        self._state = State(
            np.asarray(state.T_desk_robot, float), np.asarray(state.T_sheet_robot, float)
        )
        self._time = 0.0
        self._z: FloatArray | None = None
        self._stuck: np.ndarray | None = None
        self._prev_slip = np.zeros((8, 2))
        self._torque = np.zeros(4)
        self._slip = no_slip()
        self.last_contacts: Contacts | None = None
        self.last_solution: Solution | None = None
        self.last_wheel_speeds = np.zeros(4)

    @property
    def state(self) -> State:
        return self._state

    @property
    def time(self) -> float:
        return self._time

    def step(self, wheel_speeds: ArrayLike, dt: float) -> State:
        """Hold the commanded ``wheel_speeds`` (4,) [rad/s] for ``dt`` [s] >= 0."""
        w_cmd = check_step_args(wheel_speeds, dt)
        w = self.actual_wheel_speeds(w_cmd)
        roll = self._radius * w
        contacts = self._builder.build(self._state.T_sheet_robot, roll)
        sol = self.solve(contacts, roll)
        z = sol.z
        T = move_pose(self._state.T_desk_robot, z[0], z[1], z[2], dt)
        S = move_pose(self._state.T_sheet_robot, z[0] - z[3], z[1] - z[4], z[2] - z[5], dt)
        self._state = State(T, S)
        self._time += dt
        self._z = z
        # Torque each wheel's servo delivers: the surface's push along the wheel times its radius.
        self._torque = self._radius * sol.force[:4, 0]
        self._slip = _step_slip(contacts, sol, dt)
        # Which wheels and wheel load points stuck (slip below STICK_SPEED): the next warm start.
        r = sol.slip if sol.slip is not None else contacts.slip(z)
        prev = np.zeros((8, 2))
        prev[:4] = r[:4]
        prev[4:][contacts.on_sheet] = r[4 + contacts.n_grid :]
        self._prev_slip = prev
        self._stuck = np.hypot(prev[:, 0], prev[:, 1]) < STICK_SPEED
        self._stuck[4:] &= contacts.on_sheet
        self.last_contacts, self.last_solution, self.last_wheel_speeds = contacts, sol, w
        return self._state

    def slip(self) -> StepSlip:
        return self._slip

    # -- the parts of a step ----------------------------------------------------------------

    def actual_wheel_speeds(self, w_cmd: FloatArray) -> FloatArray:
        """What the servos turn [rad/s] when commanded ``w_cmd``: gain, offset, noise, load."""
        p = self.params
        w = self._gain * w_cmd + self._offset
        if p.slip_noise > 0:
            w = w * (1.0 + p.slip_noise * self.rng.standard_normal(4))
        if p.stall_torque > 0:
            drop = self.robot.max_wheel_speed / p.stall_torque * self._torque
            slowed = w - drop
            # A loaded servo slows down to a stop; it is not driven backwards by the load.
            w = np.where(slowed * w > 0, slowed, 0.0)
        return np.asarray(w)

    def solve(self, contacts: Contacts, rolling_speed: FloatArray) -> Solution:
        """The minimum-power twists of one step, by the configured solver."""
        self.stats.steps += 1
        stuck = target = None
        if self._stuck is not None:
            # Wheel rows keep their index; load rows follow the wheels on the sheet.
            K = len(contacts.weight)
            stuck = np.zeros(K, dtype=bool)
            target = np.zeros((K, 2))
            stuck[:4], target[:4] = self._stuck[:4], self._prev_slip[:4]
            tail = slice(4 + contacts.n_grid, K)
            stuck[tail] = self._stuck[4:][contacts.on_sheet]
            target[tail] = self._prev_slip[4:][contacts.on_sheet]
        solver = FRICTION_SOLVERS.load(self.params.solver)
        sol: Solution = solver(
            contacts,
            self._z,
            lambda: ideal_unknowns(self.robot, rolling_speed),
            stuck=stuck,
            target=target,
        )
        self.stats.cold_starts += int(sol.cold)
        self.stats.iterations += sol.iterations
        return sol


def _step_slip(contacts: Contacts, sol: Solution, dt: float) -> StepSlip:
    r = sol.slip if sol.slip is not None else contacts.slip(sol.z)
    speed = np.sqrt(r[:, 0] * r[:, 0] + r[:, 1] * r[:, 1])
    wheel = speed[:4]
    grid_speed = speed[4 : 4 + contacts.n_grid]
    # The grid's cells carry equal loads: the weight-averaged slip is the plain mean.
    mean = float(grid_speed.mean())
    f = sol.force
    cap = contacts.weight
    use = np.divide(np.hypot(f[:, 0], f[:, 1]), cap, out=np.zeros(len(cap)), where=cap > 0)
    use = np.minimum(use, 1.0)
    surface = tuple("sheet" if s else "desk" for s in contacts.on_sheet)
    # Rows 0..3 are wheels 1..4: two hands, then two feet (kinds HAND, HAND, FOOT, FOOT).
    distance = {
        "feet_on_desk": float(wheel[2] + wheel[3]) * dt,
        "hands_on_sheet": float(wheel[0] + wheel[1]) * dt,
        "sheet_on_desk": mean * dt,
    }
    return StepSlip(
        wheel_slip_speed=wheel,
        wheel_surface=surface,  # type: ignore[arg-type]
        sheet_slip_speed=float(grid_speed.max()),
        distance=distance,
        wheel_force=f[:4],
        wheel_friction_use=use[:4],
        sheet_slip_mean=mean,
        contact_slip=r,
        contact_friction_use=use,
    )
