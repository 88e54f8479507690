"""benchmarks/closed_loop.py runs (tiny) and its tables say what the rows hold."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _load():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("closed_loop", ROOT / "benchmarks/closed_loop.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["closed_loop"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_tiny_benchmark(tmp_path: Path) -> None:
    mod = _load()
    out = tmp_path / "r.md"
    assert (
        mod.main(
            [
                "--runs",
                "1",
                "--physics",
                "mismatch",
                "--scenarios",
                "a5-open",
                "--write",
                str(out),
                "--plots",
                str(tmp_path),
            ]
        )
        == 0
    )
    text = out.read_text()
    assert "| runs within 2 mm and 1 deg | 0 / 1 (0.0 %) | 1 / 1 (100.0 %) |" in text
    assert (tmp_path / "closed-loop-errors-mismatch.png").stat().st_size > 1000
    assert (tmp_path / "closed-loop-run-mismatch.png").stat().st_size > 1000


def test_draws_are_seeded_and_in_range() -> None:
    mod = _load()
    a, b = mod.draw(3), mod.draw(3)
    assert (a["gain"] == b["gain"]).all() and (a["offset"] == b["offset"]).all()
    for s in range(50):
        d = mod.draw(s)
        assert (abs(d["gain"] - 1) <= 0.1).all() and (abs(d["offset"]) <= 0.2).all()


def test_picture_of_one_seeded_run(tmp_path: Path) -> None:
    mod = _load()
    png, page = tmp_path / "run.png", tmp_path / "run.html"
    argv = ["--runs", "0", "--physics", "mismatch", "--picture", "a5-open:0"]
    assert mod.main([*argv, "--picture-file", str(png), "--replay", str(page)]) == 0
    assert png.stat().st_size > 1000
    assert '"mode":"closed"' in page.read_text()
