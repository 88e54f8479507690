"""One image in, the robot's and the sheet's poses out (or null and the reason).

Steps: detect the tags; keep those the layout knows (an id seen twice is dropped: it is not known
which one is real); camera pose from all desk tags (or focal length and pose together when the
layout has no camera matrix); refuse everything when fewer than ``min_desk_tags`` desk tags are
seen or their reprojection error exceeds ``max_reprojection_px`` (the layout does not describe
this desk); then the robot from its tag at its height and the sheet from all its tags, and, when
the layout tracks it by its outline (no sheet tags, or ``[scene] sheet_outline = true``), by
the rectangle fitted to its edges (:mod:`mobipulator.perception.sheet_outline`), with the
robot's plate and the desk tags masked. The outline's heading is known only modulo the
rectangle's symmetry (``sheet_symmetry``); the candidate nearest a prior is reported: the
sheet's tags when they are seen, else the ``sheet_prior`` given to :meth:`Tracker.track`, else
the tracker's ``prior_source`` (the executor's estimate), else the previous frame's sheet.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.errors import InvalidValueError, check_numbers
from mobipulator.perception import poses
from mobipulator.perception.camera import CameraPose
from mobipulator.perception.detect import Detection, Detector, make_detector, to_gray
from mobipulator.perception.layout import CameraIntrinsics, Layout, TagSpec
from mobipulator.perception.sheet_outline import Occluder, OutlineFit, OutlineFitter, OutlineOptions
from mobipulator.se2 import FloatArray


@dataclass(frozen=True)
class TrackOptions:
    """How strict the tracker is.

    Attributes:
        detector: ``"opencv"`` (cv2.aruco.ArucoDetector) or ``"apriltag"`` (pupil-apriltags).
        min_desk_tags: fewest desk tags that fix the camera pose (2: eight corners on the plane).
        max_reprojection_px: [px] RMS reprojection error of the desk corners above which the
            desk tags disagree with the layout and no pose is reported.
        max_host_residual: [m] RMS distance between the sheet's (or robot's) seen corners and its
            fitted layout above which that pose is refused (a tag moved, a wrong size).
        outline: how the sheet's outline is fitted (layouts that track it).
        max_disagreement_m, max_disagreement_rad: when the sheet's tags and its outline both
            give a pose and they differ by more, the tags' pose is kept alone (and the reason
            says so); otherwise the two are averaged by their standard errors.
    """

    detector: str = "opencv"
    min_desk_tags: int = 2
    max_reprojection_px: float = 2.0
    max_host_residual: float = 0.003
    outline: OutlineOptions = field(default_factory=OutlineOptions)
    max_disagreement_m: float = 0.003
    max_disagreement_rad: float = math.radians(1.0)

    def __post_init__(self) -> None:
        if not isinstance(self.min_desk_tags, int) or self.min_desk_tags < 1:
            raise InvalidValueError("min_desk_tags", self.min_desk_tags, "an integer >= 1")
        names = ("max_reprojection_px", "max_host_residual")
        check_numbers(self, (*names, "max_disagreement_m", "max_disagreement_rad"), positive=True)


@dataclass(frozen=True)
class TrackResult:
    """What one image showed.

    Attributes:
        robot: (3,) [m, m, rad] T_desk_robot, or None when it could not be measured.
        sheet: (3,) [m, m, rad] T_desk_sheet, or None.
        markers: every tag detected, layout's or not.
        reprojection_px: [px] RMS reprojection error of the desk corners under the fitted
            camera, or None without a camera pose.
        reason: why a pose is missing (``"; "``-joined), or None when both were measured.
        camera_pose: the fitted camera pose, or None.
        intrinsics: the intrinsics used (the layout's, or estimated), or None.
        focal_estimated: True when the focal length was estimated from this image.
        time: [s] the frame's time, when known.
        seen: the layout's tag ids detected, by role (``desk``, ``robot``, ``sheet``).
        sheet_source: how the sheet was measured: ``"tags"``, ``"outline"``,
            ``"tags+outline"``, or None without a sheet pose.
        sheet_symmetry: what the sheet's heading is known modulo: ``"none"`` (its tags tell
            its heading), ``"half-turn"`` (a rectangle seen by its outline only; the candidate
            nearest the prior, or without one with its heading in (-pi/2, pi/2]) or
            ``"quarter-turn"`` (a square); None without a sheet pose.
        sheet_outline: the outline fit (its inlier edge points, for drawing), when one ran.
    """

    robot: FloatArray | None
    sheet: FloatArray | None
    markers: tuple[Detection, ...]
    reprojection_px: float | None
    reason: str | None
    camera_pose: CameraPose | None = None
    intrinsics: CameraIntrinsics | None = None
    focal_estimated: bool = False
    time: float | None = None
    seen: dict[str, list[int]] = field(default_factory=dict)
    sheet_source: str | None = None
    sheet_symmetry: str | None = None
    sheet_outline: OutlineFit | None = None

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of docs/camera.md."""
        out: dict[str, Any] = {
            "robot": _pose_list(self.robot),
            "sheet": _pose_list(self.sheet),
            "markers": [m.to_dict() for m in self.markers],
            "reprojection_px": None
            if self.reprojection_px is None
            else round(self.reprojection_px, 4),
            "time": self.time,
            "reason": self.reason,
            "seen": self.seen,
            "sheet_source": self.sheet_source,
            "sheet_symmetry": self.sheet_symmetry,
        }
        if self.focal_estimated and self.intrinsics is not None:
            out["focal_px_estimated"] = round(self.intrinsics.focal_px, 2)
        return out


