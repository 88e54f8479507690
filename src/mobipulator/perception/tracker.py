"""One image in, the robot's and the sheet's poses out (or null and the reason).

Steps: detect the tags; keep those the layout knows (an id seen twice is dropped: it is not known
which one is real); camera pose from all desk tags (or focal length and pose together when the
layout has no camera matrix); refuse everything when fewer than ``min_desk_tags`` desk tags are
seen or their reprojection error exceeds ``max_reprojection_px`` (the layout does not describe
this desk); then the robot from its tag at its height and the sheet from all its tags.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.errors import InvalidValueError, check_numbers
from mobipulator.perception import poses
from mobipulator.perception.camera import CameraPose
from mobipulator.perception.detect import Detection, Detector, make_detector, to_gray
from mobipulator.perception.layout import CameraIntrinsics, Layout, TagSpec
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
    """

    detector: str = "opencv"
    min_desk_tags: int = 2
    max_reprojection_px: float = 2.0
    max_host_residual: float = 0.003

    def __post_init__(self) -> None:
        if not isinstance(self.min_desk_tags, int) or self.min_desk_tags < 1:
            raise InvalidValueError("min_desk_tags", self.min_desk_tags, "an integer >= 1")
        check_numbers(self, ("max_reprojection_px", "max_host_residual"), positive=True)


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
        }
        if self.focal_estimated and self.intrinsics is not None:
            out["focal_px_estimated"] = round(self.intrinsics.focal_px, 2)
        return out


def _pose_list(T: FloatArray | None) -> list[float] | None:
    if T is None:
        return None
    return [round(float(v), 6) for v in se2.wrap_pose(T)]


class Tracker:
    """Tracks one layout in a stream of images; the detector is built once.

    Args:
        layout: the tags, and the intrinsics unless they are to be estimated per frame.
        options: see :class:`TrackOptions`.
    """

    def __init__(self, layout: Layout, options: TrackOptions | None = None) -> None:
        self.layout = layout
        self.options = options or TrackOptions()
        self.detector: Detector = make_detector(self.options.detector, layout.family)

    def track(self, image: np.ndarray, time: float | None = None) -> TrackResult:
        """Poses from one image (grey or BGR). Raises InvalidValueError for an image whose size
        is not the layout's camera.size."""
        gray = to_gray(image)
        h, w = gray.shape[:2]
        cam = self.layout.camera
        if cam is not None and tuple(cam.size) != (w, h):
            raise InvalidValueError(
                "image size", [w, h], f"the layout's camera.size {list(cam.size)}"
            )
        markers = tuple(self.detector.detect(gray))
        return self.solve(markers, (w, h), time)

    def solve(
        self, markers: tuple[Detection, ...], size: tuple[int, int], time: float | None = None
    ) -> TrackResult:
        """Poses from detections already made in an image of ``size`` (width, height) [px]."""
        layout, opts = self.layout, self.options
        by_id: dict[int, list[Detection]] = {}
        for m in markers:
            by_id.setdefault(m.id, []).append(m)
        reasons: list[str] = []
        dup = sorted(i for i, ms in by_id.items() if len(ms) > 1 and layout.role_of(i))
        if dup:
            reasons.append(f"tags {dup} seen more than once (dropped)")
        unique = {i: ms[0] for i, ms in by_id.items() if len(ms) == 1}

        desk = [(t, unique[t.id]) for t in layout.desk if t.id in unique]
        robot = unique.get(layout.robot.id)
        sheet = [(t, unique[t.id]) for t in layout.sheet if t.id in unique]
        seen = {
            "desk": [t.id for t, _ in desk],
            "robot": [layout.robot.id] if robot else [],
            "sheet": [t.id for t, _ in sheet],
        }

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
                seen,
            )

        if len(desk) < opts.min_desk_tags:
            missing = [t.id for t in layout.desk if t.id not in unique]
            return refuse(
                f"{len(desk)} of {len(layout.desk)} desk tags seen, need {opts.min_desk_tags} "
                f"(missing ids {missing})"
            )
        points_desk = np.concatenate([_on_desk(t) for t, _ in desk])
        pixels = np.concatenate([d.corners_px for _, d in desk])
        estimated = layout.camera is None
        focal_known = True
        if layout.camera is not None:
            intr = layout.camera
            pose, rms = poses.camera_pose(intr, points_desk, pixels)
        else:
            intr, pose, rms, focal_known = poses.estimate_focal(size, points_desk, pixels)
        if rms > opts.max_reprojection_px:
            return refuse(
                f"desk tags disagree with the layout: reprojection error {rms:.2f} px > "
                f"{opts.max_reprojection_px} px",
                rms=rms,
                pose=pose,
                intr=intr,
                est=estimated,
            )

        robot_pose = None
        if robot is None:
            reasons.append(f"robot tag {layout.robot.id} not seen")
        elif not focal_known:
            reasons.append(
                "robot: the focal length is not determined by a face-on view of the desk "
                "(the raised tag's parallax needs it); add [camera] matrix (camera calibrate)"
            )
        else:
            robot_pose = self._host_pose(
                intr, pose, [(layout.robot, robot)], layout.robot.height, "robot", reasons
            )
        sheet_pose = None
        if not sheet:
            reasons.append(f"no sheet tag seen (ids {[t.id for t in layout.sheet]})")
        else:
            sheet_pose = self._host_pose(intr, pose, sheet, 0.0, "sheet", reasons)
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
            seen,
        )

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


def _on_desk(tag: TagSpec) -> FloatArray:
    c = tag.corners_host()
    return np.column_stack([c, np.zeros(4)])


def track(image: np.ndarray, layout: Layout, options: TrackOptions | None = None) -> TrackResult:
    """Poses from one image; for a stream keep a :class:`Tracker` (it builds the detector once)."""
    return Tracker(layout, options).track(image)
