"""Benchmark of campaign throughput: serial vs process pool vs Dask LocalCluster.

Run: .venv/bin/python benchmarks/campaign.py [--runs N] [--workers W] [--noop-runs M]
     [--write FILE.md]

Measures, in one run, on the same spec (the default and the a5-open scenarios, ``--runs`` runs
each, modes ideal and open-loop, the robot's start jittered so that every run plans anew):

1. real runs: rows per second of ``run_campaign`` with the serial backend, a pool of W
   processes, a running Dask LocalCluster of W single-threaded workers, and ``--dask local``
   (the backend starts and closes its own cluster: timed as a whole); every table is checked
   equal to the serial one apart from wall times;
2. the peer of the serial backend: a bare loop calling the run function, no table, no progress:
   what the campaign machinery costs a run in this process;
3. dispatch overhead per run: the same backends mapping a run function that does nothing
   (``--noop-runs`` tasks), so the time per task is the backend's own cost.
"""

from __future__ import annotations

import argparse
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from mobipulator import __version__
from mobipulator.campaign import (
    WALL_TIME_COLUMNS,
    DaskBackend,
    PoolBackend,
    SerialBackend,
    all_tasks,
    load,
    run_campaign,
    run_task,
    spec_from_dict,
)
from mobipulator.campaign.run import RunTask, clear_plan_cache, error_rows

ROOT = Path(__file__).resolve().parent.parent


def make_spec(runs: int) -> Any:
    return spec_from_dict(
        {
            "name": "benchmark",
            "scenarios": ["default", str(ROOT / "scenarios" / "a5-open.toml")],
            "runs": runs,
            "seed": 1,
            "mode": ["ideal", "open-loop"],
            "vary": {"robot.start": {"jitter": [0.003, 0.003, 0.02]}},
        },
        "benchmark",
    )


def noop_run(task: RunTask) -> list[dict[str, Any]]:
    """A run that does nothing: what is left of a campaign is the backend's own cost."""
    return error_rows(task, "noop")


def cpu_seconds() -> float:
    """CPU time of this process and of its finished children (pool workers, a closed cluster's
    nannies and workers) [s]."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


#: CPU seconds of the last timed_campaign call.
last_cpu = 0.0


def timed_campaign(spec: Any, backend: Any, folder: Path, name: str) -> tuple[float, Any]:
    global last_cpu
    out = folder / f"{name}.parquet"
    clear_plan_cache()
    c = cpu_seconds()
    t = time.perf_counter()
    run_campaign(spec, out, backend, force=True, progress=False)
    wall = time.perf_counter() - t
    last_cpu = cpu_seconds() - c
    return wall, load(out)


def bare_loop(spec: Any) -> tuple[float, float]:
    """(wall, CPU) seconds of calling the run function on every task in this process."""
    clear_plan_cache()
    c = cpu_seconds()
    t = time.perf_counter()
    for task in all_tasks(spec):
        run_task(task)
    return time.perf_counter() - t, cpu_seconds() - c


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=20, help="runs per scenario (default 20)")
    ap.add_argument("--workers", type=int, default=2, help="pool / Dask workers (default 2)")
    ap.add_argument("--noop-runs", type=int, default=200, help="tasks of the overhead test")
    ap.add_argument("--write", type=Path, help="also write the tables as Markdown here")
    args = ap.parse_args(argv)
    import distributed

    spec = make_spec(args.runs)
    rows = spec.total_runs
    noop_spec = make_spec(max(1, args.noop_runs // 2))
    w = args.workers
    lines = [
        f"mobipulator {__version__}, Python {platform.python_version()}, "
        f"{platform.machine()}, dask {distributed.__version__}; --runs {args.runs} "
        f"--workers {w} --noop-runs {args.noop_runs}",
        "",
        f"Real runs: {rows} rows ({len(spec.scenarios)} scenarios x {args.runs} runs x 2 modes).",
        "",
        "| backend | wall s | rows/s | vs serial | CPU s | rows per CPU s | same table as serial |",
        "|---|---|---|---|---|---|---|",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        run_task(all_tasks(spec)[0])  # warm-up: imports
        t_bare, cpu_bare = bare_loop(spec)
        t_serial, ref = timed_campaign(spec, SerialBackend(), folder, "serial")
        cpu_serial = last_cpu
        ref = ref.drop_columns(list(WALL_TIME_COLUMNS))
        t_pool, pool = timed_campaign(spec, PoolBackend(w), folder, "pool")
        cpu_pool = last_cpu
        # What `--dask local` does: start a LocalCluster, run, close it.
        t_local, local = timed_campaign(spec, DaskBackend("local", w), folder, "local")
        cpu_local = last_cpu
        t = time.perf_counter()
        cluster = distributed.LocalCluster(
            n_workers=w, threads_per_worker=1, processes=True, dashboard_address=None
        )
        t_start = time.perf_counter() - t
        try:
            address = cluster.scheduler_address
            t_dask, dask = timed_campaign(spec, DaskBackend(address), folder, "dask")
            noop = {}
            for name, backend in (
                ("serial", SerialBackend(noop_run)),
                (f"pool ({w})", PoolBackend(w, function=noop_run)),
                (f"Dask LocalCluster ({w})", DaskBackend(address, function=noop_run)),
            ):
                noop[name] = timed_campaign(noop_spec, backend, folder, "noop")[0]
        finally:
            cluster.close()

        def same(t: Any) -> str:
            return "yes" if t.drop_columns(list(WALL_TIME_COLUMNS)).equals(ref) else "NO"

        for name, secs, cpu, table in (
            ("bare loop over run_task (peer)", t_bare, cpu_bare, None),
            ("serial", t_serial, cpu_serial, ref),
            (f"pool ({w} processes)", t_pool, cpu_pool, pool),
            (f"Dask LocalCluster ({w} workers)", t_dask, None, dask),
            (f"`--dask local` ({w} workers): start-up, run, close", t_local, cpu_local, local),
        ):
            check = "-" if table is None else "yes" if table is ref else same(table)
            cpu_cells = "- | -" if cpu is None else f"{cpu:.2f} | {rows / cpu:.1f}"
            lines.append(
                f"| {name} | {secs:.2f} | {rows / secs:.1f} | {t_serial / secs:.2f}x | "
                f"{cpu_cells} | {check} |"
            )
        per_run_ms = (cpu_serial - cpu_bare) / (rows / 2) * 1000
        lines += [
            "",
            "CPU s: this process and its finished child processes (pool workers; the cluster "
            "of `--dask local`, closed at its end; a running cluster's workers are not counted). "
            f"On a machine with {w} idle cores, rows/s approaches {w} x rows per CPU s.",
            "",
            f"A LocalCluster of {w} workers took {t_start:.2f} s to start.",
            "",
            f"Campaign machinery in this process (serial minus the bare loop, CPU time): "
            f"{per_run_ms:.2f} ms per run ({rows // 2} runs of 2 rows).",
            "",
            f"Dispatch overhead: {noop_spec.total_runs // 2} runs that do nothing.",
            "",
            "| backend | wall s | ms per run |",
            "|---|---|---|",
        ]
        n_noop = noop_spec.total_runs // 2
        for name, secs in noop.items():
            lines.append(f"| {name} | {secs:.3f} | {secs / n_noop * 1000:.2f} |")
    text = "\n".join(lines)
    print(text)
    if args.write:
        args.write.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
