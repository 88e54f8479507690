"""The camera model: a pinhole with OpenCV's distortion, placed over the desk.

Frames: the desk frame has z up out of the desk; the camera frame is OpenCV's (x right in the
image, y down, z along the optical axis). ``R_cam_desk``, ``t_cam_desk`` map desk points into the
camera: ``p_cam = R_cam_desk @ p_desk + t_cam_desk`` [m].

Projection (OpenCV's model, k1 k2 p1 p2 k3): with ``x = X/Z, y = Y/Z, r2 = x^2 + y^2``,
``x' = x (1 + k1 r2 + k2 r2^2 + k3 r2^3) + 2 p1 x y + p2 (r2 + 2 x^2)``,
``y' = y (1 + k1 r2 + k2 r2^2 + k3 r2^3) + p1 (r2 + 2 y^2) + 2 p2 x y``, ``u = fx x' + cx``,
``v = fy y' + cy``. Pure numpy: it needs no OpenCV, and the tests hold it against
``cv2.projectPoints``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from mobipulator.perception.layout import CameraIntrinsics
from mobipulator.se2 import FloatArray


@dataclass(frozen=True)
class CameraPose:
    """Where the camera is: the desk frame seen from the camera.

    Attributes:
        R_cam_desk: (3, 3) rotation from desk to camera coordinates.
        t_cam_desk: (3,) [m] the desk origin in camera coordinates.
    """

    R_cam_desk: FloatArray
    t_cam_desk: FloatArray

    @property
    def center_desk(self) -> FloatArray:
        """(3,) [m] the camera's optical centre in the desk frame."""
        return -self.R_cam_desk.T @ self.t_cam_desk

    def to_cam(self, points_desk: ArrayLike) -> FloatArray:
        """(N, 3) desk points [m] in camera coordinates."""
        p = np.asarray(points_desk, dtype=float)
        return p @ self.R_cam_desk.T + self.t_cam_desk


@dataclass(frozen=True)
class Camera:
    """Intrinsics and pose together: enough to render or to project."""

    intrinsics: CameraIntrinsics
    pose: CameraPose

    def project(self, points_desk: ArrayLike) -> FloatArray:
        """(N, 2) pixel coordinates of (N, 3) desk points [m]; see the module docstring."""
        return project(self.intrinsics, self.pose.to_cam(points_desk))


def distort_normalized(intrinsics: CameraIntrinsics, xy: ArrayLike) -> FloatArray:
    """Apply the lens distortion to (..., 2) normalised image coordinates."""
    p = np.asarray(xy, dtype=float)
    x, y = p[..., 0], p[..., 1]
    k1, k2, p1, p2, k3 = (float(v) for v in intrinsics.distortion)
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def project(intrinsics: CameraIntrinsics, points_cam: ArrayLike) -> FloatArray:
    """(N, 2) pixels of (N, 3) points in camera coordinates [m] (all in front: Z > 0)."""
    p = np.asarray(points_cam, dtype=float)
    xy = p[..., :2] / p[..., 2:3]
    d = distort_normalized(intrinsics, xy)
    m = intrinsics.matrix
    u = m[0, 0] * d[..., 0] + m[0, 1] * d[..., 1] + m[0, 2]
    v = m[1, 1] * d[..., 1] + m[1, 2]
    return np.stack([u, v], axis=-1)


def look_at(eye_desk: ArrayLike, target_desk: ArrayLike, up_desk: ArrayLike) -> CameraPose:
    """The pose of a camera at ``eye`` [m] looking at ``target`` [m] with ``up`` toward the image
    top (desk frame vectors)."""
    eye = np.asarray(eye_desk, dtype=float)
    z = np.asarray(target_desk, dtype=float) - eye
    z = z / np.linalg.norm(z)
    up = np.asarray(up_desk, dtype=float)
    y = -(up - (up @ z) * z)  # image y runs down: against `up`
    if np.linalg.norm(y) < 1e-9:
        raise ValueError("up_desk is parallel to the viewing direction")
    y = y / np.linalg.norm(y)
    x = np.cross(y, z)
    R = np.stack([x, y, z])
    return CameraPose(R, -R @ eye)


def overhead_camera(
    intrinsics: CameraIntrinsics,
    target_desk: ArrayLike,
    height: float,
    tilt: float = 0.0,
    azimuth: float = -math.pi / 2,
    roll: float = 0.0,
) -> Camera:
    """A camera ``height`` [m] above the desk looking at ``target_desk`` (x, y) [m].

    Args:
        tilt: [rad] angle of the optical axis from the vertical.
        azimuth: [rad] direction in the desk plane from the target toward the point below the
            camera (-pi/2: the camera stands back along -y, the desk's near edge).
        roll: [rad] turn of the image about the optical axis.

    With tilt = roll = 0 the desk's x axis runs along the image's rows, y toward the image top.
    """
    tx, ty = (float(v) for v in np.asarray(target_desk, dtype=float)[:2])
    back = height * math.tan(tilt)
    eye = np.array([tx + back * math.cos(azimuth), ty + back * math.sin(azimuth), height])
    up = _up_vector(azimuth, roll)
    pose = look_at(eye, np.array([tx, ty, 0.0]), up)
    return Camera(intrinsics, pose)


def _up_vector(azimuth: float, roll: float) -> FloatArray:
    """Desk direction that appears toward the image top: away from the camera's foot, turned by
    ``roll``."""
    a = azimuth + math.pi + roll
    return np.array([math.cos(a), math.sin(a), 0.0])
