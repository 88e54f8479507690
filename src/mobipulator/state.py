"""The state of the world: the robot's pose on the desk and its pose on the sheet.

It lives at the bottom of the layers so that planning, the simulators, the executor and the
hardware link share it without importing each other. The sheet's pose follows from the two
(ARCHITECTURE.md): ``T_desk_sheet = T_desk_robot · inverse(T_sheet_robot)``.
"""

from __future__ import annotations

from dataclasses import dataclass

from mobipulator.kinematics import desk_sheet
from mobipulator.se2 import FloatArray


@dataclass(frozen=True)
class State:
    """The robot's pose on the desk and its pose on the sheet (the shape).

    Attributes:
        T_desk_robot: (3,) [m, m, rad] the robot's pose in the desk frame.
        T_sheet_robot: (3,) [m, m, rad] the robot's pose in the sheet frame.
    """

    T_desk_robot: FloatArray
    T_sheet_robot: FloatArray

    @property
    def T_desk_sheet(self) -> FloatArray:
        """(3,) the sheet's pose in the desk frame."""
        return desk_sheet(self.T_desk_robot, self.T_sheet_robot)
