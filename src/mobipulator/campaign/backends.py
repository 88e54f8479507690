"""Where runs execute: in this process, on a process pool, or on a Dask cluster.

A backend maps the pure run function over tasks and hands each task's rows to a callback as
soon as they arrive, in whatever order they finish. The table does not depend on that order,
nor on the number of workers (every run is seeded by its own indices).

A worker that dies (killed, out of memory, a crash in native code) loses only the runs it had
started. A run is charged with a death only when it died alone: every run that comes back killed
or lost while others were in flight is a *suspect*, run again alone (nothing else in flight),
where a death is its own; only a run that dies alone ``retries + 1`` times is an
error row. On the process pool the executor breaks as a whole when one of its processes dies, so
every run then in flight is a suspect and each is re-run in a new one-process pool. On Dask the
scheduler reschedules the tasks of a dead worker up to its
``distributed.scheduler.allowed-failures`` (set to ``retries`` for ``--dask local``; a remote
scheduler's own setting, default 3, applies) and charges the death to every task it had placed
on that worker; each run that comes back killed or lost is re-run alone at the end (the nanny
has replaced every dead worker by a fresh process by then).

An error row always names what happened: ``worker died while running it (N attempts)``, or the
exception the run function raised (``TypeName: message``).

Time limit: with ``time_limit_s`` each run executes on a thread of its worker while the worker's
own thread keeps the time; a run still going at the limit is a ``timeout`` row (``time limit:
the run did not finish within S s``) and the worker goes on with the next run. Python cannot end
a thread: the late run is asked to stop (an exception raised in it at its next Python line) and
left behind. A run stuck in native code that holds the interpreter past the limit plus
``HARD_GRACE_S`` would keep its worker from answering at all: on a pool or a Dask worker,
``faulthandler`` then ends the worker process (dumping every thread's stack to its stderr), which
is a worker death as above.

Ctrl-C (KeyboardInterrupt) stops submitting, cancels what has not started, stops the workers of
a pool or a local cluster, and re-raises so that the caller writes the rows it has.
"""

from __future__ import annotations

import ctypes
import faulthandler
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Protocol

from mobipulator.campaign.run import (
    RunTask,
    clear_plan_cache,
    error_rows,
    run_task,
    timeout_rows,
)
from mobipulator.errors import (
    InvalidValueError,
    MissingDependencyError,
    MobipulatorError,
    is_finite_number,
)

Rows = list[dict[str, Any]]
OnRows = Callable[[RunTask, Rows], None]
RunFunction = Callable[[RunTask], Rows]


class Backend(Protocol):
    """Runs tasks; calls ``on_rows(task, rows)`` in the calling thread as each one finishes."""

    name: str

    def run(self, tasks: Sequence[RunTask], on_rows: OnRows) -> None: ...


