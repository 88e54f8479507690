"""The lint step's conflict-marker check (tools/no_conflict_markers.py)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "tools" / "no_conflict_markers.py"
OPEN, MIDDLE, CLOSE = "<" * 7, "=" * 7, ">" * 7


def _check(repo: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(TOOL), str(repo)], capture_output=True, text=True)


def test_markers_in_a_tracked_file_fail_the_check(tmp_path: Path) -> None:
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    (tmp_path / "ok.md").write_text("Title\n" + MIDDLE + "\n\ntext\n")  # a heading underline
    (tmp_path / "bad.md").write_text(f"a\n{OPEN} HEAD\nb\n{MIDDLE}\nc\n{CLOSE} main\n")
    (tmp_path / "untracked.md").write_text(f"{OPEN} HEAD\n")
    subprocess.run(["git", "-C", str(tmp_path), "add", "ok.md", "bad.md"], check=True)
    done = _check(tmp_path)
    assert done.returncode == 1
    assert done.stdout.splitlines() == [
        f"bad.md:2: merge-conflict marker '{OPEN} HEAD'",
        f"bad.md:4: merge-conflict marker '{MIDDLE}'",
        f"bad.md:6: merge-conflict marker '{CLOSE} main'",
    ]
    (tmp_path / "bad.md").write_text("resolved\n")
    assert _check(tmp_path).returncode == 0


def test_this_repository_has_none() -> None:
    done = _check(ROOT)
    assert done.returncode == 0, done.stdout
