"""The C kernels' build flags (setup.py): -O3 by default, MOBIPULATOR_KERNEL_OPT for `make demo`'s
quicker -O1 build, whose kernels give the installed kernels' results to the bit."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path
from types import ModuleType

import pytest

from support import ROOT, skip_or_fail


def _setup_module() -> ModuleType:
    spec = importlib.util.spec_from_file_location("mobipulator_setup_py", ROOT / "setup.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # not __main__: setup() is not called
    return module


def test_the_flags_and_their_level() -> None:
    flags = _setup_module().kernel_flags
    assert flags({}) == ["-O3", "-g0", "-ffp-contract=off", "-fno-math-errno", "-fno-trapping-math"]
    assert flags({"MOBIPULATOR_KERNEL_OPT": "1"})[:2] == ["-O1", "-g0"]
    with pytest.raises(SystemExit, match="MOBIPULATOR_KERNEL_OPT='-O2': expected 0, 1, 2 or 3"):
        flags({"MOBIPULATOR_KERNEL_OPT": "-O2"})


#: Reeds-Shepp lengths and costs, clearances, sheet steps and one search plan; printed as their
#: bytes' hash.
#: With an argument (a folder of built kernels), those kernels are loaded in place of the
#: installed ones first.
PROBE = """
import glob, hashlib, importlib.machinery, importlib.util, sys
if len(sys.argv) > 1:
    for name in ("_rs_kernel", "_motion_kernel", "_sheet_kernel"):
        full = "mobipulator.planning." + name
        (path,) = glob.glob(f"{sys.argv[1]}/mobipulator/planning/{name}*.so")
        loader = importlib.machinery.ExtensionFileLoader(full, path)
        spec = importlib.util.spec_from_file_location(full, path, loader=loader)
        mod = importlib.util.module_from_spec(spec)
        loader.exec_module(mod)
        sys.modules[full] = mod
import numpy as np
from mobipulator.planning import motion_check, reeds_shepp
from mobipulator.planning.base import make_planner
from mobipulator.scenario import default_scenario
assert motion_check.BACKEND == "c" and reeds_shepp.path_lengths.__module__
rng = np.random.default_rng(5)
n = 3000
q0 = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), rng.uniform(-4, 4, n)])
q1 = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), rng.uniform(-4, 4, n)])
sc = default_scenario()
h = hashlib.sha256()
h.update(reeds_shepp.path_lengths(q0, q1, 0.05, backend="c").tobytes())
T = np.column_stack([rng.uniform(0, 0.6, n), rng.uniform(0, 0.4, n), rng.uniform(-4, 4, n)])
S = np.column_stack([rng.uniform(-0.2, 0.2, n), rng.uniform(-0.2, 0.2, n), rng.uniform(-4, 4, n)])
h.update(motion_check.MotionChecker(sc.world, sc.robot).clearances(T, S).tobytes())
from mobipulator.planning import sheet_track
assert sheet_track.kernel_robot(sc.robot) is not None
V, lam = rng.normal(0.0, 0.01, (40, 3)), rng.normal(0.0, 2.0, 40)
h.update(b"".join(a.tobytes() for a in sheet_track.sheet_steps(sc.robot, T[0], S[0], V, lam, 2.0)))
plan = make_planner("search").plan(sc, work_budget=3000).plan
h.update(repr([(s.wheel_speeds, s.duration) for s in plan.segments]).encode())
print(h.hexdigest())
"""


def test_kernels_built_at_O1_give_the_installed_kernels_bits(tmp_path: Path) -> None:
    if shutil.which("gcc") is None:
        skip_or_fail("gcc not available (make system-deps)")
    # Compiled as setuptools compiles them (Python's CFLAGS, then the kernel's flags, which
    # win), with gcc directly: this environment's setuptools may predate the project's.
    flags = _setup_module().kernel_flags({"MOBIPULATOR_KERNEL_OPT": "1"})
    cflags = str(sysconfig.get_config_var("CFLAGS") or "").split()
    include = ["-I", sysconfig.get_paths()["include"]]
    out = tmp_path / "mobipulator" / "planning"
    out.mkdir(parents=True)
    suffix = str(sysconfig.get_config_var("EXT_SUFFIX"))
    for name in ("_rs_kernel", "_motion_kernel", "_sheet_kernel"):
        source = ROOT / "src" / "mobipulator" / "planning" / f"{name}.c"
        cmd = ["gcc", *cflags, "-fPIC", *include, *flags, "-shared", str(source)]
        subprocess.run([*cmd, "-o", str(out / f"{name}{suffix}")], check=True, capture_output=True)
    probe = [sys.executable, "-c", PROBE]
    installed = subprocess.run(probe, capture_output=True, text=True, check=True).stdout
    quick = subprocess.run([*probe, str(tmp_path)], capture_output=True, text=True, check=True)
    assert len(installed.strip()) == 64 and quick.stdout == installed
