"""The quasi-static Coulomb friction model: contacts, slip velocities, loads (docs/physics.md).

Peshkin and Sanderson's minimum-power principle (CMU-RI-TR-86-16): with the wheel speeds held,
the robot and the sheet move so that the total frictional power ``sum_k mu_k N_k |r_k|`` is
least, where every slip velocity ``r_k`` is affine in the six unknowns

    z = (u, v, Om,  VRx, VRy, Om_P)

the robot's twist at its centre R and the sheet's twist at the sheet point under R, both in
robot axes (KINEMATICS.md §2; the velocity of a point p of a body with twist (vx, vy, om) at R
is ``(vx - om p_y, vy + om p_x)``). The contacts (``r_k = A[k] @ z + b[k]``, robot axes [m/s]):

- wheel i (at p_i, heading r1, rolling radius c_i, speed w_i) on the desk:
  ``r = v_robot(p_i) - c_i w_i e_x``; on the sheet:
  ``r = v_robot(p_i) - v_sheet(p_i) - c_i w_i e_x``
  (slip along and across the wheel alike: isotropic Coulomb friction);
- the sheet against the desk at the points of an n x n grid carrying its weight, and under each
  wheel that stands on the sheet, carrying that wheel's load (paper is limp: what presses the
  wheel onto the sheet presses the sheet onto the desk right there): ``r = v_sheet(q)``.

At the minimum the friction forces ``f_k = -mu_k N_k r_k / |r_k|`` (inside the cone where
``r_k = 0``) balance on the robot and on the sheet: ``sum_k A[k]^T f_k = 0`` is the optimality
condition, force and moment for each body. Which surface a wheel touches follows the geometry.

Normal loads: the robot's weight on four wheels is statically indeterminate (three equations,
four loads). It is resolved as for a rigid chassis on four equal springs (the least-squares
loads): ``N_i = m g / 4 (1 + x_c x_i / a^2 + y_c y_i / b^2)`` for the centre of mass
``(x_c, y_c)`` and wheel positions ``(x_i, y_i) = (+-a, +-b)``; equal loads for a centred mass.
The sheet's weight is spread uniformly over the grid cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mobipulator import se2
from mobipulator.physics import GRAVITY, PhysicsParams
from mobipulator.robot import Robot
from mobipulator.se2 import FloatArray

#: Contact kinds (the ``kind`` of each contact).
FOOT, HAND, SHEET = 0, 1, 2


def wheel_loads(robot: Robot, mass: float, com: tuple[float, float]) -> FloatArray:
    """Normal load [N] on each wheel (4,) of a robot of ``mass`` [kg] with centre of mass
    ``com`` (robot frame [m]): the least-squares (equal-spring) solution of the statics."""
    x, y = robot.wheel_positions().T
    a, b = robot.half_length, robot.half_width
    return np.asarray(mass * GRAVITY / 4.0 * (1.0 + com[0] * x / a**2 + com[1] * y / b**2))


def sheet_grid(sheet_size: FloatArray, n: int) -> FloatArray:
    """Centres (n * n, 2) of an n x n grid of equal cells over the sheet, sheet frame [m]."""
    hx, hy = 0.5 * np.asarray(sheet_size, dtype=float)
    gx = (np.arange(n) + 0.5) / n * 2.0 * hx - hx
    gy = (np.arange(n) + 0.5) / n * 2.0 * hy - hy
    X, Y = np.meshgrid(gx, gy, indexing="ij")
    return np.column_stack([X.ravel(), Y.ravel()])


def _point_jacobian(p: FloatArray) -> FloatArray:
    """(..., 2, 3): velocity of the body point p (robot frame) from the body's twist at R."""
    J = np.zeros((*p.shape[:-1], 2, 3))
    J[..., 0, 0] = 1.0
    J[..., 1, 1] = 1.0
    J[..., 0, 2] = -p[..., 1]
    J[..., 1, 2] = p[..., 0]
    return J


@dataclass(frozen=True)
class Contacts:
    """The contacts of one step: slip ``r_k = A[k] @ z + b[k]`` [m/s], weight ``mu_k N_k`` [N].

    Rows 0..3 are the wheels 1..4, then the sheet grid, then the load points under the wheels
    that stand on the sheet (in wheel order).

    Attributes:
        A: (K, 2, 6); b: (K, 2); weight: (K,) [N]; mu, load: (K,) their factors [-], [N].
        kind: (K,) FOOT, HAND (by the wheel's role) or SHEET.
        on_sheet: (4,) whether each wheel stands on the sheet.
        n_grid: number of grid points.
    """

    A: FloatArray
    b: FloatArray
    weight: FloatArray
    mu: FloatArray
    load: FloatArray
    kind: np.ndarray
    on_sheet: np.ndarray
    n_grid: int

    def slip(self, z: FloatArray) -> FloatArray:
        """(K, 2) slip velocities at the unknowns z (6,)."""
        return np.asarray((self.A.reshape(-1, 6) @ z).reshape(-1, 2) + self.b)

    def power(self, z: FloatArray) -> float:
        """[W] total frictional power at z."""
        return float(self.weight @ np.hypot(*self.slip(z).T))


