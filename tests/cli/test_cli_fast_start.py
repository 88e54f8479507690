"""The command line starts fast: ``--help`` imports no command module, a command only its own."""

from __future__ import annotations

import argparse
import subprocess
import sys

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
    # tempfile; the writers' json, tempfile and shutil are imported when they write).
    heavy = {"matplotlib", "scipy", "cv2", "json", "tempfile", "zipfile", "importlib.resources"}
    assert not heavy & mods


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
