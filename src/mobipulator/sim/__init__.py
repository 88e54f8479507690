"""Simulators: the exact kinematic one (ideal no-slip), behind the Physics interface."""

from mobipulator.sim.exact import simulate
from mobipulator.sim.kinematic_physics import KinematicPhysics
from mobipulator.sim.result import Event, SimResult, Trajectory
from mobipulator.state import State

__all__ = ["Event", "KinematicPhysics", "SimResult", "State", "Trajectory", "simulate"]
