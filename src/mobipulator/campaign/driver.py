"""Run a campaign: the runs the table lacks, on a backend, rows written as they finish."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from mobipulator.campaign.backends import Backend, Rows, SerialBackend
from mobipulator.campaign.run import RowStatus, RunTask, all_tasks, task_rows
from mobipulator.campaign.spec import CampaignSpec
from mobipulator.campaign.table import ResultsWriter

#: Row statuses that count as errors of the campaign (exit status 1).
PROBLEMS = (RowStatus.ERROR.value, RowStatus.TIMEOUT.value)


@dataclass(frozen=True)
class CampaignSummary:
    """What a call of :func:`run_campaign` did.

    Attributes:
        path: the results table.
        total: rows of the complete campaign.
        resumed: rows already in the file when it started.
        executed: rows produced by this call.
        reached: rows with status ``reached`` in the whole table.
        errors: rows with status ``error`` or ``timeout`` in the whole table.
        elapsed: [s] wall-clock time of this call.
    """

    path: Path
    total: int
    resumed: int
    executed: int
    reached: int
    errors: int
    elapsed: float

    @property
    def complete(self) -> bool:
        return self.resumed + self.executed >= self.total


class Progress:
    """``campaign NAME: 120/800 rows (15%)  4.2 rows/s  ETA 2m41s  3 errors`` on stderr.

    Redrawn in place on a terminal (at most every ``interval`` s); elsewhere one line every
    ``log_interval`` s and one at the end. The rate counts only rows run by this call, so the
    ETA of a resumed campaign is right.
    """

    def __init__(
        self,
        name: str,
        total: int,
        already: int,
        *,
        stream: TextIO | None = None,
        enabled: bool = True,
        interval: float = 0.2,
        log_interval: float = 10.0,
    ) -> None:
        self.name = name
        self.total = total
        self.already = already
        self.count = 0
        self.errors = 0
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        isatty = getattr(self.stream, "isatty", None)
        self.live = bool(isatty and isatty())
        self.interval = interval if self.live else log_interval
        self.start = time.monotonic()
        self._last = self.start
        self._written = -1

    def line(self) -> str:
        done = self.already + self.count
        frac = done / self.total if self.total else 1.0
        elapsed = time.monotonic() - self.start
        rate = self.count / elapsed if elapsed > 0 else 0.0
        left = self.total - done
        eta = _duration(left / rate) if rate > 0 else "?"
        errors = f"  {self.errors} error{'s' if self.errors != 1 else ''}" if self.errors else ""
        return (
            f"campaign {self.name}: {done}/{self.total} rows ({frac * 100:.0f}%)  "
            f"{rate:.2f} rows/s  ETA {eta}{errors}"
        )

    def update(self, rows: Rows) -> None:
        self.count += len(rows)
        self.errors += sum(1 for r in rows if r.get("status") in PROBLEMS)
        now = time.monotonic()
        if self.enabled and now - self._last >= self.interval:
            self._last = now
            self._write()
            self._written = self.count

    def _write(self, end: str = "") -> None:
        text = ("\r" + self.line() + "\x1b[K") if self.live else self.line() + "\n"
        self.stream.write(text + end)
        self.stream.flush()

    def close(self) -> None:
        if not self.enabled:
            return
        if self.live:
            self._write("\n")
        elif self._written != self.count or not self.count:
            self._write()


def _duration(seconds: float) -> str:
    s = round(seconds)
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


def run_campaign(
    spec: CampaignSpec,
    output: str | Path,
    backend: Backend | None = None,
    *,
    force: bool = False,
    progress: bool = True,
    stream: TextIO | None = None,
    flush_interval: float = 1.0,
) -> CampaignSummary:
    """Run the campaign's missing runs on ``backend`` (default serial), writing ``output``.

    Rows already in ``output`` for this spec are kept and their runs skipped; a file written
    for another spec is refused (:class:`~mobipulator.errors.InvalidValueError` naming ``-o``)
    unless ``force``, which starts over. On KeyboardInterrupt the rows finished so far are
    written before it propagates.
    """
    backend = backend or SerialBackend()
    t0 = time.monotonic()
    writer = ResultsWriter(output, spec, force=force, flush_interval=flush_interval)
    todo = [t for t in all_tasks(spec) if not all(writer.done(*t.key, m) for m in spec.modes)]
    bar = Progress(spec.name, spec.total_runs, writer.resumed, stream=stream, enabled=progress)
    executed = 0

    def on_rows(task: RunTask, rows: Rows) -> None:
        nonlocal executed
        full = task_rows(task, rows, spec.vary)
        writer.add(full)
        executed += len(full)
        bar.update(full)

    try:
        backend.run(todo, on_rows)
    finally:
        writer.flush()
        bar.close()
    statuses = [r.get("status") for r in writer.rows.values()]
    return CampaignSummary(
        path=writer.path,
        total=spec.total_runs,
        resumed=writer.resumed,
        executed=executed,
        reached=statuses.count(RowStatus.REACHED),
        errors=statuses.count(RowStatus.ERROR) + statuses.count(RowStatus.TIMEOUT),
        elapsed=time.monotonic() - t0,
    )
