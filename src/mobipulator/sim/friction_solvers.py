"""Solvers of the friction step: ``minimise sum_k w_k |A_k z + b_k|`` over z (6,).

Two independent methods, held against each other by the tests:

- :func:`solve_clarabel`: the second-order-cone program ``min sum_k t_k`` subject to
  ``(t_k, w_k (A_k z + b_k))`` in the 3-dimensional Lorentz cone, solved by clarabel's
  interior-point method. The weights are folded into the cone rows (nothing is parametrised, so
  there is nothing to recompile between steps). The friction forces are the cones' duals:
  with dual ``y_k = (y_0, y_v)``, ``f_k = w_k y_v``. The reference; needs the ``[physics]`` extra.
- :func:`solve_newton`: Newton's method on the smoothed objective
  ``sum_k w_k sqrt(|r_k|^2 + eps^2)`` with an Armijo line search, warm-started from the previous
  step's solution at the final ``eps`` and falling back to a continuation in ``eps`` (from 1e-2
  m/s down) from the no-slip solution when the warm start does not converge. A sticking contact
  creeps at about ``eps`` (1e-7 m/s); its force is ``-w r / sqrt(|r|^2 + eps^2)``, strictly
  inside the cone. Pure numpy on arrays of the contacts, no per-contact Python loop.

Why the warm start is good: the wheels' slip rows are fixed in the robot frame for given wheel
speeds, so from one step to the next only the sheet's grid points move (by the shape's change in
one step); the previous minimiser is within Newton's quadratic basin.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mobipulator.errors import MobipulatorError
from mobipulator.se2 import FloatArray
from mobipulator.sim.friction import Contacts


class FrictionSolverError(MobipulatorError):
    """A friction step could not be solved (the solver did not converge or is missing)."""


@dataclass(frozen=True)
class Solution:
    """A solved friction step.

    Attributes:
        z: (6,) robot twist at R and sheet twist at the sheet point under R, robot axes
            [m/s, m/s, rad/s].
        force: (K, 2) [N] friction force on the body that slips (the wheel, or the sheet at a
            sheet-desk contact) by each contact, robot axes; it opposes the slip.
        power: [W] total frictional power.
        iterations: Newton or interior-point iterations.
        solver: "newton" or "clarabel".
        cold: the Newton solver fell back to its continuation (no usable warm start).
        slip: (K, 2) [m/s] the contacts' slip velocities at z.
    """

    z: FloatArray
    force: FloatArray
    power: float
    iterations: int
    solver: str
    cold: bool = False
    slip: FloatArray | None = None


# --------------------------------------------------------------------------------------------
# clarabel


def solve_clarabel(contacts: Contacts, tol: float = 1e-10) -> Solution:
    """Solve the step as a second-order-cone program with clarabel (the reference)."""
    try:
        import clarabel
        from scipy import sparse
    except ImportError as exc:  # pragma: no cover - the test extra installs it
        raise FrictionSolverError(
            "the clarabel solver needs the [physics] extra: pip install 'mobipulator[physics]'"
        ) from exc
    K = len(contacts.weight)
    n = 6 + K
    w = contacts.weight
    # Rows 3k: -t_k; rows 3k+1, 3k+2: -w_k A_k z; b: (0, w_k b_k). Then s = b - A x is the cone
    # point (t_k, w_k r_k).
    rows_t = 3 * np.arange(K)
    rows_r = (3 * np.arange(K)[:, None] + np.array([1, 2])[None]).ravel()
    WA = (-w[:, None, None] * contacts.A).reshape(2 * K, 6)
    r_idx = np.repeat(rows_r, 6)
    c_idx = np.tile(np.arange(6), 2 * K)
    vals = WA.ravel()
    keep = vals != 0.0
    data = np.concatenate([np.full(K, -1.0), vals[keep]])
    rows = np.concatenate([rows_t, r_idx[keep]])
    cols = np.concatenate([6 + np.arange(K), c_idx[keep]])
    A = sparse.csc_matrix((data, (rows, cols)), shape=(3 * K, n))
    bvec = np.zeros(3 * K)
    bvec[rows_r] = (w[:, None] * contacts.b).ravel()
    q = np.concatenate([np.zeros(6), np.ones(K)])
    P = sparse.csc_matrix((n, n))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = tol
    settings.tol_gap_rel = tol
    settings.tol_feas = tol
    settings.tol_ktratio = 1e-8
    solver = clarabel.DefaultSolver(P, q, A, bvec, [clarabel.SecondOrderConeT(3)] * K, settings)
    sol = solver.solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        raise FrictionSolverError(f"clarabel did not solve the friction step: {sol.status}")
    x = np.asarray(sol.x)
    y = np.asarray(sol.z).reshape(K, 3)
    z = x[:6]
    force = w[:, None] * y[:, 1:]
    r = contacts.slip(z)
    power = float(w @ np.hypot(r[:, 0], r[:, 1]))
    return Solution(z, force, power, int(sol.iterations), "clarabel", slip=r)


# --------------------------------------------------------------------------------------------
# Newton

#: [m/s] smoothing of |r| at the end: a sticking contact creeps at about this speed.
EPS_FINAL = 1e-7
#: [m/s] where the continuation starts.
EPS_START = 1e-2
#: Length [m] that weighs rotation rates against velocities in the step-size test.
_LENGTH = 0.1


def _smoothed(
    A2: FloatArray, b2: FloatArray, w: FloatArray, z: FloatArray, eps2: float
) -> tuple[float, FloatArray, FloatArray]:
    r = A2 @ z + b2
    rr = r * r
    nrm = np.sqrt(rr[0::2] + rr[1::2] + eps2)
    return float(w @ nrm), r, nrm


def _newton(
    contacts: Contacts,
    z: FloatArray,
    eps: float,
    tol: float,
    max_iter: int,
) -> tuple[FloatArray, int, bool]:
    """Newton with backtracking on the eps-smoothed objective; (z, iterations, converged).

    Converged when the Newton step is below ``tol``, or when a full step leaves a gradient
    (the net generalised force on robot and sheet) below ``1e-10`` of the total friction
    capacity: one Hessian per step for a good warm start.
    """
    A = contacts.A
    A2 = A.reshape(-1, 6)
    At = A2.T
    b2 = contacts.b.ravel()
    w = contacts.weight
    eps2 = eps * eps
    f, r, nrm = _smoothed(A2, b2, w, z, eps2)
    gtol = 1e-10 * float(w.sum())
    reg = 1e-12 * (float(w.max()) / eps + 1.0)
    for it in range(1, max_iter + 1):
        s = w / nrm  # (K,)
        s2 = np.repeat(s, 2)
        g = At @ (s2 * r)
        G = A[:, 0, :] * r[0::2, None] + A[:, 1, :] * r[1::2, None]  # A_k^T r_k
        H = (At * s2) @ A2 - (G.T * (s / (nrm * nrm))) @ G
        H.flat[::7] += reg
        try:
            dz = -np.linalg.solve(H, g)
        except np.linalg.LinAlgError:
            return z, it, False
        if (
            max(abs(dz[0]), abs(dz[1]), abs(dz[3]), abs(dz[4])) < tol
            and max(abs(dz[2]), abs(dz[5])) * _LENGTH < tol
        ):
            return z + dz, it, True
        slope = float(g @ dz)
        if -slope <= 1e-15 * f:
            return z + dz, it, True
        t = 1.0
        # Rounding in f: below this no line search can tell a decrease.
        noise = 1e-14 * f
        while True:
            z_new = z + t * dz
            f_new, r_new, n_new = _smoothed(A2, b2, w, z_new, eps2)
            if f_new <= f + 1e-4 * t * slope + noise or t < 1e-10:
                break
            t *= 0.5
        z, f, r, nrm = z_new, f_new, r_new, n_new
        if t < 1e-10:
            return z, it, False
        if t == 1.0:
            g_new = At @ (np.repeat(w / nrm, 2) * r)
            if float(np.abs(g_new).max()) < gtol:
                return z, it, True
    return z, max_iter, False


def predict(
    contacts: Contacts, z_prev: FloatArray, stuck: np.ndarray, target: FloatArray
) -> FloatArray:
    """The warm start: ``z_prev`` moved the least that gives the ``stuck`` contacts their
    previous slip ``target`` (K, 2) again (a creep of about eps).

    Between two steps the wheel rows change only through the wheel speeds (servo noise, the
    torque-speed curve): this least-norm correction, ``A_S dz = target_S - r_S(z_prev)``, puts
    the contacts that stuck before back at their kink, where Newton's quadratic model holds.
    """
    if not stuck.any():
        return z_prev
    A_S = contacts.A[stuck].reshape(-1, 6)
    miss = target[stuck].ravel() - (A_S @ z_prev + contacts.b[stuck].ravel())
    if float(np.abs(miss).max()) < 1e-13:
        return z_prev  # same wheel speeds: the previous solution is the best start
    dz = np.linalg.lstsq(A_S, miss, rcond=1e-10)[0]
    return np.asarray(z_prev + dz)


def solve_clarabel_step(
    contacts: Contacts,
    z_warm: FloatArray | None,
    z_cold: FloatArray | Callable[[], FloatArray],
    *,
    stuck: np.ndarray | None = None,
    target: FloatArray | None = None,
) -> Solution:
    """:func:`solve_clarabel` behind the solver interface of
    :data:`~mobipulator.physics.FRICTION_SOLVERS` (an interior-point method: no warm start)."""
    return solve_clarabel(contacts)


def solve_newton(
    contacts: Contacts,
    z_warm: FloatArray | None,
    z_cold: FloatArray | Callable[[], FloatArray],
    *,
    stuck: np.ndarray | None = None,
    target: FloatArray | None = None,
    eps: float = EPS_FINAL,
    tol: float = 1e-11,
) -> Solution:
    """Solve the step by smoothed Newton: warm from ``z_warm``, else continuation from ``z_cold``.

    Args:
        contacts: the step's contacts.
        z_warm: the previous step's solution, or None.
        z_cold: a start for the continuation (the no-slip solution), or a function that
            gives it (called only when the warm start fails).
        stuck: (K,) the contacts that stuck at the previous step and ``target`` (K, 2) their
            slip then (see :func:`predict`); both or neither.
        eps: [m/s] final smoothing.
        tol: convergence: largest Newton step [m/s; rad/s times 0.1 m].

    Raises:
        FrictionSolverError: neither the warm start nor the continuation converged.
    """
    total = 0
    if z_warm is not None:
        z0 = np.asarray(z_warm, float)
        if stuck is not None and target is not None:
            z0 = predict(contacts, z0, stuck, target)
        z, it, ok = _newton(contacts, z0, eps, tol, 12)
        total += it
        if ok:
            return _solution(contacts, z, eps, total, cold=False)
    z = np.asarray(z_cold() if callable(z_cold) else z_cold, float)
    level = max(EPS_START, eps)
    n_levels = max(1, round(math.log10(level / eps)) + 1)
    for i, level_eps in enumerate(np.geomspace(level, eps, n_levels)):
        last = i == n_levels - 1
        z, it, ok = _newton(contacts, z, float(level_eps), tol if last else 1e-3 * level_eps, 60)
        total += it
    if not ok:
        raise FrictionSolverError(f"the friction step did not converge in {total} iterations")
    return _solution(contacts, z, eps, total, cold=True)


def _solution(
    contacts: Contacts, z: FloatArray, eps: float, iterations: int, cold: bool
) -> Solution:
    r = contacts.slip(z)
    rr = r[:, 0] * r[:, 0] + r[:, 1] * r[:, 1]
    w = contacts.weight
    force = -(w / np.sqrt(rr + eps * eps))[:, None] * r
    return Solution(z, force, float(w @ np.sqrt(rr)), iterations, "newton", cold, slip=r)
