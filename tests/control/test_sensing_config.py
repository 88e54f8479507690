"""The scenario's [sensing] table: defaults, values, every bad value refused naming its key."""

from __future__ import annotations

import tomllib

import pytest
from control_support import SCENARIOS

from mobipulator.errors import InvalidValueError, ScenarioError
from mobipulator.scenario import scenario_from_dict
from mobipulator.sensing import SensingConfig


def _data(**sensing: object) -> dict:
    data = tomllib.loads((SCENARIOS / "a5-open.toml").read_text())
    if sensing:
        data["sensing"] = dict(sensing)
    return data


def test_defaults_are_the_documented_ones() -> None:
    sc = scenario_from_dict(_data())
    assert sc.sensing == SensingConfig(10.0, 0.08, 0.0005, 0.005, 0.0, 0)


def test_values_are_read() -> None:
    sc = scenario_from_dict(_data(rate_hz=30, latency_s=0.1, dropout=0.25, seed=7))
    assert sc.sensing.rate_hz == 30.0
    assert sc.sensing.latency_s == 0.1
    assert sc.sensing.dropout == 0.25
    assert sc.sensing.seed == 7
    assert sc.sensing.period_s == pytest.approx(1 / 30)


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("rate_hz", 0),
        ("rate_hz", float("nan")),
        ("rate_hz", 5000),
        ("latency_s", -0.01),
        ("latency_s", True),
        ("position_noise_m", -1e-3),
        ("angle_noise_rad", "0.1"),
        ("dropout", 1.0),
        ("dropout", -0.1),
        ("seed", -1),
        ("seed", 1.5),
        ("fps", 10),
    ],
)
def test_bad_values_name_the_key(key: str, value: object) -> None:
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(_data(**{key: value}), source="x.toml")
    assert exc.value.field == f"sensing.{key}"
    assert str(exc.value).startswith("x.toml: sensing.")


def test_not_a_table() -> None:
    data = _data()
    data["sensing"] = 3
    with pytest.raises(ScenarioError, match="sensing"):
        scenario_from_dict(data)


def test_config_checks_itself() -> None:
    with pytest.raises(InvalidValueError, match=r"sensing\.rate_hz"):
        SensingConfig(rate_hz=-1.0)
