"""The fault soak benchmark (benchmarks/fault_soak.py) at a tiny size: one `robot run` against
the virtual robot with a board reset at a seeded time (run-closed rounds: the full soak). The full
soak (200 faults, every kind) is in BENCHMARKS.md."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _soak_module() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "fault_soak", ROOT / "benchmarks" / "fault_soak.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _rounds(module: ModuleType, rss_mb: list[float], objects: list[int], fds: list[int]) -> list:
    return [
        module.Round("run", "reset", 0.5, 1, True, True, False, 0, 0, 0, m, 150_000, o, f, 9, "")
        for m, o, f in zip(rss_mb, objects, fds, strict=True)
    ]


def test_the_soak_judges_memory_after_its_warm_up_per_round() -> None:
    soak = _soak_module()
    rng = np.random.default_rng(7)
    n, w = 70, soak.WARMUP_ROUNDS
    # A warm-up that imports and caches (+15 MB, +20k objects), then flat with noise: flat.
    warm = np.r_[np.linspace(50.0, 65.0, w), np.full(n - w, 65.0)] + rng.normal(0, 0.05, n)
    objs = np.r_[np.linspace(30_000, 50_000, w), np.full(n - w, 50_000)]
    objs = (objs + rng.integers(-2_000, 2_000, n)).astype(int).tolist()
    flat = soak.memory_trend(_rounds(soak, warm.tolist(), objs, [6] * n))
    assert flat is not None and flat.flat, flat
    assert flat.warmup == w and flat.k == 5 and flat.span == n - w - 5
    assert abs(flat.rss_kb_per_round) < 10.0
    # The same plus a world kept per round (200 kB, 50 objects): growing, by about that much.
    kept = warm + 0.2 * np.arange(n)
    leak = soak.memory_trend(_rounds(soak, kept.tolist(), objs, [6] * n))
    assert leak is not None and not leak.flat
    assert leak.rss_kb_per_round == pytest.approx(200.0, abs=15.0)
    more = [o + 50 * i for i, o in enumerate(objs)]
    assert not soak.memory_trend(_rounds(soak, warm.tolist(), more, [6] * n)).flat
    # One descriptor (a pty) left open per round after the warm-up: growing.
    fds = [6 + max(0, i - w) for i in range(n)]
    assert not soak.memory_trend(_rounds(soak, warm.tolist(), objs, fds)).flat
    # Too few rounds after the warm-up to judge.
    assert soak.memory_trend(_rounds(soak, [50.0] * (w + 3), [1] * (w + 3), [6] * (w + 3))) is None


def test_the_fault_soak_runs_and_every_round_ends_stopped(
    firmware_build,
    simulator_library,
    build_dir: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    module = _soak_module()
    logs = tmp_path / "frame-logs"
    argv = ["--faults", "1", "--kinds", "reset", "--build-dir", str(build_dir)]
    code = module.main([*argv, "--frame-logs", str(logs)])
    out = capsys.readouterr().out
    assert "| run | reset | 1 | 1 | 1 | 0 | 0 | 0 | 0 |" in out, out
    assert "too few rounds to judge" in out, out
    assert code == 0
    assert logs.is_dir() and not any(logs.iterdir())  # a round that did not miss keeps no log
