"""Simulators behind the Physics interface: the exact kinematic one (ideal, no slip) and the
friction one (quasi-static Coulomb friction, slip); :func:`simulate` runs a plan on either.

Modules: :mod:`.exact` (the exact simulator, ``simulate``), :mod:`.stepped` (any Physics at a
fixed step), :mod:`.events` (the constraint events both report), :mod:`.result`,
:mod:`.kinematic_physics` (the ideal model), :mod:`.friction`, :mod:`.friction_solvers` and
:mod:`.friction_physics` (the friction model), :mod:`.servo_mismatch`, :mod:`.factory` (the
Physics a scenario asks for, from the physics registry).
"""

from mobipulator.sim.exact import simulate
from mobipulator.sim.factory import physics_for
from mobipulator.sim.friction_physics import FrictionPhysics
from mobipulator.sim.kinematic_physics import KinematicPhysics
from mobipulator.sim.result import Event, SimResult, SimStatus, Trajectory
from mobipulator.state import State

__all__ = [
    "Event",
    "FrictionPhysics",
    "KinematicPhysics",
    "SimResult",
    "SimStatus",
    "State",
    "Trajectory",
    "physics_for",
    "simulate",
]
