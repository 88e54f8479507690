"""The package's edges: no import cycles (also through imports inside functions), no private name
imported from another module, one MissingDependencyError, every package names its modules."""

from __future__ import annotations

import ast
import functools
import re
import sys
from pathlib import Path

import pytest

import mobipulator.campaign.table as table
from mobipulator.errors import MissingDependencyError

SRC = Path(__file__).resolve().parents[1] / "src"


@functools.cache
def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted((SRC / "mobipulator").rglob("*.py")):
        parts = p.relative_to(SRC).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    return out


@functools.cache
def _imports(name: str, path: Path) -> list[tuple[str, str]]:
    """(module, imported name) of every ``from X import Y`` / ``import X`` anywhere in the file."""
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            out += [(base, a.name) for a in node.names]
        elif isinstance(node, ast.Import):
            out += [(a.name, "") for a in node.names]
    return [(m, n) for m, n in out if m.split(".")[0] == "mobipulator"]


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        for base, name in _imports(m, p):
            target = f"{base}.{name}" if f"{base}.{name}" in mods else base
            if target in mods and target != m:
                graph[m].add(target)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_checker_finds_a_cycle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles() -> None:
    graph = _graph()
    # Imports inside functions count: the executor imports the simulator only when it runs.
    assert len(graph) > 100 and "mobipulator.planning.base" in graph["mobipulator.cli.plan"]
    assert _cycles(graph) == []


def test_no_private_name_is_imported_from_another_module() -> None:
    mods = _modules()
    bad = []
    for m, p in mods.items():
        for base, name in _imports(m, p):
            private = name.startswith("_") and not name.startswith("__")
            # A private module (perception/_cv.py, the compiled planning/_rs_kernel.*.so) is its
            # package's own: its package's modules may import it, no other.
            own = base == m.rpartition(".")[0] and (
                f"{base}.{name}" in mods or name.endswith("_kernel")
            )
            if private and not own:
                bad.append(f"{m}: from {base} import {name}")
    assert bad == []


def test_one_missing_dependency_error(monkeypatch: pytest.MonkeyPatch) -> None:
    assert not hasattr(table, "MissingDependencyError") or (
        table.MissingDependencyError is MissingDependencyError
    )
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow raises ImportError
    with pytest.raises(MissingDependencyError, match=r"pip install 'mobipulator\[campaign\]'"):
        table.load("results.parquet")


def test_every_package_names_its_modules() -> None:
    mods = _modules()
    packages = sorted(m for m, p in mods.items() if p.name == "__init__.py")
    assert len(packages) >= 9
    missing = []
    for pkg in packages:
        doc = ast.get_docstring(ast.parse(mods[pkg].read_text(encoding="utf-8"))) or ""
        for m in mods:
            if m.rpartition(".")[0] == pkg:
                if not re.search(rf"\b{re.escape(m.rpartition('.')[2])}\b", doc):
                    missing.append(m)
    assert missing == []


# Top-level test files that test no single module: the whole command line's answer to bad input,
# the benchmarks, docs, packaging and the repository's own checks (docs/layout.md, "Tests").
CROSS_CUTTING = {
    "test_bad_inputs.py",
    "test_bad_inputs_camera_campaign.py",
    "test_benchmarks.py",
    "test_clean_edges.py",
    "test_enums.py",
    "test_examples.py",
    "test_extending.py",
    "test_fuzz_camera_campaign.py",
    "test_fuzz_inputs.py",
    "test_no_conflict_markers.py",
    "test_option_validator.py",
    "test_plan_file.py",
    "test_readme.py",
    "test_signals.py",
    "test_wheel.py",
    "test_witness.py",
}


def _misplaced_tests(tests: Path, package: Path) -> list[str]:
    """Why each test file under ``tests`` breaks the mirror of ``package`` (src/mobipulator):
    tests of package ``mobipulator.a.b`` live in ``tests/a/b/``; at the top only the tests of the
    top-level modules (``test_<module>*.py``) and the cross-cutting ones; no two test files share
    a name (pytest's default import mode puts each folder on ``sys.path``: it refuses the second).
    """
    packages = {p.parent.relative_to(package).parts for p in package.rglob("__init__.py")}
    top_names = {p.stem for p in package.glob("*.py") if p.stem != "__init__"}
    problems = []
    seen: dict[str, Path] = {}
    for path in sorted(tests.rglob("test_*.py")):
        rel = path.relative_to(tests)
        if path.name in seen:
            problems.append(f"{rel}: the same name as {seen[path.name].relative_to(tests)}")
        seen[path.name] = path
        folder = rel.parent.parts
        stem = path.stem.removeprefix("test_")
        if folder:
            if folder not in packages:
                problems.append(f"{rel}: mobipulator.{'.'.join(folder)} is not a package")
            continue
        owner = next((p[0] for p in sorted(packages) if len(p) == 1 and _starts(stem, p[0])), None)
        if owner is not None:
            problems.append(f"{rel}: a test of mobipulator.{owner} belongs in tests/{owner}/")
        elif path.name not in CROSS_CUTTING and not any(_starts(stem, m) for m in top_names):
            problems.append(
                f"{rel}: not named after a top-level module (test_<module>*.py) "
                "nor listed in CROSS_CUTTING"
            )
    return problems


def _starts(stem: str, word: str) -> bool:
    return stem == word or stem.startswith(word + "_")


def test_the_mirror_checker_finds_misplaced_tests(tmp_path: Path) -> None:
    package, tests = tmp_path / "src" / "pkg", tmp_path / "tests"
    for f in ["__init__.py", "robot.py", "sim/__init__.py", "sim/exact.py"]:
        (package / f).parent.mkdir(parents=True, exist_ok=True)
        (package / f).touch()
    for f in [
        "test_robot.py",  # a top-level module: fine
        "test_robot_file.py",  # also fine
        "test_readme.py",  # cross-cutting: fine
        "sim/test_exact.py",  # fine
        "test_sim_exact.py",  # the sim package's test at the top
        "test_novel.py",  # no module, not cross-cutting
        "viz/test_plots.py",  # no such package
        "sim/test_robot.py",  # the same name twice
    ]:
        (tests / f).parent.mkdir(parents=True, exist_ok=True)
        (tests / f).touch()
    assert _misplaced_tests(tests, package) == [
        "test_novel.py: not named after a top-level module (test_<module>*.py) "
        "nor listed in CROSS_CUTTING",
        "test_robot.py: the same name as sim/test_robot.py",
        "test_sim_exact.py: a test of mobipulator.sim belongs in tests/sim/",
        "viz/test_plots.py: mobipulator.viz is not a package",
    ]


def test_tests_mirror_the_package() -> None:
    tests = Path(__file__).resolve().parent
    assert _misplaced_tests(tests, SRC / "mobipulator") == []
    assert all((tests / name).is_file() for name in CROSS_CUTTING), "a stale CROSS_CUTTING entry"
