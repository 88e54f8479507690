"""Reading the user's text files: UTF-8 (a byte-order mark allowed), TOML or JSON, bounded.

Every input file (scenario, plan, calibration, measurements CSV) is read through here so that a
binary file, a non-UTF-8 file, a 5,000-digit integer or arrays nested ten thousand deep are
answered the same way: an :class:`~mobipulator.errors.InvalidValueError` (or the subclass the
caller names) that says which file and which format was expected, never a traceback.
"""

from __future__ import annotations

import os
import stat
import tomllib
from pathlib import Path
from typing import Any

from mobipulator.errors import InvalidValueError

#: Largest input file read [bytes]: a scenario or a plan of a million segments is far smaller.
MAX_INPUT_BYTES = 256 * 1024 * 1024


def _size_text(n: int) -> str:
    return f"{n >> 20} MiB" if n >= 1 << 20 else f"{n >> 10} KiB"


def check_input_file(
    path: str | Path,
    kind: str,
    error: type[InvalidValueError] = InvalidValueError,
    max_bytes: int = MAX_INPUT_BYTES,
    field: str = "(file)",
) -> int:
    """Refuse, before anything is read, what cannot be read whole and at once; returns the size.

    Refused: a missing file, a folder, a FIFO, a socket or a device (reading a FIFO with no
    writer, ``/dev/zero`` or a terminal would wait forever or never end), and a file larger
    than ``max_bytes``. Only a regular file is read, so every read ends: this is the deadline.
    """
    p = Path(path)
    try:
        st = os.stat(p)
    except OSError as exc:
        raise error(field, str(p), f"a readable {kind} ({exc.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise error(field, str(p), f"a readable {kind} (Is a directory)")
    if not stat.S_ISREG(st.st_mode):
        what = "a FIFO" if stat.S_ISFIFO(st.st_mode) else "a device or socket"
        raise error(field, str(p), f"a regular {kind} (this is {what}, which may never end)")
    if st.st_size > max_bytes:
        raise error(field, str(p), f"a {kind} of at most {_size_text(max_bytes)}")
    return st.st_size


def read_bytes(
    path: str | Path,
    kind: str,
    error: type[InvalidValueError] = InvalidValueError,
    max_bytes: int = MAX_INPUT_BYTES,
    field: str = "(file)",
) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (see :func:`check_input_file`)."""
    p = Path(path)
    check_input_file(p, kind, error, max_bytes, field)
    try:
        # O_NONBLOCK: a FIFO swapped in after the check opens at once instead of waiting.
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK)
        with os.fdopen(fd, "rb") as fh:
            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
                raise error(field, str(p), f"a regular {kind}")
            raw = fh.read(max_bytes + 1)
    except OSError as exc:
        raise error(field, str(p), f"a readable {kind} ({exc.strerror})") from None
    if len(raw) > max_bytes:
        raise error(field, str(p), f"a {kind} of at most {_size_text(max_bytes)}")
    return raw


def _kind(expected: str) -> str:
    """ "a UTF-8 JSON plan (docs/...)" -> "plan file", for "expected a readable plan file"."""
    words = expected.split(" (")[0].split()
    return f"{words[-1]} file" if words else "file"


def read_text(
    path: str | Path,
    expected: str,
    error: type[InvalidValueError] = InvalidValueError,
    kind: str | None = None,
    max_bytes: int = MAX_INPUT_BYTES,
) -> str:
    """The UTF-8 text of ``path``.

    ``expected`` names the format ("a UTF-8 JSON plan"), ``kind`` the file ("plan file", by
    default the last word of ``expected`` followed by "file"); a file larger than
    ``max_bytes``, a FIFO or a device is refused before it is read (:func:`check_input_file`).
    """
    p = Path(path)
    kind = kind or _kind(expected)
    raw = read_bytes(p, kind, error, max_bytes)
    if b"\0" in raw:
        raise error("(file)", str(p), f"{expected} (this is a binary file)")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(
            "(file)", str(p), f"{expected} (byte {exc.start} is not UTF-8: binary file?)"
        ) from None


def parse_toml(
    text: str, source: str, expected: str, error: type[InvalidValueError] = InvalidValueError
) -> dict[str, Any]:
    """Parse TOML text; syntax errors, huge integers and deep nesting become ``error``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error("(syntax)", str(exc), f"valid TOML: {expected}", source) from None
    except ValueError as exc:  # an integer of more than 4300 digits
        raise error("(syntax)", str(exc)[:80], f"valid TOML: {expected}", source) from None
    except RecursionError:
        raise error(
            "(syntax)", "arrays nested too deep", f"valid TOML: {expected}", source
        ) from None


def load_toml(
    path: str | Path,
    expected: str,
    error: type[InvalidValueError] = InvalidValueError,
    kind: str | None = None,
    max_bytes: int = MAX_INPUT_BYTES,
) -> dict[str, Any]:
    """Read and parse a UTF-8 TOML file."""
    text = read_text(path, expected, error, kind, max_bytes)
    return parse_toml(text, str(path), expected, error)


def parse_json(
    text: str, source: str, expected: str, error: type[InvalidValueError] = InvalidValueError
) -> Any:
    """Parse JSON text; syntax errors, huge integers and deep nesting become ``error``."""
    import json  # here: the command line's start imports this module, a JSON input is rarer

    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(
            f"(line {exc.lineno}, column {exc.colno})", exc.msg, f"valid JSON: {expected}", source
        ) from None
    except ValueError as exc:  # an integer of more than 4300 digits
        raise error("(syntax)", str(exc)[:80], f"valid JSON: {expected}", source) from None
    except RecursionError:
        raise error(
            "(syntax)", "arrays nested too deep", f"valid JSON: {expected}", source
        ) from None


def load_json(
    path: str | Path, expected: str, error: type[InvalidValueError] = InvalidValueError
) -> Any:
    """Read and parse a UTF-8 JSON file."""
    return parse_json(read_text(path, expected, error), str(path), expected, error)