@dataclass(frozen=True)
class Geometry:
    """What does not change during a run: wheel positions and loads, the grid, the sheet."""

    wheels: FloatArray  # (4, 2) robot frame
    wheel_load: FloatArray  # (4,) [N]
    grid: FloatArray  # (G, 2) sheet frame
    grid_load: FloatArray  # (G,) [N]
    half_extent: FloatArray  # (2,) of the sheet
    jac_wheels: FloatArray  # (4, 2, 3)

    @classmethod
    def of(cls, robot: Robot, sheet_size: FloatArray, params: PhysicsParams) -> Geometry:
        wheels = robot.wheel_positions()
        grid = sheet_grid(sheet_size, params.sheet_grid)
        g_load = np.full(len(grid), params.sheet_mass * GRAVITY / len(grid))
        return cls(
            wheels,
            wheel_loads(robot, params.robot_mass, params.robot_com),
            grid,
            g_load,
            0.5 * np.asarray(sheet_size, dtype=float),
            _point_jacobian(wheels),
        )


def wheels_on_sheet(geo: Geometry, T_sheet_robot: FloatArray) -> np.ndarray:
    """(4,) whether each wheel's contact point lies on the sheet (inside its rectangle)."""
    P = se2.apply(T_sheet_robot, geo.wheels)
    return np.asarray(np.all(np.abs(P) < geo.half_extent, axis=-1))


class ContactBuilder:
    """Builds the contacts of each step, fast: everything but the grid's rows is cached per
    pattern of wheels on the sheet (at most 16), and the grid's rows differ only in their two
    moment-arm entries. Gives the same contacts as :func:`build_contacts`."""

    def __init__(self, geo: Geometry, params: PhysicsParams) -> None:
        self.geo = geo
        self.params = params
        self._cache: dict[tuple[bool, ...], Contacts] = {}
        self._gx, self._gy = geo.grid[:, 0].copy(), geo.grid[:, 1].copy()

    def _template(self, on_sheet: np.ndarray) -> Contacts:
        key = tuple(bool(v) for v in on_sheet)
        t = self._cache.get(key)
        if t is None:
            t = build_contacts(self.geo, self.params, np.zeros(3), np.zeros(4), on_sheet)
            self._cache[key] = t
        return t

    def build(self, T_sheet_robot: FloatArray, rolling_speed: FloatArray) -> Contacts:
        x, y, th = (float(v) for v in T_sheet_robot)
        c, s = math.cos(th), math.sin(th)
        h = self.geo.half_extent
        wheels = self.geo.wheels
        on = np.empty(4, dtype=bool)
        for i in range(4):
            px = x + c * wheels[i, 0] - s * wheels[i, 1]
            py = y + s * wheels[i, 0] + c * wheels[i, 1]
            on[i] = abs(px) < h[0] and abs(py) < h[1]
        t = self._template(on)
        A = t.A.copy()
        b = np.zeros_like(t.b)
        b[:4, 0] = -rolling_speed
        # Grid points in the robot frame: q_R = Rot(-th) (q_P - (x, y)).
        dx, dy = self._gx - x, self._gy - y
        qx = c * dx + s * dy
        qy = -s * dx + c * dy
        g = slice(4, 4 + t.n_grid)
        A[g, 0, 5] = -qy
        A[g, 1, 5] = qx
        return Contacts(A, b, t.weight, t.mu, t.load, t.kind, t.on_sheet, t.n_grid)


def build_contacts(
    geo: Geometry,
    params: PhysicsParams,
    T_sheet_robot: FloatArray,
    rolling_speed: FloatArray,
    on_sheet: np.ndarray | None = None,
) -> Contacts:
    """The contacts at the shape ``T_sheet_robot`` with wheel rolling speeds ``c_i w_i`` [m/s]
    (``on_sheet`` overrides which wheels stand on the sheet)."""
    if on_sheet is None:
        on_sheet = wheels_on_sheet(geo, T_sheet_robot)
    grid_R = se2.apply(se2.inverse(T_sheet_robot), geo.grid)  # grid points in the robot frame
    n_g = len(grid_R)
    idx = np.flatnonzero(on_sheet)
    K = 4 + n_g + idx.size
    A = np.zeros((K, 2, 6))
    b = np.zeros((K, 2))
    A[:4, :, :3] = geo.jac_wheels
    A[idx, :, 3:] = -geo.jac_wheels[idx]
    b[:4, 0] = -rolling_speed
    A[4 : 4 + n_g, :, 3:] = _point_jacobian(grid_R)
    A[4 + n_g :, :, 3:] = geo.jac_wheels[idx]
    mu = np.empty(K)
    mu[:4] = np.where(on_sheet, params.mu_wheel_sheet, params.mu_wheel_desk)
    mu[4:] = params.mu_sheet_desk
    load = np.concatenate([geo.wheel_load, geo.grid_load, geo.wheel_load[idx]])
    kind = np.full(K, SHEET)
    kind[:4] = [HAND, HAND, FOOT, FOOT]
    return Contacts(A, b, mu * load, mu, load, kind, np.asarray(on_sheet, dtype=bool), n_g)


def ideal_unknowns(robot: Robot, rolling_speed: FloatArray) -> FloatArray:
    """z (6,) of the no-slip model: feet drive the robot, hands drive it over the sheet."""
    s1, s2, s3, s4 = rolling_speed
    a, b = robot.half_length, robot.half_width
    robot_twist = np.array([(s3 + s4) / 2, a * (s4 - s3) / (2 * b), (s4 - s3) / (2 * b)])
    rel = np.array([(s1 + s2) / 2, -a * (s2 - s1) / (2 * b), (s2 - s1) / (2 * b)])
    return np.concatenate([robot_twist, robot_twist - rel])
