"""A camera frame seen from straight above: the image rectified onto the desk plane.

:func:`rectify_to_desk` resamples a frame onto a raster of the desk rectangle (:class:`DeskRaster`)
with the fitted camera pose and the intrinsics: each raster pixel's centre, a point of the plane
z = 0, is projected into the frame with the lens distortion (:func:`mobipulator.perception.camera.
project`, OpenCV's model) and the frame is sampled there (``cv2.remap``, bilinear). That is the
desk -> image homography ``K [r1 r2 t]`` of the pose, with the distortion applied exactly rather
than by undistorting the whole frame first (one resampling, not two). Points above the desk (the
robot's plate) are drawn where their ray meets the desk, as in any top view from one camera.

The raster covers the desk exactly: its pixel (column c, row r) is the square whose centre is
``x = (c + 0.5) * W / width``, ``y = D - (r + 0.5) * D / height`` [m] (row 0 along the desk's
far edge y = D, as a map is drawn: x to the right, y up). A detector's sub-pixel coordinates
(u, v) in it (pixel centres at whole numbers, OpenCV's convention) are the desk point
``((u + 0.5) * W / width, D - (v + 0.5) * D / height)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from mobipulator.errors import InvalidValueError, is_finite_number
from mobipulator.perception import _cv
from mobipulator.perception.camera import CameraPose, project
from mobipulator.perception.layout import CameraIntrinsics
from mobipulator.se2 import FloatArray


@dataclass(frozen=True)
class DeskRaster:
    """The desk rectangle [0, W] x [0, D] [m] as an image of ``width`` x ``height`` pixels.

    Attributes:
        desk_size: (W, D) [m].
        width, height: [px].
    """

    desk_size: tuple[float, float]
    width: int
    height: int

    @classmethod
    def fit(cls, desk_size: ArrayLike, max_px: int = 640) -> DeskRaster:
        """The raster of ``desk_size`` [m] whose longer side is ``max_px`` pixels (square
        pixels, to the rounding of the shorter side)."""
        W, D = (float(v) for v in np.asarray(desk_size, dtype=float).reshape(2))
        if not (is_finite_number(W) and is_finite_number(D) and W > 0 and D > 0):
            raise InvalidValueError("desk_size", [W, D], "two finite sizes > 0 [m]")
        if isinstance(max_px, bool) or not isinstance(max_px, int) or not 8 <= max_px <= 4096:
            raise InvalidValueError("max_px", max_px, "a whole number of pixels in [8, 4096]")
        scale = max_px / max(W, D)
        return cls((W, D), max(1, round(W * scale)), max(1, round(D * scale)))

    def desk_points(self) -> FloatArray:
        """(height, width, 3) [m] the desk point (z = 0) at each pixel's centre."""
        W, D = self.desk_size
        x = (np.arange(self.width) + 0.5) * (W / self.width)
        y = D - (np.arange(self.height) + 0.5) * (D / self.height)
        X, Y = np.meshgrid(x, y)
        return np.stack([X, Y, np.zeros_like(X)], axis=-1)


def desk_homography(intrinsics: CameraIntrinsics, pose: CameraPose) -> FloatArray:
    """(3, 3) the homography from desk points (x, y, 1) [m] on z = 0 to undistorted pixels."""
    R, t = pose.R_cam_desk, pose.t_cam_desk
    H: FloatArray = intrinsics.matrix @ np.column_stack([R[:, 0], R[:, 1], t])
    return H


def rectify_to_desk(
    image: np.ndarray,
    intrinsics: CameraIntrinsics,
    pose: CameraPose,
    raster: DeskRaster,
    background: int = 0,
) -> np.ndarray:
    """``image`` (grey or BGR, the camera's frame) resampled onto ``raster`` (module
    docstring); desk points the camera does not see, or sees behind it, are ``background``."""
    cv2 = _cv.cv2()
    points = raster.desk_points().reshape(-1, 3)
    cam = pose.to_cam(points)
    in_front = cam[:, 2] > 1e-9
    cam[~in_front, 2] = 1.0  # (projected, then discarded)
    px = project(intrinsics, cam)
    px[~in_front] = -1e6
    # remap samples at integer pixel centres: the detector's pixel (u, v) is at (u, v) here.
    map_x = px[:, 0].reshape(raster.height, raster.width).astype(np.float32)
    map_y = px[:, 1].reshape(raster.height, raster.width).astype(np.float32)
    out: np.ndarray = cv2.remap(
        image,
        map_x,
        map_y,
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=background,
    )
    return out


def image_to_desk(
    intrinsics: CameraIntrinsics, pose: CameraPose, pixels: ArrayLike, height: float = 0.0
) -> FloatArray:
    """(N, 2) [m] where the rays through (N, 2) frame pixels meet the plane z = ``height``
    (a tag's corners on the desk, or on the robot's plate); NaN where they do not."""
    from mobipulator.perception.poses import rays_to_plane

    p = np.asarray(pixels, dtype=float).reshape(-1, 2)
    if len(p) == 0:
        return np.zeros((0, 2))
    if not math.isfinite(height):
        raise InvalidValueError("height", height, "a finite height [m]")
    return rays_to_plane(intrinsics, pose, p, height)


def encode_jpeg(image: np.ndarray, quality: int = 80) -> bytes:
    """``image`` as JPEG bytes (OpenCV's encoder)."""
    cv2 = _cv.cv2()
    ok, buf = cv2.imencode(".jpg", image, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise InvalidValueError("image", image.shape, "an 8-bit grey or BGR image")
    return bytes(buf.tobytes())


__all__ = ["DeskRaster", "desk_homography", "encode_jpeg", "image_to_desk", "rectify_to_desk"]
