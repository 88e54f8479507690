"""benchmarks/console.py runs to its table at a tiny size (its figures are in BENCHMARKS.md)."""

from __future__ import annotations

import importlib.util
import re

from console_support import ROOT


def test_the_console_benchmark_prints_its_table(capsys, tmp_path, browser) -> None:
    # The session's browser: Playwright's sync API allows one instance at a time.
    spec = importlib.util.spec_from_file_location(
        "benchmark_console", ROOT / "benchmarks" / "console.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    argv = ["--run-s", "0.5", "--idle-s", "0.3", "--plan-budget", "0.3", "--settle-s", "0.1"]
    argv += ["--screenshots", str(tmp_path)]
    assert module.main(argv, browser) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| ") and "---" not in line][1:]
    names = [r.split(" | ")[0] for r in rows]
    assert names[:2] == ["| live updates drawn", "| world change to frame drawn, median (p95)"]
    assert names[2].startswith("| longest frame while planning (")
    assert names[2].endswith(" s of a 0.3 s budget)")
    assert names[3] == "| server CPU, idle, one page open"
    shots = sorted(p.name for p in tmp_path.glob("*.png"))
    assert shots == [
        "console-invalid-goal.png",
        "console-planned.png",
        "console-running.png",
        "console-stopped.png",
    ]
    rate = float(re.search(r"\| ([\d.]+) /s \|", rows[0]).group(1))
    assert rate > 0  # the page drew live updates during the run
