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


def test_a_file_in_conflict_is_reported_once(tmp_path: Path) -> None:
    def git(*args: str) -> None:
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    git("init", "-q", "-b", "main")
    git("config", "user.email", "t@example.org")
    git("config", "user.name", "t")
    (tmp_path / "f.txt").write_text("base\n")
    git("add", "f.txt")
    git("commit", "-qm", "base")
    git("checkout", "-qb", "other")
    (tmp_path / "f.txt").write_text("other\n")
    git("commit", "-qam", "other")
    git("checkout", "-q", "main")
    (tmp_path / "f.txt").write_text("main\n")
    git("commit", "-qam", "main")
    subprocess.run(["git", "-C", str(tmp_path), "merge", "other"], capture_output=True)
    done = _check(tmp_path)
    assert done.returncode == 1
    assert [line.split(":")[:2] for line in done.stdout.splitlines()] == [
        ["f.txt", "1"],
        ["f.txt", "3"],
        ["f.txt", "5"],
    ]


def test_this_repository_has_none() -> None:
    done = _check(ROOT)
    assert done.returncode == 0, done.stdout
