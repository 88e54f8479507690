"""The sheet by its outline: a rectangle of known size fitted to its edges on the desk plane.

No tag on the sheet: its four edges, lighter inside than the desk outside, are a long edge that
survives blur better than any tag's cells. The procedure, all in the desk frame (metres):

1. A start pose: the prior (the previous frame, the executor's estimate, ``--sheet-prior``, the
   sheet's tags) or, without one or when the fit from it fails, a coarse detection: light
   regions of the image (brighter than their 0.5 m surroundings by ``min_contrast``, which
   removes the lighting gradient), their outer contours mapped through the lens onto the desk
   plane, those whose area fits the sheet's kept, a rectangle of the sheet's size fitted to
   each contour (nearest-side assignment, Huber weights).
2. Edge profiles: every ``step_m`` along each side of the start rectangle (not within
   ``corner_gap_m`` of a corner, where blur rounds the edge), a profile of desk points across
   the side, from outside in, ``reach_m / 2`` either way (``reach_m`` when a coarse start fails
   at that), is projected through the camera model (distortion included) and sampled
   bilinearly. A profile is dropped where any of its points is hidden: behind the
   robot's plate (the ray to the point passes through the plate rectangle at its height, grown
   by ``mask_margin_m`` for the wheels), on a desk tag or its white border, or outside the
   image. On each kept profile the edge is the first place, from outside, where the grey level
   rises past half-way between the desk's level (the outer quarter of the profile) and the
   paper's (the upper quartile of the inner half): the middle of a blurred step is where the
   step is, whatever a symmetric blur's width. Printed ink inside the page does not matter: the
   first rise from the desk is the paper's edge, not a line of text further in.
3. A robust fit: the pose (x, y, theta) minimising the sum of Huber losses of the edge points'
   distances to their side's line, by iteratively reweighted Gauss-Newton (the Huber scale from
   the points' median absolute deviation); then, while the fit still moves the pose, the
   profiles are taken again around the fitted rectangle and fitted again.
4. The test that refuses a wrong fit (null sheet and the reason): enough of the outline must be
   seen (inlier edge points over ``min_coverage`` of the perimeter), with inliers on both a long
   and a short side (x, y and theta determined), most of the visible profiles must agree
   (``min_inlier_fraction``), and the inliers' RMS distance must stay under ``max_rms_m``.
5. Symmetry: a rectangle is the same turned half a turn (a square a quarter turn), so one image
   gives the heading only modulo that. The candidate nearest the prior's heading is reported;
   without a prior the one with its heading in (-pi/2, pi/2] ((-pi/4, pi/4] for a square).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mobipulator import se2
from mobipulator.errors import InvalidValueError, is_finite_number
from mobipulator.perception import _cv
from mobipulator.perception.camera import CameraPose, project
from mobipulator.perception.layout import CameraIntrinsics
from mobipulator.perception.poses import rays_to_plane
from mobipulator.se2 import FloatArray

#: The symmetry field's values: what one image cannot tell apart.
SYMMETRIES = ("half-turn", "quarter-turn")


@dataclass(frozen=True)
class OutlineOptions:
    """How the outline is searched and when a fit is refused (lengths in metres).

    Attributes:
        step_m: spacing of the edge profiles along the outline.
        reach_m: half-length of a profile across the edge when a coarse start is far off
            (the start may be this far off); otherwise ``reach_m / 2``.
        sample_m: spacing of the samples along a profile.
        corner_gap_m: no profile this close to a corner.
        min_contrast: [grey levels] paper minus desk below which a profile shows no edge.
        mask_margin_m: the robot's plate and the desk tags are grown by this before masking.
        inlier_m: an edge point within this of its side is an inlier.
        min_coverage: fraction of the perimeter that inlier profiles must cover.
        min_inlier_fraction: fraction of the visible profiles that must be inliers.
        min_side_points: inliers needed on a long side and on a short side.
        max_rms_m: largest RMS distance of the inliers to the rectangle.
    """

    step_m: float = 0.004
    reach_m: float = 0.016
    sample_m: float = 0.0005
    corner_gap_m: float = 0.012
    min_contrast: float = 20.0
    mask_margin_m: float = 0.015
    inlier_m: float = 0.0015
    min_coverage: float = 0.3
    min_inlier_fraction: float = 0.8
    min_side_points: int = 8
    max_rms_m: float = 0.0008

    def __post_init__(self) -> None:
        for name in (
            "step_m",
            "reach_m",
            "sample_m",
            "min_contrast",
            "inlier_m",
            "max_rms_m",
        ):
            v = getattr(self, name)
            if not is_finite_number(v) or v <= 0:
                raise InvalidValueError(f"outline.{name}", v, "a finite number > 0")
        for name in ("corner_gap_m", "mask_margin_m"):
            v = getattr(self, name)
            if not is_finite_number(v) or v < 0:
                raise InvalidValueError(f"outline.{name}", v, "a finite number >= 0")
        for name in ("min_coverage", "min_inlier_fraction"):
            v = getattr(self, name)
            if not is_finite_number(v) or not 0 < v <= 1:
                raise InvalidValueError(f"outline.{name}", v, "a fraction in (0, 1]")
        if not isinstance(self.min_side_points, int) or self.min_side_points < 2:
            raise InvalidValueError("outline.min_side_points", self.min_side_points, "an int >= 2")


@dataclass(frozen=True)
class Occluder:
    """A rectangle that hides the desk plane behind it: the robot's plate, a desk tag.

    Attributes:
        pose: (3,) [m, m, rad] the rectangle's centre and angle in the desk frame.
        size: (2,) [m] its side lengths along its own x and y.
        height: [m] above the desk (the plate hides what the rays through it would reach).
    """

    pose: FloatArray
    size: FloatArray
    height: float = 0.0


@dataclass(frozen=True)
class OutlineFit:
    """The outline fit of one frame.

    Attributes:
        pose: (3,) [m, m, rad] T_desk_sheet, or None when the fit was refused.
        reason: why it was refused, or None.
        symmetry: ``"half-turn"`` or ``"quarter-turn"`` (a square): the heading is known
            only modulo it.
        rms_m: [m] RMS distance of the inlier edge points to the fitted rectangle.
        std_m, std_rad: standard errors of the position and the heading from the fit.
        coverage: fraction of the perimeter covered by inlier profiles.
        inlier_fraction: inliers over the visible profiles.
        edge_points: (N, 2) [m] the inlier edge points on the desk plane (for drawing).
    """

    pose: FloatArray | None
    reason: str | None
    symmetry: str
    rms_m: float | None = None
    std_m: float | None = None
    std_rad: float | None = None
    coverage: float = 0.0
    inlier_fraction: float = 0.0
    edge_points: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))


def symmetry_of(sheet_size: FloatArray) -> str:
    """``"quarter-turn"`` for a square (sides within 0.1 % of each other), else ``"half-turn"``."""
    a, b = (float(v) for v in sheet_size)
    return "quarter-turn" if abs(a - b) <= 1e-3 * max(a, b) else "half-turn"


def choose_heading(theta: float, symmetry: str, prior_theta: float | None) -> float:
    """The heading among ``theta`` and its symmetric twins nearest ``prior_theta`` [rad], or
    without a prior the one in (-pi/2, pi/2] ((-pi/4, pi/4] for ``"quarter-turn"``)."""
    period = math.pi / 2 if symmetry == "quarter-turn" else math.pi
    if prior_theta is None:
        # the twin in (-period/2, period/2]
        k = math.ceil((theta - period / 2) / period)
        out = theta - k * period
    else:
        d = float(se2.wrap_angle(theta - prior_theta))
        out = prior_theta + (d - period * round(d / period))
    return float(se2.wrap_angle(out))


class OutlineFitter:
    """Fits the sheet's rectangle in frames of one camera set-up.

    Args:
        sheet_size: (2,) [m] the sheet's side lengths along its x and y.
        options: see :class:`OutlineOptions`.
        desk_region: (P, 2) [m] the desk's outline (a convex polygon, desk frame): the coarse
            detection compares with the desk's level inside it only. None: the whole image.
    """

    def __init__(
        self,
        sheet_size: FloatArray,
        options: OutlineOptions | None = None,
        desk_region: FloatArray | None = None,
    ) -> None:
        self.size = np.asarray(sheet_size, dtype=float)
        self.desk_region = None if desk_region is None else np.asarray(desk_region, dtype=float)
        self.options = options or OutlineOptions()
        self.symmetry = symmetry_of(self.size)

    # --- the whole fit ----------------------------------------------------------------------

    def fit(
        self,
        gray: np.ndarray,
        intrinsics: CameraIntrinsics,
        camera: CameraPose,
        occluders: tuple[Occluder, ...] = (),
        prior: FloatArray | None = None,
    ) -> OutlineFit:
        """The sheet's pose from a grey image (uint8) seen by a camera of known pose.

        Args:
            prior: (3,) [m, m, rad] where the sheet probably is: the start of the search and
                the heading the symmetric candidates are chosen by. None: coarse detection,
                heading in (-pi/2, pi/2].
        """
        img = np.asarray(gray)
        prior_theta = None if prior is None else float(prior[2])
        tried: list[OutlineFit] = []
        if prior is not None:
            fit = self._refine(
                img,
                intrinsics,
                camera,
                occluders,
                np.asarray(prior, float),
                0.5 * self.options.reach_m,
            )
            if fit.pose is not None:
                return self._named(fit, prior_theta)
            tried.append(fit)
        starts, why = self.coarse_starts(img, intrinsics, camera, occluders)
        for start in starts:
            # the coarse rectangle is mostly within a few mm: short profiles first (half the
            # samples), the full reach only when they fail
            fit = self._refine(
                img, intrinsics, camera, occluders, start, 0.5 * self.options.reach_m
            )
            if fit.pose is None:
                fit = self._refine(img, intrinsics, camera, occluders, start, self.options.reach_m)
            if fit.pose is not None:
                if prior is not None or len(starts) == 1:
                    return self._named(fit, prior_theta)
                tried.insert(0, fit)
            else:
                tried.append(fit)
        good = [f for f in tried if f.pose is not None]
        if good:
            best = max(good, key=lambda f: f.coverage * f.inlier_fraction)
            return self._named(best, prior_theta)
        if tried:
            return tried[0]
        return OutlineFit(None, f"sheet outline: {why}", self.symmetry)

    def _named(self, fit: OutlineFit, prior_theta: float | None) -> OutlineFit:
        assert fit.pose is not None  # only called on accepted fits
        pose = fit.pose.copy()
        pose[2] = choose_heading(float(pose[2]), self.symmetry, prior_theta)
        return OutlineFit(
            pose,
            None,
            self.symmetry,
            fit.rms_m,
            fit.std_m,
            fit.std_rad,
            fit.coverage,
            fit.inlier_fraction,
            fit.edge_points,
        )

    # --- coarse detection -------------------------------------------------------------------

    def coarse_starts(
        self,
        gray: np.ndarray,
        intrinsics: CameraIntrinsics,
        camera: CameraPose,
        occluders: tuple[Occluder, ...] = (),
    ) -> tuple[list[FloatArray], str]:
        """Start poses from the light regions of the sheet's area (largest first), and what
        was found when there is none.

        The light regions are found at a quarter of the resolution (:meth:`_light_mask`);
        each outer contour is mapped onto the desk plane; those whose hull covers 0.3 to 2
        times the sheet's area give a start (:meth:`_region_start`). A start is
        (3,) [m, m, rad] T_desk_sheet.
        """
        cv2 = _cv.cv2()
        scale = _COARSE_SCALE
        m_per_px = abs(float(camera.center_desk[2])) / intrinsics.focal_px * scale
        binary = self._light_mask(gray, intrinsics, camera, occluders, m_per_px)
        area = float(self.size[0] * self.size[1])
        min_px = 0.25 * area / (m_per_px * m_per_px)
        found = []
        largest = 0.0
        sized = 0  # regions of about the sheet's area
        for c in _outer_contours(binary):
            # hull areas: the robot's plate cut out of a printed page's light margin leaves a
            # thin open ring, whose own area is small
            if len(c) < 8 or cv2.contourArea(cv2.convexHull(c)) < min_px:
                continue
            region = _contour_on_desk(c, intrinsics, camera)
            if region is None:
                continue
            px, on_desk, ok = region
            a = float(cv2.contourArea(cv2.convexHull(on_desk[ok].astype(np.float32))))
            largest = max(largest, a)
            if not 0.3 * area <= a <= 2.0 * area:
                continue
            sized += 1
            start = self._region_start(px, on_desk, ok, gray.shape, camera, occluders)
            if start is not None:
                found.append((a, start))
        found.sort(key=lambda t: -t[0])
        if found:
            return [s for _, s in found], ""
        return [], self._no_start_reason(largest, sized, area)

    def _light_mask(
        self,
        gray: np.ndarray,
        intrinsics: CameraIntrinsics,
        camera: CameraPose,
        occluders: tuple[Occluder, ...],
        m_per_px: float,
    ) -> np.ndarray:
        """(h / 4, w / 4) uint8 1 where the image, reduced :data:`_COARSE_SCALE` times, is
        lighter than the desk around it by 0.75 ``min_contrast``, with the ``occluders`` cut
        out; ``m_per_px`` [m] is a reduced pixel's size on the desk."""
        cv2 = _cv.cv2()
        opts = self.options
        scale = _COARSE_SCALE
        # the brightest pixel of every 4 x 4 block: white paper between lines of print, or in a
        # thin margin, keeps a printed page light at a quarter of the resolution
        light = cv2.dilate(gray, np.ones((scale, scale), np.uint8))
        small = np.ascontiguousarray(light[scale // 2 :: scale, scale // 2 :: scale])
        # The desk's level around each place (a 0.5 m box, wider than the sheet, averaged over
        # the desk only: the floor around it would make the desk's rim look light); what lies
        # 0.75 min_contrast above it is light. No lighting model is needed: the local level
        # follows a lighting gradient.
        box = int(np.clip(0.5 / m_per_px, 9, max(small.shape)))
        desk = self._desk_mask(small.shape, scale, intrinsics, camera)
        img = small.astype(np.float32)
        num = cv2.blur(img * desk, (box, box))
        den = cv2.blur(desk, (box, box))
        level = num / np.maximum(den, 1e-3)
        binary = ((img > level + 0.75 * opts.min_contrast) & (desk > 0)).astype(np.uint8)
        # the plate and the desk tags (their white borders) are not the sheet: cut them out
        for occ in occluders:
            corners = _rect_corners(occ, opts.mask_margin_m)
            cam = camera.to_cam(np.column_stack([corners, np.full(4, occ.height)]))
            if np.all(cam[:, 2] > 0):
                px = (project(intrinsics, cam) - scale // 2) / scale
                cv2.fillConvexPoly(binary, np.round(px).astype(np.int32), 0)
        return binary

    def _region_start(
        self,
        px: FloatArray,
        on_desk: FloatArray,
        ok: np.ndarray,
        shape: tuple[int, ...],
        camera: CameraPose,
        occluders: tuple[Occluder, ...],
    ) -> FloatArray | None:
        """The sheet's rectangle (:meth:`_coarse_rectangle`) fitted to a light region's
        contour: ``px`` (N, 2) [px] in an image of ``shape``, ``on_desk`` (N, 2) [m] on the
        desk plane (``ok`` where finite); only the points neither hidden by an occluder nor
        near the image's border count. None when fewer than 8 remain or the fit fails."""
        h, w = shape[:2]
        scale = _COARSE_SCALE
        margin = 1.5 * self.options.mask_margin_m
        visible = ok & ~self._hidden(on_desk, camera, occluders, margin)
        edge = (px[:, 0] > 2 * scale) & (px[:, 0] < w - 2 * scale)
        edge &= (px[:, 1] > 2 * scale) & (px[:, 1] < h - 2 * scale)
        pts = on_desk[visible & edge]
        if len(pts) < 8:
            return None
        return self._coarse_rectangle(pts)

    def _no_start_reason(self, largest: float, sized: int, area: float) -> str:
        """Why no start was found: the ``largest`` light region's area [m^2] on the desk,
        the count of those of about the sheet's ``area`` [m^2] (``sized``)."""
        if largest == 0.0:
            return (
                f"no region lighter than the desk by {0.75 * self.options.min_contrast:.0f} "
                "grey levels (no contrast: a light desk, or the sheet not in view)"
            )
        if sized:
            return (
                f"{sized} light region(s) of about the sheet's area, none with straight sides "
                "that fit its rectangle"
            )
        return (
            f"no light region of the sheet's area {area * 1e4:.0f} cm^2 (largest "
            f"{largest * 1e4:.0f} cm^2)"
        )

    def _desk_mask(
        self,
        shape: tuple[int, ...],
        scale: int,
        intrinsics: CameraIntrinsics,
        camera: CameraPose,
    ) -> np.ndarray:
        """(h, w) float32 1 where the desk region (``desk_region``) is seen in the image
        reduced ``scale`` times, 0 elsewhere; all ones without a region."""
        cv2 = _cv.cv2()
        if self.desk_region is None:
            return np.ones(shape[:2], dtype=np.float32)
        poly = np.asarray(self.desk_region, dtype=float)
        # the outline densely, so that the lens distortion bends it as it does the desk's edge
        t = np.linspace(0.0, 1.0, 16, endpoint=False)
        ends = np.roll(poly, -1, axis=0)
        dense = (poly[:, None, :] + t[None, :, None] * (ends - poly)[:, None, :]).reshape(-1, 2)
        cam = camera.to_cam(np.column_stack([dense, np.zeros(len(dense))]))
        if np.any(cam[:, 2] <= 0):
            return np.ones(shape[:2], dtype=np.float32)
        px = (project(intrinsics, cam) - scale // 2) / scale
        mask = np.zeros(shape[:2], dtype=np.uint8)
        cv2.fillPoly(mask, [np.round(px).astype(np.int32).reshape(-1, 1, 2)], 1)
        return mask.astype(np.float32)

    def _coarse_rectangle(self, pts: FloatArray) -> FloatArray | None:
        """The sheet's rectangle from a light region's outline (desk points, a few mm apart,
        in order along it), by voting, so that what touches the sheet (a light object, the
        cut of the robot's plate) or hides a corner does not move it.

        The outline's main direction (mod a quarter turn) is the weighted circular mean of its
        tangents' directions near their histogram's peak. Then, for each way the sheet's long
        side can lie along it, each outline point on a side (tangent along the main direction
        or across it) votes for the sheet centre's coordinate across that side: its own plus
        half the sheet's width toward the inside. The hypothesis with most votes at its peaks
        wins; a few robust nearest-side fits polish it.
        """
        t = np.roll(pts, -3, axis=0) - np.roll(pts, 3, axis=0)
        length = np.linalg.norm(t, axis=1)
        ok = length > 1e-9
        pts, t, length = pts[ok], t[ok], length[ok]
        if len(pts) < 8:
            return None
        pose = self._voted_rectangle(pts, t, length, _main_direction(t, length))
        if pose is None:
            return None
        for _ in range(3):
            sides = self._nearest_side(pts, pose)
            near_side = np.abs(self._side_distance(pts, pose, sides)) < 0.01
            if near_side.sum() < 8:
                break
            pose, _, _ = self._irls(
                pts[near_side], sides[near_side], pose, iterations=3, min_sigma=0.003
            )
        return pose

    def _voted_rectangle(
        self, pts: FloatArray, t: FloatArray, length: FloatArray, theta0: float
    ) -> FloatArray | None:
        """The sheet's pose (3,) [m, m, rad] by voting (see :meth:`_coarse_rectangle`): the
        outline points ``pts`` (N, 2) [m] with their tangents ``t`` (N, 2) of ``length`` (N,)
        [m], the main direction ``theta0`` [rad]; None when neither way of laying the sheet
        along it gets votes on both pairs of sides."""
        # the inside is to the left of the tangent on a counter-clockwise outline
        x, y = pts[:, 0], pts[:, 1]
        ccw = float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)) > 0
        n_in = np.column_stack([-t[:, 1], t[:, 0]]) / length[:, None]
        if not ccw:
            n_in = -n_in
        u = np.array([math.cos(theta0), math.sin(theta0)])
        v = np.array([-u[1], u[0]])
        pu, pv = pts @ u, pts @ v
        nu, nv = n_in @ u, n_in @ v
        on_u, on_v = np.abs(nv) > 0.9, np.abs(nu) > 0.9  # sides along u, sides along v
        best: tuple[int, FloatArray] | None = None
        for theta, (half_u, half_v) in (
            (theta0, 0.5 * self.size),
            (theta0 + math.pi / 2, 0.5 * self.size[::-1]),
        ):
            cv_ = _vote(pv[on_u] + np.sign(nv[on_u]) * half_v)
            cu_ = _vote(pu[on_v] + np.sign(nu[on_v]) * half_u)
            if cv_ is None or cu_ is None:
                continue
            score = cv_[1] + cu_[1]
            if best is None or score > best[0]:
                best = (score, np.array([*(cu_[0] * u + cv_[0] * v), theta]))
        return None if best is None else best[1]

    def _side_distance(self, pts: FloatArray, pose: FloatArray, sides: np.ndarray) -> FloatArray:
        local = _to_local(pose, pts)
        half = 0.5 * self.size
        coord = np.where(sides % 2 == 0, local[:, 0], local[:, 1])
        sign = np.where(sides < 2, 1.0, -1.0)
        return np.asarray(sign * coord - np.where(sides % 2 == 0, half[0], half[1]))

    def _nearest_side(self, pts: FloatArray, pose: FloatArray) -> np.ndarray:
        local = _to_local(pose, pts)
        half = 0.5 * self.size
        # distance to each side's line: +x, +y, -x, -y
        d = np.stack(
            [
                np.abs(local[:, 0] - half[0]),
                np.abs(local[:, 1] - half[1]),
                np.abs(local[:, 0] + half[0]),
                np.abs(local[:, 1] + half[1]),
            ],
            axis=1,
        )
        return np.asarray(np.argmin(d, axis=1))

    # --- edge profiles and the fine fit -----------------------------------------------------

    def _refine(
        self,
        gray: np.ndarray,
        intrinsics: CameraIntrinsics,
        camera: CameraPose,
        occluders: tuple[Occluder, ...],
        start: FloatArray,
        reach: float,
    ) -> OutlineFit:
        """Profiles around ``start`` reaching ``reach`` [m] either way, a robust fit; again
        around the fitted pose, reaching ``reach_m / 2``, until a pass at that reach moves
        the pose by less than a quarter of it and 0.02 rad (at most three passes)."""
        opts = self.options
        pose = np.asarray(start, dtype=float)
        fit: OutlineFit | None = None
        for _ in range(3):
            pts, sides, visible = self.edge_points(gray, intrinsics, camera, occluders, pose, reach)
            if len(pts) < 2 * opts.min_side_points:
                return self._refused(
                    f"only {len(pts)} of {visible} visible edge profiles show an edge "
                    f"(paper lighter than the desk by {opts.min_contrast:.0f} grey levels)",
                )
            new, resid, cov = self._irls(pts, sides, pose, iterations=6)
            fit = self._judge(new, pts, sides, resid, cov, visible)
            if fit.pose is None:
                return fit
            moved = float(np.hypot(*(new[:2] - pose[:2])))
            turned = abs(float(se2.wrap_angle(new[2] - pose[2])))
            pose = new
            # Where a profile crosses the edge does not matter, as long as the edge is well
            # inside its reach and the profiles keep clear of the corners: a start a few mm
            # off measures the same edge points.
            if reach <= 0.5 * opts.reach_m and moved < 0.25 * reach and turned < 0.02:
                break
            reach = 0.5 * opts.reach_m
        assert fit is not None
        return fit

    def _refused(self, why: str) -> OutlineFit:
        return OutlineFit(None, f"sheet outline: {why}", self.symmetry)

    def profile_bases(self, pose: FloatArray) -> tuple[FloatArray, FloatArray, np.ndarray]:
        """Where the profiles cross the rectangle of ``pose``: (M, 2) [m] desk points, (M, 2)
        outward normals and (M,) side indices (0: +x, 1: +y, 2: -x, 3: -y of the sheet)."""
        opts = self.options
        half = 0.5 * self.size
        bases, normals, sides = [], [], []
        for k, (n, length, off) in enumerate(
            [
                ((1.0, 0.0), self.size[1], half[0]),
                ((0.0, 1.0), self.size[0], half[1]),
                ((-1.0, 0.0), self.size[1], half[0]),
                ((0.0, -1.0), self.size[0], half[1]),
            ]
        ):
            usable = length - 2 * opts.corner_gap_m
            count = max(2, int(usable / opts.step_m) + 1)
            t = np.linspace(-usable / 2, usable / 2, count)
            nv = np.array(n)
            along = np.array([-nv[1], nv[0]])
            bases.append(nv * off + t[:, None] * along)
            normals.append(np.repeat(nv[None, :], count, axis=0))
            sides.append(np.full(count, k))
        R = se2.rotation(float(pose[2]))
        b = np.concatenate(bases) @ R.T + pose[:2]
        nn = np.concatenate(normals) @ R.T
        return b, nn, np.concatenate(sides)

    def edge_points(
        self,
        gray: np.ndarray,
        intrinsics: CameraIntrinsics,
        camera: CameraPose,
        occluders: tuple[Occluder, ...],
        pose: FloatArray,
        reach: float,
    ) -> tuple[FloatArray, np.ndarray, int]:
        """The edge points (N, 2) [m] found on the profiles across the rectangle of ``pose``,
        their side indices (N,), and how many profiles were visible (not hidden, in the image).

        Each profile runs ``reach`` [m] either way across its side (:meth:`profile_bases`);
        the visible ones (:meth:`_visible_profiles`) are sampled (:func:`_sample_profiles`)
        and the edge located on each (:meth:`_edges_on_profiles`)."""
        opts = self.options
        base, normal, side = self.profile_bases(pose)
        k = round(2 * reach / opts.sample_m) + 1
        offsets = np.linspace(reach, -reach, k)  # outside (desk) first
        px, ok_profile = self._visible_profiles(
            gray.shape, intrinsics, camera, occluders, base, normal, offsets
        )
        visible = int(ok_profile.sum())
        if visible == 0:
            return np.zeros((0, 2)), np.zeros(0, dtype=int), 0
        prof = _sample_profiles(gray, px)  # (V, K), from the desk into the sheet
        s, good = self._edges_on_profiles(prof, offsets)
        b, n = base[ok_profile], normal[ok_profile]
        edge = b + s[:, None] * n
        return edge[good], side[ok_profile][good], visible

    def _visible_profiles(
        self,
        shape: tuple[int, ...],
        intrinsics: CameraIntrinsics,
        camera: CameraPose,
        occluders: tuple[Occluder, ...],
        base: FloatArray,
        normal: FloatArray,
        offsets: FloatArray,
    ) -> tuple[FloatArray, np.ndarray]:
        """The profiles through ``base`` (M, 2) [m] along ``normal`` (M, 2) at ``offsets``
        (K,) [m] that lie wholly in an image of ``shape`` and are hidden nowhere: their pixels
        (V, K, 2) [px] and which of the M they are (M,) bool."""
        opts = self.options
        k = len(offsets)
        pts = base[:, None, :] + offsets[None, :, None] * normal[:, None, :]  # (M, K, 2)
        flat = pts.reshape(-1, 2)
        px = project(intrinsics, camera.to_cam(np.column_stack([flat, np.zeros(len(flat))])))
        h, w = shape[:2]
        inside = (px[:, 0] >= 1) & (px[:, 0] <= w - 2) & (px[:, 1] >= 1) & (px[:, 1] <= h - 2)
        inside &= np.all(np.isfinite(px), axis=1)
        # hidden profiles: every 2 mm along them is enough (the masks are grown by more)
        every = max(1, round(0.002 / opts.sample_m))
        coarse = pts[:, ::every].reshape(-1, 2)
        hidden = self._hidden(coarse, camera, occluders, opts.mask_margin_m)
        ok_profile = np.all(inside.reshape(-1, k), axis=1)
        ok_profile &= ~np.any(hidden.reshape(len(pts), -1), axis=1)
        return px.reshape(-1, k, 2)[ok_profile], ok_profile

    def _edges_on_profiles(
        self, prof: FloatArray, offsets: FloatArray
    ) -> tuple[FloatArray, np.ndarray]:
        """Where each profile of ``prof`` (V, K) (grey levels at ``offsets`` (K,) [m], from
        the desk in) first rises past half-way between the desk's level and the paper's:
        the edge's outward offset (V,) [m] (linear between samples), and whether the profile
        shows an edge (a contrast of ``min_contrast`` and a rise after its first sample)."""
        opts = self.options
        k = len(offsets)
        quarter = max(2, k // 4)
        outer = np.median(prof[:, :quarter], axis=1)
        half = prof[:, k // 2 :]
        inner = np.partition(half, (3 * half.shape[1]) // 4, axis=1)[:, (3 * half.shape[1]) // 4]
        mid = 0.5 * (outer + inner)
        first = np.argmax(prof >= mid[:, None], axis=1)
        # The paper's level is taken again right inside that first rise, as the brightest
        # value within `window` of it: ink parallel to the edge a few mm in (a frame, a line
        # of text) must not darken the level the middle of the step is measured against.
        window = max(2, round(0.006 / opts.sample_m))
        idx = np.clip(first[:, None] + np.arange(window)[None, :], 0, k - 1)
        inner = np.maximum(np.take_along_axis(prof, idx, axis=1).max(axis=1), mid)
        mid = 0.5 * (outer + inner)
        first = np.argmax(prof >= mid[:, None], axis=1)
        good = (inner - outer >= opts.min_contrast) & (first > 0)
        i = np.clip(first, 1, k - 1)
        rows = np.arange(len(prof))
        p0, p1 = prof[rows, i - 1], prof[rows, i]
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.clip(np.where(p1 > p0, (mid - p0) / (p1 - p0), 0.5), 0.0, 1.0)
        return offsets[i - 1] + frac * (offsets[1] - offsets[0]), good

    def _hidden(
        self,
        points: FloatArray,
        camera: CameraPose,
        occluders: tuple[Occluder, ...],
        margin: float,
    ) -> np.ndarray:
        """(N,) True where desk-plane points (N, 2) are hidden by an occluder (grown by
        ``margin``): the ray from the camera to the point passes through it."""
        out = np.zeros(len(points), dtype=bool)
        if len(points) == 0:
            return out
        c = camera.center_desk
        lo, hi = points.min(axis=0), points.max(axis=0)
        for occ in occluders:
            # far from every point (seen through its height's parallax, at most 2x): skip
            r = 2.0 * (0.5 * float(np.hypot(*occ.size)) + margin)
            if np.any(np.asarray(occ.pose[:2]) < lo - r) or np.any(
                np.asarray(occ.pose[:2]) > hi + r
            ):
                continue
            # where the ray camera -> point crosses the occluder's plane
            f = (c[2] - occ.height) / c[2]
            q = c[:2] + (points - c[:2]) * f
            local = _to_local(np.asarray(occ.pose, float), q)
            half = 0.5 * np.asarray(occ.size, float) + margin
            out |= (np.abs(local[:, 0]) <= half[0]) & (np.abs(local[:, 1]) <= half[1])
        return out

    def _irls(
        self,
        pts: FloatArray,
        sides: np.ndarray,
        pose: FloatArray,
        iterations: int,
        min_sigma: float = 2e-4,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Huber-weighted Gauss-Newton of the point-to-side distances (the Huber scale 1.345
        times the residuals' robust standard deviation, at least ``min_sigma`` [m]); returns
        the pose, the residuals (N,) [m] and the (3, 3) covariance of the pose (from the
        inliers' scatter)."""
        n0 = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])[sides]
        half = 0.5 * self.size
        h = np.where(sides % 2 == 0, half[0], half[1])
        x = np.asarray(pose, dtype=float).copy()
        r, J = _side_residuals(pts, n0, h, x)
        for _ in range(iterations):
            mad = float(np.median(np.abs(r - np.median(r))))
            k = 1.345 * max(1.4826 * mad, min_sigma)
            a = np.abs(r)
            w = np.where(a <= k, 1.0, k / np.maximum(a, 1e-12))
            JW = J * w[:, None]
            try:
                step = np.linalg.solve(JW.T @ J + 1e-12 * np.eye(3), -JW.T @ r)
            except np.linalg.LinAlgError:
                break
            x = x + step
            r, J = _side_residuals(pts, n0, h, x)
            if np.abs(step).max() < 1e-7:
                break
        cov = np.full((3, 3), np.inf)
        inl = np.abs(r) <= self.options.inlier_m
        if inl.sum() >= 3:
            s2 = float(np.mean(r[inl] ** 2))
            try:
                cov = s2 * np.linalg.inv(J[inl].T @ J[inl])
            except np.linalg.LinAlgError:
                pass
        return x, r, cov

    def _judge(
        self,
        pose: FloatArray,
        pts: FloatArray,
        sides: np.ndarray,
        resid: FloatArray,
        cov: FloatArray,
        visible: int,
    ) -> OutlineFit:
        opts = self.options
        inl = np.abs(resid) <= opts.inlier_m
        count = int(inl.sum())
        perimeter = 2.0 * float(self.size.sum())
        coverage = count * opts.step_m / perimeter
        fraction = count / max(visible, 1)
        x_sides = int(np.sum(inl & (sides % 2 == 0)))  # the sides across the sheet's x axis
        y_sides = int(np.sum(inl & (sides % 2 == 1)))
        rms = float(math.sqrt(np.mean(resid[inl] ** 2))) if count else math.inf
        if coverage < opts.min_coverage:
            why = (
                f"only {coverage:.0%} of the outline seen (need {opts.min_coverage:.0%}: the "
                "sheet mostly hidden or out of the image)"
            )
        elif min(x_sides, y_sides) < opts.min_side_points:
            why = (
                f"edge points on one pair of sides only ({x_sides} and {y_sides}; need "
                f"{opts.min_side_points} on each): the position along them is unknown"
            )
        elif fraction < opts.min_inlier_fraction:
            why = (
                f"only {fraction:.0%} of the visible edge profiles fit the rectangle (need "
                f"{opts.min_inlier_fraction:.0%}: another light shape, ink or blur along the "
                "edge, or a wrong sheet_size)"
            )
        elif rms > opts.max_rms_m:
            why = (
                f"edge points {rms * 1000:.2f} mm RMS off the rectangle "
                f"(> {opts.max_rms_m * 1000:.2f} mm)"
            )
        else:
            std_m = float(math.sqrt(max(cov[0, 0] + cov[1, 1], 0.0)))
            std_rad = float(math.sqrt(max(cov[2, 2], 0.0)))
            return OutlineFit(
                pose, None, self.symmetry, rms, std_m, std_rad, coverage, fraction, pts[inl]
            )
        return OutlineFit(
            None, f"sheet outline: {why}", self.symmetry, rms, None, None, coverage, fraction
        )


#: The coarse detection works on the image reduced this many times (the brightest pixel of each
#: block kept).
_COARSE_SCALE = 4


def _sample_profiles(gray: np.ndarray, px: FloatArray) -> FloatArray:
    """Grey levels (V, K) of ``gray`` at the pixels ``px`` (V, K, 2) [px], bilinearly; only
    the region the profiles cover is copied to float."""
    cv2 = _cv.cv2()
    lo = np.floor(px.reshape(-1, 2).min(axis=0)).astype(int)
    hi = np.ceil(px.reshape(-1, 2).max(axis=0)).astype(int) + 1
    roi = np.asarray(gray[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1], dtype=np.float32)
    map_x = np.ascontiguousarray((px[..., 0] - lo[0]).astype(np.float32))
    map_y = np.ascontiguousarray((px[..., 1] - lo[1]).astype(np.float32))
    prof = cv2.remap(roi, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return np.asarray(prof, dtype=float)


def _main_direction(t: FloatArray, length: FloatArray) -> float:
    """An outline's main direction [rad] modulo a quarter turn, from its tangents ``t`` (N, 2)
    of ``length`` (N,) [m]: the length-weighted circular mean of the tangents' directions
    within 0.07 rad of their histogram's peak."""
    ang = np.mod(np.arctan2(t[:, 1], t[:, 0]), math.pi / 2)
    hist, edges = np.histogram(ang, bins=45, range=(0.0, math.pi / 2), weights=length)
    hist = hist + np.roll(hist, 1) + np.roll(hist, -1)  # a direction on a bin's border
    k = int(np.argmax(hist))
    peak = 0.5 * (edges[k] + edges[k + 1])
    near = np.abs(np.mod(ang - peak + math.pi / 4, math.pi / 2) - math.pi / 4) < 0.07
    w = length[near]
    return (
        math.atan2(
            float(np.sum(w * np.sin(4 * ang[near]))), float(np.sum(w * np.cos(4 * ang[near])))
        )
        / 4
    )


def _outer_contours(binary: np.ndarray) -> tuple[np.ndarray, ...]:
    """Every component's outer boundary in ``binary``, also of those lying in another's hole
    (the sheet inside the light rim of a desk seen against a dark floor)."""
    cv2 = _cv.cv2()
    contours, hierarchy = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    if hierarchy is None:
        return ()
    return tuple(c for c, hh in zip(contours, hierarchy[0], strict=True) if hh[3] < 0)


def _contour_on_desk(
    contour: np.ndarray, intrinsics: CameraIntrinsics, camera: CameraPose
) -> tuple[FloatArray, FloatArray, np.ndarray] | None:
    """A contour of the reduced image in full-image pixels (N, 2) [px] and on the desk plane
    (N, 2) [m], with where the latter is finite; None when fewer than 8 of its points reach
    the plane."""
    scale = _COARSE_SCALE
    px = contour.reshape(-1, 2).astype(float) * scale + scale // 2
    on_desk = rays_to_plane(intrinsics, camera, px, 0.0)
    ok = np.all(np.isfinite(on_desk), axis=1)
    if ok.sum() < 8:
        return None
    return px, on_desk, ok


def _side_residuals(
    pts: FloatArray, n0: FloatArray, h: FloatArray, pose: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Signed distances (N,) [m] of points to their sides' lines, outward positive, for the
    rectangle at ``pose``: ``r = (R n0) . (p - c) - h``, with the Jacobian (N, 3) in (x, y,
    theta): ``dr/dc = -R n0``, ``dr/dtheta = (R n0)_perp . (p - c)``."""
    n = n0 @ se2.rotation(float(pose[2])).T
    d = pts - pose[:2]
    r = np.sum(n * d, axis=1) - h
    J = np.column_stack([-n[:, 0], -n[:, 1], n[:, 0] * d[:, 1] - n[:, 1] * d[:, 0]])
    return r, J


def _vote(values: FloatArray, bin_m: float = 0.003) -> tuple[float, int] | None:
    """The peak of 1-D votes [m]: the mean of the votes within 1.5 bins of the fullest
    3-bin window's centre, and how many they are; None without votes."""
    if len(values) == 0:
        return None
    lo = float(values.min()) - bin_m
    n = max(3, math.ceil((float(values.max()) + bin_m - lo) / bin_m))
    hist, edges = np.histogram(values, bins=n, range=(lo, lo + n * bin_m))
    window = hist + np.roll(hist, 1) + np.roll(hist, -1)
    k = int(np.argmax(window))
    centre = 0.5 * (edges[k] + edges[k + 1])
    sel = np.abs(values - centre) <= 1.5 * bin_m
    return float(np.mean(values[sel])), int(sel.sum())


def _rect_corners(occ: Occluder, margin: float) -> FloatArray:
    """(4, 2) [m] the corners of an occluder grown by ``margin``, desk frame."""
    hx, hy = 0.5 * np.asarray(occ.size, dtype=float) + margin
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    return local @ se2.rotation(float(occ.pose[2])).T + np.asarray(occ.pose[:2], dtype=float)


def _to_local(pose: FloatArray, points: FloatArray) -> FloatArray:
    """(N, 2) desk points in the frame of ``pose``."""
    c, s = math.cos(float(pose[2])), math.sin(float(pose[2]))
    d = np.asarray(points, dtype=float) - np.asarray(pose[:2], dtype=float)
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])
