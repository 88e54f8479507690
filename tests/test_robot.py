"""Robot dimensions: defaults, derived geometry, and refusal of invalid values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mobipulator.errors import InvalidValueError, MobipulatorError
from mobipulator.robot import DEFAULT_ROBOT, WHEEL_NAMES, Robot

FIELDS = ("half_length", "half_width", "wheel_radius", "wheel_width", "max_wheel_speed")
BAD_VALUES = [0, 0.0, -0.01, -1, math.nan, math.inf, -math.inf, True, False, "0.06", None, [0.06]]


def test_defaults_are_the_seed_build() -> None:
    r = DEFAULT_ROBOT
    assert (r.a, r.b, r.c) == (0.06, 0.045, 0.0127)
    assert r.wheel_width == 0.008 and r.max_wheel_speed == 4.5  # S3004 on 5 V
    # 1 inch wheel diameter, axles 12 cm apart, track 9 cm.
    assert 2 * r.c == pytest.approx(0.0254)


def test_wheel_layout_follows_kinematics_md() -> None:
    r = Robot(half_length=2.0, half_width=1.0, wheel_radius=0.5)
    np.testing.assert_array_equal(
        r.wheel_positions(), [[2.0, 1.0], [2.0, -1.0], [-2.0, 1.0], [-2.0, -1.0]]
    )
    assert WHEEL_NAMES[1] == "front-left hand" and WHEEL_NAMES[4] == "rear-right foot"
    fp = r.footprint()
    hx, hy = 2.0 + 0.5, 1.0 + 0.5 * r.wheel_width
    np.testing.assert_allclose(fp, [[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    # Counter-clockwise.
    area = 0.5 * np.sum(fp[:, 0] * np.roll(fp[:, 1], -1) - fp[:, 1] * np.roll(fp[:, 0], -1))
    assert area == pytest.approx(4 * hx * hy)


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("value", BAD_VALUES, ids=repr)
def test_invalid_values_are_refused_naming_the_field(name: str, value: object) -> None:
    with pytest.raises(InvalidValueError) as info:
        Robot(**{name: value})  # type: ignore[arg-type]
    err = info.value
    assert isinstance(err, MobipulatorError) and isinstance(err, ValueError)
    assert err.field == f"robot.{name}"
    assert err.value is value
    assert f"robot.{name}" in str(err) and "> 0" in str(err)
    assert "\n" not in str(err)


def test_numbers_are_stored_as_float() -> None:
    r = Robot(half_length=1, half_width=np.float64(0.5), wheel_radius=0.1)
    assert type(r.half_length) is float and type(r.half_width) is float


def test_round_trip_and_unknown_key() -> None:
    r = Robot(0.07, 0.05, 0.015, 0.01, 5.0)
    assert Robot.from_dict(r.to_dict()) == r
    with pytest.raises(InvalidValueError, match=r"robot\.wheelbase") as info:
        Robot.from_dict({"wheelbase": 0.1}, source="x.toml")
    assert str(info.value).startswith("x.toml: ")
    with pytest.raises(InvalidValueError, match=r"x\.toml: robot\.half_width = -1"):
        Robot.from_dict({"half_width": -1}, source="x.toml")


def test_robot_is_frozen() -> None:
    with pytest.raises(AttributeError):
        DEFAULT_ROBOT.half_length = 1.0  # type: ignore[misc]
