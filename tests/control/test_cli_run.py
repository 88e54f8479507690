"""``mobipulator run``: JSON document, exit statuses, the picture, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from control_support import SCENARIOS
from PIL import Image

from mobipulator.cli import main

A5 = str(SCENARIOS / "a5-open.toml")


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_json_and_plot(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    png = tmp_path / "run.png"
    code, out, _ = _run(capsys, "run", A5, "--json", "--plot", str(png))
    assert code == 0
    doc = json.loads(out)
    assert doc["status"] == "exact" and doc["physics"] == "ideal" and doc["camera"] == "sim"
    assert {"final", "goal_error", "replans", "time_s", "events"} <= set(doc)
    assert doc["goal_error"]["position_m"] <= 0.003
    with Image.open(png) as im:
        assert im.size[0] > 800


def test_open_loop_text(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "run", A5, "--open-loop")
    assert code == 0  # the ideal world: the plan is exact
    assert "status: exact (open loop)" in out and "goal error" in out


def _with(tmp_path: Path, extra: str) -> str:
    text = Path(A5).read_text() + "\n" + extra
    p = tmp_path / "s.toml"
    p.write_text(text)
    return str(p)


def test_friction_open_loop_misses_and_exits_1(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    servos = "[physics]\nwheel_speed_gain = [1.06, 0.95, 1.04, 0.93]\n"
    code, out, _ = _run(
        capsys, "run", _with(tmp_path, servos), "--physics", "friction", "--open-loop", "--json"
    )
    assert code == 1
    doc = json.loads(out)
    assert doc["physics"] == "friction" and doc["status"] == "approximate"
    assert doc["goal_error"]["position_m"] > 0.01


def test_bad_sensing_value_exits_2(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out, err = _run(capsys, "run", _with(tmp_path, "[sensing]\nrate_hz = -5\n"))
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "sensing.rate_hz = -5" in err
