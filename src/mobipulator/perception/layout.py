"""The camera layout file: camera intrinsics and where every fiducial tag sits (docs/camera.md).

A tag's frame has its origin at the tag's centre, x toward the right of the printed tag and y
toward its top; the detector's corners top-left, top-right, bottom-right, bottom-left sit at
``(-s/2, s/2), (s/2, s/2), (s/2, -s/2), (-s/2, -s/2)`` for a tag of side ``s`` (the outer black
square). ``theta`` turns the tag frame in its host frame (desk, robot or sheet). Lengths in
metres, angles in radians, image sizes in pixels.

This module reads and checks the file; it needs neither OpenCV nor an image.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from mobipulator import geometry
from mobipulator.errors import InvalidValueError, MissingDependencyError, is_finite_number
from mobipulator.inputs import load_toml, parse_toml
from mobipulator.robot import DEFAULT_ROBOT
from mobipulator.se2 import FloatArray, rotation


@dataclass(frozen=True)
class Family:
    """A tag family: its OpenCV dictionary, how many ids it has, the cells across its black square.

    Attributes:
        name: the name used in layout files (``tag36h11``, ``DICT_4X4_50``).
        opencv_name: the ``cv2.aruco`` dictionary constant.
        count: number of ids (0 .. count - 1).
        cells: cells across the outer black square (data bits plus a one-cell black border).
        apriltag_name: the family's name in the AprilTag libraries, or None for ArUco families.
    """

    name: str
    opencv_name: str
    count: int
    cells: int
    apriltag_name: str | None = None


def _aruco_families() -> list[Family]:
    out = []
    for bits in (4, 5, 6, 7):
        for n in (50, 100, 250, 1000):
            name = f"DICT_{bits}X{bits}_{n}"
            out.append(Family(name, name, n, bits + 2))
    out.append(Family("DICT_ARUCO_ORIGINAL", "DICT_ARUCO_ORIGINAL", 1024, 7))
    return out


FAMILIES: dict[str, Family] = {
    f.name: f
    for f in [
        Family("tag16h5", "DICT_APRILTAG_16h5", 30, 6, "tag16h5"),
        Family("tag25h9", "DICT_APRILTAG_25h9", 35, 7, "tag25h9"),
        Family("tag36h10", "DICT_APRILTAG_36h10", 2320, 8, "tag36h10"),
        Family("tag36h11", "DICT_APRILTAG_36h11", 587, 8, "tag36h11"),
        *_aruco_families(),
    ]
}


@dataclass(frozen=True)
class CameraIntrinsics:
    """A pinhole camera with OpenCV's lens distortion.

    Attributes:
        size: (width, height) of the image [px].
        matrix: (3, 3) camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` [px].
        distortion: (5,) OpenCV coefficients k1 k2 p1 p2 k3 (dimensionless).
    """

    size: tuple[int, int]
    matrix: FloatArray
    distortion: FloatArray = field(default_factory=lambda: np.zeros(5))

    @property
    def focal_px(self) -> float:
        """Mean of fx and fy [px]."""
        return 0.5 * float(self.matrix[0, 0] + self.matrix[1, 1])

    @classmethod
    def ideal(cls, size: tuple[int, int], focal_px: float) -> CameraIntrinsics:
        """Square pixels, principal point at the image centre, no distortion."""
        w, h = size
        matrix = np.array([[focal_px, 0.0, w / 2.0], [0.0, focal_px, h / 2.0], [0.0, 0.0, 1.0]])
        return cls((int(w), int(h)), matrix, np.zeros(5))


@dataclass(frozen=True)
class TagSpec:
    """One tag of the layout.

    Attributes:
        id: the tag's id in its family.
        center: (2,) [m] the tag's centre in its host frame (desk, robot or sheet).
        size: [m] side of the tag's outer black square.
        theta: [rad] the tag frame's angle in the host frame.
        height: [m] above the desk plane (the robot's tag; 0 for desk and sheet tags).
    """

    id: int
    center: FloatArray
    size: float
    theta: float = 0.0
    height: float = 0.0

    def corners_host(self) -> FloatArray:
        """(4, 2) [m] corners TL, TR, BR, BL in the host frame (the detector's order)."""
        h = 0.5 * self.size
        local = np.array([[-h, h], [h, h], [h, -h], [-h, -h]])
        return np.asarray(self.center) + local @ rotation(self.theta).T


@dataclass(frozen=True)
class SceneSize:
    """Sizes the tracker does not need but the overlay and the synthetic camera draw.

    Attributes:
        desk_size: (width, depth) [m], or None to draw no desk outline.
        sheet_size: (length_x, length_y) [m] of the sheet (A4 unless given).
        robot_size: (length, width) [m] of the robot's top plate, centred on the robot frame.
    """

    desk_size: FloatArray | None = None
    sheet_size: FloatArray = field(
        default_factory=lambda: np.array(geometry.SHEET_PRESETS["A4"], dtype=float)
    )
    robot_size: FloatArray = field(
        default_factory=lambda: 2.0 * np.abs(DEFAULT_ROBOT.footprint()[0])
    )


@dataclass(frozen=True)
class Layout:
    """A camera layout: the optional intrinsics and every tag.

    Attributes:
        family: the tag family, a key of :data:`FAMILIES`.
        desk: the desk's tags (at least 4), on the desk plane, desk frame.
        robot: the robot's tag, robot frame, at ``robot.height`` above the desk.
        sheet: the sheet's tags, sheet frame, on the desk plane; none: the sheet is tracked
            by its outline (:mod:`mobipulator.perception.sheet_outline`).
        camera: the intrinsics, or None to estimate the focal length from the desk tags.
        scene: sizes used for drawing, and the sheet's size for its outline.
        sheet_outline: track the sheet by its outline too when it has tags (``[scene]
            sheet_outline = true``); a layout without sheet tags always does.
    """

    family: str
    desk: tuple[TagSpec, ...]
    robot: TagSpec
    sheet: tuple[TagSpec, ...]
    camera: CameraIntrinsics | None = None
    scene: SceneSize = field(default_factory=SceneSize)
    sheet_outline: bool = False

    @property
    def tracks_outline(self) -> bool:
        """True when the sheet is tracked by its outline (no sheet tags, or asked for)."""
        return self.sheet_outline or not self.sheet

    @property
    def family_info(self) -> Family:
        return FAMILIES[self.family]

    def all_tags(self) -> tuple[TagSpec, ...]:
        return (*self.desk, self.robot, *self.sheet)

    def role_of(self, tag_id: int) -> str | None:
        """``"desk"``, ``"robot"``, ``"sheet"`` or None for an id the layout does not know."""
        if tag_id == self.robot.id:
            return "robot"
        if any(t.id == tag_id for t in self.desk):
            return "desk"
        if any(t.id == tag_id for t in self.sheet):
            return "sheet"
        return None

    def with_camera(self, camera: CameraIntrinsics | None) -> Layout:
        return replace(self, camera=camera)


#: Largest layout file [bytes]: every id of the largest family with comments is about 300 kB.
MAX_LAYOUT_BYTES = 4 << 20


# --- reading ------------------------------------------------------------------------------------

_TOP_KEYS = {"camera", "markers", "scene"}
_CAMERA_KEYS = {"size", "matrix", "distortion"}
_MARKERS_KEYS = {"family", "desk", "robot", "sheet"}
_TAG_KEYS = {"id", "center", "size", "theta"}
_ROBOT_TAG_KEYS = _TAG_KEYS | {"height"}
_SCENE_KEYS = {"desk_size", "sheet_size", "robot_size", "sheet_outline"}

# Accepted ranges: a value outside them is a typo, and it would reach OpenCV's solvers as an
# overflow (fx = 1e-300, a distortion of 1e300, a tag at 1e200 m) and come out as NaN.
#: |x|, |y| of a tag centre [m] and each side of a scene size [m] (the scenario's desk limit).
COORDINATE_LIMIT_M = 100.0
#: Side of a tag [m].
TAG_SIZE_RANGE_M = (1e-3, 10.0)
#: Height of the robot's tag above the desk [m].
MAX_TAG_HEIGHT_M = 10.0
#: |theta| of a tag [rad].
MAX_THETA_RAD = 1000.0
#: Width and height of a camera image [px].
IMAGE_SIDE_RANGE_PX = (16, 20000)
#: Focal lengths fx, fy [px].
FOCAL_RANGE_PX = (1.0, 1e5)
#: |k1|, |k2|, |k3| and |p1|, |p2| of the distortion.
MAX_RADIAL = 100.0
MAX_TANGENTIAL = 1.0


class _Reader:
    def __init__(self, source: str | None) -> None:
        self.source = source

    def error(self, key: str, value: Any, accepted: str) -> InvalidValueError:
        return InvalidValueError(key, value, accepted, self.source)

    def table(self, data: Any, key: str, keys: set[str]) -> Mapping[str, Any]:
        if not isinstance(data, Mapping):
            raise self.error(key, data, "a table")
        unknown = sorted(set(data) - keys)
        if unknown:
            raise self.error(f"{key}.{unknown[0]}", data[unknown[0]], f"one of {sorted(keys)}")
        return data

    def number(
        self,
        data: Mapping[str, Any],
        key: str,
        name: str,
        accepted: str,
        lo: float,
        lo_open: bool = False,
        default: float | None = None,
        hi: float = math.inf,
    ) -> float:
        if name not in data:
            if default is None:
                raise self.error(f"{key}.{name}", None, f"{accepted} (required)")
            return default
        v = data[name]
        if not is_finite_number(v) or v < lo or (lo_open and v == lo) or v > hi:
            raise self.error(f"{key}.{name}", v, accepted)
        return float(v)

    def vector(
        self,
        value: Any,
        key: str,
        n: int,
        accepted: str,
        positive: bool = False,
        limit: float = COORDINATE_LIMIT_M,
    ) -> FloatArray:
        ok = (
            isinstance(value, list)
            and len(value) == n
            and all(
                is_finite_number(x) and (not positive or x > 0) and abs(x) <= limit for x in value
            )
        )
        if not ok:
            raise self.error(key, value, accepted)
        return np.array(value, dtype=float)

    def tag(self, data: Any, key: str, family: Family, robot: bool) -> TagSpec:
        t = self.table(data, key, _ROBOT_TAG_KEYS if robot else _TAG_KEYS)
        tag_id = t.get("id")
        if (
            not isinstance(tag_id, int)
            or isinstance(tag_id, bool)
            or not (0 <= tag_id < family.count)
        ):
            raise self.error(
                f"{key}.id", tag_id, f"an integer 0..{family.count - 1} (family {family.name})"
            )
        if "center" not in t:
            raise self.error(f"{key}.center", None, "[x, y] in metres (required)")
        lim = COORDINATE_LIMIT_M
        center = self.vector(t["center"], f"{key}.center", 2, f"[x, y] within +/-{lim:g} m")
        s_lo, s_hi = TAG_SIZE_RANGE_M
        size = self.number(t, key, "size", f"a side in [{s_lo:g}, {s_hi:g}] m", s_lo, hi=s_hi)
        theta = t.get("theta", 0.0)
        if not is_finite_number(theta) or abs(theta) > MAX_THETA_RAD:
            raise self.error(f"{key}.theta", theta, f"a number within +/-{MAX_THETA_RAD:g} rad")
        height = 0.0
        if robot:
            height = self.number(
                t,
                key,
                "height",
                f"a height in [0, {MAX_TAG_HEIGHT_M:g}] m",
                0.0,
                hi=MAX_TAG_HEIGHT_M,
            )
        return TagSpec(tag_id, center, size, float(theta), height)

    def camera(self, data: Any) -> CameraIntrinsics | None:
        """The [camera] table: image ``size`` [px], ``matrix`` [px] and ``distortion``
        (OpenCV's k1, k2, p1, p2, k3); None without a matrix (the focal length is then
        estimated per frame)."""
        c = self.table(data, "camera", _CAMERA_KEYS)
        if "matrix" not in c:
            if "distortion" in c:
                raise self.error(
                    "camera.distortion", c["distortion"], "no distortion without camera.matrix"
                )
            return None
        size = self._camera_size(c.get("size"))
        matrix = self._camera_matrix(c["matrix"], size)
        dist = self._camera_distortion(c["distortion"]) if "distortion" in c else np.zeros(5)
        return CameraIntrinsics((size[0], size[1]), matrix, dist)

    def _camera_size(self, size: Any) -> list[int]:
        """``camera.size``: [width, height] [px], integers in :data:`IMAGE_SIDE_RANGE_PX`."""
        side_lo, side_hi = IMAGE_SIDE_RANGE_PX
        if not (
            isinstance(size, list)
            and len(size) == 2
            and all(
                isinstance(x, int) and not isinstance(x, bool) and side_lo <= x <= side_hi
                for x in size
            )
        ):
            raise self.error(
                "camera.size", size, f"[width, height] in pixels, integers {side_lo}..{side_hi}"
            )
        return size

    def _camera_matrix(self, m: Any, size: list[int]) -> FloatArray:
        """``camera.matrix``: (3, 3) [px] upper triangular with fx, fy in
        :data:`FOCAL_RANGE_PX`, ``|skew| <= fx`` and the principal point inside an image of
        ``size`` (width, height) [px]."""
        rows_ok = (
            isinstance(m, list)
            and len(m) == 3
            and all(
                isinstance(r, list) and len(r) == 3 and all(is_finite_number(x) for x in r)
                for r in m
            )
        )
        f_lo, f_hi = FOCAL_RANGE_PX
        accepted = (
            f"[[fx, s, cx], [0, fy, cy], [0, 0, 1]] (px) with fx, fy in [{f_lo:g}, {f_hi:g}], "
            "|s| <= fx and (cx, cy) inside the image"
        )
        if not rows_ok:
            raise self.error("camera.matrix", m, accepted)
        matrix = np.array(m, dtype=float)
        w, h = size
        if not (
            f_lo <= matrix[0, 0] <= f_hi
            and f_lo <= matrix[1, 1] <= f_hi
            and abs(matrix[0, 1]) <= matrix[0, 0]
            and 0 <= matrix[0, 2] <= w
            and 0 <= matrix[1, 2] <= h
            and matrix[1, 0] == 0
            and np.array_equal(matrix[2], [0.0, 0.0, 1.0])
        ):
            raise self.error("camera.matrix", m, accepted)
        return matrix

    def _camera_distortion(self, d: Any) -> FloatArray:
        """``camera.distortion``: (5,) k1, k2, p1, p2, k3 within :data:`MAX_RADIAL` (k) and
        :data:`MAX_TANGENTIAL` (p)."""
        limits = (MAX_RADIAL, MAX_RADIAL, MAX_TANGENTIAL, MAX_TANGENTIAL, MAX_RADIAL)
        ok = (
            isinstance(d, list)
            and len(d) == 5
            and all(is_finite_number(x) and abs(x) <= lim for x, lim in zip(d, limits, strict=True))
        )
        if not ok:
            raise self.error(
                "camera.distortion",
                d,
                f"[k1, k2, p1, p2, k3] with |k| <= {MAX_RADIAL:g} and |p| <= {MAX_TANGENTIAL:g}",
            )
        return np.array(d, dtype=float)

    def scene(self, data: Any) -> SceneSize:
        s = self.table(data, "scene", _SCENE_KEYS)
        out = SceneSize()
        accepted = f"[x, y] with numbers > 0 and <= {COORDINATE_LIMIT_M:g} (m)"
        desk = out.desk_size
        if "desk_size" in s:
            desk = self.vector(s["desk_size"], "scene.desk_size", 2, accepted, positive=True)
        sheet = out.sheet_size
        if "sheet_size" in s:
            sheet = self.vector(s["sheet_size"], "scene.sheet_size", 2, accepted, positive=True)
        robot = out.robot_size
        if "robot_size" in s:
            robot = self.vector(s["robot_size"], "scene.robot_size", 2, accepted, positive=True)
        return SceneSize(desk, sheet, robot)


def layout_from_dict(data: Mapping[str, Any], source: str | None = None) -> Layout:
    """Check a parsed layout file and build the :class:`Layout`.

    Raises:
        InvalidValueError: naming the key, the value and what is accepted.
    """
    r = _Reader(source)
    top = r.table(data, "layout", _TOP_KEYS)
    camera = r.camera(top["camera"]) if "camera" in top else None
    if "markers" not in top:
        raise r.error("markers", None, "a [markers] table (required)")
    m = r.table(top["markers"], "markers", _MARKERS_KEYS)
    fam_name = m.get("family", "tag36h11")
    if not isinstance(fam_name, str) or fam_name not in FAMILIES:
        raise r.error("markers.family", fam_name, f"one of {sorted(FAMILIES)}")
    family = FAMILIES[fam_name]

    desk_list = m.get("desk")
    if not isinstance(desk_list, list) or len(desk_list) < 4:
        raise r.error("markers.desk", desk_list, "a list of at least 4 [[markers.desk]] tags")
    desk = tuple(r.tag(d, f"markers.desk[{i}]", family, False) for i, d in enumerate(desk_list))
    if "robot" not in m or isinstance(m["robot"], list):
        raise r.error("markers.robot", m.get("robot"), "one [markers.robot] table (required)")
    robot = r.tag(m["robot"], "markers.robot", family, True)
    sheet_list = m.get("sheet", [])
    if not isinstance(sheet_list, list):
        raise r.error(
            "markers.sheet", sheet_list, "a list of [[markers.sheet]] tags (or none: the outline)"
        )
    sheet = tuple(r.tag(d, f"markers.sheet[{i}]", family, False) for i, d in enumerate(sheet_list))

    seen: dict[int, str] = {}
    named = [(f"markers.desk[{i}]", t) for i, t in enumerate(desk)]
    named += [("markers.robot", robot)]
    named += [(f"markers.sheet[{i}]", t) for i, t in enumerate(sheet)]
    for key, t in named:
        if t.id in seen:
            raise r.error(f"{key}.id", t.id, f"an id not already used (by {seen[t.id]})")
        seen[t.id] = key
    _check_desk_spread(r, desk)
    scene_table = top.get("scene", {})
    scene = r.scene(scene_table) if "scene" in top else SceneSize()
    outline = scene_table.get("sheet_outline", False) if isinstance(scene_table, Mapping) else False
    if not isinstance(outline, bool):
        raise r.error("scene.sheet_outline", outline, "true or false")
    if (outline or not sheet) and "sheet_size" not in scene_table:
        why = "no [[markers.sheet]] tags" if not sheet else "scene.sheet_outline = true"
        raise r.error(
            "scene.sheet_size",
            None,
            f"[length_x, length_y] of the sheet in metres (required: {why}, the sheet is "
            "tracked by its outline)",
        )
    return Layout(fam_name, desk, robot, sheet, camera, scene, outline)


def _check_desk_spread(r: _Reader, desk: tuple[TagSpec, ...]) -> None:
    """The desk tags must span an area: tags on one line leave the camera's tilt unknown."""
    centers = np.array([t.center for t in desk])
    spread = centers - centers.mean(axis=0)
    s = np.linalg.svd(spread, compute_uv=False)
    largest_tag = max(t.size for t in desk)
    if s[-1] / math.sqrt(len(desk)) < largest_tag:
        raise r.error(
            "markers.desk",
            [t.center.tolist() for t in desk],
            "desk tag centres that span an area, not a line (e.g. near the desk's corners)",
        )


def camera_from_dict(data: Mapping[str, Any], source: str | None = None) -> CameraIntrinsics | None:
    """The ``[camera]`` table ``data`` read as :func:`layout_from_dict` reads it (None when it
    has no ``matrix``); InvalidValueError naming the key otherwise."""
    return _Reader(source).camera(data)


def load_layout(path: str | Path) -> Layout:
    """Read a layout file (TOML).

    Raises:
        InvalidValueError: the file is missing, not TOML, or a key is out of range.
    """
    p = Path(path)
    data = load_toml(
        p, "a UTF-8 TOML marker layout", kind="layout file", max_bytes=MAX_LAYOUT_BYTES
    )
    return layout_from_dict(data, str(p))


# --- writing ------------------------------------------------------------------------------------


def _tomlkit() -> Any:
    try:
        import tomlkit
    except ImportError as exc:
        raise MissingDependencyError(
            f"writing a layout needs tomlkit, which is not installed ({exc}): "
            "pip install 'mobipulator[camera]'"
        ) from None
    return tomlkit


def _camera_table(camera: CameraIntrinsics) -> Any:
    tomlkit = _tomlkit()
    table = tomlkit.table()
    table["size"] = [int(camera.size[0]), int(camera.size[1])]
    table["matrix"] = [[round(float(x), 6) for x in row] for row in camera.matrix]
    dist = tomlkit.item([round(float(x), 8) for x in camera.distortion])
    dist.comment("k1 k2 p1 p2 k3")
    table["distortion"] = dist
    return table


def _camera_dict(camera: CameraIntrinsics) -> dict[str, Any]:
    return {
        "size": [int(camera.size[0]), int(camera.size[1])],
        "matrix": [[round(float(x), 6) for x in row] for row in camera.matrix],
        "distortion": [round(float(x), 8) for x in camera.distortion],
    }


def camera_toml(camera: CameraIntrinsics) -> str:
    """The ``[camera]`` table for ``camera`` (what ``camera calibrate`` writes)."""
    tomlkit = _tomlkit()
    doc = tomlkit.document()
    doc["camera"] = _camera_table(camera)
    return str(tomlkit.dumps(doc))


def replace_camera_section(text: str, camera: CameraIntrinsics, source: str = "layout") -> str:
    """``text`` (a layout file) with its ``[camera]`` table replaced by ours, or ours added.

    The file is edited by a TOML reader and writer (tomlkit), which keeps every other table,
    key and comment as it was, whatever way the old camera was written (``[ camera ]``, dotted
    ``camera.size`` keys). The result is read back: it must be the same data with only the
    camera changed, and, when it has ``[markers]``, a layout that loads; otherwise the file is
    refused as bad input and left alone (never a file that no longer loads).

    Raises:
        InvalidValueError: ``text`` is not TOML, has keys a layout does not have, or is a
            layout with an error (naming the key).
    """
    tomlkit = _tomlkit()
    expected = "a TOML camera layout to put the [camera] table into (docs/camera.md)"
    data = parse_toml(text, source, expected)
    r = _Reader(source)
    r.table(data, "layout", _TOP_KEYS)
    try:
        doc = tomlkit.parse(text)
    except Exception as exc:  # tomlkit's parse errors have no common base with tomllib's
        raise InvalidValueError("(syntax)", str(exc)[:80], expected, source) from None
    want = {k: v for k, v in data.items() if k != "camera"}
    want["camera"] = _camera_dict(camera)
    out = ""
    for in_place in (True, False):
        attempt = tomlkit.parse(text) if not in_place else doc
        if not in_place and "camera" in attempt:
            del attempt["camera"]
        try:
            attempt["camera"] = _camera_table(camera)
            out = str(tomlkit.dumps(attempt))
            if tomllib.loads(out) == want:
                break
        except Exception:  # a layout tomlkit cannot edit in place: try appending the table
            pass
    else:
        raise InvalidValueError(
            "-o", source, "a layout whose [camera] table can be replaced (write it as [camera])"
        )
    if "markers" in want:
        layout_from_dict(want, source)
    return out
