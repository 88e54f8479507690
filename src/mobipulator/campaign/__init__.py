"""Robustness campaigns: seeded Monte Carlo over scenarios, on a process pool or Dask.

A campaign (docs/campaigns.md) maps one pure run function
(:func:`~mobipulator.campaign.run.run_task`: scenario text, sampled parameters, seed -> rows)
over every (scenario, run) of a spec, on a backend, and writes the rows into one table as they
finish. Run ``j`` of scenario ``i`` draws its parameters from
``numpy.random.default_rng([seed, i, j])``, so the table is the same whatever the backend or the
number of workers.

    spec = load_spec("spec.toml")
    run_campaign(spec, "results.parquet", make_backend(workers=4))
    table = load("results.parquet")          # a pyarrow.Table

Modules: :mod:`.spec` (spec files), :mod:`.run` (one run as a pure function; the row
statuses), :mod:`.backends` (serial, process pool, Dask), :mod:`.driver` (the runs a table
lacks, written as they finish), :mod:`.table` (Parquet or CSV), :mod:`.report` (plots and a
summary).
"""

from mobipulator.campaign.backends import (
    DaskBackend,
    PoolBackend,
    SerialBackend,
    default_workers,
    make_backend,
)
from mobipulator.campaign.driver import CampaignSummary, Progress, run_campaign
from mobipulator.campaign.run import (
    STATUSES,
    WALL_TIME_COLUMNS,
    RowStatus,
    RunTask,
    all_tasks,
    run_task,
)
from mobipulator.campaign.spec import (
    MODES,
    CampaignSpec,
    CampaignSpecError,
    load_spec,
    spec_from_dict,
)
from mobipulator.campaign.table import load

__all__ = [
    "MODES",
    "STATUSES",
    "WALL_TIME_COLUMNS",
    "CampaignSpec",
    "CampaignSpecError",
    "CampaignSummary",
    "DaskBackend",
    "PoolBackend",
    "Progress",
    "RowStatus",
    "RunTask",
    "SerialBackend",
    "all_tasks",
    "default_workers",
    "load",
    "load_spec",
    "make_backend",
    "run_campaign",
    "run_task",
    "spec_from_dict",
]
