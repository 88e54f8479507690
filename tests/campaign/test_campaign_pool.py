"""The process pool gives the serial table bit for bit; a worker that dies costs only its runs."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest
from campaign_support import (
    SLEEP_S,
    check_timeout_rows,
    comparable,
    poison_run,
    raising_run,
    sleeping_run,
    write_spec,
)

from mobipulator.campaign import CampaignSpec, PoolBackend, load, load_spec, run_campaign


def test_pool_table_equals_serial(
    small_spec: tuple[Path, CampaignSpec], serial_table: Any, tmp_path: Path
) -> None:
    out = tmp_path / "pool.parquet"
    summary = run_campaign(small_spec[1], out, PoolBackend(2), progress=False)
    assert summary.complete and summary.executed == 16 and summary.errors == 0
    table = load(out)
    assert table.schema == serial_table.schema
    assert comparable(table).equals(comparable(serial_table))
    # Not a table of identical rows: runs differ, and the ideal model reaches every goal.
    rows = table.to_pylist()
    assert len({r["jitter(robot.start)[0]"] for r in rows}) == 8
    assert {r["status"] for r in rows if r["mode"] == "ideal"} == {"reached"}


def test_serial_table_content(serial_table: Any) -> None:
    rows = serial_table.to_pylist()
    assert [(r["scenario_index"], r["run"], r["mode"]) for r in rows] == [
        (i, j, m) for i in range(2) for j in range(4) for m in ("ideal", "open-loop")
    ]
    for r in rows:
        assert r["error"] == "" and r["planning_status"] == "exact"
        assert r["position_error_m"] < 1e-9 and r["angle_error_rad"] < 1e-9
        assert r["plan_duration_s"] > 0 and r["segments"] >= 1
        assert r["wall_time_s"] > 0 and r["planning_time_s"] > 0
        assert r["slip_feet_on_desk_m"] == 0.0  # the ideal model never slips


def test_worker_death_is_retried_then_recorded(serial_table: Any, tmp_path: Path) -> None:
    """Run 1 of each scenario kills its worker every time: after the retries it is an error
    row; run 0 is the same as in the serial table (same seed, same indices)."""
    spec = load_spec(write_spec(tmp_path, runs=2))
    out = tmp_path / "poison.parquet"
    backend = PoolBackend(2, retries=1, function=poison_run)
    summary = run_campaign(spec, out, backend, progress=False)
    assert summary.complete and summary.errors == 4
    rows = load(out).to_pylist()
    dead = [r for r in rows if r["run"] == 1]
    assert len(dead) == 4
    for r in dead:
        assert r["status"] == "error"
        assert r["error"] == "worker died while running it (2 attempts)"
        assert r["position_error_m"] is None
    ref = comparable(serial_table).drop_columns(["spec_hash"]).to_pylist()
    ref_rows = {(r["scenario_index"], r["run"], r["mode"]): r for r in ref}
    alive = [r for r in comparable(load(out)).drop_columns(["spec_hash"]).to_pylist()]
    alive = [r for r in alive if r["run"] == 0]
    assert len(alive) == 4
    for r in alive:
        assert r == ref_rows[(r["scenario_index"], r["run"], r["mode"])]


def test_a_run_that_raises_or_is_invalid_is_a_row(tmp_path: Path) -> None:
    """A run whose scenario the sampled values break is ``invalid``; one that raises is an
    ``error`` row with the exception's text; neither raises out of run_task."""
    from dataclasses import replace

    from mobipulator.campaign import run_task
    from mobipulator.campaign.run import make_task

    spec = load_spec(write_spec(tmp_path, runs=1))
    task = make_task(spec, 0, 0)
    off = replace(task, parameters=(("robot.start", "jitter", [0.5, 0.0, 0.0]),))
    rows = run_task(off)
    assert [r["status"] for r in rows] == ["invalid", "invalid"]
    assert rows[0]["error"].startswith("robot.start = [0.65, 0.3, 0.0]: expected a start that")
    broken = replace(task, planner="nope")
    rows = run_task(broken)
    assert [r["status"] for r in rows] == ["error", "error"]
    assert rows[0]["error"].startswith("InvalidValueError: planner = 'nope'")
    assert rows[0]["wall_time_s"] > 0