def default_workers() -> int:
    """The number of CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def max_workers() -> int:
    """Most worker processes on this machine: 4 per CPU.

    Each worker is a Python process of about 55 MB that plans and simulates: more than a few
    per CPU only costs memory (1,000 of them would be 55 GB).
    """
    return 4 * (os.cpu_count() or 1)


def check_workers(workers: object) -> int:
    """``workers`` if it is an integer 1..:func:`max_workers`.

    Raises:
        InvalidValueError: names ``workers``, the value and the range.
    """
    most = max_workers()
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= most:
        raise InvalidValueError(
            "workers", workers, f"an integer 1..{most} (4 per CPU of this machine)"
        )
    return workers


#: [s] after its time limit, how long a run may hold its worker's interpreter (native code)
#: before ``faulthandler`` ends the worker process.
HARD_GRACE_S = 30.0
#: [s] the longest per-run time limit (a day).
MAX_TIME_LIMIT_S = 86400.0


def check_time_limit(limit_s: object) -> float | None:
    """``limit_s`` [s] if it is None or a number of seconds in (0, a day].

    Raises:
        InvalidValueError: names ``time_limit``, the value and the range.
    """
    if limit_s is None:
        return None
    if not is_finite_number(limit_s) or not 0 < limit_s <= MAX_TIME_LIMIT_S:
        raise InvalidValueError(
            "time_limit", limit_s, f"a number of seconds > 0 and <= {MAX_TIME_LIMIT_S:g}"
        )
    return float(limit_s)


@dataclass(frozen=True)
class TimeLimited:
    """``function`` with a wall-clock limit of ``limit_s`` [s] per run (module docstring):
    picklable, so it travels to a pool's or Dask's workers as the function itself would.
    ``hard``: arm ``faulthandler``'s exit for a run that holds the interpreter (only in a
    worker process: it ends the whole process)."""

    function: RunFunction
    limit_s: float
    hard: bool = False

    def __call__(self, task: RunTask) -> Rows:
        box: dict[str, Any] = {}

        def target() -> None:
            try:
                box["rows"] = self.function(task)
            except BaseException as exc:  # handed to the worker's thread below
                box["exc"] = exc

        runner = threading.Thread(target=target, name=f"mobipulator-run-{task.key}", daemon=True)
        if self.hard:
            faulthandler.dump_traceback_later(self.limit_s + HARD_GRACE_S, exit=True)
        try:
            runner.start()
            runner.join(self.limit_s)
        finally:
            if self.hard:
                faulthandler.cancel_dump_traceback_later()
        if runner.is_alive():
            _ask_to_stop(runner)
            return timeout_rows(task, self.limit_s)
        if "exc" in box:
            raise box["exc"]
        rows: Rows = box["rows"]
        return rows


def _ask_to_stop(thread: threading.Thread) -> None:
    """Raise ``TimeoutError`` in ``thread`` at its next Python line (CPython's async
    exception; a thread in native code or a sleep gets it when that returns)."""
    if thread.ident is not None:
        ctypes.pythonapi.PyThreadState_SetAsyncExc(
            ctypes.c_ulong(thread.ident), ctypes.py_object(TimeoutError)
        )


def _died_message(attempts: int) -> str:
    return f"worker died while running it ({attempts} attempt{'s' if attempts > 1 else ''})"


def exception_text(exc: BaseException) -> str:
    """An error row's text for an exception the run function raised: ``TypeName: message``
    (the type alone when the message is empty)."""
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


@dataclass
class SerialBackend:
    """Every run in this process, one after the other (no retries: nothing can die alone)."""

    function: RunFunction = run_task
    name: str = "serial"
    time_limit_s: float | None = None

    def __post_init__(self) -> None:
        self.time_limit_s = check_time_limit(self.time_limit_s)

    def run(self, tasks: Sequence[RunTask], on_rows: OnRows) -> None:
        limit = self.time_limit_s
        function = self.function if limit is None else TimeLimited(self.function, limit)
        for t in tasks:
            on_rows(t, function(t))


def _worker_init() -> None:
    # Ctrl-C in a terminal reaches the whole process group: the workers leave it to the parent,
    # which stops them, so that the pool does not break before the parent writes its rows.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # A forked worker would inherit the parent's plans; it plans for itself, as a remote one.
    clear_plan_cache()


@dataclass
class PoolBackend:
    """A ``concurrent.futures.ProcessPoolExecutor`` of ``workers`` processes.

    At most ``2 * workers`` tasks are submitted at a time, so that a broken pool or Ctrl-C
    loses little queued work.
    """

    workers: int
    retries: int = 2
    function: RunFunction = run_task
    name: str = "pool"
    time_limit_s: float | None = None

    def __post_init__(self) -> None:
        check_workers(self.workers)
        self.time_limit_s = check_time_limit(self.time_limit_s)

    def _function(self) -> RunFunction:
        limit = self.time_limit_s
        return self.function if limit is None else TimeLimited(self.function, limit, hard=True)

    def run(self, tasks: Sequence[RunTask], on_rows: OnRows) -> None:
        pending = deque(tasks)
        while pending:
            suspects = self._run_pool(pending, on_rows)
            for t in suspects:
                self._run_alone(t, on_rows)

    def _run_pool(self, pending: deque[RunTask], on_rows: OnRows) -> list[RunTask]:
        """Run tasks from ``pending`` until it is empty or the pool breaks; return the tasks
        that were in flight when it broke (one of them may have killed its worker)."""
        ex = self._executor(self.workers)
        in_flight: dict[Future[Rows], RunTask] = {}
        suspects: list[RunTask] = []
        try:
            while (pending or in_flight) and not suspects:
                while pending and len(in_flight) < 2 * self.workers:
                    t = pending.popleft()
                    in_flight[ex.submit(self._function(), t)] = t
                done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
                for f in done:
                    t = in_flight.pop(f)
                    if not self._take(f, t, on_rows):
                        suspects.append(t)
            for f, t in in_flight.items():
                if not (f.done() and self._take(f, t, on_rows)):
                    suspects.append(t)
        except BaseException:
            _stop_pool(ex)
            raise
        ex.shutdown(wait=True, cancel_futures=True)
        return sorted(suspects, key=lambda t: t.key)

    @staticmethod
    def _take(f: Future[Rows], t: RunTask, on_rows: OnRows) -> bool:
        """Hand a finished future's rows (or its exception's error rows) to ``on_rows``;
        False when its process died (the pool broke), the run is then a suspect."""
        exc = f.exception()
        if isinstance(exc, BrokenProcessPool):
            return False
        on_rows(t, f.result() if exc is None else error_rows(t, exception_text(exc)))
        return True

    def _run_alone(self, t: RunTask, on_rows: OnRows) -> None:
        """Re-run a suspect alone in a fresh process, up to ``retries`` times: a death now is
        its own. It has died once already, with the pool."""
        deaths = 1
        while deaths <= self.retries:
            ex = self._executor(1)
            try:
                f = ex.submit(self._function(), t)
                wait([f])
                taken = self._take(f, t, on_rows)
            except BaseException:
                _stop_pool(ex)
                raise
            finally:
                ex.shutdown(wait=True, cancel_futures=True)
            if taken:
                return
            deaths += 1
        on_rows(t, error_rows(t, _died_message(deaths)))

    @staticmethod
    def _executor(workers: int) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=workers, initializer=_worker_init)


def _stop_pool(ex: ProcessPoolExecutor) -> None:
    """Cancel queued work and end the worker processes at once (Ctrl-C, an error)."""
    # The executor has no public way to end running work; its processes are in _processes.
    procs = list(getattr(ex, "_processes", {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)


#: [s] An outer cap on fetching a finished run's rows (a few kB) from its worker. Its worker may
#: die between the run's end and the fetch (killed by the next run): the rows are then lost and
#: the run is a suspect, run again alone.
RESULT_FETCH_TIMEOUT_S = 20.0
#: [s] how often a campaign waiting on Dask looks for finished runs, and for live workers.
WORKER_POLL_S = 0.05
WORKER_CHECK_S = 1.0


class NoWorkersError(MobipulatorError):
    """A Dask cluster has had no worker for too long while runs wait."""


@dataclass
class DaskBackend:
    """Dask distributed: ``address`` is a scheduler (``tcp://host:8786``) or ``local``.

    ``local`` starts a ``distributed.LocalCluster`` of ``workers`` single-threaded worker
    processes on this machine (about 1.2 s to start) and closes it at the end. The workers of a
    remote cluster must have the same mobipulator installed: the run function travels by
    reference, its inputs (scenario text, parameters, seed) by value.
    """

    address: str
    workers: int | None = None
    retries: int = 2
    function: RunFunction = run_task
    name: str = "dask"
    time_limit_s: float | None = None
    #: [s] how long runs may wait on a cluster with no worker before the campaign ends
    #: (:class:`NoWorkersError`).
    no_workers_timeout_s: float = 120.0

    def __post_init__(self) -> None:
        if self.workers is not None:
            check_workers(self.workers)
        self.time_limit_s = check_time_limit(self.time_limit_s)

    def run(self, tasks: Sequence[RunTask], on_rows: OnRows) -> None:
        distributed = _distributed()
        cluster = None
        if self.address == "local":
            import dask

            # worker-saturation 1.0: fewer runs wait on each worker (the scheduler counts a death
            # against every task it had placed on the dead worker, not only the executing one).
            with dask.config.set(
                {
                    "distributed.scheduler.allowed-failures": self.retries,
                    "distributed.scheduler.worker-saturation": 1.0,
                }
            ):
                cluster = distributed.LocalCluster(
                    n_workers=self.workers or default_workers(),
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                )
            client = distributed.Client(cluster)
        else:
            try:
                client = distributed.Client(self.address, timeout=10)
            except (OSError, TimeoutError) as exc:
                raise InvalidValueError(
                    "--dask", self.address, f"the address of a running Dask scheduler ({exc})"
                ) from None
        try:
            _check_versions(client, self.address)
            self._run_client(client, distributed, tasks, on_rows)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()

    def _run_client(
        self, client: Any, distributed: Any, tasks: Sequence[RunTask], on_rows: OnRows
    ) -> None:
        import uuid

        tag = uuid.uuid4().hex[:8]
        window = 4 * max(1, len(client.scheduler_info().get("workers", {})) or 1)
        # The scheduler charges a worker's death to every task it had placed on that worker, so
        # a healthy run queued beside a crashing one can come back as killed too. Such runs are
        # suspects: each is run again ALONE at the end (nothing else in flight), where a death
        # is its own.
        suspects = self._run_window(client, distributed, tasks, on_rows, window, tag)
        for n, t in enumerate(suspects):
            lost = self._run_window(client, distributed, [t], on_rows, 1, f"{tag}-alone{n}")
            for t_lost in lost:
                on_rows(t_lost, error_rows(t_lost, _died_message(self.retries + 1)))

    def _run_window(
        self,
        client: Any,
        distributed: Any,
        tasks: Sequence[RunTask],
        on_rows: OnRows,
        window: int,
        tag: str,
    ) -> list[RunTask]:
        """Run ``tasks`` with at most ``window`` in flight; the runs whose worker died (or that
        the scheduler lost or cancelled) are returned, the others' rows, or their exception's
        error rows, go to ``on_rows``."""
        pending = deque(tasks)
        futures: dict[Any, RunTask] = {}
        completed = distributed.as_completed()
        limit = self.time_limit_s
        function = self.function if limit is None else TimeLimited(self.function, limit, hard=True)
        lost: list[RunTask] = []

        def submit() -> None:
            while pending and len(futures) < window:
                t = pending.popleft()
                key = f"mobipulator-run-{t.key[0]}-{t.key[1]}-{tag}"
                f = client.submit(function, t, key=key, pure=False)
                futures[f] = t
                completed.add(f)

        try:
            submit()
            for f in self._finished(client, distributed, completed):
                t = futures.pop(f)
                if f.status == "finished":
                    rows = self._fetch(f)
                    if rows is None:
                        lost.append(t)
                    else:
                        on_rows(t, rows)
                else:
                    exc = f.exception() if f.status == "error" else None
                    if exc is None or isinstance(exc, distributed.KilledWorker):
                        # Killed, cancelled or lost by the scheduler: not the run's own doing
                        # until it dies alone (an error without an exception names nothing).
                        lost.append(t)
                    else:
                        on_rows(t, error_rows(t, exception_text(exc)))
                f.release()
                submit()
        except BaseException:
            client.cancel(list(futures))
            raise
        return lost

    def _finished(self, client: Any, distributed: Any, completed: Any) -> Iterator[Any]:
        """The futures of ``completed`` as they finish; raises :class:`NoWorkersError` once the
        cluster has had no worker for ``no_workers_timeout_s`` while runs wait (the scheduler
        would wait for one for ever: every worker died and none came back)."""
        seen = checked = time.monotonic()
        while not completed.is_empty():
            batch = completed.next_batch(block=False)
            if batch:
                seen = time.monotonic()
                yield from batch
                continue
            time.sleep(WORKER_POLL_S)
            now = time.monotonic()
            if now - checked < WORKER_CHECK_S:
                continue
            checked = now
            if client.scheduler_info().get("workers"):
                seen = now
            elif now - seen > self.no_workers_timeout_s:
                raise NoWorkersError(
                    f"the Dask cluster at {self.address} has had no worker for "
                    f"{self.no_workers_timeout_s:g} s with runs waiting (every worker died or "
                    "left); the rows finished so far are kept: start workers and run the "
                    "campaign again to resume"
                )

    @staticmethod
    def _fetch(f: Any) -> Rows | None:
        """A finished run's rows; None when they were lost (the worker holding them died
        before they were fetched: gathering them would wait for it forever)."""
        try:
            return f.result(timeout=RESULT_FETCH_TIMEOUT_S)
        except Exception:  # timeout, closed connection, a worker lost on the way
            return None


def _worker_version() -> str:
    from mobipulator import __version__

    return __version__


def _check_versions(client: Any, address: str) -> None:
    """Refuse workers that run another mobipulator version than this one (other results)."""
    from mobipulator import __version__

    found = client.run(_worker_version)
    other = {w: v for w, v in found.items() if v != __version__}
    if other:
        w, v = sorted(other.items())[0]
        raise InvalidValueError(
            "--dask",
            address,
            f"workers that run mobipulator {__version__} like this client ({w} runs {v})",
        )


def _distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise MissingDependencyError(
            "--dask needs Dask distributed: pip install 'mobipulator[cluster]'"
        ) from None
    return distributed


def make_backend(
    workers: int | None = None,
    dask: str | None = None,
    retries: int = 2,
    serial: bool = False,
    time_limit_s: float | None = None,
) -> Backend:
    """The backend the command line asks for: Dask when ``dask`` is given, else a pool of
    ``workers`` processes (default: the CPU count); ``serial`` or ``workers == 0`` runs in this
    process. ``time_limit_s``: each run's wall-clock limit [s] (None: none).

    Raises:
        InvalidValueError: ``workers`` is not 0 (serial), None or an integer 1..max_workers()
            (4 per CPU), ``dask`` is empty, or ``time_limit_s`` is not in (0, a day].
    """
    if workers is not None and not (type(workers) is int and workers == 0):
        check_workers(workers)
    if dask is not None:
        if not dask:
            raise InvalidValueError(
                "--dask", dask, "a scheduler address (tcp://host:8786) or local"
            )
        return DaskBackend(dask, workers, retries, time_limit_s=time_limit_s)
    if serial or workers == 0:
        return SerialBackend(time_limit_s=time_limit_s)
    return PoolBackend(workers or default_workers(), retries, time_limit_s=time_limit_s)
