"""Build of the optional C kernel; all project metadata lives in pyproject.toml.

pyproject.toml cannot declare C extensions, so this file adds them: the Reeds-Shepp batch kernel,
the motion checker's kernel and the sheet-space search's kernel. All are optional: where no C
compiler or Python headers are present, ``pip install`` still succeeds without them, and
``mobipulator.planning.reeds_shepp.path_lengths``,
``mobipulator.planning.motion_check.MotionChecker`` and
``mobipulator.planning.sheet_search`` use their numpy implementations.

Flags: -ffp-contract=off, no fused multiply-adds (GCC contracts by default where the target has
them, e.g. aarch64), so the kernel rounds the way its source says; -fno-math-errno and
-fno-trapping-math let the compiler turn the kernel's selects into vector blends and sqrt into
one instruction (the kernel never takes the square root of a negative number and reads no
floating-point flags). None of them lets the compiler reorder or contract arithmetic. -g0:
no debug information (a third of the Reeds-Shepp kernel's compile time).

MOBIPULATOR_KERNEL_OPT (0 to 3, default 3) sets the optimisation level: `make demo` builds
with 1, in a fifth of the time; the planners take the same time on every scenario of the
repository with either build (benchmarks/results-demo.md), only the batch Reeds-Shepp lengths
(``path_lengths``, vectorised at -O3) are about 5x slower. The results are the same to the
bit at any level (the flags above forbid what would change them).
"""

import os
from collections.abc import Mapping

from setuptools import Extension, setup


def kernel_flags(environ: Mapping[str, str]) -> list[str]:
    """The C compiler's flags of the kernels (MOBIPULATOR_KERNEL_OPT read from ``environ``)."""
    level = environ.get("MOBIPULATOR_KERNEL_OPT", "3")
    if level not in ("0", "1", "2", "3"):
        raise SystemExit(f"MOBIPULATOR_KERNEL_OPT={level!r}: expected 0, 1, 2 or 3")
    return [f"-O{level}", "-g0", "-ffp-contract=off", "-fno-math-errno", "-fno-trapping-math"]


if __name__ == "__main__":  # pip's build backend and `python setup.py` run it so; a test imports it
    flags = kernel_flags(os.environ)
    setup(
        ext_modules=[
            Extension(
                "mobipulator.planning._rs_kernel",
                ["src/mobipulator/planning/_rs_kernel.c"],
                optional=True,
                extra_compile_args=flags,
            ),
            Extension(
                "mobipulator.planning._motion_kernel",
                ["src/mobipulator/planning/_motion_kernel.c"],
                optional=True,
                extra_compile_args=flags,
            ),
            Extension(
                "mobipulator.planning._sheet_kernel",
                ["src/mobipulator/planning/_sheet_kernel.c"],
                optional=True,
                extra_compile_args=flags,
            ),
        ]
    )
