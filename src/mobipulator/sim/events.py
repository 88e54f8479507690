"""The constraint events both simulators report, and the time they are located to."""

from __future__ import annotations

import numpy as np

from mobipulator import geometry
from mobipulator.constraints import CONSTRAINT_NAMES, constraint_info, witness
from mobipulator.kinematics import desk_sheet
from mobipulator.robot import Robot
from mobipulator.se2 import FloatArray
from mobipulator.sim.result import Event
from mobipulator.world import World

#: Events are located to this time [s].
TIME_TOLERANCE = 1e-9


def constraint_event(
    world: World,
    robot: Robot,
    t: float,
    k: int,
    ci: int,
    T: FloatArray,
    S: FloatArray,
    mode: int = 0,
) -> Event:
    """The event of constraint ``ci`` (contact ``mode``) broken at time ``t`` [s] in segment
    ``k``, robot ``T`` and shape ``S``, with its witness (where and what it hit)."""
    info = constraint_info(ci, mode)
    # The witness is computed here, for events only: it costs more than the clearance itself.
    w = witness(world, robot, T, S, ci, mode)
    return Event(
        t,
        k,
        info.name,
        info.wheel,
        info.description,
        np.asarray(T, float),
        desk_sheet(T, S),
        clearance=float(w.clearance),
        point_desk=np.asarray(w.point_desk, float),
        boundary_desk=np.asarray(w.boundary_desk, float),
        obstacle=int(w.obstacle) if w.obstacle >= 0 else None,
        corner=geometry.CORNER_NAMES[int(w.corner)] if w.corner >= 0 else None,
    )


def min_clearances(clearances: FloatArray, times: FloatArray) -> dict[str, tuple[float, float]]:
    """Each constraint's smallest clearance [m] over ``clearances`` (N, C) and the time [s] of
    ``times`` (N,) it was reached (the first when it is reached more than once); empty for an
    unchecked run (C = 0)."""
    out: dict[str, tuple[float, float]] = {}
    if clearances.size:
        for i, name in enumerate(CONSTRAINT_NAMES):
            j = int(np.argmin(clearances[:, i]))
            out[name] = (float(clearances[j, i]), float(times[j]))
    return out