@dataclass(frozen=True)
class TrackedFrame:
    """One camera frame and what the tracker made of it: what a live view of the camera needs
    (the console draws it under the desk, :mod:`mobipulator.perception.desk_view`). The cameras
    of the closed loop hand one to their ``on_tracked`` hook after each frame.

    Attributes:
        time: [s] when the frame was taken, on the camera's clock (monotonic seconds on the
            robot, world seconds in simulation).
        image: the frame as tracked (grey or BGR); not copied: the hook must not change it.
        result: the tracker's result (its ``camera_pose`` and ``intrinsics`` place the frame
            on the desk).
        layout: the tracker's layout (the robot tag's height, the sheet's size).
        latency_s: [s] from the exposure to the moment the poses were available (measured on
            the robot; the ``[sensing]`` latency in simulation).
    """

    time: float
    image: Any
    result: TrackResult
    layout: Layout
    latency_s: float


def _pose_list(T: FloatArray | None) -> list[float] | None:
    if T is None:
        return None
    return [round(float(v), 6) for v in se2.wrap_pose(T)]


class Tracker:
    """Tracks one layout in a stream of images; the detector is built once.

    Args:
        layout: the tags, and the intrinsics unless they are to be estimated per frame.
        options: see :class:`TrackOptions`.

    Attributes:
        prior_source: a function giving where the sheet probably is now ((3,) [m, m, rad] or
            None), asked before each outline fit: the closed loop's estimate.
        previous_sheet: the last sheet pose measured (the next frame's prior otherwise).
    """

    def __init__(self, layout: Layout, options: TrackOptions | None = None) -> None:
        self.layout = layout
        self.options = options or TrackOptions()
        self.detector: Detector = make_detector(self.options.detector, layout.family)
        self.outline: OutlineFitter | None = None
        if layout.tracks_outline:
            self.outline = OutlineFitter(
                layout.scene.sheet_size, self.options.outline, _desk_region(layout)
            )
        self.prior_source: Callable[[], FloatArray | None] | None = None
        self.previous_sheet: FloatArray | None = None

    def track(
        self,
        image: np.ndarray,
        time: float | None = None,
        sheet_prior: FloatArray | None = None,
    ) -> TrackResult:
        """Poses from one image (grey or BGR). ``sheet_prior``: (3,) [m, m, rad] where the
        sheet probably is (it picks the outline's symmetric candidate). Raises
        InvalidValueError for an image whose size is not the layout's camera.size."""
        gray = to_gray(image)
        h, w = gray.shape[:2]
        cam = self.layout.camera
        if cam is not None and tuple(cam.size) != (w, h):
            raise InvalidValueError(
                "image size", [w, h], f"the layout's camera.size {list(cam.size)}"
            )
        markers = tuple(self.detector.detect(gray))
        result = self.solve(markers, (w, h), time, gray, sheet_prior)
        if result.sheet is not None:
            self.previous_sheet = result.sheet
        return result

    def solve(
        self,
        markers: tuple[Detection, ...],
        size: tuple[int, int],
        time: float | None = None,
        gray: np.ndarray | None = None,
        sheet_prior: FloatArray | None = None,
    ) -> TrackResult:
        """Poses from detections already made in an image of ``size`` (width, height) [px];
        the sheet's outline is fitted only when the grey image is given.

        Steps: the layout's tags by role (:func:`_sort_tags`); the camera from the desk tags,
        or everything refused; the robot from its tag (:meth:`_robot_pose`); the sheet from
        its tags and its outline (:meth:`_sheet_pose`). Every missing pose says why.
        """
        layout, opts = self.layout, self.options
        tags = _sort_tags(layout, markers)
        reasons: list[str] = []
        if tags.duplicates:
            reasons.append(f"tags {tags.duplicates} seen more than once (dropped)")

        def refuse(reason: str, **kw: Any) -> TrackResult:
            return TrackResult(
                None,
                None,
                markers,
                kw.get("rms"),
                "; ".join([*reasons, reason]),
                kw.get("pose"),
                kw.get("intr"),
                kw.get("est", False),
                time,
                tags.seen,
            )

        if len(tags.desk) < opts.min_desk_tags:
            return refuse(
                f"{len(tags.desk)} of {len(layout.desk)} desk tags seen, need "
                f"{opts.min_desk_tags} (missing ids {tags.missing_desk})"
            )
        estimated = layout.camera is None
        intr, pose, rms, focal_known = self._camera_pose(tags.desk, size)
        if rms > opts.max_reprojection_px:
            return refuse(
                f"desk tags disagree with the layout: reprojection error {rms:.2f} px > "
                f"{opts.max_reprojection_px} px",
                rms=rms,
                pose=pose,
                intr=intr,
                est=estimated,
            )
        robot_pose = self._robot_pose(intr, pose, tags.robot, focal_known, reasons)
        sheet_pose, source, symmetry, fit = self._sheet_pose(
            intr, pose, tags.sheet, robot_pose, gray, sheet_prior, reasons
        )
        return TrackResult(
            robot_pose,
            sheet_pose,
            markers,
            rms,
            "; ".join(reasons) or None,
            pose,
            intr,
            estimated,
            time,
            tags.seen,
            None if sheet_pose is None else source,
            None if sheet_pose is None else symmetry,
            fit,
        )

    def _camera_pose(
        self, desk: list[tuple[TagSpec, Detection]], size: tuple[int, int]
    ) -> tuple[CameraIntrinsics, CameraPose, float, bool]:
        """The camera from the desk tags' corners in an image of ``size`` (width, height) [px]:
        (intrinsics, pose, RMS reprojection error [px], whether the focal length is known).
        With the layout's intrinsics the focal length is known; without, it is estimated
        (:func:`mobipulator.perception.poses.estimate_focal`) and a face-on view leaves it
        undetermined."""
        points_desk = np.concatenate([_on_desk(t) for t, _ in desk])
        pixels = np.concatenate([d.corners_px for _, d in desk])
        if self.layout.camera is not None:
            intr = self.layout.camera
            pose, rms = poses.camera_pose(intr, points_desk, pixels)
            return intr, pose, rms, True
        return poses.estimate_focal(size, points_desk, pixels)

    def _robot_pose(
        self,
        intr: CameraIntrinsics,
        pose: CameraPose,
        robot: Detection | None,
        focal_known: bool,
        reasons: list[str],
    ) -> FloatArray | None:
        """(3,) [m, m, rad] T_desk_robot from the robot's tag ``robot`` at its height, or None
        with the reason added to ``reasons`` (not seen, the focal length undetermined, the
        tag's rays or its fit refused)."""
        layout = self.layout
        if robot is None:
            reasons.append(f"robot tag {layout.robot.id} not seen")
            return None
        if not focal_known:
            reasons.append(
                "robot: the focal length is not determined by a face-on view of the desk "
                "(the raised tag's parallax needs it); add [camera] matrix (camera calibrate)"
            )
            return None
        return self._host_pose(
            intr, pose, [(layout.robot, robot)], layout.robot.height, "robot", reasons
        )

    def _sheet_pose(
        self,
        intr: CameraIntrinsics,
        pose: CameraPose,
        tags: list[tuple[TagSpec, Detection]],
        robot_pose: FloatArray | None,
        gray: np.ndarray | None,
        sheet_prior: FloatArray | None,
        reasons: list[str],
    ) -> tuple[FloatArray | None, str, str, OutlineFit | None]:
        """The sheet from its ``tags`` and, for a layout that tracks it, its outline in
        ``gray`` (with the robot at ``robot_pose`` masked): (T_desk_sheet (3,) [m, m, rad] or
        None, source, symmetry, the outline fit or None). The sheet's reasons are added to
        ``reasons`` when it has no pose, and only a disagreement when the tags alone gave it."""
        layout = self.layout
        sheet_reasons: list[str] = []
        tags_pose: FloatArray | None = None
        tags_std: tuple[float, float] | None = None
        if layout.sheet and not tags:
            sheet_reasons.append(f"no sheet tag seen (ids {[t.id for t in layout.sheet]})")
        elif tags:
            tags_pose = self._host_pose(intr, pose, tags, 0.0, "sheet", sheet_reasons)
            tags_std = self._tags_std(tags)
        sheet_pose, source, symmetry = tags_pose, "tags", "none"
        fit: OutlineFit | None = None
        if self.outline is not None and gray is not None:
            prior = tags_pose if tags_pose is not None else self._prior(sheet_prior)
            occluders = self._occluders(robot_pose)
            fit = self.outline.fit(gray, intr, pose, occluders, prior)
            if fit.pose is None:
                if fit.reason:
                    sheet_reasons.append(fit.reason)
            elif tags_pose is None:
                sheet_pose, source, symmetry = fit.pose, "outline", fit.symmetry
            else:
                sheet_pose, source = self._combine(tags_pose, tags_std, fit, sheet_reasons)
        elif self.outline is not None:
            sheet_reasons.append("sheet outline: no image given to fit it in")
        if sheet_pose is None:
            reasons.extend(sheet_reasons)
        elif source == "tags":
            reasons.extend(r for r in sheet_reasons if "disagrees" in r)
        return sheet_pose, source, symmetry, fit

    def _prior(self, given: FloatArray | None) -> FloatArray | None:
        if given is not None:
            return np.asarray(given, dtype=float)
        if self.prior_source is not None:
            p = self.prior_source()
            if p is not None:
                return np.asarray(p, dtype=float)
        return self.previous_sheet

    def _occluders(self, robot_pose: FloatArray | None) -> tuple[Occluder, ...]:
        """What hides the desk plane: the robot's plate at its tag's height (when measured)
        and every desk tag with its white border of one cell."""
        layout = self.layout
        cells = layout.family_info.cells
        out = [
            Occluder(
                np.array([*t.center, t.theta]),
                np.full(2, t.size * (cells + 2) / cells),
            )
            for t in layout.desk
        ]
        if robot_pose is not None:
            out.append(Occluder(robot_pose, layout.scene.robot_size, layout.robot.height))
        return tuple(out)

    def _tags_std(self, tags: list[tuple[TagSpec, Detection]]) -> tuple[float, float]:
        """Rough standard errors [m], [rad] of a sheet pose from its tags: a corner's error
        (0.3 mm, about a quarter pixel at 1 m) over the root of the corner count, and over
        the corners' spread for the heading."""
        corners = np.concatenate([t.corners_host() for t, _ in tags])
        spread = float(np.sqrt(np.mean(np.sum((corners - corners.mean(0)) ** 2, axis=1))))
        sigma = 3e-4 / math.sqrt(len(corners))
        return sigma, sigma / max(spread, 1e-3)

    def _combine(
        self,
        tags: FloatArray,
        tags_std: tuple[float, float] | None,
        fit: OutlineFit,
        reasons: list[str],
    ) -> tuple[FloatArray, str]:
        """The sheet from its tags and its outline together (weighted by their standard
        errors), or from the tags alone when the two disagree."""
        assert fit.pose is not None and tags_std is not None
        d = fit.pose - tags
        dp = float(np.hypot(d[0], d[1]))
        da = abs(float(se2.wrap_angle(d[2])))
        o = self.options
        if dp > o.max_disagreement_m or da > o.max_disagreement_rad:
            reasons.append(
                f"sheet outline disagrees with the sheet tags by {dp * 1000:.1f} mm, "
                f"{math.degrees(da):.2f} deg (the tags' pose kept)"
            )
            return tags, "tags"
        # the fit's own standard errors count only the edge noise; floors for what it does not
        # see (the sub-texel placement of the edges, the blur's asymmetry)
        sp = max(fit.std_m or 1e-4, 5e-5)
        sa = max(fit.std_rad or 1e-3, 2e-4)
        wp = tags_std[0] ** -2 / (tags_std[0] ** -2 + sp**-2)
        wa = tags_std[1] ** -2 / (tags_std[1] ** -2 + sa**-2)
        out = np.array(
            [
                tags[0] + (1 - wp) * d[0],
                tags[1] + (1 - wp) * d[1],
                tags[2] + (1 - wa) * float(se2.wrap_angle(d[2])),
            ]
        )
        return se2.wrap_pose(out), "tags+outline"

    def _host_pose(
        self,
        intr: CameraIntrinsics,
        pose: CameraPose,
        tags: list[tuple[TagSpec, Detection]],
        height: float,
        name: str,
        reasons: list[str],
    ) -> FloatArray | None:
        corners_host = np.concatenate([t.corners_host() for t, _ in tags])
        pixels = np.concatenate([d.corners_px for _, d in tags])
        on_plane = poses.rays_to_plane(intr, pose, pixels, height)
        ok = np.all(np.isfinite(on_plane), axis=1)
        if ok.sum() < 2:
            reasons.append(f"{name}: its tag's rays miss the plane at {height} m")
            return None
        T, resid = poses.fit_se2(corners_host[ok], on_plane[ok])
        if resid > self.options.max_host_residual:
            reasons.append(
                f"{name} tags disagree with the layout: residual {resid * 1000:.1f} mm > "
                f"{self.options.max_host_residual * 1000:.1f} mm"
            )
            return None
        return se2.wrap_pose(T)


