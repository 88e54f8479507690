"""The synthetic camera: what the overhead camera sees for a given State, so tests know the truth.

Each image pixel's ray (through the lens distortion, undone exactly) meets three planar layers,
painted back to front: the desk (grey, with its tags on white quiet zones, a darker floor around
it), the sheet (white, with its tags) on the desk plane, and the robot's top plate (dark, with its
tag) at the robot tag's height. A layer is a texture in its host frame (desk, sheet or robot) at
``texture_px_per_m``, pre-filtered to the image's scale so that sampling it does not alias; the
image samples it through the ray-plane intersection. Then, in order: lighting gradient, optional
motion blur, Gaussian blur (the lens), Gaussian noise from the given Generator, rounding to uint8.

Nothing here is fitted to the tracker: the geometry is the camera model of
:mod:`mobipulator.perception.camera` and the layout's tag frames.
"""

from __future__ import annotations

import copy
import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from mobipulator import se2
from mobipulator.errors import InvalidValueError, check_numbers, is_finite_number
from mobipulator.perception import _cv
from mobipulator.perception.camera import Camera
from mobipulator.perception.layout import Layout, TagSpec
from mobipulator.perception.poses import undistort
from mobipulator.se2 import FloatArray
from mobipulator.state import State

#: What the synthetic camera can print on the sheet (:attr:`RenderOptions.sheet_print`).
SHEET_PRINTS = ("none", "text", "drawing")


