"""From tag corners in the image to the camera's, the robot's and the sheet's poses.

1. Camera pose from every seen desk tag's corners together (``cv2.solvePnP`` on all of them:
   IPPE's planar solution, refined by Levenberg-Marquardt). Many points spread over the desk
   leave no room for the two-fold ambiguity that one face-on tag has.
2. Without a camera matrix, the focal length is the one that makes the desk tags' corners
   reproject best (square pixels, principal point at the image centre, no distortion): a
   golden-section search over log f, each step a PnP solve. It is determined only when the
   camera looks at the desk at a slant; face-on, only f / height shows, which still fixes the
   desk plane (the sheet) but not the parallax of the raised robot tag.
3. Robot and sheet: each corner's ray meets its plane (z = robot tag height, or the desk plane for
   the sheet) in desk coordinates; the planar rigid motion that best maps the layout's corners
   (host frame) onto those points, in the least-squares sense over all corners of all the host's
   tags, is the host's pose (2-D Procrustes / Kabsch). Mapping the raised robot tag through the
   desk homography instead would be off by centimetres (parallax).
"""

from __future__ import annotations

import math

import numpy as np

from mobipulator.perception import _cv
from mobipulator.perception.camera import CameraPose, project
from mobipulator.perception.layout import CameraIntrinsics
from mobipulator.se2 import FloatArray


def camera_pose(
    intrinsics: CameraIntrinsics, points_desk: FloatArray, pixels: FloatArray
) -> tuple[CameraPose, float]:
    """The camera pose from (N, 3) desk points [m] (N >= 4, on the plane z = 0) and their (N, 2)
    pixels; returns the pose and the RMS reprojection error [px]."""
    cv2 = _cv.cv2()
    obj = np.ascontiguousarray(points_desk, dtype=np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
    K, dist = intrinsics.matrix, intrinsics.distortion
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    R, _ = cv2.Rodrigues(rvec)
    pose = CameraPose(np.asarray(R, dtype=float), np.asarray(tvec, dtype=float).ravel())
    return pose, reprojection_rms(intrinsics, pose, points_desk, pixels)


def reprojection_rms(
    intrinsics: CameraIntrinsics, pose: CameraPose, points_desk: FloatArray, pixels: FloatArray
) -> float:
    """RMS distance [px] between the projections of (N, 3) desk points and (N, 2) pixels."""
    err = project(intrinsics, pose.to_cam(points_desk)) - np.asarray(pixels, dtype=float)
    return float(math.sqrt(np.mean(np.sum(err * err, axis=-1))))


def estimate_focal(
    size: tuple[int, int], points_desk: FloatArray, pixels: FloatArray
) -> tuple[CameraIntrinsics, CameraPose, float, bool]:
    """Square-pixel, centred, distortion-free intrinsics whose focal length fits best.

    Args:
        size: (width, height) [px] of the image.
        points_desk, pixels: desk tag corners (N, 3) [m] and their pixels (N, 2).

    Returns:
        intrinsics, camera pose, the RMS reprojection error [px], and whether the focal length
        is determined: False when a 20 % change of f raises the error by less than 0.1 px (a
        face-on view, where only f / height shows). Desk-plane poses are right either way;
        anything raised above the desk needs a determined f.
    """
    w, h = size
    scale = float(max(w, h))

    def fit(log_f: float) -> tuple[float, CameraIntrinsics, CameraPose]:
        intr = CameraIntrinsics.ideal((w, h), scale * math.exp(log_f))
        pose, rms = camera_pose(intr, points_desk, pixels)
        return rms, intr, pose

    lo, hi = math.log(0.15), math.log(8.0)  # f from 0.15 to 8 image widths
    golden = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, d = b - golden * (b - a), a + golden * (b - a)
    fc, fd = fit(c)[0], fit(d)[0]
    while b - a > 1e-4:
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - golden * (b - a)
            fc = fit(c)[0]
        else:
            a, c, fc = c, d, fd
            d = a + golden * (b - a)
            fd = fit(d)[0]
    best = 0.5 * (a + b)
    rms, intr, pose = fit(best)
    rise = min(fit(best - math.log(1.2))[0], fit(best + math.log(1.2))[0]) - rms
    return intr, pose, rms, rise >= 0.1


def undistort(intrinsics: CameraIntrinsics, pixels: FloatArray) -> FloatArray:
    """(N, 2) normalised image coordinates (x/z, y/z) of (N, 2) pixels, the distortion undone
    iteratively to 1e-10."""
    cv2 = _cv.cv2()
    pts = np.ascontiguousarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
    xy = cv2.undistortPoints(pts, intrinsics.matrix, intrinsics.distortion, criteria=criteria)
    return np.asarray(xy, dtype=float).reshape(-1, 2)


def rays_to_plane(
    intrinsics: CameraIntrinsics, pose: CameraPose, pixels: FloatArray, height: float
) -> FloatArray:
    """(N, 2) [m] desk x, y where the rays through (N, 2) pixels meet the plane z = height [m].

    Rows whose ray misses the plane (parallel to it or meeting it behind the camera) are NaN.
    """
    xy = undistort(intrinsics, pixels)
    dirs = np.column_stack([xy, np.ones(len(xy))]) @ pose.R_cam_desk  # R^T d, row-wise
    c = pose.center_desk
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (height - c[2]) / dirs[:, 2]
    s = np.where(s > 0, s, np.nan)
    return np.column_stack([c[0] + s * dirs[:, 0], c[1] + s * dirs[:, 1]])


def fit_se2(points_host: FloatArray, points_desk: FloatArray) -> tuple[FloatArray, float]:
    """The planar rigid motion T_desk_host minimising sum |T·p_host - p_desk|^2 (Kabsch in 2-D).

    Returns the pose (3,) [m, m, rad] with theta in (-pi, pi] and the RMS residual [m].
    """
    P = np.asarray(points_host, dtype=float)
    Q = np.asarray(points_desk, dtype=float)
    pc, qc = P.mean(axis=0), Q.mean(axis=0)
    A, B = P - pc, Q - qc
    # the angle maximising sum q . R p: atan2(sum(p x q), sum(p . q))
    cross = float(np.sum(A[:, 0] * B[:, 1] - A[:, 1] * B[:, 0]))
    dot = float(np.sum(A * B))
    theta = math.atan2(cross, dot)
    c, s = math.cos(theta), math.sin(theta)
    R = np.array([[c, -s], [s, c]])
    t = qc - R @ pc
    pose = np.array([t[0], t[1], theta])
    resid = _apply(pose, P) - Q
    return pose, float(math.sqrt(np.mean(np.sum(resid * resid, axis=-1))))


def fit_host_pose(
    intrinsics: CameraIntrinsics,
    pose: CameraPose,
    pixels: FloatArray,
    height: float,
    corners_host: FloatArray,
) -> tuple[FloatArray, float]:
    """T_desk_host of a host (robot or sheet) whose tag corners (N, 2) [m] lie at ``height`` [m]
    and are seen at (N, 2) pixels; returns the pose and the RMS residual on the plane [m]."""
    on_plane = rays_to_plane(intrinsics, pose, pixels, height)
    ok = np.all(np.isfinite(on_plane), axis=1)
    return fit_se2(np.asarray(corners_host)[ok], on_plane[ok])


def _apply(T: FloatArray, points: FloatArray) -> FloatArray:
    c, s = math.cos(float(T[2])), math.sin(float(T[2]))
    p = np.asarray(points, dtype=float)
    return np.column_stack([T[0] + c * p[:, 0] - s * p[:, 1], T[1] + s * p[:, 0] + c * p[:, 1]])
