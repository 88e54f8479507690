"""A camera frame seen from straight above: the image rectified onto the desk plane.

:func:`rectify_to_desk` resamples a frame onto a raster of the desk rectangle (:class:`DeskRaster`)
with the fitted camera pose and the intrinsics: each raster pixel's centre, a point of the plane
z = 0, is projected into the frame with the lens distortion (:func:`mobipulator.perception.camera.
project`, OpenCV's model; exactly on a grid of nodes, bilinear between them) and the frame is
sampled there (``cv2.remap``, bilinear). That is the desk -> image homography ``K [r1 r2 t]`` of
the pose with the distortion applied, rather than undistorting the whole frame first (one
resampling, not two). Points above the desk (the
robot's plate) are drawn where their ray meets the desk, as in any top view from one camera.

The raster covers the desk exactly: its pixel (column c, row r) is the square whose centre is
``x = (c + 0.5) * W / width``, ``y = D - (r + 0.5) * D / height`` [m] (row 0 along the desk's
far edge y = D, as a map is drawn: x to the right, y up). A detector's sub-pixel coordinates
(u, v) in it (pixel centres at whole numbers, OpenCV's convention) are the desk point
``((u + 0.5) * W / width, D - (v + 0.5) * D / height)``.
"""

from __future__ import annotations

import functools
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


#: [raster px] between two nodes of the grid on which the exact projection is computed; the
#: map between them is bilinear (the projection is smooth: well under 0.05 px off at this step
#: for a camera over a desk, tests/perception/test_desk_view.py).
NODE_STEP_PX = 8


@functools.lru_cache(maxsize=8)
def _node_coords(width: int, height: int, step: int) -> tuple[np.ndarray, np.ndarray]:
    """(height, width) float32 arrays: each raster pixel's position in node units."""
    u = np.arange(width, dtype=np.float32) / step
    v = np.arange(height, dtype=np.float32) / step
    U, V = np.meshgrid(u, v)
    U.setflags(write=False)
    V.setflags(write=False)
    return U, V


def rectify_to_desk(
    image: np.ndarray,
    intrinsics: CameraIntrinsics,
    pose: CameraPose,
    raster: DeskRaster,
    background: int = 0,
) -> np.ndarray:
    """``image`` (grey or BGR, the camera's frame) resampled onto ``raster`` (module
    docstring); desk points the camera does not see, or sees behind it, are ``background``.

    The exact projection (with the distortion) is computed on a grid of nodes every
    :data:`NODE_STEP_PX` raster pixels and interpolated between them (``cv2.remap`` of the
    node map), then the frame is sampled (``cv2.remap``, bilinear): a few milliseconds for a
    640 px raster, where projecting every pixel took tens."""
    cv2 = _cv.cv2()
    step = NODE_STEP_PX
    W, D = raster.desk_size
    nx = -(-(raster.width - 1) // step) + 1  # nodes 0, step, ... up to the last pixel or past it
    ny = -(-(raster.height - 1) // step) + 1
    x = (np.arange(nx) * step + 0.5) * (W / raster.width)
    y = D - (np.arange(ny) * step + 0.5) * (D / raster.height)
    X, Y = np.meshgrid(x, y)
    points = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=-1)
    cam = pose.to_cam(points)
    in_front = cam[:, 2] > 1e-9
    cam[~in_front, 2] = 1.0  # (projected, then discarded)
    px = project(intrinsics, cam)
    px[~in_front] = -1e6
    nodes = px.reshape(ny, nx, 2).astype(np.float32)
    U, V = _node_coords(raster.width, raster.height, step)
    fine = cv2.remap(nodes, U, V, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    # remap samples at integer pixel centres: the detector's pixel (u, v) is at (u, v) here.
    out: np.ndarray = cv2.remap(
        image,
        np.ascontiguousarray(fine[..., 0]),
        np.ascontiguousarray(fine[..., 1]),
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


__all__ = ["NODE_STEP_PX", "DeskRaster", "encode_jpeg", "image_to_desk", "rectify_to_desk"]