@dataclass(frozen=True)
class RenderOptions:
    """How the synthetic image is degraded and painted.

    Attributes:
        blur_sigma_px: [px] Gaussian blur of the lens (0: none).
        noise_sigma: [grey levels of 255] standard deviation of additive Gaussian noise.
        gradient: relative brightness change across the image width (0.3: from 0.85 to 1.15).
        gradient_angle: [rad] direction of the brightness gradient in the image.
        motion_blur_px: [px] length of a straight motion-blur streak (0: none).
        motion_blur_angle: [rad] direction of the streak in the image.
        texture_px_per_m: resolution of the painted textures [px/m].
        desk_gray, floor_gray, sheet_gray, plate_gray: grey levels (0..255) of the surfaces.
        sheet_print: what is printed on the sheet besides its tags: ``"none"`` (a plain page),
            ``"text"`` (lines of words parallel to its long edge inside 15 mm margins) or
            ``"drawing"`` (strokes, circles and a frame, some within 8 mm of the edge).
        ink_gray: grey level of the print.
        wood_grain: [grey levels] amplitude of a wood-grain texture on the desk (0: none).
        desk_objects: light objects (paper scraps, a mug's rim, cards) lying on the desk.
        texture_seed: seed of the print, the grain and the objects (fixed for a set-up; the
            frame noise comes from the Generator given to :meth:`SyntheticCamera.render`).
    """

    blur_sigma_px: float = 1.0
    noise_sigma: float = 4.0
    gradient: float = 0.3
    gradient_angle: float = 0.4
    motion_blur_px: float = 0.0
    motion_blur_angle: float = 0.0
    texture_px_per_m: float = 2500.0
    desk_gray: float = 150.0
    floor_gray: float = 70.0
    sheet_gray: float = 240.0
    plate_gray: float = 90.0
    sheet_print: str = "none"
    ink_gray: float = 40.0
    wood_grain: float = 0.0
    desk_objects: int = 0
    texture_seed: int = 0

    def __post_init__(self) -> None:
        if self.sheet_print not in SHEET_PRINTS:
            raise InvalidValueError(
                "render.sheet_print", self.sheet_print, f"one of {SHEET_PRINTS}"
            )
        for name in ("desk_objects", "texture_seed"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise InvalidValueError(f"render.{name}", v, "an integer >= 0")
        blur = ("blur_sigma_px", "noise_sigma", "gradient", "motion_blur_px", "wood_grain")
        check_numbers(self, blur, prefix="render.")
        if not is_finite_number(self.texture_px_per_m) or self.texture_px_per_m <= 0:
            raise InvalidValueError(
                "render.texture_px_per_m", self.texture_px_per_m, "a finite number > 0"
            )


#: Most texels of the painted textures together (8 bytes each, grey and alpha): 20 million is
#: 160 MB, a 2.8 x 2.8 m desk at the default 2500 px/m.
MAX_TEXTURE_TEXELS = 20_000_000


def check_texture_budget(layout: Layout, px_per_m: float) -> None:
    """Refuse, before anything is allocated, a desk too large for the texture resolution.

    The desk texture covers ``scene.desk_size`` (or the desk tags' extent) at ``px_per_m``: a
    100 x 100 m desk at 2500 px/m would be 62.5 billion texels (233 GiB).
    """
    scene = layout.scene
    if scene.desk_size is not None:
        extent = np.asarray(scene.desk_size, dtype=float)
        field = "scene.desk_size"
    else:
        centers = np.array([t.center for t in layout.desk])
        reach = max(t.size for t in layout.desk)
        extent = centers.max(axis=0) - centers.min(axis=0) + 4 * reach
        field = "markers.desk"
    texels = 0.0
    for size in (extent, scene.sheet_size, scene.robot_size):
        texels += float(np.prod(np.asarray(size, dtype=float) * px_per_m + 10.0))
    if not texels <= MAX_TEXTURE_TEXELS:
        area = MAX_TEXTURE_TEXELS / px_per_m**2
        raise InvalidValueError(
            field,
            [float(x) for x in extent],
            f"a desk that fits the synthetic camera's {MAX_TEXTURE_TEXELS / 1e6:.0f} million "
            f"texels at {px_per_m:g} px/m (at most about {area:.3g} m^2)",
        )


@dataclass
class _Layer:
    """A texture (grey and alpha) and its placement: texel (col, row) of host point (x, y) is
    ``((x - x0) * ppm - 0.5, (y1 - y) * ppm - 0.5)`` (OpenCV pixel centres are integers)."""

    texture: np.ndarray  # (H, W, 2) float32: grey, alpha
    x0: float
    y1: float
    ppm: float


class SyntheticCamera:
    """Renders frames of one layout seen by one camera; textures and rays are computed once.

    Args:
        layout: the tags, and ``layout.scene`` for the desk, sheet and plate sizes.
        camera: intrinsics and pose.
        options: see :class:`RenderOptions`.
    """

    def __init__(self, layout: Layout, camera: Camera, options: RenderOptions | None = None):
        self._cv2 = _cv.cv2()
        self.layout = layout
        self.camera = camera
        self.options = options or RenderOptions()
        check_texture_budget(layout, self.options.texture_px_per_m)
        w, h = camera.intrinsics.size
        self.size = (w, h)
        self._rays = pixel_rays(camera)
        center = camera.pose.center_desk
        # pre-filter width: texels per image pixel at the desk plane below the image centre
        dist = float(np.linalg.norm(center - self._hit(0.0, h // 2, w // 2)))
        ratio = self.options.texture_px_per_m * dist / camera.intrinsics.focal_px
        self._prefilter = max(0.0, 0.5 * ratio)
        self._desk_layer = self._make_desk_layer()
        self._sheet_layer = self._make_rect_layer(
            layout.scene.sheet_size,
            self.options.sheet_gray,
            layout.sheet,
            quiet_zone=False,
            print_kind=self.options.sheet_print,
        )
        self._plate_layer = self._make_rect_layer(
            layout.scene.robot_size, self.options.plate_gray, (layout.robot,), quiet_zone=True
        )
        xy0 = plane_points(camera, self._rays, 0.0)
        self._desk_xy = xy0
        self._robot_xy = plane_points(camera, self._rays, layout.robot.height)
        self._background = self._sample(self._desk_layer, xy0[..., 0], xy0[..., 1])[..., 0]
        self._background[~np.isfinite(xy0[..., 0])] = self.options.floor_gray

    def degraded(self, options: RenderOptions) -> SyntheticCamera:
        """The same camera and textures with another degradation (blur, noise, lighting
        gradient, motion blur): much cheaper than a new camera. Raises InvalidValueError when
        ``options`` changes what the textures are made of (greys, print, grain, objects)."""
        painted = (
            "texture_px_per_m",
            "desk_gray",
            "floor_gray",
            "sheet_gray",
            "plate_gray",
            "sheet_print",
            "ink_gray",
            "wood_grain",
            "desk_objects",
            "texture_seed",
        )
        for name in painted:
            if getattr(options, name) != getattr(self.options, name):
                raise InvalidValueError(
                    f"render.{name}",
                    getattr(options, name),
                    f"{getattr(self.options, name)!r} "
                    "(the textures are painted; make a new SyntheticCamera to change them)",
                )
        out = copy.copy(self)
        out.options = options
        return out

    # --- geometry ---------------------------------------------------------------------------

    def _hit(self, height: float, row: int, col: int) -> FloatArray:
        c = self.camera.pose.center_desk
        d = self._rays[row, col]
        s = (height - c[2]) / d[2]
        return c + s * d

    # --- textures ---------------------------------------------------------------------------

    def _make_desk_layer(self) -> _Layer:
        scene = self.layout.scene
        centers = np.array([t.center for t in self.layout.desk])
        reach = max(t.size for t in self.layout.desk)
        if scene.desk_size is not None:
            lo = np.zeros(2)
            hi = np.asarray(scene.desk_size, dtype=float)
        else:
            lo = centers.min(axis=0) - 2 * reach
            hi = centers.max(axis=0) + 2 * reach
        ppm = self.options.texture_px_per_m
        cols = math.ceil((hi[0] - lo[0]) * ppm)
        rows = math.ceil((hi[1] - lo[1]) * ppm)
        tex = np.full((rows, cols), self.options.desk_gray, dtype=np.float32)
        layer = _Layer(np.empty(0), float(lo[0]), float(hi[1]), ppm)
        rng = np.random.default_rng(self.options.texture_seed)
        if self.options.wood_grain > 0:
            tex += _wood_grain(rows, cols, ppm, self.options.wood_grain, rng)
        if self.options.desk_objects:
            _paint_objects(self._cv2, tex, ppm, self.options.desk_objects, rng)
        for tag in self.layout.desk:
            self._paint_tag(tex, layer, tag, quiet_zone=True)
        return self._finish(tex, np.ones_like(tex), layer)

    def _make_rect_layer(
        self,
        size: FloatArray,
        gray: float,
        tags: tuple[TagSpec, ...],
        quiet_zone: bool,
        print_kind: str = "none",
    ) -> _Layer:
        """A rectangle of ``size`` [m] centred on its host frame's origin, with its tags."""
        ppm = self.options.texture_px_per_m
        pad = 4.0 / ppm
        hx, hy = 0.5 * float(size[0]), 0.5 * float(size[1])
        cols = math.ceil((2 * hx + 2 * pad) * ppm)
        rows = math.ceil((2 * hy + 2 * pad) * ppm)
        layer = _Layer(np.empty(0), -hx - pad, hy + pad, ppm)
        tex = np.full((rows, cols), gray, dtype=np.float32)
        # the rectangle itself: the part of each texel it covers (so that its edges sit where
        # they are to a small fraction of a texel, not on the texel grid)
        xs = layer.x0 + (np.arange(cols) + 0.5) / ppm
        ys = layer.y1 - (np.arange(rows) + 0.5) / ppm
        cover_x = np.clip((hx - np.abs(xs)) * ppm + 0.5, 0.0, 1.0)
        cover_y = np.clip((hy - np.abs(ys)) * ppm + 0.5, 0.0, 1.0)
        alpha = np.outer(cover_y, cover_x).astype(np.float32)
        if print_kind != "none":
            rng = np.random.default_rng(self.options.texture_seed + 1)
            _paint_print(self._cv2, tex, layer, (hx, hy), print_kind, self.options.ink_gray, rng)
        for tag in tags:
            self._paint_tag(tex, layer, tag, quiet_zone=quiet_zone)
        return self._finish(tex, alpha, layer)

    def _paint_tag(self, tex: np.ndarray, layer: _Layer, tag: TagSpec, quiet_zone: bool) -> None:
        """Paint a tag's cells (nearest texel: exact cell edges) into a texture."""
        cv2 = self._cv2
        info = self.layout.family_info
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, info.opencv_name))
        cells = info.cells
        bits = cv2.aruco.generateImageMarker(dictionary, tag.id, cells, borderBits=1)
        n = cells + 2 if quiet_zone else cells
        img = np.full((n, n), 255.0, dtype=np.float32)
        k = (n - cells) // 2
        img[k : k + cells, k : k + cells] = bits
        cell = tag.size / cells
        c, s = math.cos(tag.theta), math.sin(tag.theta)
        # continuous cell coords (a, b) -> tag frame (x, y) -> host -> continuous texel coords
        # x = (a - n/2) cell, y = (n/2 - b) cell; host = centre + R (x, y);
        # col = (hx - x0) ppm, row = (y1 - hy) ppm
        p = layer.ppm
        A = np.array(
            [
                [c * cell * p, s * cell * p, 0.0],
                [-s * cell * p, c * cell * p, 0.0],
            ]
        )
        # translation: the point a = b = n/2 (tag centre) goes to the tag centre's texel
        cx = (tag.center[0] - layer.x0) * p
        cy = (layer.y1 - tag.center[1]) * p
        A[0, 2] = cx - (A[0, 0] + A[0, 1]) * n / 2
        A[1, 2] = cy - (A[1, 0] + A[1, 1]) * n / 2
        # OpenCV maps pixel centres: centre coords = continuous - 0.5 on both sides
        A[:, 2] += A[:, :2] @ np.array([0.5, 0.5]) - 0.5
        rows, cols = tex.shape
        painted = cv2.warpAffine(
            img,
            A,
            (cols, rows),
            flags=cv2.INTER_NEAREST,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=-1.0,
        )
        mask = painted >= 0
        tex[mask] = painted[mask]

    def _finish(self, tex: np.ndarray, alpha: np.ndarray, layer: _Layer) -> _Layer:
        cv2 = self._cv2
        both = np.stack([tex, alpha], axis=-1).astype(np.float32)
        if self._prefilter > 0.3:
            both = cv2.GaussianBlur(both, (0, 0), self._prefilter)
        layer.texture = both
        return layer

    def _sample(self, layer: _Layer, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """(…, 2) grey and alpha of ``layer`` at host points (x, y) [m] (alpha 0 outside)."""
        cv2 = self._cv2
        map_x = ((x - layer.x0) * layer.ppm - 0.5).astype(np.float32)
        map_y = ((layer.y1 - y) * layer.ppm - 0.5).astype(np.float32)
        bad = ~np.isfinite(map_x) | ~np.isfinite(map_y)
        map_x[bad] = -1e6
        map_y[bad] = -1e6
        out: np.ndarray = cv2.remap(
            layer.texture,
            map_x,
            map_y,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(self.options.floor_gray, 0.0),
        )
        return out

    # --- frames -----------------------------------------------------------------------------

    def _composite(
        self,
        img: np.ndarray,
        layer: _Layer,
        T_desk_host: FloatArray,
        xy: np.ndarray,
        size: FloatArray,
    ) -> None:
        """Paint a moving rectangle layer over ``img`` where its host rectangle projects."""
        hx, hy = 0.5 * float(size[0]), 0.5 * float(size[1])
        x, y, th = (float(v) for v in T_desk_host)
        c, s = math.cos(th), math.sin(th)
        # rows/cols of the image whose plane points can fall in the rectangle
        r = math.hypot(hx, hy) + 4.0 / layer.ppm
        near = (np.abs(xy[..., 0] - x) <= r) & (np.abs(xy[..., 1] - y) <= r)
        rows = np.flatnonzero(near.any(axis=1))
        cols = np.flatnonzero(near.any(axis=0))
        if rows.size == 0 or cols.size == 0:
            return
        sl = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        dx = xy[sl][..., 0] - x
        dy = xy[sl][..., 1] - y
        lx = c * dx + s * dy
        ly = -s * dx + c * dy
        ga = self._sample(layer, lx, ly)
        alpha = ga[..., 1]
        img[sl] = img[sl] * (1.0 - alpha) + ga[..., 0] * alpha

    def render(self, state: State, rng: np.random.Generator) -> np.ndarray:
        """The (H, W) uint8 grey image of ``state`` (robot pose, sheet pose; desk frame)."""
        img = self._background.copy()
        scene = self.layout.scene
        self._composite(
            img, self._sheet_layer, np.asarray(state.T_desk_sheet), self._desk_xy, scene.sheet_size
        )
        self._composite(
            img, self._plate_layer, np.asarray(state.T_desk_robot), self._robot_xy, scene.robot_size
        )
        return _degrade(img, self.options, rng)


def pixel_rays(camera: Camera) -> FloatArray:
    """(H, W, 3) ray directions in the desk frame through every pixel centre (the distortion
    undone exactly). The last few cameras' rays are kept (undoing the distortion of every pixel
    is most of the cost of a new :class:`SyntheticCamera`); the array is read-only."""
    i, p = camera.intrinsics, camera.pose
    key = (
        tuple(i.size),
        i.matrix.tobytes(),
        np.asarray(i.distortion, dtype=float).tobytes(),
        p.R_cam_desk.tobytes(),
        p.t_cam_desk.tobytes(),
    )
    return _cached_rays(key, camera)


_RAYS: dict[tuple[object, ...], FloatArray] = {}


def _cached_rays(key: tuple[object, ...], camera: Camera) -> FloatArray:
    if key not in _RAYS:
        if len(_RAYS) >= 4:
            _RAYS.pop(next(iter(_RAYS)))
        rays = _pixel_rays(camera)
        rays.setflags(write=False)
        _RAYS[key] = rays
    return _RAYS[key]


def _pixel_rays(camera: Camera) -> FloatArray:
    w, h = camera.intrinsics.size
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    pts = np.stack([u.ravel(), v.ravel()], axis=-1)
    xy = undistort(camera.intrinsics, pts).reshape(h, w, 2)
    dirs_cam = np.concatenate([xy, np.ones((h, w, 1))], axis=-1)
    rays: FloatArray = dirs_cam @ camera.pose.R_cam_desk  # R^T d, row-wise
    return rays


def plane_points(camera: Camera, rays: FloatArray, height: float) -> FloatArray:
    """(H, W, 2) [m] desk x, y where each ray meets the plane z = height (NaN where it does not,
    in front of the camera)."""
    c = camera.pose.center_desk
    dz = rays[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (height - c[2]) / dz
    s = np.where(s > 0, s, np.nan)
    return np.stack([c[0] + s * rays[..., 0], c[1] + s * rays[..., 1]], axis=-1)


def render_plane(
    texture: np.ndarray,
    size_m: tuple[float, float],
    camera: Camera,
    rng: np.random.Generator,
    options: RenderOptions | None = None,
    background: float = 60.0,
) -> np.ndarray:
    """A flat picture (grey uint8 ``texture`` covering [0, w] x [0, h] m of the plane z = 0,
    its top row at y = h) seen by ``camera``, degraded like :meth:`SyntheticCamera.render`.
    The calibration tests photograph a ChArUco board with it."""
    cv2 = _cv.cv2()
    opts = options or RenderOptions()
    xy = plane_points(camera, pixel_rays(camera), 0.0)
    cols = texture.shape[1]
    ppm = cols / float(size_m[0])
    centre = np.array([size_m[0] / 2, size_m[1] / 2, 0.0])
    dist = float(np.linalg.norm(camera.pose.center_desk - centre))
    ratio = ppm * dist / camera.intrinsics.focal_px  # texels per pixel at the centre
    tex = texture.astype(np.float32)
    if ratio > 0.6:
        tex = cv2.GaussianBlur(tex, (0, 0), 0.5 * ratio)
    map_x = (xy[..., 0] * ppm - 0.5).astype(np.float32)
    map_y = ((float(size_m[1]) - xy[..., 1]) * ppm - 0.5).astype(np.float32)
    bad = ~np.isfinite(map_x) | ~np.isfinite(map_y)
    map_x[bad] = -1e6
    map_y[bad] = -1e6
    img = cv2.remap(
        tex,
        map_x,
        map_y,
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=background,
    )
    return _degrade(img, opts, rng)


def _degrade(img: np.ndarray, opts: RenderOptions, rng: np.random.Generator) -> np.ndarray:
    """Lighting gradient, motion blur, lens blur, noise; rounded to uint8."""
    cv2 = _cv.cv2()
    h, w = img.shape[:2]
    if opts.gradient > 0:
        img = img * _lighting((w, h), opts.gradient, opts.gradient_angle)
    if opts.motion_blur_px > 0:
        img = cv2.filter2D(img, -1, _streak(opts.motion_blur_px, opts.motion_blur_angle))
    if opts.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), opts.blur_sigma_px)
    if opts.noise_sigma > 0:
        img = img + opts.noise_sigma * rng.standard_normal(img.shape, dtype=np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


@functools.lru_cache(maxsize=4)
def _lighting(size: tuple[int, int], gradient: float, angle: float) -> np.ndarray:
    """Brightness factor: ``1 + gradient`` times the position across the image along
    ``angle``, from -1/2 to 1/2 of the width."""
    w, h = size
    u, v = np.meshgrid(np.arange(w) - w / 2, np.arange(h) - h / 2)
    ramp = (u * math.cos(angle) + v * math.sin(angle)) / w
    return (1.0 + gradient * ramp).astype(np.float32)


def _streak(length_px: float, angle: float) -> np.ndarray:
    """A normalised line kernel ``length_px`` long in direction ``angle`` (anti-aliased ends)."""
    half = math.ceil(length_px / 2) + 1
    n = 2 * half + 1
    k = np.zeros((n, n), dtype=np.float32)
    steps = max(2, math.ceil(length_px * 4))
    for t in np.linspace(-length_px / 2, length_px / 2, steps):
        u = half + t * math.cos(angle)
        v = half + t * math.sin(angle)
        i0, j0 = math.floor(v), math.floor(u)
        fv, fu = v - i0, u - j0
        k[i0, j0] += (1 - fv) * (1 - fu)
        k[i0, j0 + 1] += (1 - fv) * fu
        k[i0 + 1, j0] += fv * (1 - fu)
        k[i0 + 1, j0 + 1] += fv * fu
    return k / k.sum()


def _wood_grain(
    rows: int, cols: int, ppm: float, amplitude: float, rng: np.random.Generator
) -> np.ndarray:
    """Wood grain: streaks along the desk's x axis, their phase wandering slowly (rings cut
    lengthwise), plus fine fibres; values in about [-amplitude, amplitude]. Computed at a
    quarter of the texture's resolution (rings are millimetres apart) and enlarged."""
    cv2 = _cv.cv2()
    q = 4
    r4, c4 = max(2, rows // q), max(2, cols // q)
    y = (np.arange(r4, dtype=np.float32)[:, None] + 0.5) * q / ppm
    x = (np.arange(c4, dtype=np.float32)[None, :] + 0.5) * q / ppm
    waves = np.zeros((r4, c4), dtype=np.float32)
    for _ in range(3):
        k = rng.uniform(2.0, 6.0)  # wander, 1/m
        a, p = rng.uniform(0.005, 0.02), rng.uniform(0, 2 * math.pi)
        waves += (a * np.sin(2 * math.pi * k * x + p)).astype(np.float32)
    period = rng.uniform(0.006, 0.012)  # m between rings
    grain = np.sin(2 * math.pi * (y + waves) / period) ** 3
    grain = cv2.resize(grain.astype(np.float32), (cols, rows), interpolation=cv2.INTER_LINEAR)
    fibres = rng.standard_normal((rows, 1)).astype(np.float32) * 0.3
    return (amplitude * (0.8 * grain + fibres)).astype(np.float32)


def _paint_objects(
    cv2: Any, tex: np.ndarray, ppm: float, count: int, rng: np.random.Generator
) -> None:
    """Light objects on the desk: cards, scraps and discs of 3-12 cm, grey 200-250."""
    rows, cols = tex.shape
    for _ in range(count):
        gray = float(rng.uniform(200, 250))
        c = (float(rng.uniform(0.1, 0.9) * cols), float(rng.uniform(0.1, 0.9) * rows))
        size = rng.uniform(0.03, 0.12, 2) * ppm
        if rng.random() < 0.4:
            cv2.circle(tex, (round(c[0]), round(c[1])), round(size[0] / 2), gray, -1)
        else:
            box = ((c[0], c[1]), (float(size[0]), float(size[1])), float(rng.uniform(0, 180)))
            pts = cv2.boxPoints(box).astype(np.int32)
            cv2.fillConvexPoly(tex, pts, gray)


def _paint_print(
    cv2: Any,
    tex: np.ndarray,
    layer: _Layer,
    half: tuple[float, float],
    kind: str,
    ink: float,
    rng: np.random.Generator,
) -> None:
    """Print on a sheet texture: lines of words (``"text"``) or a drawing (``"drawing"``)."""
    hx, hy = half
    p = layer.ppm

    def px(x: float, y: float) -> tuple[int, int]:
        return round((x - layer.x0) * p), round((layer.y1 - y) * p)

    if kind == "text":
        margin, pitch, height = 0.015, 0.006, 0.0028
        y = hy - margin - height
        while y > -hy + margin:
            x = -hx + margin
            end = hx - margin - (rng.uniform(0, 0.1) if rng.random() < 0.2 else 0.0)
            while x < end:
                word = min(float(rng.uniform(0.006, 0.03)), end - x)
                cv2.rectangle(tex, px(x, y + height), px(x + word, y), ink, -1)
                x += word + 0.0025
            y -= pitch
        return
    # a drawing: a frame 8 mm inside the edge, strokes, circles
    w = max(1, round(0.0015 * p))
    cv2.rectangle(tex, px(-hx + 0.008, hy - 0.008), px(hx - 0.008, -hy + 0.008), ink, w)
    for _ in range(6):
        pts = np.array(
            [
                px(float(rng.uniform(-hx, hx) * 0.9), float(rng.uniform(-hy, hy) * 0.9))
                for _ in range(5)
            ],
            dtype=np.int32,
        )
        cv2.polylines(tex, [pts.reshape(-1, 1, 2)], False, ink, round(rng.uniform(1, 4) * w))
    for _ in range(3):
        c = px(float(rng.uniform(-0.6, 0.6) * hx), float(rng.uniform(-0.6, 0.6) * hy))
        cv2.circle(tex, c, round(float(rng.uniform(0.01, 0.05)) * p), ink, 2 * w)


def random_state(rng: np.random.Generator, desk_size: FloatArray, sheet_size: FloatArray) -> State:
    """A plausible State: the sheet anywhere on the desk (fully on it, any angle), the robot
    behind it with its hands on the sheet, turned a little against it."""
    w, d = (float(v) for v in desk_size)
    half_diag = 0.5 * math.hypot(float(sheet_size[0]), float(sheet_size[1]))
    reach = half_diag + 0.12
    T_desk_sheet = np.array(
        [
            rng.uniform(reach, w - reach),
            rng.uniform(reach, d - reach),
            rng.uniform(-math.pi, math.pi),
        ]
    )
    T_sheet_robot = np.array(
        [
            -0.5 * float(sheet_size[0]) + rng.uniform(0.0, 0.03),
            rng.uniform(-0.04, 0.04),
            rng.uniform(-0.3, 0.3),
        ]
    )
    return State(se2.compose(T_desk_sheet, T_sheet_robot), T_sheet_robot)


def render(
    state: State,
    layout: Layout,
    camera: Camera,
    rng: np.random.Generator,
    options: RenderOptions | None = None,
) -> np.ndarray:
    """One synthetic frame; for many frames of one set-up keep a :class:`SyntheticCamera`."""
    return SyntheticCamera(layout, camera, options).render(state, rng)
