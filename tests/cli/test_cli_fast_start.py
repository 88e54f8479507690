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
    for name in cli.COMMANDS:
        # Built for one command: that command's real parser, the others listed by name.
        one = cli.build_parser(name)
        sub = next(a for a in one._actions if isinstance(a, argparse._SubParsersAction))
        assert set(sub.choices) == set(cli.COMMANDS)
        assert "-h" in sub.choices[name]._option_string_actions, name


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


def test_info_imports_its_module_only() -> None:
    mods = _imported_after(["info"])
    assert "mobipulator.cli.core" in mods
    heavy = {"mobipulator.cli.robot", "mobipulator.cli.camera", "mobipulator.planning.search"}
    heavy |= {"mobipulator.control.executor", "matplotlib", "scipy", "cv2"}
    assert not heavy & mods