@dataclass(frozen=True)
class _SortedTags:
    """The layout's tags among one image's detections, by role; an id detected more than once
    is dropped (which one is real is not known).

    Attributes:
        desk, sheet: (layout tag, detection) of each desk and sheet tag seen, in layout order.
        robot: the robot tag's detection, or None.
        seen: the ids seen by role (``desk``, ``robot``, ``sheet``): :attr:`TrackResult.seen`.
        duplicates: the layout's ids detected more than once.
        missing_desk: the desk tags' ids not seen (once).
    """

    desk: list[tuple[TagSpec, Detection]]
    robot: Detection | None
    sheet: list[tuple[TagSpec, Detection]]
    seen: dict[str, list[int]]
    duplicates: list[int]
    missing_desk: list[int]


def _sort_tags(layout: Layout, markers: tuple[Detection, ...]) -> _SortedTags:
    """``markers`` sorted by their role in ``layout`` (see :class:`_SortedTags`)."""
    by_id: dict[int, list[Detection]] = {}
    for m in markers:
        by_id.setdefault(m.id, []).append(m)
    dup = sorted(i for i, ms in by_id.items() if len(ms) > 1 and layout.role_of(i))
    unique = {i: ms[0] for i, ms in by_id.items() if len(ms) == 1}
    desk = [(t, unique[t.id]) for t in layout.desk if t.id in unique]
    robot = unique.get(layout.robot.id)
    sheet = [(t, unique[t.id]) for t in layout.sheet if t.id in unique]
    seen = {
        "desk": [t.id for t, _ in desk],
        "robot": [layout.robot.id] if robot else [],
        "sheet": [t.id for t, _ in sheet],
    }
    missing = [t.id for t in layout.desk if t.id not in unique]
    return _SortedTags(desk, robot, sheet, seen, dup, missing)


def _on_desk(tag: TagSpec) -> FloatArray:
    c = tag.corners_host()
    return np.column_stack([c, np.zeros(4)])


def _desk_region(layout: Layout) -> FloatArray:
    """(4, 2) [m] the desk's outline: ``scene.desk_size`` from the origin, or the box around
    the desk tags."""
    if layout.scene.desk_size is not None:
        w, d = (float(v) for v in layout.scene.desk_size)
        return np.array([[0.0, 0.0], [w, 0.0], [w, d], [0.0, d]])
    corners = np.concatenate([t.corners_host() for t in layout.desk])
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    return np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]])


def track(image: np.ndarray, layout: Layout, options: TrackOptions | None = None) -> TrackResult:
    """Poses from one image; for a stream keep a :class:`Tracker` (it builds the detector once)."""
    return Tracker(layout, options).track(image)
