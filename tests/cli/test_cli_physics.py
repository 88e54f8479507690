"""``mobipulator simulate --physics``: the model override, the "physics" and "slip" keys."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from support import ROOT
from support import run_cli as run

SCENARIO = str(ROOT / "scenarios" / "a4-carry.toml")
PARK = str(ROOT / "plans" / "parallel-park.json")


def test_simulate_friction_json_has_physics_and_slip(capsys: pytest.CaptureFixture[str]) -> None:
    # The park is a maneuver, not a task: --no-goal (it leaves the sheet short of the goal).
    code, out, err = run(capsys, "simulate", SCENARIO, PARK, "--json", "--no-goal")
    ideal = json.loads(out)
    assert code == 0 and ideal["physics"] == "ideal"
    assert ideal["slip"] == {"feet_on_desk": 0.0, "hands_on_sheet": 0.0, "sheet_on_desk": 0.0}
    code, out, err = run(capsys, "simulate", SCENARIO, PARK, "--json", "--physics", "friction")
    real = json.loads(out)
    assert real["physics"] == "friction" and err == ""
    assert set(real["slip"]) == {"feet_on_desk", "hands_on_sheet", "sheet_on_desk"}
    assert real["slip"]["feet_on_desk"] > 0.001  # the park's pivots slip at the defaults
    assert real["final"]["robot"] != pytest.approx(ideal["final"]["robot"], abs=1e-4)
    code, out, _ = run(capsys, "simulate", SCENARIO, PARK, "--physics", "friction")
    assert "physics: friction; slip: feet_on_desk" in out


def test_scenario_model_and_bad_physics_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = Path(SCENARIO).read_text()
    good = tmp_path / "friction.toml"
    good.write_text(text + '\n[physics]\nmodel = "friction"\n')
    code, out, _ = run(capsys, "simulate", str(good), PARK, "--json")
    assert json.loads(out)["physics"] == "friction"
    code, out, _ = run(capsys, "simulate", str(good), PARK, "--json", "--physics", "ideal")
    assert json.loads(out)["physics"] == "ideal"
    bad = tmp_path / "bad.toml"
    bad.write_text(text + "\n[physics]\nmu_sheet_desk = -0.3\n")
    code, out, err = run(capsys, "simulate", str(bad), PARK, "--physics", "friction")
    lines = err.strip().splitlines()
    assert code == 2 and out == "" and len(lines) == 1
    assert "physics.mu_sheet_desk = -0.3" in lines[0] and lines[0].startswith("mobipulator")
