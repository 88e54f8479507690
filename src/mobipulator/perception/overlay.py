"""Draw what the tracker found onto the frame: desk frame, tag outlines, robot and sheet outlines.

It takes a :class:`TrackResult` and computes nothing but projections: the desk axes (x red, y
green, 0.1 m), every detected tag's outline (its id at the top-left corner), the robot's top
plate at its tag's height and the sheet (``layout.scene`` sizes), the edge points its outline was
fitted to (yellow) and which symmetry its heading is known modulo, the desk outline when
``scene.desk_size`` is given, and the reason when a pose is missing.
"""

from __future__ import annotations

import math

import numpy as np

from mobipulator.perception import _cv
from mobipulator.perception.camera import project
from mobipulator.perception.layout import Layout
from mobipulator.perception.tracker import TrackResult
from mobipulator.se2 import FloatArray

_TAG = (255, 160, 0)
_ROBOT = (0, 140, 255)
_SHEET = (255, 0, 255)
_DESK = (200, 200, 200)
_EDGE = (0, 255, 255)


def _rect(T: FloatArray | None, size: FloatArray, height: float) -> FloatArray:
    """(4, 3) [m] corners of a rectangle of ``size`` centred on pose ``T`` at ``height``."""
    hx, hy = 0.5 * float(size[0]), 0.5 * float(size[1])
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    if T is not None:
        c, s = math.cos(float(T[2])), math.sin(float(T[2]))
        local = local @ np.array([[c, -s], [s, c]]).T + np.asarray(T[:2])
    return np.column_stack([local, np.full(4, height)])


def draw_overlay(image: np.ndarray, result: TrackResult, layout: Layout) -> np.ndarray:
    """A BGR copy of ``image`` with the tracker's findings drawn on it."""
    cv2 = _cv.cv2()
    out = image.copy() if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)

    def poly(points_px: FloatArray, color: tuple[int, int, int], width: int = 2) -> None:
        pts = np.round(points_px).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [pts], True, color, width, cv2.LINE_AA)

    for m in result.markers:
        poly(m.corners_px, _TAG, 1)
        u, v = (round(float(x)) for x in m.corners_px[0])
        cv2.putText(out, str(m.id), (u, v - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.4, _TAG, 1)
    intr, pose = result.intrinsics, result.camera_pose
    if intr is not None and pose is not None:

        def to_px(points_desk: FloatArray) -> FloatArray:
            return project(intr, pose.to_cam(points_desk))

        scene = layout.scene
        if scene.desk_size is not None:
            corners = _rect(None, scene.desk_size, 0.0) + np.array([*(0.5 * scene.desk_size), 0.0])
            poly(to_px(corners), _DESK, 1)
        o, x, y = to_px(np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], dtype=float))
        for end, color in ((x, (0, 0, 255)), (y, (0, 200, 0))):
            p0 = (round(float(o[0])), round(float(o[1])))
            p1 = (round(float(end[0])), round(float(end[1])))
            cv2.arrowedLine(out, p0, p1, color, 2, cv2.LINE_AA, tipLength=0.15)
        if result.sheet is not None:
            corners = to_px(_rect(result.sheet, scene.sheet_size, 0.0))
            poly(corners, _SHEET)
            if result.sheet_symmetry not in (None, "none"):
                u, v = (round(float(x)) for x in corners.min(axis=0))
                label = f"sheet outline (heading mod a {result.sheet_symmetry})"
                cv2.putText(out, label, (u, v - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, _SHEET, 1)
        fit = result.sheet_outline
        if fit is not None and len(fit.edge_points):
            # the edge points the outline was fitted to: where the sheet's edge was seen
            pts = np.column_stack([fit.edge_points, np.zeros(len(fit.edge_points))])
            for u, v in np.round(to_px(pts)).astype(int):
                cv2.circle(out, (int(u), int(v)), 1, _EDGE, -1, cv2.LINE_AA)
        if result.robot is not None:
            poly(to_px(_rect(result.robot, scene.robot_size, layout.robot.height)), _ROBOT)
    if result.reason:
        cv2.putText(
            out,
            result.reason[:120],
            (8, 20),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5,
            (0, 0, 255),
            1,
            cv2.LINE_AA,
        )
    return out
