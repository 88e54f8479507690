"""Every benchmark script is imported, and the quick ones run at a tiny size, so none breaks unseen.

A benchmark nothing imports rots: ``benchmarks/demo.py`` once imported a function that had been
removed. Timings are not checked here (they belong in the benchmark tables), only that each
script still loads and the cheap ones still run to their table.
"""

from __future__ import annotations

import importlib.util
import inspect
import os
import shutil
import sys
from pathlib import Path
from types import ModuleType

import pytest

from support import skip_or_fail

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = sorted((ROOT / "benchmarks").glob("*.py"))


def load(path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"benchmark_{path.stem}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is built
    spec.loader.exec_module(module)
    return module


def test_there_are_benchmarks() -> None:
    assert len(SCRIPTS) >= 5


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_benchmark_imports_and_has_a_main(path: Path) -> None:
    module = load(path)
    assert callable(getattr(module, "main", None)), f"{path.name} has no main()"
    assert (module.__doc__ or "").strip(), f"{path.name} has no docstring (its --help text)"


# (script, tiny arguments): the scripts that finish in a few seconds at this size.
TINY = [
    ("reeds_shepp.py", ["--n", "40", "--n-rsplan", "10", "--repeats", "1"]),
    ("witness.py", ["--repeats", "1"]),
    ("startup.py", ["--repeats", "1"]),
    ("identical_tables.py", ["--runs", "1", "--hogs", "0", "--mode", "ideal"]),
    ("camera_view.py", ["--frames", "1"]),
    ("sheet_search.py", ["--seeds", "0", "--units", "60", "--repeats", "1"]),
]


@pytest.mark.parametrize(("name", "argv"), TINY, ids=[n for n, _ in TINY])
def test_benchmark_runs_at_a_tiny_size(
    name: str, argv: list[str], capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    module = load(ROOT / "benchmarks" / name)
    monkeypatch.setattr(sys, "argv", [name, *argv])
    # Some main()s take argv, the others read sys.argv (set above).
    takes_argv = bool(inspect.signature(module.main).parameters)
    code = module.main(argv) if takes_argv else module.main()
    assert code in (0, None)
    assert "|" in capsys.readouterr().out  # printed its table


def test_startup_counts_instructions_under_valgrind() -> None:
    if shutil.which("valgrind") is None:
        skip_or_fail("valgrind not installed (make system-deps)")
    startup = load(ROOT / "benchmarks" / "startup.py")
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    # One count (valgrind is slow to start): the bare interpreter's start is about 40 million
    # instructions here (benchmarks/results-startup.md); a misread count is far outside.
    bare = startup.instructions_once(["-c", "pass"], env)
    assert 10e6 < bare < 200e6
