"""The command line starts fast: ``--help`` imports no command module, a command only its own."""

from __future__ import annotations

import argparse
import ast
import os
import shutil
import subprocess
import sys

import pytest

import mobipulator.cli as cli


def test_the_command_table_matches_what_the_modules_register() -> None:
    parser = cli.build_parser()  # every module
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    registered = {a.dest: a.help for a in sub._choices_actions}
    assert registered == {name: text for name, (_, text) in cli.COMMANDS.items()}
    for name, (module, _) in cli.COMMANDS.items():
        # Built for one command: its module's real parsers, no other command.
        one = cli.build_parser(name)
        sub = next(a for a in one._actions if isinstance(a, argparse._SubParsersAction))
        assert set(sub.choices) == {n for n, (m, _) in cli.COMMANDS.items() if m == module}
        assert "-h" in sub.choices[name]._option_string_actions, name
    for argv in ("", "no-such-command"):
        # --help and a mistyped command: every command by name and help, none imported.
        listed = cli.build_parser(argv)
        sub = next(a for a in listed._actions if isinstance(a, argparse._SubParsersAction))
        assert {a.dest: a.help for a in sub._choices_actions} == registered


def _imported_after(argv: list[str]) -> set[str]:
    code = (
        "import sys\n"
        "from mobipulator.cli import main\n"
        f"try:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
        "print(' '.join(sorted(sys.modules)))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(done.stdout.split())


def test_help_imports_no_command_module_and_no_numpy() -> None:
    mods = _imported_after(["--help"])
    assert "mobipulator.cli" in mods and "numpy" not in mods
    assert not {m for m in mods if m.startswith("mobipulator.cli.")} - {"mobipulator.cli.status"}
    assert not {"json", "tempfile", "zipfile"} & mods  # imported where a command writes


#: Every mobipulator module ``mobipulator info`` imports: its command module, the scenario
#: with what it is made of (robot, desk, constraints, the physics parameters), the kinematics of
#: the wheel patterns and the registries' declarations, none of the modules they name.
INFO_MODULES = {
    "mobipulator",
    "mobipulator.atomic",
    "mobipulator.cli",
    "mobipulator.cli.common",
    "mobipulator.cli.core",
    "mobipulator.cli.status",
    "mobipulator.constraints",
    "mobipulator.control",
    "mobipulator.control.registry",
    "mobipulator.errors",
    "mobipulator.geometry",
    "mobipulator.inputs",
    "mobipulator.kinematics",
    "mobipulator.physics",
    "mobipulator.planning",
    "mobipulator.planning.registry",
    "mobipulator.registry",
    "mobipulator.robot",
    "mobipulator.scenario",
    "mobipulator.se2",
    "mobipulator.sensing",
    "mobipulator.state",
    "mobipulator.world",
}


def test_info_imports_its_module_and_the_registries_declarations_only() -> None:
    mods = _imported_after(["info"])
    assert {m for m in mods if m.startswith("mobipulator")} == INFO_MODULES
    # Not the sensors, planners, solvers or the simulator the registries name, and none of
    # the standard library a start does not need (importlib.resources brings zipfile and
    # tempfile; the writers' json, tempfile and shutil are imported when they write; argparse's
    # help formatter would bring shutil, bz2 and lzma for the terminal's width).
    heavy = {"matplotlib", "scipy", "cv2", "json", "tempfile", "zipfile", "importlib.resources"}
    assert not heavy & mods
    assert not {"shutil", "bz2", "lzma"} & mods


def _threads_after(code: str, **env: str) -> tuple[dict[str, str | None], int]:
    """The BLAS thread variables and the process's thread count after ``code`` ran in a fresh
    interpreter whose environment has ``env`` and none of the variables otherwise."""
    base = {k: v for k, v in os.environ.items() if k not in cli.MATH_THREAD_VARIABLES}
    code += (
        "\nimport os\n"
        f"print([os.environ.get(k) for k in {cli.MATH_THREAD_VARIABLES!r}])\n"
        "print(len(os.listdir('/proc/self/task')))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        env={**base, **env},
        capture_output=True,
        text=True,
        check=True,
    )
    values, threads = done.stdout.splitlines()[-2:]
    return dict(zip(cli.MATH_THREAD_VARIABLES, ast.literal_eval(values), strict=True)), int(threads)


RUN_INFO = (
    "import contextlib, io\nfrom mobipulator.cli import main\n"
    "with contextlib.redirect_stdout(io.StringIO()):\n    assert main(['info']) == 0"
)


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="counts threads in /proc")
def test_the_command_line_runs_numpys_blas_on_one_thread() -> None:
    # Nothing set: every variable 1, and numpy imported without OpenBLAS's thread per core.
    values, threads = _threads_after(RUN_INFO)
    assert values == dict.fromkeys(cli.MATH_THREAD_VARIABLES, "1")
    assert threads == 1
    # The same import outside the command line starts one a core (OpenBLAS).
    _, plain = _threads_after("import numpy")
    if (os.cpu_count() or 1) > 1:
        assert plain > 1
    # A choice of the user's is theirs: nothing is set beside it.
    values, _ = _threads_after(RUN_INFO, OMP_NUM_THREADS="3")
    assert values == {"OPENBLAS_NUM_THREADS": None, "OMP_NUM_THREADS": "3", "MKL_NUM_THREADS": None}
    # Called from a program that imported numpy already: too late to matter, nothing changed.
    values, _ = _threads_after("import numpy\n" + RUN_INFO)
    assert values == dict.fromkeys(cli.MATH_THREAD_VARIABLES)


@pytest.mark.parametrize("columns", [None, "", "0", "-5", "wide", "37", "200"])
def test_help_is_formatted_at_the_width_shutil_gives(columns, monkeypatch) -> None:
    if columns is None:
        monkeypatch.delenv("COLUMNS", raising=False)
    else:
        monkeypatch.setenv("COLUMNS", columns)
    assert cli._terminal_columns() == shutil.get_terminal_size().columns

    def help_of(cls: type[argparse.ArgumentParser]) -> str:
        p = cls(prog="mobipulator x", description="A description that wraps. " * 6)
        p.add_argument("--flag", metavar="N", help="a help text that wraps as well " * 4)
        return p.format_help()

    # The same text as argparse's own formatter at the width it finds (through shutil).
    assert help_of(cli.OneLineParser) == help_of(argparse.ArgumentParser)


def test_info_lists_every_registered_choice() -> None:
    from mobipulator.control.registry import SENSORS
    from mobipulator.physics import FRICTION_SOLVERS, PHYSICS_MODELS
    from mobipulator.planning.registry import PLANNERS

    done = subprocess.run(
        [sys.executable, "-m", "mobipulator.cli", "info"], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    listed = done.stdout.split("planners:\n", 1)[1].splitlines()
    expected = []
    for title, reg in (
        ("planners", PLANNERS),
        ("physics models", PHYSICS_MODELS),
        ("friction solvers", FRICTION_SOLVERS),
        ("sensors", SENSORS),
    ):
        if title != "planners":
            expected.append(f"{title}:")
        expected += [f"  {name:10s} {text} ({state})" for name, text, state in reg.describe()]
    assert listed == expected
    assert "  sim        true poses with the [sensing] table's noise" in done.stdout
