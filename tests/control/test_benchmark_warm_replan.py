"""benchmarks/warm_replan.py runs (tiny): every replan of a cold run is planned cold and warm."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _load():  # type: ignore[no-untyped-def]
    sys.path.insert(0, str(ROOT / "benchmarks"))
    spec = importlib.util.spec_from_file_location("warm_replan", ROOT / "benchmarks/warm_replan.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["warm_replan"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_tiny_benchmark(tmp_path: Path) -> None:
    mod = _load()
    out = tmp_path / "r.md"
    argv = ["--runs", "1", "--physics", "mismatch", "--scenarios", "a5-open", "--tube", "0.0015"]
    assert mod.main([*argv, "--budgets", "0.3", "--no-end-to-end", "--write", str(out)]) == 0
    row = next(line for line in out.read_text().splitlines() if line.startswith("| 0.3 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    n = int(cells[1])
    cold_usable, cold_valid = (int(v) for v in cells[2].split(" / "))
    warm_usable, warm_valid = (int(v) for v in cells[3].split(" / "))
    rejoined = int(cells[4])
    assert n >= 1 and 1 <= rejoined <= warm_valid <= warm_usable <= n
    assert cold_valid <= cold_usable <= n
