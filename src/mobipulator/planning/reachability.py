"""Proof that the sheet cannot reach its goal: start and goal in different free regions.

The disk of radius ``r = min(half sheet sides)`` about the sheet's centre lies inside the sheet
whatever its heading. In every valid state the sheet is on the desk and clear of every obstacle by
the obstacle margin, so its centre lies in

    F = {p : p at least r + margins.sheet inside the desk, at least r + margins.obstacles from
         every obstacle}.

The centre moves continuously, so a plan exists only if the start and goal centres lie in one
connected component of F. This module tests that on a grid of cells of size ``h``, marking a cell
free when its centre passes the test *relaxed* by ``h / sqrt(2)`` (both distances are 1-Lipschitz,
so every cell holding a point of F is marked). A continuous path in F crosses from cell to
8-neighbouring cell, so free cells over-approximate F's connectivity: start and goal cells in
different 8-connected components of the marked cells prove that no plan exists. The converse does
not hold (the robot's own constraints are ignored): a test that passes proves nothing.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from mobipulator import geometry
from mobipulator.planning.budget import now
from mobipulator.world import World

#: Largest number of grid cells; the cell grows on big desks to stay below it.
MAX_CELLS = 40_000
#: Smallest cell [m].
MIN_CELL = 0.004


def separated(
    world: World, sheet_start: ArrayLike, sheet_goal: ArrayLike, deadline: float | None = None
) -> str | None:
    """Why the sheet's goal is unreachable (start and goal in different free regions), or None.

    None also when ``deadline`` (a :func:`~mobipulator.planning.budget.now` value) passes first:
    the proof is then not attempted further, which is never wrong, only less informative.
    """
    if not world.obstacles:
        return None  # the free set is a rectangle (or empty, which check_task reports)
    W, D = (float(v) for v in world.desk_size)
    r = float(np.min(world.sheet_half_extent))
    m = world.margins
    h = max(MIN_CELL, math.sqrt(W * D / MAX_CELLS))
    nx, ny = max(1, math.ceil(W / h)), max(1, math.ceil(D / h))
    relax = h / math.sqrt(2.0)
    need = r + m.obstacles - relax
    # Most tasks: the straight line from start to goal crosses free cells only. Samples h / 2
    # apart lie in the same or 8-neighbouring cells, so then the start and goal cells are
    # connected; only the cells on the line are tested (the same test as the grid's below).
    a = np.asarray(sheet_start, float)[:2]
    b = np.asarray(sheet_goal, float)[:2]
    k = max(1, math.ceil(2.0 * float(np.hypot(*(b - a))) / h))
    line = a + (b - a) * (np.arange(k + 1) / k)[:, None]
    li = np.clip((line[:, 0] // h).astype(int), 0, nx - 1)
    lj = np.clip((line[:, 1] // h).astype(int), 0, ny - 1)
    centres = (np.unique(np.stack([li, lj], -1), axis=0) + 0.5) * h
    ok = geometry.inside_desk(centres, world.desk_size) >= r + m.sheet - relax
    for ob in world.obstacles:
        ok &= -geometry.inside_polygon(centres, np.asarray(ob, float)) >= need
    if bool(ok.all()):
        return None
    xs = (np.arange(nx) + 0.5) * h
    ys = (np.arange(ny) + 0.5) * h
    G = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1)  # (nx, ny, 2)
    free = geometry.inside_desk(G, world.desk_size) >= r + m.sheet - relax
    for ob in world.obstacles:
        if deadline is not None and now() > deadline:
            return None
        V = np.asarray(ob, float)
        lo = np.floor((V.min(0) - need) / h).astype(int)
        hi = np.ceil((V.max(0) + need) / h).astype(int)
        i0, j0 = max(lo[0], 0), max(lo[1], 0)
        i1, j1 = min(hi[0] + 1, nx), min(hi[1] + 1, ny)
        if i0 >= i1 or j0 >= j1:
            continue
        sub = G[i0:i1, j0:j1]
        # Signed distance, positive outside the obstacle.
        far = -geometry.inside_polygon(sub, V) >= need
        free[i0:i1, j0:j1] &= far
    cells = []
    for P in (sheet_start, sheet_goal):
        p = np.asarray(P, float)[:2]
        cells.append((min(max(int(p[0] // h), 0), nx - 1), min(max(int(p[1] // h), 0), ny - 1)))
    (si, sj), (gi, gj) = cells
    if not (free[si, sj] and free[gi, gj]):
        return None  # cannot happen for valid start and goal; no claim then
    # Flood fill from the start by repeated 8-neighbour dilation within the free cells.
    seen = np.zeros_like(free)
    seen[si, sj] = True
    while not seen[gi, gj]:
        if deadline is not None and now() > deadline:
            return None
        grown = seen.copy()
        grown[1:, :] |= seen[:-1, :]
        grown[:-1, :] |= seen[1:, :]
        rows = grown.copy()
        grown[:, 1:] |= rows[:, :-1]
        grown[:, :-1] |= rows[:, 1:]
        grown &= free
        if np.array_equal(grown, seen):
            break
        seen = grown
    if seen[gi, gj]:
        return None
    return (
        "the sheet's goal lies in another free region of the desk than its start: obstacles "
        f"and desk edges separate them for a sheet whose centre must stay {r + m.obstacles:.3f} m "
        f"from every obstacle (grid {nx} x {ny} cells of {1000 * h:.1f} mm)"
    )
