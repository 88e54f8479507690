"""Campaign specs: parsing, seeded sampling, and malformed specs refused naming the key."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from campaign_support import ROOT, write_spec

from mobipulator.campaign import CampaignSpecError, all_tasks, load_spec, spec_from_dict
from mobipulator.campaign.run import make_task
from mobipulator.campaign.spec import apply_parameters
from mobipulator.cli import main
from support import one_error_line, run_cli


def test_small_spec_parses(tmp_path: Path) -> None:
    spec = load_spec(write_spec(tmp_path))
    assert spec.name == "small"
    assert [s.label for s in spec.scenarios] == [
        str(ROOT / "scenarios/a4-carry.toml"),
        str(ROOT / "scenarios/a5-open.toml"),
    ]
    assert spec.runs == 4 and spec.seed == 11 and spec.modes == ("ideal", "open-loop")
    assert [d.key for d in spec.vary] == ["margins.desk", "robot.start"]  # sorted: draw order
    assert spec.total_runs == 16


def test_globs_and_default_relative_to_the_spec(tmp_path: Path) -> None:
    for name in ("b.toml", "a.toml"):
        (tmp_path / name).write_text((ROOT / "scenarios/a5-open.toml").read_text())
    spec = spec_from_dict(
        {"scenarios": ["*.toml", "default", "a.toml"], "runs": 1}, "s.toml", tmp_path
    )
    assert [s.label for s in spec.scenarios] == ["a.toml", "b.toml", "default"]


def test_parameters_come_from_the_run_seed(tmp_path: Path) -> None:
    spec = load_spec(write_spec(tmp_path))
    task = make_task(spec, 1, 3)
    rng = np.random.default_rng([11, 1, 3])  # independent: the documented recipe
    margin = rng.uniform(0.005, 0.015)
    jitter = rng.normal(0.0, 1.0, 3) * np.array([0.002, 0.002, 0.01])
    assert task.parameters[0] == ("margins.desk", "uniform", margin)
    key, kind, value = task.parameters[1]
    assert (key, kind) == ("robot.start", "jitter")
    assert value == list(jitter)
    assert task.seed == int(rng.integers(0, 2**62))
    # Every task is its own: the list of all tasks holds the same one.
    assert all_tasks(spec)[1 * 4 + 3] == task
    assert make_task(spec, 0, 3).parameters != task.parameters


def test_jitter_adds_and_tables_are_created() -> None:
    data = {"robot": {"start": [0.1, 0.2, 0.0]}}
    out = apply_parameters(
        data, [("robot.start", "jitter", [0.01, -0.02, 0.5]), ("physics.mu", "uniform", 0.3)]
    )
    assert out["robot"]["start"] == pytest.approx([0.11, 0.18, 0.5])
    assert out["physics"] == {"mu": 0.3}
    assert data == {"robot": {"start": [0.1, 0.2, 0.0]}}  # the input is not changed


def test_sampled_values_respect_their_distribution(tmp_path: Path) -> None:
    spec = load_spec(write_spec(tmp_path, runs=50))
    margins = [t.parameters[0][2] for t in all_tasks(spec)]
    assert min(margins) >= 0.005 and max(margins) <= 0.015
    assert len(set(margins)) == len(margins)


BAD = [
    ("nmae = 'x'\n", "nmae"),
    ("runs = 0\n", "runs"),
    ("mode = ['sideways']\n", "mode"),
    ("mode = ['ideal', 'ideal']\n", "mode"),
    ("planner = 'magic'\n", "planner"),
    ("time_budget = -1\n", "time_budget"),
    ("time_limit = 0\n", "time_limit"),
    ("time_limit = 1e9\n", "time_limit"),
    ("time_limit = 'long'\n", "time_limit"),
    ('scenarios = ["nothing-*.toml"]\n', "scenarios[0]"),
    ('[vary]\n"robot.start" = { jitter = [-0.1, 0, 0] }\n', 'vary."robot.start".jitter'),
    ('[vary]\n"margins.desk" = { uniform = [0.02, 0.01] }\n', 'vary."margins.desk".uniform'),
    ('[vary]\n"margins.desk" = { normal = [0.01] }\n', 'vary."margins.desk".normal'),
    ('[vary]\n"margins.desk" = { poisson = [1] }\n', 'vary."margins.desk".poisson'),
    ('[vary]\n"margins.desk" = { uniform = [0, 1], normal = [0, 1] }\n', 'vary."margins.desk"'),
    ('[vary]\n"margins.desk" = { choice = [0.01], size = 2 }\n', 'vary."margins.desk".size'),
    # Keys and values the scenario parser refuses, named with the varied key:
    ('[vary]\n"robot.nope" = { uniform = [0, 1] }\n', 'vary."robot.nope" -> robot.nope'),
    ('[vary]\n"margins.desk" = { uniform = [-2, -1] }\n', 'vary."margins.desk" -> margins.desk'),
    ('[vary]\n"robot.start" = { jitter = [0.1, 0.1] }\n', 'vary."robot.start"'),
    ('[vary]\n"sheet.preset" = { choice = ["A0"] }\n', 'vary."sheet.preset" -> sheet.preset'),
]


def _spec_text(body: str) -> str:
    base = {
        "name": '"bad"',
        "scenarios": f'["{ROOT}/scenarios/a4-carry.toml"]',
        "runs": "2",
    }
    for line in body.splitlines():
        key = line.split("=")[0].strip()
        base.pop(key, None)
    head = "".join(f"{k} = {v}\n" for k, v in base.items())
    return head + body


@pytest.mark.parametrize(("body", "key"), BAD)
def test_malformed_spec_exit_2_naming_the_key(
    body: str, key: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text(_spec_text(body))
    code, _, err = run_cli(capsys, "campaign", str(spec), "-o", str(tmp_path / "out.parquet"))
    assert code == 2, err
    err = one_error_line(err, "campaign")
    assert f"{key} = " in err or f"{key} -> " in err or f": {key}" in err, err
    assert not (tmp_path / "out.parquet").exists()


def test_spec_error_is_a_value_error_with_the_field(tmp_path: Path) -> None:
    with pytest.raises(CampaignSpecError) as info:
        spec_from_dict({"scenarios": ["default"], "runs": 1, "vary": {"x": 3}}, "s.toml")
    assert info.value.field == "vary.x"
    assert "s.toml" in str(info.value)


def test_bad_output_suffix_and_missing_output(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = write_spec(tmp_path)
    assert main(["campaign", str(spec), "-o", str(tmp_path / "out.xlsx")]) == 2
    assert "-o = " in capsys.readouterr().err
    assert main(["campaign", str(spec)]) == 2
    assert "-o = None" in capsys.readouterr().err


def test_the_spec_in_the_docs_loads(tmp_path: Path) -> None:
    """docs/campaigns.md's example spec is valid (its scenario glob is relative to docs/)."""
    import re

    text = (ROOT / "docs" / "campaigns.md").read_text()
    block = re.search(r"```toml\n(.*?)```", text, flags=re.S)
    assert block is not None
    assert '"../scenarios/a4-*.toml"' in block.group(1)
    spec = tmp_path / "example-spec.toml"
    spec.write_text(block.group(1).replace("../scenarios/", f"{ROOT}/scenarios/"))
    loaded = load_spec(spec)
    assert loaded.modes == ("ideal", "open-loop", "closed-loop")
    assert "default" in [s.label for s in loaded.scenarios]
    assert len(loaded.scenarios) >= 3
