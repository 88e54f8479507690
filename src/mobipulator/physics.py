"""The Physics interface: one door for everything that advances the world.

A Physics holds a :class:`~mobipulator.state.State` and a clock. ``step(wheel_speeds, dt)``
holds the four wheel speeds [rad/s] (wheel numbering of KINEMATICS.md: 1, 2 the hands, 3, 4 the
feet) for ``dt`` [s] and returns the new state; ``slip()`` tells what slipped in that step. The
ideal model (:class:`mobipulator.sim.KinematicPhysics`), the friction model and the link to the
real robot implement it, so planners, the executor and campaigns drive any of them the same way,
as dm_control separates its Physics from the Task acting on it.

Randomness (slip noise) comes only from a ``numpy.random.Generator`` given to the Physics.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from mobipulator.errors import InvalidValueError, is_finite_number
from mobipulator.registry import Registry
from mobipulator.se2 import FloatArray
from mobipulator.state import State

#: Names of the contact kinds whose slip is reported, in this order.
SLIP_KINDS = ("feet_on_desk", "hands_on_sheet", "sheet_on_desk")


@dataclass(frozen=True)
class StepSlip:
    """What slipped during one step.

    Attributes:
        wheel_slip_speed: (4,) [m/s] slip speed of each wheel against the surface it touches
            (0 for a wheel that rolled without slipping).
        wheel_surface: (4,) what each wheel touched: "desk" or "sheet".
        sheet_slip_speed: [m/s] the largest slip speed of the sheet against the desk over its area.
        distance: [m] slip distance of each kind in :data:`SLIP_KINDS` during the step
            (speed integrated over the step; for the sheet, the area-weighted mean). A wheel
            counts by its role: a foot that strayed onto the sheet still counts as a foot.
        wheel_force: (4, 2) [N] friction force of the surface on each wheel, robot axes
            (None for a model without forces).
        wheel_friction_use: (4,) |force| / (mu N) of each wheel: 1 when it slides, < 1 when it
            sticks (None for a model without forces).
        sheet_slip_mean: [m/s] the sheet's slip speed against the desk, weight-averaged.
        contact_slip: (K, 2) [m/s] every contact's slip velocity, robot axes: rows 0..3 the
            wheels 1..4, then the sheet's grid points, then the load points under the wheels
            that stand on the sheet (None for a model without contacts).
        contact_friction_use: (K,) every contact's |force| / (mu N) (0 where mu N = 0).
    """

    wheel_slip_speed: FloatArray
    wheel_surface: tuple[str, str, str, str]
    sheet_slip_speed: float
    distance: dict[str, float] = field(default_factory=dict)
    wheel_force: FloatArray | None = None
    wheel_friction_use: FloatArray | None = None
    sheet_slip_mean: float = 0.0
    contact_slip: FloatArray | None = None
    contact_friction_use: FloatArray | None = None


def no_slip(
    wheel_surface: tuple[str, str, str, str] = ("sheet", "sheet", "desk", "desk"),
) -> StepSlip:
    """The slip of a step of the ideal model: none."""
    return StepSlip(np.zeros(4), wheel_surface, 0.0, dict.fromkeys(SLIP_KINDS, 0.0))


@runtime_checkable
class Physics(Protocol):
    """Anything that advances the world: a simulator or the robot.

    ``time`` [s] counts from the last :meth:`reset`. A Physics names its model in a ``model``
    attribute (``"ideal"``, ``"friction"``, a registered name of :data:`PHYSICS_MODELS`, or
    ``"robot"``): :func:`physics_model` reads it, through wrappers. It is not required, so a
    Physics written without it still runs: it is an unknown world (:data:`UNKNOWN_MODEL`), and
    the executor then predicts no slip unless the scenario's [physics] table says friction.
    """

    @property
    def state(self) -> State: ...

    @property
    def time(self) -> float: ...

    def reset(self, state: State) -> None:
        """Put the world in ``state`` and set the clock to 0."""
        ...

    def step(self, wheel_speeds: ArrayLike, dt: float) -> State:
        """Hold ``wheel_speeds`` (4,) [rad/s] for ``dt`` [s]; return the new state."""
        ...

    def slip(self) -> StepSlip:
        """What slipped during the last step (no slip before the first)."""
        ...


#: The identity of a Physics that does not name its model (a user's own class).
UNKNOWN_MODEL = "unknown"


def physics_model(physics: object) -> str:
    """The model ``physics`` says it is (its ``model``), through wrappers (their ``inner``);
    :data:`UNKNOWN_MODEL` when it names none."""
    for _ in range(16):
        model = getattr(physics, "model", None)
        if isinstance(model, str):
            return model
        if not hasattr(physics, "inner"):
            break
        physics = physics.inner
    return UNKNOWN_MODEL


# --------------------------------------------------------------------------------------------
# The registries: physics models and friction solvers (a new one: one module, one register call)

#: The models a scenario's ``physics.model`` (and ``--physics``) may name: name -> a factory
#: ``(scenario, params, robot, start, rng) -> Physics`` (:func:`mobipulator.sim.physics_for`).
PHYSICS_MODELS: Registry[Any] = Registry("physics model")
PHYSICS_MODELS.register(
    "ideal", "mobipulator.sim.factory:ideal_physics", "no slip: every wheel rolls (exact)"
)
PHYSICS_MODELS.register(
    "friction",
    "mobipulator.sim.factory:friction_physics",
    "quasi-static Coulomb friction: slip, servo gains and offsets of the [physics] table",
)

#: The solvers of the friction model: name -> ``solve(contacts, z_warm, z_cold, *, stuck,
#: target) -> Solution`` (:mod:`mobipulator.sim.friction_solvers`). The warm-started smoothed
#: Newton method (pure numpy, the default) and clarabel's interior-point SOCP (the reference;
#: listed as unavailable without the ``[physics]`` extra).
FRICTION_SOLVERS: Registry[Any] = Registry("friction solver")
FRICTION_SOLVERS.register(
    "newton",
    "mobipulator.sim.friction_solvers:solve_newton",
    "warm-started smoothed Newton (pure numpy, default)",
)
FRICTION_SOLVERS.register(
    "clarabel",
    "mobipulator.sim.friction_solvers:solve_clarabel_step",
    "clarabel's interior-point SOCP (the reference)",
    requires=("clarabel",),
    extra="physics",
)

# --------------------------------------------------------------------------------------------
# Parameters of the friction model (the scenario's [physics] table, docs/physics.md)

#: [m/s^2] standard gravity.
GRAVITY = 9.80665


#: Largest accepted value of each [physics] number (unit as in :class:`PhysicsParams`): a
#: friction coefficient of 1e300 or a 1e9 kg robot is a typo, and it would overflow the
#: friction solver (a RuntimeWarning instead of an answer).
PHYSICS_LIMITS = {
    "mu_wheel_desk": 100.0,
    "mu_wheel_sheet": 100.0,
    "mu_sheet_desk": 100.0,
    "robot_mass": 100.0,
    "sheet_mass": 10.0,
    "stall_torque": 100.0,
    "slip_noise": 1.0,
    "step": 0.1,
}
#: Shortest fixed step [s]: shorter steps only cost memory and time (see sim.stepped.MAX_STEPS).
MIN_STEP = 1e-5


def _check_number(name: str, value: object, *, positive: bool = False) -> float:
    high = PHYSICS_LIMITS[name]
    low = MIN_STEP if name == "step" else 0.0
    rule = (
        f"a finite number in [{low:g}, {high:g}]"
        if name == "step"
        else "a finite number" + (" > 0" if positive else " >= 0") + f" and <= {high:g}"
    )
    if not is_finite_number(value) or value < low or (positive and value == 0) or value > high:
        raise InvalidValueError(f"physics.{name}", value, rule)
    return float(value)


def _check_vector(
    name: str, value: object, what: str, *, positive: bool = False, limit: float = 100.0
) -> tuple[float, ...]:
    """Four finite numbers of magnitude at most ``limit`` (and > 0 if ``positive``)."""
    items = list(value) if isinstance(value, (list, tuple, np.ndarray)) else None
    ok = (
        items is not None
        and len(items) == 4
        and all(is_finite_number(x) and abs(x) <= limit for x in items)
        and (not positive or all(x > 0 for x in items))
    )
    if not ok or items is None:
        raise InvalidValueError(f"physics.{name}", value, what)
    return tuple(float(x) for x in items)


@dataclass(frozen=True)
class PhysicsParams:
    """The world's physics: which model runs a plan and the friction model's parameters.

    SI units. The defaults and their sources are in docs/physics.md.

    Attributes:
        model: "ideal" (no slip, exact) or "friction" (quasi-static Coulomb friction).
        mu_wheel_desk: friction coefficient of a rubber wheel on the desk.
        mu_wheel_sheet: of a rubber wheel on paper.
        mu_sheet_desk: of paper on the desk.
        robot_mass: [kg] robot with battery and electronics.
        robot_com: (x, y) [m] centre of mass in the robot frame; it must lie inside the
            diamond ``|x|/a + |y|/b < 1`` so that every wheel carries a positive load.
        sheet_mass: [kg] (an A4 sheet of 80 g/m^2 weighs 5 g).
        wheel_speed_gain: per wheel (1..4), actual speed = gain * commanded + offset.
        wheel_speed_offset: per wheel [rad/s].
        wheel_radius: per wheel effective rolling radius [m]; None = the robot's.
        stall_torque: [N m] of the linear torque-speed curve: a wheel that delivers torque
            ``tau`` turns ``max_wheel_speed * tau / stall_torque`` slower (using the torque of the
            previous step); 0 turns the effect off.
        slip_noise: relative standard deviation of each wheel's speed, drawn every step from the
            seeded generator; 0 = none.
        sheet_grid: points per side of the grid that spreads the sheet's weight (n x n).
        step: [s] fixed time step of the stepped simulation.
        seed: seed of the noise generator.
        solver: "newton" or "clarabel" (see :data:`FRICTION_SOLVERS`).
    """

    model: str = "ideal"
    mu_wheel_desk: float = 0.7
    mu_wheel_sheet: float = 0.9
    mu_sheet_desk: float = 0.3
    robot_mass: float = 0.35
    robot_com: tuple[float, float] = (0.0, 0.0)
    sheet_mass: float = 0.005
    wheel_speed_gain: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    wheel_speed_offset: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    wheel_radius: tuple[float, ...] | None = None
    stall_torque: float = 0.0
    slip_noise: float = 0.0
    sheet_grid: int = 10
    step: float = 0.005
    seed: int = 0
    solver: str = "newton"

    def __post_init__(self) -> None:
        if self.model not in PHYSICS_MODELS:
            raise InvalidValueError("physics.model", self.model, f"one of {list(PHYSICS_MODELS)}")
        if self.solver not in FRICTION_SOLVERS:
            raise InvalidValueError(
                "physics.solver", self.solver, f"one of {list(FRICTION_SOLVERS)}"
            )
        for name in ("mu_wheel_desk", "mu_wheel_sheet", "mu_sheet_desk"):
            object.__setattr__(self, name, _check_number(name, getattr(self, name)))
        for name in ("robot_mass", "sheet_mass", "step"):
            object.__setattr__(self, name, _check_number(name, getattr(self, name), positive=True))
        for name in ("stall_torque", "slip_noise"):
            object.__setattr__(self, name, _check_number(name, getattr(self, name)))
        com = self.robot_com
        items = list(com) if isinstance(com, (list, tuple, np.ndarray)) else None
        if items is None or len(items) != 2 or not all(is_finite_number(x) for x in items):
            raise InvalidValueError("physics.robot_com", com, "[x, y] with finite numbers (m)")
        object.__setattr__(self, "robot_com", (float(items[0]), float(items[1])))
        gains = _check_vector(
            "wheel_speed_gain",
            self.wheel_speed_gain,
            "4 finite numbers > 0 and <= 10 (wheels 1..4)",
            positive=True,
            limit=10.0,
        )
        object.__setattr__(self, "wheel_speed_gain", gains)
        offsets = _check_vector(
            "wheel_speed_offset",
            self.wheel_speed_offset,
            "4 finite numbers within +/-100 (rad/s, wheels 1..4)",
        )
        object.__setattr__(self, "wheel_speed_offset", offsets)
        if self.wheel_radius is not None:
            radii = _check_vector(
                "wheel_radius",
                self.wheel_radius,
                "4 finite numbers > 0 and <= 1 (m, wheels 1..4)",
                positive=True,
                limit=1.0,
            )
            object.__setattr__(self, "wheel_radius", radii)
        grid = self.sheet_grid
        if isinstance(grid, bool) or not isinstance(grid, int) or not 2 <= grid <= 40:
            raise InvalidValueError("physics.sheet_grid", grid, "an integer in [2, 40]")
        seed = self.seed
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise InvalidValueError("physics.seed", seed, "an integer >= 0")

    def with_model(self, model: str) -> PhysicsParams:
        """The same parameters with another model (what ``--physics`` does)."""
        return replace(self, model=model)

    def check_robot(self, a: float, b: float) -> None:
        """Refuse a centre of mass that leaves a wheel unloaded (``a``, ``b`` [m] of the robot)."""
        x, y = self.robot_com
        if abs(x) / a + abs(y) / b >= 1.0:
            raise InvalidValueError(
                "physics.robot_com",
                list(self.robot_com),
                f"a point with |x|/{a} + |y|/{b} < 1 (every wheel loaded)",
            )

    def to_dict(self) -> dict[str, object]:
        out: dict[str, object] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


#: The keys of the [physics] table.
PHYSICS_KEYS = frozenset(f.name for f in fields(PhysicsParams))


class PhysicsWrapper:
    """A Physics that passes everything to ``inner``; subclasses change what they need.

    The servo-mismatch model changes the wheel speeds on the way in, a campaign's slip counter
    reads the slip on the way out; state, clock and reset stay the inner world's.
    """

    def __init__(self, inner: Physics) -> None:
        self.inner = inner

    @property
    def state(self) -> State:
        return self.inner.state

    @property
    def time(self) -> float:
        return self.inner.time

    def reset(self, state: State) -> None:
        self.inner.reset(state)

    def step(self, wheel_speeds: ArrayLike, dt: float) -> State:
        return self.inner.step(wheel_speeds, dt)

    def slip(self) -> StepSlip:
        return self.inner.slip()

    @property
    def model(self) -> str:
        """The inner world's model (:func:`physics_model`)."""
        return physics_model(self.inner)
