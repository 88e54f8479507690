"""Examples run headless; the example plans and the embedded default scenario are current."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = sorted((ROOT / "examples").glob("*.py"))


def headless_env() -> dict[str, str]:
    env = dict(os.environ)
    env["MPLBACKEND"] = "Agg"
    env.pop("DISPLAY", None)
    return env


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_example_runs_headless(script: Path, tmp_path: Path) -> None:
    if script.name == "make_plans.py":
        # It writes next to itself (plans/): run a copy in a scratch tree.
        (tmp_path / "examples").mkdir()
        script = Path(shutil.copy(script, tmp_path / "examples" / script.name))
    p = subprocess.run(
        [sys.executable, str(script)],
        cwd=tmp_path,
        env=headless_env(),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr


def test_quickstart_writes_its_plot(tmp_path: Path) -> None:
    out = tmp_path / "qs"
    p = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "quickstart.py"), str(out)],
        env=headless_env(),
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    assert "status: ok" in p.stdout
    assert (out / "trajectory.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plans_are_what_make_plans_generates(tmp_path: Path) -> None:
    (tmp_path / "examples").mkdir()
    script = shutil.copy(ROOT / "examples" / "make_plans.py", tmp_path / "examples")
    subprocess.run([sys.executable, script], check=True, capture_output=True, timeout=300)
    generated = sorted((tmp_path / "plans").glob("*.json"))
    assert [p.name for p in generated] == sorted(p.name for p in (ROOT / "plans").glob("*.json"))
    for p in generated:
        assert p.read_bytes() == (ROOT / "plans" / p.name).read_bytes(), p.name


def test_default_scenario_is_byte_identical() -> None:
    repo = (ROOT / "scenarios" / "a4-carry.toml").read_bytes()
    embedded = (ROOT / "src" / "mobipulator" / "data" / "scenarios" / "a4-carry.toml").read_bytes()
    assert repo == embedded


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios").glob("*.toml")), ids=lambda p: p.name)
def test_example_scenarios_validate_on_the_command_line(path: Path) -> None:
    p = subprocess.run(
        [sys.executable, "-m", "mobipulator.cli", "validate", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith(f"{path}: ok")


def test_there_are_at_least_five_example_scenarios() -> None:
    assert len(list((ROOT / "scenarios").glob("*.toml"))) >= 5
