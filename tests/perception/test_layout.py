"""The layout file: the example reads, every bad value is named, the camera table round-trips."""

from __future__ import annotations

import copy
import tomllib

import numpy as np
import pytest
from camera_support import EXAMPLE_LAYOUT

from mobipulator.errors import InvalidValueError
from mobipulator.perception.layout import (
    CameraIntrinsics,
    layout_from_dict,
    load_layout,
    replace_camera_section,
)


def example_data() -> dict:
    return tomllib.loads(EXAMPLE_LAYOUT.read_text())


def test_example_layout_reads() -> None:
    layout = load_layout(EXAMPLE_LAYOUT)
    assert layout.family == "tag36h11"
    assert [t.id for t in layout.desk] == [0, 1, 2, 3, 4, 5]
    assert layout.robot.id == 10 and layout.robot.height == pytest.approx(0.05)
    assert len(layout.sheet) == 4
    assert layout.camera is not None and layout.camera.size == (1280, 960)
    assert layout.role_of(10) == "robot" and layout.role_of(21) == "sheet"
    assert layout.role_of(3) == "desk" and layout.role_of(99) is None


def test_tag_corners_follow_the_issue_convention() -> None:
    layout = load_layout(EXAMPLE_LAYOUT)
    tag = layout.desk[0]
    s = tag.size / 2
    expected = np.array([[-s, s], [s, s], [s, -s], [-s, -s]]) + tag.center
    np.testing.assert_allclose(tag.corners_host(), expected)
    turned = type(tag)(1, np.zeros(2), 2.0, theta=np.pi / 2)
    np.testing.assert_allclose(turned.corners_host()[0], [-1.0, -1.0], atol=1e-12)


def _set(data: dict, path: str, value: object) -> dict:
    out = copy.deepcopy(data)
    node = out
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if k.isdigit() else node[k]
    last = keys[-1]
    if value is _DELETE:
        del node[last]
    else:
        node[last] = value
    return out


_DELETE = object()


@pytest.mark.parametrize(
    ("path", "value", "field", "accepted"),
    [
        ("markers.family", "tag99h1", "markers.family", "tag36h11"),
        ("markers.desk.0.size", -0.05, "markers.desk[0].size", "[0.001, 10]"),
        ("markers.desk.0.size", 1e9, "markers.desk[0].size", "[0.001, 10]"),
        ("markers.family", ["tag36h11"], "markers.family", "tag36h11"),
        ("markers.desk.3.center", [1e200, 0.0], "markers.desk[3].center", "+/-100 m"),
        ("markers.sheet.0.theta", 1e300, "markers.sheet[0].theta", "+/-1000 rad"),
        (
            "camera.matrix",
            [[1e-300, 0, 640], [0, 800, 480], [0, 0, 1]],
            "camera.matrix",
            "fx, fy in [1, 100000]",
        ),
        ("camera.matrix", [[800, 0, 1e9], [0, 800, 480], [0, 0, 1]], "camera.matrix", "inside"),
        ("camera.distortion", [1e300, 0, 0, 0, 0], "camera.distortion", "|k| <= 100"),
        ("camera.size", [1280, 10**9], "camera.size", "16..20000"),
        ("markers.desk.1.id", 5000, "markers.desk[1].id", "0..586"),
        ("markers.desk.2.center", [0.1], "markers.desk[2].center", "[x, y]"),
        ("markers.desk.2.colour", "red", "markers.desk[2].colour", "one of"),
        ("markers.robot.height", _DELETE, "markers.robot.height", "required"),
        ("markers.robot.height", -0.01, "markers.robot.height", "[0, 10]"),
        ("markers.sheet.0.id", 0, "markers.sheet[0].id", "already used"),
        ("markers.sheet.0.theta", "up", "markers.sheet[0].theta", "rad"),
        ("camera.size", [1280], "camera.size", "[width, height]"),
        ("camera.matrix", [[1, 0, 0], [0, 1, 0]], "camera.matrix", "fx"),
        ("camera.matrix", [[-800.0, 0, 640], [0, 800, 480], [0, 0, 1]], "camera.matrix", "fx"),
        ("camera.distortion", [0.0, 0.0], "camera.distortion", "k1"),
        ("scene.sheet_size", [0.3, 0.0], "scene.sheet_size", "> 0"),
        ("lens", {}, "layout.lens", "one of"),
    ],
)
def test_bad_values_are_named(path: str, value: object, field: str, accepted: str) -> None:
    data = _set(example_data(), path, value)
    with pytest.raises(InvalidValueError) as info:
        layout_from_dict(data, "test.toml")
    assert info.value.field == field
    assert accepted in info.value.accepted
    assert str(info.value).startswith("test.toml: ")


def test_too_few_or_collinear_desk_tags() -> None:
    data = example_data()
    few = _set(data, "markers.desk", data["markers"]["desk"][:3])
    with pytest.raises(InvalidValueError, match="at least 4"):
        layout_from_dict(few)
    line = copy.deepcopy(data)
    for i, tag in enumerate(line["markers"]["desk"]):
        tag["center"] = [0.1 + 0.2 * i, 0.05]
    with pytest.raises(InvalidValueError, match="span an area"):
        layout_from_dict(line)


def test_layout_without_camera_matrix() -> None:
    data = example_data()
    del data["camera"]
    assert layout_from_dict(data).camera is None
    bare = {"camera": {"distortion": [0.0] * 5}, "markers": data["markers"]}
    with pytest.raises(InvalidValueError, match=r"camera\.matrix"):
        layout_from_dict(bare)


def test_missing_or_bad_file(tmp_path) -> None:
    with pytest.raises(InvalidValueError, match="readable"):
        load_layout(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[markers\nfamily = 1")
    with pytest.raises(InvalidValueError, match="valid TOML"):
        load_layout(bad)


def test_camera_section_replaced_and_read_back(tmp_path) -> None:
    camera = CameraIntrinsics(
        (640, 480),
        np.array([[500.5, 0.0, 320.25], [0.0, 501.0, 240.75], [0.0, 0.0, 1.0]]),
        np.array([-0.1, 0.02, 0.001, -0.002, 0.0]),
    )
    text = replace_camera_section(EXAMPLE_LAYOUT.read_text(), camera)
    assert text.count("[camera]") == 1
    path = tmp_path / "camera.toml"
    path.write_text(text)
    layout = load_layout(path)
    assert layout.camera is not None and layout.camera.size == (640, 480)
    np.testing.assert_allclose(layout.camera.matrix, camera.matrix, atol=1e-6)
    np.testing.assert_allclose(layout.camera.distortion, camera.distortion, atol=1e-8)
    assert len(layout.desk) == 6
