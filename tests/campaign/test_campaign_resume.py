"""A killed campaign leaves a whole table; the same command resumes it, running only what is
missing; a changed spec is refused unless --force; Ctrl-C stops cleanly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from campaign_support import comparable, write_spec

from mobipulator.campaign import CampaignSpec, SerialBackend, load, run_campaign
from mobipulator.campaign.run import RunTask
from mobipulator.cli import main

# The CLI with a fixed extra time per run, so that a partial table exists long enough to kill.
CLI = [sys.executable, str(Path(__file__).with_name("slow_campaign_cli.py"))]


def _start(spec: Path, out: Path, *flags: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*CLI, str(spec), "-o", str(out), *flags],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def _wait_for_partial(proc: subprocess.Popen[str], out: Path, total: int) -> int:
    """Wait until the table holds some rows but not all; return how many."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        if out.exists():
            n = load(out).num_rows
            if 0 < n < total:
                return n
        time.sleep(0.02)
    raise AssertionError("the campaign never wrote a partial table")


class CountingSerial(SerialBackend):
    ran: list[tuple[int, int]]

    def run(self, tasks: Any, on_rows: Any) -> None:
        self.ran = [t.key for t in tasks]

        def count(task: RunTask, rows: list[dict[str, Any]]) -> None:
            on_rows(task, rows)

        super().run(tasks, count)


def test_resume_after_kill(
    small_spec: tuple[Path, CampaignSpec], serial_table: Any, tmp_path: Path
) -> None:
    spec_path, spec = small_spec
    out = tmp_path / "killed.parquet"
    proc = _start(spec_path, out, "--serial")
    kept = _wait_for_partial(proc, out, spec.total_runs)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    partial = load(out)  # whole, readable, a prefix of the serial table's rows
    assert partial.num_rows >= kept and partial.num_rows < spec.total_runs
    done = {(r["scenario_index"], r["run"]) for r in partial.to_pylist()}

    backend = CountingSerial()
    summary = run_campaign(spec, out, backend, progress=False)
    assert summary.resumed == partial.num_rows
    assert set(backend.ran).isdisjoint(done)
    assert len(backend.ran) == len(spec.scenarios) * spec.runs - len(done)
    assert comparable(load(out)).equals(comparable(serial_table))
    # A third time nothing runs.
    again = CountingSerial()
    assert run_campaign(spec, out, again, progress=False).executed == 0 and again.ran == []


def test_changed_spec_is_refused_unless_forced(
    serial_table: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    one = write_spec(tmp_path, runs=1, name="one.toml")
    two = write_spec(tmp_path, runs=2, name="two.toml")
    out = tmp_path / "results.csv"
    assert main(["campaign", str(one), "-o", str(out), "--serial", "-q"]) == 0
    capsys.readouterr()
    # CSV keeps every number: run 0 is the same as in the Parquet table of the serial run.
    ref = comparable(serial_table).drop_columns(["spec_hash"]).to_pylist()[:2]
    got = comparable(load(out).cast(serial_table.schema)).drop_columns(["spec_hash"])
    assert got.to_pylist()[:2] == ref
    assert main(["campaign", str(two), "-o", str(out), "--serial", "-q"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "-o = " in err and "--force" in err, err
    assert load(out).num_rows == 4  # untouched
    assert main(["campaign", str(two), "-o", str(out), "--serial", "-q", "--force"]) == 0
    assert load(out).num_rows == 8


@pytest.mark.parametrize(
    ("sig", "flags"), [(signal.SIGINT, ("--workers", "2")), (signal.SIGTERM, ("--serial",))]
)
def test_ctrl_c_keeps_finished_rows(
    sig: int, flags: tuple[str, ...], small_spec: tuple[Path, CampaignSpec], tmp_path: Path
) -> None:
    """Ctrl-C (SIGINT), or a batch system's SIGTERM: exit 130, finished rows written."""
    spec_path, spec = small_spec
    out = tmp_path / "interrupted.parquet"
    proc = _start(spec_path, out, *flags)
    _wait_for_partial(proc, out, spec.total_runs)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    kept = load(out).num_rows
    assert 0 < kept <= spec.total_runs
    assert f"interrupted: {kept} of {spec.total_runs} rows kept" in err
