"""Simulators: the exact kinematic one (ideal no-slip) behind a small Physics interface."""

from mobipulator.sim.exact import KinematicPhysics, simulate
from mobipulator.sim.result import Event, SimResult, State, Trajectory

__all__ = ["Event", "KinematicPhysics", "SimResult", "State", "Trajectory", "simulate"]
