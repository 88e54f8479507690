"""Build the Uno firmware with its Makefile, and flash it with avrdude.

The firmware sources live in the repository's ``firmware/`` folder. They are found, in order,
from the environment variable ``MOBIPULATOR_FIRMWARE_DIR``, the ``firmware/`` folder of the source
tree this package runs from (a clone, or an editable install), and package data under
``mobipulator/data/firmware``, and ``<sys.prefix>/share/mobipulator/firmware`` (where a wheel
installs them).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from mobipulator.errors import HardwareError, InvalidValueError

#: Debian packages that provide the toolchain the Makefile calls.
TOOLCHAIN_PACKAGES = ("gcc-avr", "binutils-avr", "avr-libc", "arduino-core-avr", "make")
SIMULATOR_PACKAGES = ("libsimavr-dev", "libsimavr2", "gcc")
RAM_BYTES = 2048
FLASH_BYTES = 32256  # 32 KB less the 512-byte bootloader

_SIZE_LINE = re.compile(r"firmware-size: flash (\d+) of \d+ bytes, ram (\d+) of \d+ bytes")


@dataclass(frozen=True)
class BuildResult:
    """A built firmware: paths and memory use (flash = text + data, RAM = static data + bss)."""

    hex_path: Path
    elf_path: Path
    flash_bytes: int
    ram_bytes: int

    @property
    def ram_free_bytes(self) -> int:
        """RAM left for the stack and the heap, in bytes."""
        return RAM_BYTES - self.ram_bytes


def _is_firmware_dir(path: Path) -> bool:
    return (path / "Makefile").is_file() and (path / "src" / "protocol_constants.h").is_file()


def firmware_source_dir() -> Path:
    """The folder holding the firmware's Makefile and sources.

    Raises:
        HardwareError: if none of the places in the module docstring has them.
    """
    candidates: list[Path] = []
    env = os.environ.get("MOBIPULATOR_FIRMWARE_DIR")
    if env:
        candidates.append(Path(env))
    # src/mobipulator/hardware/firmware.py -> the repository root is three folders up.
    candidates.append(Path(__file__).resolve().parents[3] / "firmware")
    candidates.append(Path(str(resources.files("mobipulator"))) / "data" / "firmware")
    # A wheel installs the sources as data files under the environment's prefix.
    candidates.append(Path(sys.prefix) / "share" / "mobipulator" / "firmware")
    for path in candidates:
        if _is_firmware_dir(path):
            return path
    tried = ", ".join(str(p) for p in candidates)
    raise HardwareError(
        f"firmware sources not found (tried {tried}); set MOBIPULATOR_FIRMWARE_DIR to the "
        "repository's firmware/ folder"
    )


def missing_tools(tools: tuple[str, ...] = ("avr-gcc", "avr-g++", "avr-size", "make")) -> list[str]:
    """The programs of ``tools`` that are not on PATH."""
    return [tool for tool in tools if shutil.which(tool) is None]


def _default_output_dir(source: Path) -> Path:
    build = source / "build"
    if os.access(source, os.W_OK) or os.access(build, os.W_OK):
        return build
    return Path.home() / ".cache" / "mobipulator" / "firmware"


def _make(
    target: str, output_dir: Path | None, tools: tuple[str, ...], packages: tuple[str, ...]
) -> tuple[Path, str]:
    missing = missing_tools(tools)
    if missing:
        raise HardwareError(
            f"cannot build the firmware: {', '.join(missing)} not found; install the Debian "
            f"packages {' '.join(packages)} (or run `make system-deps`)"
        )
    source = firmware_source_dir()
    out = Path(output_dir) if output_dir is not None else _default_output_dir(source)
    out = out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(
        ["make", "-C", str(source), f"BUILD={out}", target],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-15:])
        raise HardwareError(f"firmware `make {target}` failed (exit {proc.returncode}):\n{tail}")
    return out, proc.stdout


def build(output_dir: Path | str | None = None) -> BuildResult:
    """Build the firmware (``make firmware``) into ``output_dir``.

    Args:
        output_dir: folder for objects, ELF and HEX; default ``firmware/build`` of the source tree,
            or ``~/.cache/mobipulator/firmware`` if that is not writable.

    Raises:
        HardwareError: the toolchain is missing, the build failed, or its RAM use leaves less
            than 1 KB free (the Makefile checks that).
    """
    out, stdout = _make(
        "firmware",
        None if output_dir is None else Path(output_dir),
        ("avr-gcc", "avr-g++", "avr-size", "make"),
        TOOLCHAIN_PACKAGES,
    )
    match = _SIZE_LINE.search(stdout)
    if match is None:
        raise HardwareError(f"firmware build printed no size line:\n{stdout[-2000:]}")
    return BuildResult(
        hex_path=out / "mobipulator.hex",
        elf_path=out / "mobipulator.elf",
        flash_bytes=int(match.group(1)),
        ram_bytes=int(match.group(2)),
    )


def build_simulator_library(output_dir: Path | str | None = None) -> Path:
    """Build the libsimavr harness (``make simlib``); returns the path of ``libmpsim.so``."""
    out, _ = _make(
        "simlib",
        None if output_dir is None else Path(output_dir),
        ("gcc", "make"),
        SIMULATOR_PACKAGES,
    )
    lib = out / "libmpsim.so"
    if not Path("/usr/include/simavr/sim_avr.h").is_file() and not lib.is_file():
        raise HardwareError("libsimavr headers missing: install libsimavr-dev")
    return lib


def build_native_parser(output_dir: Path | str | None = None) -> Path:
    """Build the protocol codec as a native test program (``make native``); returns its path."""
    out, _ = _make(
        "native", None if output_dir is None else Path(output_dir), ("gcc", "make"), ("gcc",)
    )
    return out / "native" / "parser_driver"


def avrdude_command(port: str, hex_path: Path | str) -> list[str]:
    """The avrdude command line that writes ``hex_path`` to an Uno (optiboot, 115200 baud)."""
    if not isinstance(port, str) or not port.strip():
        raise InvalidValueError("port", port, "a serial port such as /dev/ttyACM0")
    return [
        "avrdude",
        "-p",
        "atmega328p",
        "-c",
        "arduino",
        "-P",
        port,
        "-b",
        "115200",
        "-U",
        f"flash:w:{hex_path}:i",
    ]


def flash(port: str, hex_path: Path | str, dry_run: bool = False) -> list[str]:
    """Write ``hex_path`` to the Uno on ``port`` with avrdude; returns the command line.

    Args:
        port: serial device of the Uno (``/dev/ttyACM0``).
        hex_path: Intel HEX file from :func:`build`.
        dry_run: only build and return the command, run nothing.

    Raises:
        InvalidValueError: empty port, or no HEX file at ``hex_path``.
        HardwareError: avrdude missing or failed.
    """
    cmd = avrdude_command(port, hex_path)
    if not Path(hex_path).is_file():
        raise InvalidValueError("hex_path", str(hex_path), "an existing Intel HEX file")
    if dry_run:
        return cmd
    if shutil.which("avrdude") is None:
        raise HardwareError("avrdude not found: install the Debian package avrdude")
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        tail = "\n".join(proc.stderr.strip().splitlines()[-10:])
        raise HardwareError(f"avrdude failed (exit {proc.returncode}):\n{tail}")
    return cmd
