"""Build of the optional C kernel; all project metadata lives in pyproject.toml.

pyproject.toml cannot declare C extensions, so this file adds them: the Reeds-Shepp batch kernel
and the motion checker's kernel. Both are optional: where no C compiler or Python headers are
present, ``pip install`` still succeeds without them, and
``mobipulator.planning.reeds_shepp.path_lengths`` and
``mobipulator.planning.motion_check.MotionChecker`` use their numpy implementations.

Flags: -ffp-contract=off, no fused multiply-adds (GCC contracts by default where the target has
them, e.g. aarch64), so the kernel rounds the way its source says; -fno-math-errno and
-fno-trapping-math let the compiler turn the kernel's selects into vector blends and sqrt into
one instruction (the kernel never takes the square root of a negative number and reads no
floating-point flags). None of them lets the compiler reorder or contract arithmetic.
"""

from setuptools import Extension, setup

_FLAGS = ["-O3", "-ffp-contract=off", "-fno-math-errno", "-fno-trapping-math"]

setup(
    ext_modules=[
        Extension(
            "mobipulator.planning._rs_kernel",
            ["src/mobipulator/planning/_rs_kernel.c"],
            optional=True,
            extra_compile_args=_FLAGS,
        ),
        Extension(
            "mobipulator.planning._motion_kernel",
            ["src/mobipulator/planning/_motion_kernel.c"],
            optional=True,
            extra_compile_args=_FLAGS,
        ),
    ]
)
