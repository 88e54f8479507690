"""Dask distributed: a LocalCluster (started once for this module) gives the serial table bit
for bit, also when one of its workers is killed in the middle of the campaign."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from campaign_support import (
    SLEEP_S,
    check_timeout_rows,
    comparable,
    poison_run,
    raising_run,
    require_module,
    sleeping_run,
    write_spec,
)

from mobipulator.campaign import CampaignSpec, DaskBackend, load, load_spec, run_campaign
from mobipulator.campaign.backends import NoWorkersError, OnRows, _died_message
from mobipulator.campaign.run import RunTask

#: Deaths of a worker running a task before the scheduler gives up on the task (the
#: ``retries`` of ``--dask local``); small, so that the poison test restarts few workers.
ALLOWED_FAILURES = 0


@pytest.fixture(scope="module")
def cluster() -> Iterator[Any]:
    distributed = require_module("distributed")
    import dask

    with (
        dask.config.set(
            {
                "distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
                # As --dask local: only the executing run is charged with a worker's death.
                "distributed.scheduler.worker-saturation": 1.0,
            }
        ),
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as c,
    ):
        yield c


def test_dask_table_equals_serial(
    cluster: Any, small_spec: tuple[Path, CampaignSpec], serial_table: Any, tmp_path: Path
) -> None:
    out = tmp_path / "dask.parquet"
    summary = run_campaign(
        small_spec[1], out, DaskBackend(cluster.scheduler_address), progress=False
    )
    assert summary.complete and summary.errors == 0
    table = load(out)
    assert table.schema == serial_table.schema
    assert comparable(table).equals(comparable(serial_table))


class KillOneWorker(DaskBackend):
    """Kills one worker process (SIGKILL) as soon as the first run has finished."""

    killed: int | None = None

    def run(self, tasks: Any, on_rows: OnRows) -> None:
        distributed = require_module("distributed")
        with distributed.Client(self.address) as c:
            pids = sorted(c.run(os.getpid).values())

        def kill_then(task: RunTask, rows: list[dict[str, Any]]) -> None:
            if self.killed is None:
                self.killed = pids[0]
                os.kill(pids[0], signal.SIGKILL)
            on_rows(task, rows)

        super().run(tasks, kill_then)


def test_worker_killed_mid_run(
    cluster: Any, small_spec: tuple[Path, CampaignSpec], serial_table: Any, tmp_path: Path
) -> None:
    distributed = require_module("distributed")
    out = tmp_path / "killed.parquet"
    backend = KillOneWorker(cluster.scheduler_address)
    summary = run_campaign(small_spec[1], out, backend, progress=False)
    assert backend.killed is not None
    assert summary.complete and summary.errors == 0
    assert comparable(load(out)).equals(comparable(serial_table))
    with distributed.Client(cluster.scheduler_address) as c:
        c.wait_for_workers(2, timeout=30)  # the nanny started a new worker in its place
        assert backend.killed not in c.run(os.getpid).values()


# Before the poison test below: it kills workers, which a loaded machine restarts slowly.
def test_a_run_function_that_raises_on_dask_is_an_error_row_naming_it(
    cluster: Any, serial_table: Any, tmp_path: Path
) -> None:
    import campaign_support
    import cloudpickle

    cloudpickle.register_pickle_by_value(campaign_support)
    try:
        spec = load_spec(write_spec(tmp_path, runs=2))
        out = tmp_path / "raises.parquet"
        backend = DaskBackend(cluster.scheduler_address, function=raising_run)
        summary = run_campaign(spec, out, backend, progress=False)
    finally:
        cloudpickle.unregister_pickle_by_value(campaign_support)
    assert summary.complete and summary.errors == 4
    errors = sorted(r["error"] for r in load(out).to_pylist() if r["status"] == "error")
    assert errors == [f"RuntimeError: run ({i}, 1) broke" for i in (0, 0, 1, 1)]


def test_a_run_past_its_time_limit_on_dask_is_a_timeout_row(
    cluster: Any, serial_table: Any, tmp_path: Path
) -> None:
    import campaign_support
    import cloudpickle

    cloudpickle.register_pickle_by_value(campaign_support)
    try:
        spec = load_spec(write_spec(tmp_path, runs=2))
        out = tmp_path / "timeout.parquet"
        backend = DaskBackend(cluster.scheduler_address, function=sleeping_run, time_limit_s=1.5)
        summary = run_campaign(spec, out, backend, progress=False)
    finally:
        cloudpickle.unregister_pickle_by_value(campaign_support)
    assert summary.complete and summary.errors == 4
    assert summary.elapsed < SLEEP_S / 2
    rows = comparable(load(out)).drop_columns(["spec_hash"]).to_pylist()
    ref = comparable(serial_table).drop_columns(["spec_hash"]).to_pylist()
    check_timeout_rows(rows, ref, 1.5)


def test_a_run_that_kills_every_worker_is_an_error_row(
    cluster: Any, serial_table: Any, tmp_path: Path
) -> None:
    """The scheduler retries a task whose worker died, then gives up (KilledWorker): an error
    row; the campaign goes on and the other runs are the serial table's."""
    import campaign_support
    import cloudpickle

    # The workers do not have the tests on their path: send the function by value.
    cloudpickle.register_pickle_by_value(campaign_support)
    try:
        spec = load_spec(write_spec(tmp_path, runs=2))
        out = tmp_path / "poison.parquet"
        # Every poisoned run kills its worker and the nanny starts a new one: on a loaded
        # machine a restart can take minutes, so the no-worker watchdog waits longer here.
        backend = DaskBackend(
            cluster.scheduler_address,
            retries=ALLOWED_FAILURES,
            function=poison_run,
            no_workers_timeout_s=400.0,
        )
        summary = run_campaign(spec, out, backend, progress=False)
    finally:
        cloudpickle.unregister_pickle_by_value(campaign_support)
    # Exactly the poisoned runs are error rows. Dask charges a worker's death to every task the
    # scheduler had placed on it; the backend runs each such run again alone, so a healthy run
    # placed beside a poisoned one is not charged with its death.
    assert summary.complete and summary.errors == 4
    rows = comparable(load(out)).drop_columns(["spec_hash"]).to_pylist()
    assert len(rows) == 8
    ref = comparable(serial_table).drop_columns(["spec_hash"]).to_pylist()
    ref_rows = {(r["scenario_index"], r["run"], r["mode"]): r for r in ref}
    for r in rows:
        if r["run"] == 1:
            assert r["status"] == "error"
            assert r["error"] == _died_message(ALLOWED_FAILURES + 1)
        else:
            assert r == ref_rows[(r["scenario_index"], 0, r["mode"])]
    assert summary.errors == sum(r["status"] == "error" for r in rows)


def test_a_cluster_with_no_worker_ends_the_campaign_with_a_clear_error(
    small_spec: tuple[Path, CampaignSpec], tmp_path: Path
) -> None:
    """Every worker gone (here: none started) and runs waiting: the scheduler would wait for
    ever; the campaign ends after ``no_workers_timeout_s`` naming the cluster."""
    distributed = require_module("distributed")
    out = tmp_path / "none.parquet"
    with distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=None) as c:
        backend = DaskBackend(c.scheduler_address, no_workers_timeout_s=1.0)
        with pytest.raises(NoWorkersError) as info:
            run_campaign(small_spec[1], out, backend, progress=False)
    assert f"the Dask cluster at {c.scheduler_address} has had no worker for 1 s" in str(info.value)
    assert "rows finished so far are kept" in str(info.value)
