"""The fault soak benchmark (benchmarks/fault_soak.py) at a tiny size: one `robot run` against
the virtual robot with a board reset at a seeded time (run-closed rounds: the full soak). The full
soak (200 faults, every kind) is in BENCHMARKS.md."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_the_fault_soak_runs_and_every_round_ends_stopped(
    firmware_build,
    simulator_library,
    build_dir: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    spec = importlib.util.spec_from_file_location(
        "fault_soak", ROOT / "benchmarks" / "fault_soak.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    logs = tmp_path / "frame-logs"
    argv = ["--faults", "1", "--kinds", "reset", "--build-dir", str(build_dir)]
    code = module.main([*argv, "--frame-logs", str(logs)])
    out = capsys.readouterr().out
    assert "| run | reset | 1 | 1 | 1 | 0 | 0 | 0 | 0 |" in out, out
    assert code == 0
    assert logs.is_dir() and not any(logs.iterdir())  # a round that did not miss keeps no log
