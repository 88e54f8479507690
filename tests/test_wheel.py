"""The wheel and the sdist: `python -m build` makes both; the wheel installed in a fresh venv
runs `mobipulator --version`, `demo` (whose replay page is made from the page assets in the
wheel) and `firmware build` (from the firmware sources in the wheel); the sdist built into a
wheel without a C compiler installs and plans with the numpy kernels.

The fresh venvs have no pip and no packages of their own: the project's dependencies (numpy,
scipy, matplotlib) come from this test's environment through a ``.pth`` line, so nothing is
downloaded but the build backend (setuptools, from pip's cache after the first run). That
environment's own editable install is not seen there (its ``.pth`` files are not read).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from pathlib import Path

import pytest

from mobipulator import __version__
from support import skip_or_fail

ROOT = Path(__file__).resolve().parent.parent


def run(cmd: list[str], cwd: Path, **env: str) -> str:
    environ = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "CI_WHEEL")}
    environ.update(env)
    proc = subprocess.run(cmd, cwd=cwd, env=environ, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{cmd}: {proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
    return proc.stdout


def fresh_venv(where: Path, wheel: Path) -> Path:
    """A venv with ``wheel`` installed (no deps: they come through a .pth line)."""
    run([sys.executable, "-m", "venv", "--without-pip", str(where)], where.parent)
    py = where / "bin" / "python"
    purelib = run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], where.parent
    ).strip()
    Path(purelib, "_project_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(py),
            "install",
            "-q",
            "--no-deps",
            "--no-index",
            str(wheel),
        ],
        where.parent,
    )
    return where / "bin"


@pytest.fixture(scope="module")
def dist(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """sdist, the wheel built from it (with the compiler), and one built from it without."""
    try:
        import build  # noqa: F401
    except ImportError:
        skip_or_fail("the build package is not installed (the test extra has it)")
    out = tmp_path_factory.mktemp("dist")
    # A copy of the tree, so that the build's egg-info never lands in the checkout.
    src = out / "tree"
    shutil.copytree(
        ROOT,
        src,
        ignore=shutil.ignore_patterns(
            ".venv",
            ".git",
            "build",
            "out",
            "*.so",
            "__pycache__",
            "*.egg-info",
            ".*_cache",
            "results-physics",
            "witnesses",
        ),
    )
    run([sys.executable, "-m", "build", "--outdir", str(out / "a"), str(src)], out)
    sdist = next((out / "a").glob("*.tar.gz"))
    wheel = next((out / "a").glob("*.whl"))
    with tarfile.open(sdist) as tar:
        tar.extractall(out / "sdist", filter="data")
    unpacked = next((out / "sdist").iterdir())
    run(
        [sys.executable, "-m", "build", "--wheel", "--outdir", str(out / "b"), str(unpacked)],
        out,
        CC="/bin/false",
    )
    return {"sdist": sdist, "wheel": wheel, "plain": next((out / "b").glob("*.whl")), "out": out}


def test_the_wheel_carries_kernels_firmware_and_page_assets(dist) -> None:
    names = zipfile.ZipFile(dist["wheel"]).namelist()
    data = f"mobipulator-{__version__}.data/data/share/mobipulator/firmware/"
    for needed in (
        "mobipulator/viz/replay.js",
        "mobipulator/viz/replay.html",
        "mobipulator/console/static/index.html",
        "mobipulator/console/static/console.js",
        "mobipulator/console/static/console.css",
        "mobipulator/data/scenarios/a4-carry.toml",
        "mobipulator/py.typed",
        data + "Makefile",
        data + "src/mobipulator.cpp",
        data + "src/protocol.c",
    ):
        assert needed in names, needed
    kernels = sorted(n for n in names if n.endswith(".so"))
    expected = ("_motion_kernel", "_rs_kernel", "_sheet_kernel")  # every C kernel of setup.py
    assert [n.split("/")[-1].split(".")[0] for n in kernels] == list(expected), kernels
    plain = zipfile.ZipFile(dist["plain"]).namelist()
    assert not any(n.endswith(".so") for n in plain)  # no compiler: no kernel, still a wheel
    assert set(names) - set(plain) == {n for n in names if n.endswith(".so")}


def test_the_wheel_runs_the_demo_the_replay_page_and_the_firmware_build(dist) -> None:
    out = dist["out"]
    bin_ = fresh_venv(out / "venv", dist["wheel"])
    mp = str(bin_ / "mobipulator")
    assert run([mp, "--version"], out).strip() == f"mobipulator {__version__}"
    where = run(
        [
            str(bin_ / "python"),
            "-c",
            "import mobipulator, mobipulator.planning."
            "motion_check as m; print(mobipulator.__file__, m.BACKEND)",
        ],
        out,
    ).split()
    assert where[0].startswith(str(out / "venv")) and where[1] == "c"
    run([mp, "demo", "-o", str(out / "demo")], out)
    page = (out / "demo" / "replay.html").read_text()
    assert "mobipulatorReplay" in page and (out / "demo" / "plan.json").is_file()
    if shutil.which("avr-gcc") is None:
        skip_or_fail("avr-gcc is not installed (Makefile APT_PACKAGES)")
    text = run([mp, "firmware", "build", "--output-dir", str(out / "fw")], out)
    assert "flash:" in text and (out / "fw" / "mobipulator.hex").stat().st_size > 1000


def test_the_sdist_installs_without_a_c_compiler_and_plans_with_numpy(dist) -> None:
    out = dist["out"]
    bin_ = fresh_venv(out / "plain-venv", dist["plain"])
    backend = run(
        [
            str(bin_ / "python"),
            "-c",
            "import mobipulator.planning.motion_check as m; print(m.BACKEND)",
        ],
        out,
    ).strip()
    assert backend == "numpy"
    run([str(bin_ / "mobipulator"), "plan", "default", "-o", str(out / "plan.json")], out)
    assert (out / "plan.json").stat().st_size > 100
