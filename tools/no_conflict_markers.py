"""Fail when a tracked file holds a merge-conflict marker (the lint step runs this).

Usage: ``python tools/no_conflict_markers.py [REPO]``. Prints ``path:line: ...`` for every
marker and exits 1; exits 0 when there is none. A line of seven ``=`` counts only after an
opening marker in the same file (a Markdown heading underline may be one).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

OPEN, MIDDLE, CLOSE = "<" * 7, "=" * 7, ">" * 7


def markers(text: str) -> list[tuple[int, str]]:
    """(line number, the marker line) of every conflict marker in ``text``."""
    out = []
    opened = False
    for n, line in enumerate(text.splitlines(), 1):
        if line.startswith(OPEN + " ") or line == OPEN:
            opened = True
            out.append((n, line))
        elif line.startswith(CLOSE + " ") or line == CLOSE:
            out.append((n, line))
        elif opened and line == MIDDLE:
            out.append((n, line))
    return out


def tracked_files(repo: Path) -> list[Path]:
    """Every file git tracks in ``repo``."""
    names = subprocess.run(
        ["git", "-C", str(repo), "ls-files", "-z"], check=True, capture_output=True
    ).stdout.split(b"\0")
    # A file in conflict is listed once per stage (base, ours, theirs): once here.
    return [repo / n.decode() for n in sorted(set(names)) if n]


def main(argv: list[str]) -> int:
    """Check the repository ``argv[0]`` (default: the current folder); the exit status."""
    repo = Path(argv[0] if argv else ".").resolve()
    found = 0
    for path in tracked_files(repo):
        try:
            data = path.read_bytes()
        except (FileNotFoundError, IsADirectoryError):
            continue  # deleted in the work tree, or a submodule
        if b"\0" in data[:8192]:
            continue  # binary
        for n, line in markers(data.decode("utf-8", "replace")):
            print(f"{path.relative_to(repo)}:{n}: merge-conflict marker {line[:40]!r}")
            found += 1
    if found:
        print(f"{found} merge-conflict marker(s) in tracked files", file=sys.stderr)
    return 1 if found else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
