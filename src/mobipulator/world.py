"""What the robot works in: the desk, the sheet's size, obstacles and clearance margins."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mobipulator.se2 import FloatArray


@dataclass(frozen=True)
class Margins:
    """Extra clearances [m] kept on top of half the wheel width.

    Attributes:
        hands: hands stay this far inside the sheet's edges.
        feet: feet stay this far outside the sheet.
        desk: every wheel stays this far inside the desk's edges.
        sheet: the sheet's corners stay this far inside the desk.
        obstacles: robot and sheet stay this far from every obstacle.
    """

    hands: float = 0.005
    feet: float = 0.005
    desk: float = 0.01
    sheet: float = 0.0
    obstacles: float = 0.005


@dataclass(frozen=True)
class World:
    """The desk spans [0, width] x [0, depth]; the sheet is a rectangle of ``sheet_size``.

    Attributes:
        desk_size: (width, depth) [m].
        sheet_size: (length_x, length_y) [m] along the sheet's own axes.
        obstacles: polygons (K, 2) in desk coordinates [m].
        margins: see :class:`Margins`.
    """

    desk_size: FloatArray
    sheet_size: FloatArray
    obstacles: tuple[FloatArray, ...] = ()
    margins: Margins = field(default_factory=Margins)

    @property
    def sheet_half_extent(self) -> FloatArray:
        return 0.5 * np.asarray(self.sheet_size, dtype=float)