def test_a_run_function_that_raises_is_an_error_row_naming_the_exception(
    serial_table: Any, tmp_path: Path
) -> None:
    """An exception out of the run function (not a worker's death) is that run's error row,
    named; the campaign goes on and nothing is re-run for it."""
    spec = load_spec(write_spec(tmp_path, runs=2))
    out = tmp_path / "raises.parquet"
    summary = run_campaign(spec, out, PoolBackend(2, function=raising_run), progress=False)
    assert summary.complete and summary.errors == 4
    rows = comparable(load(out)).drop_columns(["spec_hash"]).to_pylist()
    ref = comparable(serial_table).drop_columns(["spec_hash"]).to_pylist()
    ref_rows = {(r["scenario_index"], r["run"], r["mode"]): r for r in ref}
    for r in rows:
        if r["run"] == 1:
            assert r["status"] == "error"
            assert r["error"] == f"RuntimeError: run ({r['scenario_index']}, 1) broke"
        else:
            assert r == ref_rows[(r["scenario_index"], 0, r["mode"])]


def test_an_error_row_must_name_what_happened(tmp_path: Path) -> None:
    from mobipulator.campaign.backends import exception_text
    from mobipulator.campaign.run import error_rows, make_task

    task = make_task(load_spec(write_spec(tmp_path, runs=1)), 0, 0)
    for blank in ("", "  ", "NoneType: None"):
        with pytest.raises(ValueError, match="must name what happened"):
            error_rows(task, blank)
    assert exception_text(TimeoutError()) == "TimeoutError"
    assert exception_text(OSError("port gone")) == "OSError: port gone"


def test_make_backend_caps_the_workers_as_the_command_line_does() -> None:
    """1,000 workers would be 55 GB of processes: the library refuses what --workers refuses."""
    from mobipulator.campaign import DaskBackend, SerialBackend
    from mobipulator.campaign.backends import make_backend, max_workers
    from mobipulator.errors import InvalidValueError

    most = max_workers()
    assert most == 4 * (os.cpu_count() or 1)
    for bad in (most + 1, 1000, -1, 2.5, True):
        for make in (
            lambda n: make_backend(workers=n),
            lambda n: make_backend(workers=n, dask="local"),
            PoolBackend,
            lambda n: DaskBackend("local", n),
        ):
            with pytest.raises(InvalidValueError, match=rf"workers.*{bad!r}.*1\.\.{most}"):
                make(bad)
    pool = make_backend(workers=most)
    assert isinstance(pool, PoolBackend) and pool.workers == most
    assert isinstance(make_backend(workers=0), SerialBackend)
    assert isinstance(make_backend(), PoolBackend)


def test_a_run_past_its_time_limit_is_a_timeout_row_and_frees_its_worker(
    serial_table: Any, tmp_path: Path
) -> None:
    """A stuck run (it sleeps a minute) is a ``timeout`` row after the spec's time_limit;
    the other runs, on the same two workers, get their own rows; nothing waits for it."""
    path = write_spec(tmp_path, runs=2)
    path.write_text("time_limit = 1.5\n" + path.read_text())
    spec = load_spec(path)
    assert spec.time_limit == 1.5
    out = tmp_path / "timeout.parquet"
    backend = PoolBackend(2, function=sleeping_run, time_limit_s=spec.time_limit)
    summary = run_campaign(spec, out, backend, progress=False)
    assert summary.complete and summary.errors == 4  # run 1 of 2 scenarios, 2 modes
    assert summary.elapsed < SLEEP_S / 2  # no worker waited for a sleeper
    rows = comparable(load(out)).drop_columns(["spec_hash"]).to_pylist()
    ref = comparable(serial_table).drop_columns(["spec_hash"]).to_pylist()
    check_timeout_rows(rows, ref, 1.5)
