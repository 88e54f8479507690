"""Without the logs and gym extras: the CLI builds without importing them, and `--log
FILE.mcap`, `log info` and `import mobipulator.gym` say in one line what to install."""

from __future__ import annotations

import json
import subprocess
import sys

BLOCK = "import sys; " + "".join(
    f"sys.modules[{m!r}] = None; "
    for m in ("mcap", "mcap_protobuf", "foxglove_schemas_protobuf", "foxglove", "gymnasium")
)


def _run(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )


def test_the_cli_imports_none_of_them_and_a_log_says_what_to_install(tmp_path) -> None:
    p = _run(
        "import sys, mobipulator.cli; mobipulator.cli.build_parser(); "
        "print(sorted(m for m in ('mcap', 'foxglove', 'gymnasium', 'google.protobuf') "
        "if m in sys.modules))"
    )
    assert p.returncode == 0 and p.stdout.strip() == "[]", p.stderr
    argvs = [
        ["run", "default", "--log", str(tmp_path / "r.mcap")],
        ["log", "info", str(tmp_path / "r.mcap")],
        ["run", "default", "--foxglove"],
    ]
    p = _run(
        BLOCK + "import contextlib, io, json; from mobipulator.cli import main\n"
        f"out = []\nfor argv in {argvs!r}:\n"
        "    err = io.StringIO()\n"
        "    with contextlib.redirect_stderr(err):\n"
        "        code = main(argv)\n"
        "    out.append([code, err.getvalue()])\n"
        "try:\n    import mobipulator.gym\nexcept Exception as exc:\n"
        "    out.append([type(exc).__name__, str(exc)])\n"
        "print(json.dumps(out))"
    )
    assert p.returncode == 0, p.stderr
    *cli, gym = json.loads(p.stdout)
    for code, err in cli:
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1, err
        assert "pip install 'mobipulator[logs]'" in lines[0], lines
    assert gym[0] == "MissingDependencyError" and "pip install 'mobipulator[gym]'" in gym[1]
