"""benchmarks/physics.py runs (at a tiny size) and prints every table; the plots are written."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from support import ROOT


def test_physics_benchmark_tiny(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = importlib.util.spec_from_file_location("bench_physics", ROOT / "benchmarks/physics.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["bench_physics"] = mod
    spec.loader.exec_module(mod)
    md = tmp_path / "r.md"
    argv = ["--steps", "60", "--clarabel-steps", "10", "--duration", "0.5", "--states", "4"]
    argv += ["--onset-iterations", "4", "--curve-points", "3", "--mismatch-segments", "1"]
    argv += ["--mismatch-step", "0.05", "--plots", str(tmp_path), "--write", str(md)]
    assert mod.main(argv) == 0
    out = capsys.readouterr().out
    for heading in ("Physics.step", "whole run", "solver agreement", "seed observation"):
        assert heading in out
    assert "hand calculation (d_1 + d_2) / 2b = 2.848" in out
    for name in ("turn-onset.png", "drift.png", "servo-mismatch.png"):
        assert (tmp_path / name).stat().st_size > 1000
    assert md.read_text().startswith("# Friction simulator benchmark")
