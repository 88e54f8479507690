"""Certified validity of candidate motions, batched (the search planner's motion validator).

A motion is a sequence of constant-wheel-speed segments from a start state. Every clearance of
mobipulator.constraints is 1-Lipschitz in the positions of the points it measures, and within a
segment no such point moves faster than a bound ``V`` (the same bound the exact simulator uses).
Between two samples ``dt`` apart the clearance therefore stays above ``(c0 + c1 - V dt) / 2``: a
motion is accepted when every interval has ``c0, c1 >= 0`` and ``c0 + c1 >= V dt``; intervals that
miss the second test are bisected a few times before the motion is refused. An accepted motion
cannot break a constraint anywhere, so the exact simulator finds no event in it.

Two backends do the same checks. ``"c"`` (the default where it is built) is the compiled
kernel ``_motion_kernel.c``: every candidate of a call in one C call, each sample's clearances
in scalar C with the formulas of :func:`~mobipulator.constraints.clearance_matrix` (obstacle
clearances exact, an obstacle skipped only when its bounding circle proves it is not the
nearest), a motion given up at its first refuting sample. ``"numpy"`` samples all candidates
together and computes their clearances in batched array calls, with an obstacle broad phase
(a lower bound beyond :data:`_FAR`); it is the fallback where no C compiler was present, and the
reference the kernel is tested against. Both are certified; the C one is never stricter
(exact clearances are no smaller than lower bounds), except for rounding at the last digit.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from mobipulator import geometry, se2
from mobipulator.constraints import clearance_matrix
from mobipulator.errors import InvalidValueError
from mobipulator.kinematics import desk_sheet, mode_code, mode_twists
from mobipulator.robot import Robot
from mobipulator.schedule import Segment
from mobipulator.se2 import FloatArray
from mobipulator.world import World

#: Slack [m] on the interval test, above rounding between this code and the simulator.
_EPS = 1e-9
#: [m] beyond this bounding-circle gap obstacle clearances are not computed exactly.
_FAR = 0.03
#: The coarse pass of MotionChecker.check samples this many times more sparsely.
_COARSE = 4.0
#: Bisection levels tried on an interval before the motion is refused.
_REFINE_LEVELS = 8

# The compiled backend, registered by try-import: setup.py builds it where a C compiler is
# present (optional).
_kernel: ModuleType | None
try:
    from mobipulator.planning import _motion_kernel as _kernel
except ImportError:
    _kernel = None

#: Contact-mode codes of the kernel, by a segment's ``mode`` (the numbering of
#: mobipulator.kinematics; a segment without one is dual).
_MODE_CODES = {"dual": 0.0, "side-drag": 1.0, "null-space": 2.0}
#: The kernel's codes of the Reeds-Shepp segment kinds (left arc, straight, right arc).
_KIND_CODES = {"L": 0, "S": 1, "R": 2}
#: Segment sequences whose kernel arrays :meth:`MotionChecker.check_one` keeps.
_PACKED_LIMIT = 10_000

BACKENDS: tuple[str, ...] = ("c", "numpy") if _kernel is not None else ("numpy",)
"""Backends of :class:`MotionChecker` in this installation, fastest first."""

BACKEND_ENV = "MOBIPULATOR_CHECK_BACKEND"
"""Environment variable that picks the default backend ("c" or "numpy"), read at import."""


def _default_backend() -> str:
    wanted = os.environ.get(BACKEND_ENV, "")
    if not wanted:
        return BACKENDS[0]
    if wanted not in BACKENDS:
        hint = "" if _kernel is not None else " (the C kernel is not built: reinstall with gcc)"
        raise InvalidValueError(
            BACKEND_ENV, wanted, f"one of {', '.join(BACKENDS)}, or unset{hint}"
        )
    return wanted


BACKEND: str = _default_backend()
"""The backend a :class:`MotionChecker` uses unless told: "c" where the kernel is built."""


#: One segment's twists over desk and sheet, speed bound, sample times and sample poses relative
#: to its start (over the desk, over the sheet), and its mode code.
_SegmentSamples = tuple[
    FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, np.ndarray
]


@dataclass(frozen=True)
class Candidate:
    """A motion to check: start state and segments."""

    T_desk_robot: FloatArray
    T_sheet_robot: FloatArray
    segments: tuple[Segment, ...]


class MotionChecker:
    """Checks batches of candidate motions in one world.

    Args:
        world, robot: what the constraints are evaluated in.
        resolution: [m] the bound ``V dt`` between samples; smaller is slower and refuses fewer
            motions that pass close to a constraint.
        shape_only: check the hand and foot constraints only (hands-only motions).
        backend: "c" or "numpy" (:data:`BACKENDS`); None: :data:`BACKEND`.
    """

    def __init__(
        self,
        world: World,
        robot: Robot,
        resolution: float = 0.008,
        shape_only: bool = False,
        backend: str | None = None,
    ) -> None:
        backend = BACKEND if backend is None else backend
        if backend not in BACKENDS:
            raise InvalidValueError("backend", backend, f"one of {', '.join(BACKENDS)}")
        self.backend = backend
        self.world = world
        self.robot = robot
        self.resolution = float(resolution)
        # Only the hand and foot constraints (the first four) for hands-only motions, whose
        # clearances move with the wheels over the sheet alone.
        self.shape_only = shape_only
        self._wheel_r = math.hypot(robot.a, robot.b)
        fp = robot.footprint()
        self._foot_r = float(np.hypot(fp[:, 0], fp[:, 1]).max())
        self._sheet_r = self._wheel_r + float(np.hypot(*world.sheet_size)) + robot.wheel_width
        self._sheet_half_diag = 0.5 * float(np.hypot(*world.sheet_size))
        self._free_world = World(world.desk_size, world.sheet_size, (), world.margins)
        obs = [np.asarray(ob, float) for ob in world.obstacles]
        self._obs_c = np.array([ob.mean(0) for ob in obs]).reshape(-1, 2)
        self._obs_r = np.array(
            [float(np.hypot(*(ob - c).T).max()) for ob, c in zip(obs, self._obs_c, strict=True)]
        )
        # Obstacles padded to one vertex count by repeating the last vertex, for batched pairs.
        k_max = max((len(ob) for ob in obs), default=0)
        self._obs_pad = np.array(
            [np.concatenate([ob, np.repeat(ob[-1:], k_max - len(ob), 0)]) for ob in obs]
        ).reshape(len(obs), k_max, 2)
        self._fp_size = 2.0 * robot.footprint()[0]
        self._sheet_size = np.asarray(world.sheet_size, float)
        self.states_checked = 0
        # The kernel computes an obstacle clearance only where it can decide (near the robot
        # or the sheet); True computes every one (the same answers: the tests compare the two).
        self._exact_obstacles = False
        self._seg_cache: dict[tuple[int, float], tuple[Segment, _SegmentSamples]] = {}
        self._packed: dict[
            int, tuple[Sequence[Segment], np.ndarray, np.ndarray, np.ndarray, np.ndarray]
        ] = {}
        self._packed_heads: dict[
            tuple[int, ...],
            tuple[tuple[Sequence[Segment], ...], np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        ] = {}
        # The kernel's world parameters (the order of its P_* indices) and obstacle records
        # (count, then vertex count, bounding centre and radius, vertices).
        m = world.margins
        self._c_world = np.array(
            [
                *world.desk_size,
                *world.sheet_half_extent,
                robot.a,
                robot.b,
                robot.c,
                0.5 * robot.wheel_width,
                m.hands,
                m.feet,
                m.desk,
                m.sheet,
                m.obstacles,
                *(0.5 * self._fp_size),
                self._wheel_r,
                max(self._wheel_r, self._foot_r),
                self._sheet_r,
                1.0 if shape_only else 0.0,
            ],
            dtype=float,
        )
        recs: list[float] = [float(len(obs))]
        for ob, c, r in zip(obs, self._obs_c, self._obs_r, strict=True):
            recs += [float(len(ob)), float(c[0]), float(c[1]), float(r), *ob.reshape(-1)]
        self._c_obstacles = np.array(recs, dtype=float)

    def clearances(self, T: FloatArray, S: FloatArray) -> FloatArray:
        """Clearances (n, 11) of :func:`~mobipulator.constraints.clearance_matrix` at n states
        (the compiled kernel's where the backend is "c"; shape-only checkers: +inf past the
        first four columns)."""
        T = np.ascontiguousarray(T, dtype=float).reshape(-1, 3)
        S = np.ascontiguousarray(S, dtype=float).reshape(-1, 3)
        if self.backend == "c":
            assert _kernel is not None
            out = np.empty((len(T), 11))
            _kernel.clearances(self._c_world, self._c_obstacles, T, S, out)
            return out
        C = clearance_matrix(self._free_world if self.shape_only else self.world, self.robot, T, S)
        if self.shape_only:
            C[:, 4:] = np.inf
        return C

    def _speed_bound(self, xi: FloatArray, xr: FloatArray) -> FloatArray:
        lin = np.hypot(xi[:, 0], xi[:, 1])
        lin_r = np.hypot(xr[:, 0], xr[:, 1])
        om, om_r = np.abs(xi[:, 2]), np.abs(xr[:, 2])
        if self.shape_only:
            return np.asarray(lin_r + om_r * self._wheel_r)
        return np.asarray(
            np.maximum.reduce(
                [
                    lin_r + om_r * self._wheel_r,
                    lin + om * max(self._wheel_r, self._foot_r),
                    lin + om * self._sheet_r + lin_r + om_r * self._sheet_r,
                ]
            )
        )

    def _clear(
        self,
        T: FloatArray,
        S: FloatArray,
        need: np.ndarray | None = None,
        mode: np.ndarray | None = None,
    ) -> FloatArray:
        """Clearances as clearance_matrix, or lower bounds of them where they are large.

        Obstacle clearances are costly (polygon distances). A broad phase bounds every
        (state, obstacle) pair at once from below: the gap between the rectangle (footprint or
        sheet) and the obstacle's bounding circle, ``-inside_box(centre) - radius`` in the
        rectangle's frame. Only pairs within :data:`_FAR` of touching get the exact clearance,
        all in one batched call (:func:`~mobipulator.geometry.rectangle_clearance_pairs`). A
        lower bound only makes the test stricter. Rows outside ``need`` (states of motions
        already refused) get -1 in the obstacle columns instead.
        """
        if self.shape_only:
            return clearance_matrix(self._free_world, self.robot, T, S, mode)[..., :4]
        C = clearance_matrix(self._free_world, self.robot, T, S, mode)
        if not self.world.obstacles:
            return C
        return self._clear_obstacles(T, S, C, need)

    def _clear_obstacles(
        self, T: FloatArray, S: FloatArray, C: FloatArray, need: np.ndarray | None
    ) -> FloatArray:
        """Fill the two obstacle columns of ``C`` (clearances in the obstacle-free world)."""
        rows = np.arange(len(T)) if need is None else np.flatnonzero(need)
        if need is not None:
            C[~need, -2:] = -1.0
        if rows.size == 0:
            return C
        Tn = T[rows]
        C[rows, -2] = self._obstacle_clearance(Tn, self._fp_size)
        C[rows, -1] = self._obstacle_clearance(desk_sheet(Tn, S[rows]), self._sheet_size)
        return C

    def _obstacle_clearance(self, poses: FloatArray, size: FloatArray) -> FloatArray:
        """Lower bound (exact within :data:`_FAR`) of the clearance of rectangles of ``size`` at
        ``poses`` (n, 3) to the nearest obstacle, minus the obstacle margin: (n,) [m]."""
        local = se2.apply_inverse(poses[:, None, :], self._obs_c)  # (n, K, 2)
        out = -geometry.inside_box(local, 0.5 * size) - self._obs_r
        i, j = np.nonzero(out < _FAR)
        if i.size:
            out[i, j] = geometry.rectangle_clearance_pairs(poses[i], size, self._obs_pad[j])
        return np.asarray(out.min(-1) - self.world.margins.obstacles)

    def check(self, candidates: Sequence[Candidate], refute_first: bool = False) -> np.ndarray:
        """Validity (bool per candidate) of every candidate over its whole motion.

        With ``refute_first`` (for long motions that mostly fail, such as the search's
        analytic expansions) a coarse pass runs first (samples :data:`_COARSE` times further
        apart, no certification): a sample that breaks a constraint is a proof, so it refutes
        most invalid motions at a fraction of the cost. The certified pass runs on the
        survivors only.
        """
        if self.backend == "c":
            return self._check_c(candidates, refute_first)
        if not refute_first:
            return self._check(candidates, self.resolution, certify=True)
        ok = self._check(candidates, _COARSE * self.resolution, certify=False)
        keep = np.flatnonzero(ok)
        if keep.size:
            ok[keep] = self._check([candidates[int(i)] for i in keep], self.resolution, True)
        return ok

    def check_one(
        self, T_desk_robot: FloatArray, T_sheet_robot: FloatArray, segments: tuple[Segment, ...]
    ) -> bool:
        """``check([Candidate(T_desk_robot, T_sheet_robot, segments)])[0]``, the same test,
        with the kernel's arrays of ``segments`` made once per sequence object (cached by
        identity): the search checks its few primitive tuples over and over, one popped child
        at a time, and building those arrays cost more than the check of a short carry."""
        if self.backend != "c" or not segments:
            return bool(self.check([Candidate(T_desk_robot, T_sheet_robot, segments)])[0])
        assert _kernel is not None
        hit = self._packed.get(id(segments))
        if hit is None or hit[0] is not segments:
            m = len(segments)
            W = np.array([sg.wheel_speeds for sg in segments], dtype=float).reshape(m, 4)
            dur = np.array([sg.duration for sg in segments], dtype=float)
            modes = np.array([_MODE_CODES[getattr(sg, "mode", "dual")] for sg in segments])
            if len(self._packed) > _PACKED_LIMIT:
                self._packed.clear()
            hit = self._packed[id(segments)] = (segments, np.zeros(m), W, dur, modes)
        ok = np.ones(1)
        self.states_checked += self._kernel_check(
            self._c_world,
            self._c_obstacles,
            hit[1],
            np.ascontiguousarray(T_desk_robot, dtype=float),
            np.ascontiguousarray(T_sheet_robot, dtype=float),
            hit[2],
            hit[3],
            hit[4],
            self.resolution,
            True,
            0.0,
            _REFINE_LEVELS,
            _EPS,
            ok,
        )
        return bool(ok[0] != 0.0)

    def check_carries(
        self,
        T_desk_robot: FloatArray,
        T_sheet_robot: FloatArray,
        heads: Sequence[tuple[Segment, ...]],
        T_from: FloatArray,
        Q_goal: FloatArray,
        words: Sequence[tuple[str, tuple[float, ...]]],
        radius: float,
        wheel_speed: float,
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The search's analytic-expansion motions from one state, made and checked in the
        kernel: motion i is ``heads[i]`` then the carry of Reeds-Shepp word ``words[i]`` (kinds
        and signed lengths [m] of the rear axle, on arcs of ``radius`` [m], the fastest wheel
        at ``wheel_speed`` [rad/s]: :func:`~mobipulator.planning.primitives.carry`, pieces of
        no length skipped) from the robot pose ``T_from[i]``, meant to end with the rear axle at
        ``Q_goal[i]``. Returns (kept: the carry ends within 1e-7 m, rad of its goal; valid:
        ``check(..., refute_first=True)`` of the kept motions from the state), bool (n,) each,
        or None where the kernel is not used (the numpy backend, or a kernel built before
        this call existed): the caller then makes the segments and checks them itself."""
        if self.backend != "c" or _kernel is None or not hasattr(_kernel, "analytic"):
            return None
        n = len(heads)
        # The heads' arrays, cached by the identities of the heads: the search passes its
        # roadmap's shared regrasp paths, in the same few combinations over and over.
        key = tuple(id(h) for h in heads)
        hit = self._packed_heads.get(key)
        if hit is None or any(a is not b for a, b in zip(hit[0], heads, strict=True)):
            hn = np.array([len(h) for h in heads], dtype=float)
            every = [sg for h in heads for sg in h]
            hW = np.array([sg.wheel_speeds for sg in every], dtype=float).reshape(len(every), 4)
            hdur = np.array([sg.duration for sg in every], dtype=float)
            hmodes = np.array([_MODE_CODES[getattr(sg, "mode", "dual")] for sg in every])
            if len(self._packed_heads) > _PACKED_LIMIT:
                self._packed_heads.clear()
            hit = self._packed_heads[key] = (tuple(heads), hn, hW, hdur, hmodes)
        _, hn, hW, hdur, hmodes = hit
        pn = np.array([len(wd[0]) for wd in words], dtype=float)
        pk = np.array([_KIND_CODES[k] for wd in words for k in wd[0]], dtype=float)
        pl = np.array([v for wd in words for v in wd[1]], dtype=float)
        out = np.empty(2 * n)
        self.states_checked += _kernel.analytic(
            self._c_world,
            self._c_obstacles,
            np.ascontiguousarray(T_desk_robot, dtype=float),
            np.ascontiguousarray(T_sheet_robot, dtype=float),
            hn,
            hW,
            hdur,
            hmodes,
            np.ascontiguousarray(T_from, dtype=float).reshape(n, 3),
            np.ascontiguousarray(Q_goal, dtype=float).reshape(n, 3),
            pn,
            pk,
            pl,
            float(radius),
            float(wheel_speed),
            self.resolution,
            _COARSE,
            _REFINE_LEVELS,
            _EPS,
            self._exact_obstacles,
            out,
        )
        return out[:n] != 0.0, out[n:] != 0.0

    def _kernel_check(self, *args: object) -> int:
        """``_kernel.check(*args)``, with ``exact`` passed only when it is set (a kernel built
        before that argument existed still serves every other call)."""
        assert _kernel is not None
        if self._exact_obstacles:
            return _kernel.check(*args, True)
        return _kernel.check(*args)

    def _check_c(self, candidates: Sequence[Candidate], refute_first: bool) -> np.ndarray:
        """:meth:`check` in the compiled kernel: one call for every candidate."""
        assert _kernel is not None
        n = len(candidates)
        if n == 1 and candidates[0].segments:
            # One candidate (the search's lazily checked children): no per-candidate lists.
            c = candidates[0]
            segs = c.segments
            ok = np.ones(1)
            if len(segs) == 1:
                W = segs[0].wheel_speeds
                dur = np.array([segs[0].duration])
            else:
                W = np.array([sg.wheel_speeds for sg in segs], dtype=float)
                dur = np.array([sg.duration for sg in segs], dtype=float)
            modes = np.array([_MODE_CODES[getattr(sg, "mode", "dual")] for sg in segs])
            self.states_checked += self._kernel_check(
                self._c_world,
                self._c_obstacles,
                np.zeros(len(segs)),
                np.ascontiguousarray(c.T_desk_robot, dtype=float),
                np.ascontiguousarray(c.T_sheet_robot, dtype=float),
                np.ascontiguousarray(W, dtype=float),
                dur,
                modes,
                self.resolution,
                True,
                _COARSE if refute_first else 0.0,
                _REFINE_LEVELS,
                _EPS,
                ok,
            )
            return ok != 0.0
        ok = np.ones(n)
        if n == 0:
            return ok != 0.0
        T0 = np.array([c.T_desk_robot for c in candidates], dtype=float).reshape(n, 3)
        S0 = np.array([c.T_sheet_robot for c in candidates], dtype=float).reshape(n, 3)
        counts = [len(c.segments) for c in candidates]
        still = [i for i, k in enumerate(counts) if k == 0]
        if still:
            ok[still] = self.clearances(T0[still], S0[still]).min(-1) >= 0.0
            self.states_checked += len(still)
        if len(still) < n:
            every = [sg for c in candidates for sg in c.segments]
            owner = np.repeat(np.arange(n, dtype=float), counts)
            W = np.array([sg.wheel_speeds for sg in every], dtype=float).reshape(len(every), 4)
            dur = np.array([sg.duration for sg in every], dtype=float)
            modes = np.array([_MODE_CODES[getattr(sg, "mode", "dual")] for sg in every])
            self.states_checked += self._kernel_check(
                self._c_world,
                self._c_obstacles,
                owner,
                T0,
                S0,
                W,
                dur,
                modes,
                self.resolution,
                True,
                _COARSE if refute_first else 0.0,
                _REFINE_LEVELS,
                _EPS,
                ok,
            )
        return ok != 0.0

    def _check(
        self, candidates: Sequence[Candidate], resolution: float, certify: bool
    ) -> np.ndarray:
        ok = np.ones(len(candidates), dtype=bool)
        if not candidates:
            return ok
        robot = self.robot
        starts_T = np.stack([np.asarray(c.T_desk_robot, float) for c in candidates])
        starts_S = np.stack([np.asarray(c.T_sheet_robot, float) for c in candidates])
        # A motion without segments is checked at its start only; the others' first sample is
        # their start.
        still = np.flatnonzero([not c.segments for c in candidates])
        if still.size:
            ok[still] = self._clear(starts_T[still], starts_S[still]).min(-1) >= 0.0
        segs = [s for c in candidates for s in c.segments]
        if not segs:
            return ok
        if len(segs) == 1:
            # One segment (the search's children): its samples relative to its start are cached.
            owner = np.zeros(1, dtype=int)
            T0, S0 = starts_T, starts_S
            xi, xr, V, tau, rel_T, rel_S, modes = self._one_segment(segs[0], resolution)
            k = np.zeros(len(tau), dtype=int)
            T = se2.compose(T0[0], rel_T)
            S = se2.compose(S0[0], rel_S)
        else:
            owner, k, tau, T, S, T0, S0, xi, xr, V, modes = self._sample(
                candidates, segs, starts_T, starts_S, resolution
            )
        mode_k = modes[k] if modes.any() else None
        # The cheap constraints first: obstacle clearances only for motions they leave valid.
        C_free = clearance_matrix(self._free_world, robot, T, S, mode_k)
        if self.shape_only:
            C = C_free[..., :4]
        elif self.world.obstacles:
            alive = ok.copy()
            np.logical_and.at(alive, owner[k], C_free.min(-1) >= 0.0)
            C = self._clear_obstacles(T, S, C_free, alive[owner[k]])
        else:
            C = C_free
        self.states_checked += len(k) + len(still)
        bad_sample = C.min(-1) < 0.0
        np.logical_and.at(ok, owner[k], ~bad_sample)
        if not certify:
            return ok
        same = k[1:] == k[:-1]
        dt = tau[1:] - tau[:-1]
        c0, c1 = C[:-1], C[1:]
        dip = same & ((c0 + c1) < (V[k[:-1]] * dt + _EPS)[:, None]).any(-1)
        dip &= ok[owner[k[:-1]]]
        if dip.any():
            j = np.flatnonzero(dip)
            good = self._refine(k[j], tau[j], tau[j + 1], c0[j], c1[j], T0, S0, xi, xr, V, modes)
            np.logical_and.at(ok, owner[k[j]], good)
        return ok

    def _one_segment(self, seg: Segment, resolution: float) -> _SegmentSamples:
        """(xi, xr, V as 1-arrays, sample times, sample poses relative to the segment's start
        over the desk and over the sheet) of one segment, cached by identity (the key object is
        kept alive in the cache, so its id is not reused)."""
        key = (id(seg), resolution)
        hit = self._seg_cache.get(key)
        if hit is not None:
            return hit[1]
        W = seg.wheel_speeds[None, :]
        modes = np.array([mode_code(seg.mode)])
        xi, xr = mode_twists(self.robot, W, modes)
        V = self._speed_bound(xi, xr)
        n = max(1, math.ceil(float(V[0]) * seg.duration / resolution))
        tau = np.arange(n + 1) / n * seg.duration
        out: _SegmentSamples = (
            xi,
            xr,
            V,
            tau,
            se2.exp(xi * tau[:, None]),
            se2.exp(xr * tau[:, None]),
            modes,
        )
        if len(self._seg_cache) < 4096:
            self._seg_cache[key] = (seg, out)
        return out

    def _sample(
        self,
        candidates: Sequence[Candidate],
        segs: Sequence[Segment],
        starts_T: FloatArray,
        starts_S: FloatArray,
        resolution: float,
    ) -> tuple[np.ndarray, ...]:
        """Sample every segment of every candidate ``V dt <= resolution`` apart: (owner per
        segment, segment per sample, sample times, desk and sheet poses of the samples, segment
        starts over desk and sheet, twists over desk and sheet and speed bound per segment)."""
        robot = self.robot
        owner = np.repeat(np.arange(len(candidates)), [len(c.segments) for c in candidates])
        W = np.array([s.wheel_speeds for s in segs])
        dur = np.array([s.duration for s in segs])
        first = np.searchsorted(owner, owner)  # index of each segment's first sibling
        modes = np.array([0 if s.mode == "dual" else mode_code(s.mode) for s in segs])
        xi, xr = mode_twists(robot, W, modes)
        T0 = _segmented_chain(starts_T, owner, first, se2.exp(xi * dur[:, None]))
        S0 = _segmented_chain(starts_S, owner, first, se2.exp(xr * dur[:, None]))
        V = self._speed_bound(xi, xr)
        counts = np.maximum(1, np.ceil(V * dur / resolution)).astype(int)
        k = np.repeat(np.arange(len(dur)), counts + 1)
        offsets = np.concatenate([[0], np.cumsum(counts + 1)])[:-1]
        idx = np.arange(k.size) - np.repeat(offsets, counts + 1)
        tau = idx / np.repeat(counts, counts + 1) * dur[k]
        T = se2.compose(T0[k], se2.exp(xi[k] * tau[:, None]))
        S = se2.compose(S0[k], se2.exp(xr[k] * tau[:, None]))
        return owner, k, tau, T, S, T0, S0, xi, xr, V, modes

    def _refine(
        self,
        k: np.ndarray,
        ta: FloatArray,
        tb: FloatArray,
        ca: FloatArray,
        cb: FloatArray,
        T0: FloatArray,
        S0: FloatArray,
        xi: FloatArray,
        xr: FloatArray,
        V: FloatArray,
        modes: np.ndarray,
    ) -> np.ndarray:
        """Bisect doubtful intervals; True where an interval is proved clear."""
        good = np.ones(len(k), dtype=bool)
        # Pending sub-intervals, each tagged with the interval it came from.
        tag = np.arange(len(k))
        kk, a, b, c0, c1 = k, ta, tb, ca, cb
        for _ in range(_REFINE_LEVELS):
            mid = 0.5 * (a + b)
            Tm = se2.compose(T0[kk], se2.exp(xi[kk] * mid[:, None]))
            Sm = se2.compose(S0[kk], se2.exp(xr[kk] * mid[:, None]))
            cm = self._clear(Tm, Sm, mode=modes[kk] if modes.any() else None)
            self.states_checked += len(kk)
            neg = cm.min(-1) < 0.0
            np.logical_and.at(good, tag, ~neg)
            half = 0.5 * (b - a)
            lim = (V[kk] * half + _EPS)[:, None]
            left_bad = ((c0 + cm) < lim).any(-1) & ~neg
            right_bad = ((cm + c1) < lim).any(-1) & ~neg
            alive = good[tag]
            left_bad &= alive
            right_bad &= alive
            if not (left_bad.any() or right_bad.any()):
                return good
            tag = np.concatenate([tag[left_bad], tag[right_bad]])
            kk = np.concatenate([kk[left_bad], kk[right_bad]])
            a, b = (
                np.concatenate([a[left_bad], mid[right_bad]]),
                np.concatenate([mid[left_bad], b[right_bad]]),
            )
            c0, c1 = (
                np.concatenate([c0[left_bad], cm[right_bad]]),
                np.concatenate([cm[left_bad], c1[right_bad]]),
            )
        good[tag] = False
        return good


def _exclusive_cumsum(v: FloatArray, first: np.ndarray) -> FloatArray:
    """Sum of the earlier entries of each entry's group (groups contiguous, ``first`` = start)."""
    c = np.cumsum(v, axis=0) - v
    return np.asarray(c - c[first])


def _segmented_chain(
    X0: FloatArray, owner: np.ndarray, first: np.ndarray, incr: FloatArray
) -> FloatArray:
    """Pose before each increment: ``X0[g] * incr[first] * ... * incr[j - 1]`` for the group
    ``g = owner[j]`` of increment ``j`` (body-frame increments, groups contiguous): (n, 3)."""
    th = X0[owner, 2] + _exclusive_cumsum(incr[:, 2], first)
    c, s = np.cos(th), np.sin(th)
    d = np.stack([c * incr[:, 0] - s * incr[:, 1], s * incr[:, 0] + c * incr[:, 1]], -1)
    xy = X0[owner, :2] + _exclusive_cumsum(d, first)
    return np.concatenate([xy, th[:, None]], -1)
