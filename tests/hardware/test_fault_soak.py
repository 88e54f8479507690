"""The fault soak benchmark (benchmarks/fault_soak.py) at a tiny size: one `robot run` against
the virtual robot with a board reset at a seeded time (run-closed rounds: the full soak). The full
soak (200 faults, every kind) is in BENCHMARKS.md."""

from __future__ import annotations

import importlib.util
import re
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


def _rounds(
    module: ModuleType,
    rss_mb: list[float],
    objects: list[int],
    fds: list[int],
    heap_kb: list[float] | None = None,
    blocks: list[int] | None = None,
) -> list:
    n = len(rss_mb)
    heaps: list[float | None] = [None] * n if heap_kb is None else list(heap_kb)
    counts = blocks or [150_000] * n
    return [
        module.Round(
            "run",
            "reset",
            0.5,
            1,
            True,
            True,
            False,
            0,
            0,
            0,
            module.MemorySample(m, h, None if h is None else 22_000.0, b, o, f, 9),
            "",
        )
        for m, h, b, o, f in zip(rss_mb, heaps, counts, objects, fds, strict=True)
    ]


def test_the_soak_judges_memory_after_its_warm_up_per_round() -> None:
    soak = _soak_module()
    rng = np.random.default_rng(7)
    n, w = 70, soak.WARMUP_ROUNDS
    # A warm-up that imports and caches (+15 MB, +20k objects), then flat with noise: flat.
    warm = np.r_[np.linspace(50.0, 65.0, w), np.full(n - w, 65.0)] + rng.normal(0, 0.05, n)
    objs = np.r_[np.linspace(30_000, 50_000, w), np.full(n - w, 50_000)]
    objs = (objs + rng.integers(-2_000, 2_000, n)).astype(int).tolist()
    heap = (
        np.r_[np.linspace(6_000, 8_000, w), np.full(n - w, 8_000)] + rng.normal(0, 30, n)
    ).tolist()
    flat = soak.memory_trend(_rounds(soak, warm.tolist(), objs, [6] * n, heap))
    assert flat is not None and flat.flat, flat
    line = soak._memory_line(_rounds(soak, warm.tolist(), objs, [6] * n, heap), 1.0)
    assert re.search(r"C heap in use \d+ -> \d+ kB \([+-]\d+\.\d kB per round, bound 20\)", line)
    assert ": flat; not judged: resident" in line, line
    assert flat.warmup == w and flat.k == 5 and flat.span == n - w - 5
    assert abs(flat.rss_kb_per_round) < 10.0 and abs(flat.native_kb_per_round) < 10.0
    # The allocator touching more of the free memory it keeps (resident +46 kB per round, the
    # C heap in use flat): reported, not judged.
    kept = warm + 0.046 * np.arange(n)
    retained = soak.memory_trend(_rounds(soak, kept.tolist(), objs, [6] * n, heap))
    assert retained is not None and retained.flat, retained
    assert retained.rss_kb_per_round == pytest.approx(46.0, abs=5.0)
    # A world kept per round (200 kB of C heap, resident too): growing, by about that much.
    leaked = (np.asarray(heap) + 200.0 * np.arange(n)).tolist()
    grow = soak.memory_trend(
        _rounds(soak, (warm + 0.2 * np.arange(n)).tolist(), objs, [6] * n, leaked)
    )
    assert grow is not None and not grow.flat
    assert grow.native_kb_per_round == pytest.approx(200.0, abs=15.0)
    # No glibc (no heap figure): resident memory is judged instead.
    no_heap = soak.memory_trend(_rounds(soak, kept.tolist(), objs, [6] * n))
    assert no_heap is not None and no_heap.heap_kb is None and not no_heap.flat
    assert no_heap.native_kb_per_round == pytest.approx(46.0, abs=5.0)
    more = [o + 50 * i for i, o in enumerate(objs)]
    assert not soak.memory_trend(_rounds(soak, warm.tolist(), more, [6] * n, heap)).flat
    # Strings and numbers are blocks, not tracked objects: 500 more blocks per round grows.
    blocks = [150_000 + 500 * i for i in range(n)]
    assert not soak.memory_trend(_rounds(soak, warm.tolist(), objs, [6] * n, heap, blocks)).flat
    # One descriptor (a pty) left open per round after the warm-up: growing.
    fds = [6 + max(0, i - w) for i in range(n)]
    assert not soak.memory_trend(_rounds(soak, warm.tolist(), objs, fds, heap)).flat
    # Too few rounds after the warm-up to judge.
    assert soak.memory_trend(_rounds(soak, [50.0] * (w + 3), [1] * (w + 3), [6] * (w + 3))) is None


def test_the_memory_verdict_flags_a_leak_kept_in_this_process() -> None:
    """The soak's own readings (a full collection, the C heap over every malloc arena, Python's
    blocks and objects) over 5 rounds with nothing else happening: flat; with the soak's
    deliberate leak (``--inject-leak-kb 50``) before each reading: growing, by 50 kB a round."""
    soak = _soak_module()
    if soak._heap_kb() is None:
        pytest.skip("no glibc mallinfo2: the soak judges resident memory there")

    def rounds(leak_kb: float) -> list:
        out = []
        for _ in range(5):
            soak._inject_leak(leak_kb)
            out.append(
                soak.Round("run", "reset", 0.5, 1, True, True, False, 0, 0, 0, soak._memory(), "")
            )
        return out

    try:
        quiet = soak.memory_trend(rounds(0.0), warmup=1)
        leaky = soak.memory_trend(rounds(50.0), warmup=1)
    finally:
        soak._KEPT.clear()
    assert quiet is not None and quiet.flat, quiet
    assert abs(quiet.native_kb_per_round) < 5.0, quiet
    assert leaky is not None and not leaky.flat, leaky
    assert leaky.native_kb_per_round == pytest.approx(50.0, abs=5.0), leaky
    # What the soak's own record of a round keeps: a Round and its MemorySample (tracked).
    assert soak._record_cost()[1] == pytest.approx(2.0, abs=0.1)
    with pytest.raises(SystemExit) as bad:  # the flag's value checked before anything runs
        soak.main(["--inject-leak-kb", "-1"])
    assert bad.value.code == 2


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
    assert re.search(r"round 1 C heap in use \d+ kB, resident [\d.]+ MB", out), out
    assert code == 0
    assert logs.is_dir() and not any(logs.iterdir())  # a round that did not miss keeps no log
