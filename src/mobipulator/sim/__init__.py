"""Simulators behind the Physics interface: the exact kinematic one (ideal, no slip) and the
friction one (quasi-static Coulomb friction, slip); :func:`simulate` runs a plan on either."""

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
