"""Reading the user's text files: UTF-8 (a byte-order mark allowed), TOML or JSON, bounded.

Every input file (scenario, plan, calibration, measurements CSV) is read through here so that a
binary file, a non-UTF-8 file, a 5,000-digit integer or arrays nested ten thousand deep are
answered the same way: an :class:`~mobipulator.errors.InvalidValueError` (or the subclass the
caller names) that says which file and which format was expected, never a traceback.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

from mobipulator.errors import InvalidValueError

#: Largest input file read [bytes]: a scenario or a plan of a million segments is far smaller.
MAX_INPUT_BYTES = 256 * 1024 * 1024


def _kind(expected: str) -> str:
    """ "a UTF-8 JSON plan (docs/...)" -> "plan file", for "expected a readable plan file"."""
    words = expected.split(" (")[0].split()
    return f"{words[-1]} file" if words else "file"


def read_text(
    path: str | Path,
    expected: str,
    error: type[InvalidValueError] = InvalidValueError,
    kind: str | None = None,
) -> str:
    """The UTF-8 text of ``path``.

    ``expected`` names the format ("a UTF-8 JSON plan"), ``kind`` the file ("plan file", by
    default the last word of ``expected`` followed by "file").
    """
    p = Path(path)
    kind = kind or _kind(expected)
    try:
        if p.is_dir():
            raise error("(file)", str(p), f"a readable {kind} (Is a directory)")
        with p.open("rb") as fh:
            raw = fh.read(MAX_INPUT_BYTES + 1)
    except OSError as exc:
        raise error("(file)", str(p), f"a readable {kind} ({exc.strerror})") from None
    if len(raw) > MAX_INPUT_BYTES:
        raise error("(file)", str(p), f"{expected} of at most {MAX_INPUT_BYTES >> 20} MiB")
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
) -> dict[str, Any]:
    """Read and parse a UTF-8 TOML file."""
    return parse_toml(read_text(path, expected, error, kind), str(path), expected, error)


def parse_json(
    text: str, source: str, expected: str, error: type[InvalidValueError] = InvalidValueError
) -> Any:
    """Parse JSON text; syntax errors, huge integers and deep nesting become ``error``."""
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
