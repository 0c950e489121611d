"""A DoE executor on Dask distributed: samples in, results stored as they complete, restartable.

    from models.executor import evaluate_rows, run_doe
    report = run_doe(task, samples, "out/fe-sweep")            # LocalCluster, 2 workers
    report = run_doe(task, samples, out, scheduler="tcp://host:8786")
    y = evaluate_rows(x, make, columns, "out/fmu-doe", batch_size=256)   # a table, vectorized

run_doe: samples are dicts with a unique string ``"id"``; task a picklable callable sample ->
result dict (or an object with ``run_batch(samples) -> list[dict | Exception]``); one result line
per sample. evaluate_rows / run_rows: x (n, k) float through a vectorized simulator made on each
worker by ``make()``; rows travel and are stored as arrays per batch, so an FMU row (tens of
microseconds) pays no per-row Python bookkeeping. The folder layouts: :mod:`models.doe_store`;
what the workers run: :mod:`models.doe_tasks`.

A restart skips what is stored and runs the rest; each sample (row) is tried ``1 + retries`` times
and a failure after the last try is stored and reported (``Report.failed``), not raised. Samples
are grouped ``batch_size`` to a Dask task so that cheap ones do not pay the scheduler's per-task
cost each. Progress: a tqdm bar on a terminal, a line now and then otherwise.
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from models.doe_store import (
    RESULTS,
    DoeError,
    RowStore,
    SampleWriter,
    check_samples,
    one_line,
    open_samples,
    read_results,
)
from models.doe_tasks import ArrayTask, failed_line, run_array_batch, run_batch

__all__ = [
    "RESULTS",
    "ArrayTask",
    "DoeError",
    "Report",
    "connect",
    "evaluate_rows",
    "read_results",
    "run_doe",
    "run_rows",
    "session",
    "task_rows",
]

#: progress lines when stderr is not a terminal: at most one per this many seconds
PROGRESS_EVERY_S = 10.0
#: a LocalCluster without a dashboard needs no stack profiler (it samples the task's thread every
#: 10 ms) nor fine-grained monitors: an idle cluster then costs ~1 % of a core, not ~5 %
QUIET_CLUSTER = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
    # two tasks per worker thread in flight: the next batch is there when one ends (1.1 leaves
    # the worker idle for a scheduler round trip between cheap tasks)
    "distributed.scheduler.worker-saturation": 2.0,
}


#: a table's rows per task when the simulator says what a row costs (``make.row_cost_s``): at
#: least TASK_MIN_S of work, so that Dask's ~10 ms of CPU per task (client, scheduler, worker) is
#: a few per cent of it; at most TASK_MAX_S, so that a kill loses little and the bar moves; in
#: between, TASKS_WANTED tasks for the table
TASK_MIN_S, TASK_MAX_S = 0.4, 2.0
TASKS_WANTED = 8
#: rows per task for a simulator of unknown cost
DEFAULT_TASK_ROWS = 256


@dataclass
class Report:
    """What one call did: counts, the failed samples {id: error}, wall time and workers."""

    total: int
    skipped: int = 0
    done: int = 0
    failed: dict[str, str] = field(default_factory=dict)
    wall_s: float = 0.0
    workers: int = 0

    def summary(self) -> str:
        return (
            f"{self.total} samples: {self.skipped} already stored, {self.done} run, "
            f"{len(self.failed)} failed, {self.wall_s:.1f} s on {self.workers} worker(s)"
        )


# ------------------------------------------------------------------ the cluster


@contextlib.contextmanager
def connect(scheduler: str | None = None, workers: int = 2) -> Iterator[Any]:
    """A distributed.Client: to the scheduler at ``scheduler`` ("tcp://host:8786"), or to a new
    LocalCluster of ``workers`` processes with one thread each (an FE task runs its own solver
    process; the FMU is not thread-safe). Closed, with its cluster, on leaving."""
    from distributed import Client, LocalCluster

    if workers < 1:
        raise DoeError(f"workers must be >= 1, got {workers}")
    if scheduler:
        try:  # waits up to Dask's distributed.comm.timeouts.connect (30 s)
            client = Client(scheduler)
        except OSError as exc:
            raise DoeError(f"no Dask scheduler at {scheduler}: {one_line(exc)}") from None
    else:
        import dask

        with dask.config.set(QUIET_CLUSTER):
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                # no dashboard, and its HTTP server (health and metrics routes, which the
                # scheduler starts even without one) on a free loopback port, not on 8787
                scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                # CRITICAL: a worker's last heartbeat can race the scheduler's close and log an
                # ERROR traceback; a task's failure reaches the Report, not the log
                silence_logs=50,
            )
            client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        own_cluster = getattr(client, "cluster", None)
        if own_cluster is not None:
            own_cluster.close()


class Session:
    """A cluster connection for several DoEs: ``client`` connects as :func:`connect` does,
    ``close`` ends what it started. A LocalCluster starts when first needed (a DoE found all
    stored starts none); a scheduler address is tried at once (a wrong one fails before any
    work). Or a wrapper of a running client, which it leaves open."""

    def __init__(self, scheduler: str | None = None, workers: int = 2, client: Any = None):
        self.scheduler, self.workers = scheduler, workers
        self._given = client
        self._stack = contextlib.ExitStack()
        self._client: Any = client
        if scheduler and client is None:
            self._connect()

    def _connect(self) -> None:
        self._client = self._stack.enter_context(connect(self.scheduler, self.workers))

    @property
    def client(self) -> Any:
        if self._client is None:
            self._connect()
        return self._client

    def close(self) -> None:
        self._stack.close()
        self._client = self._given


@contextlib.contextmanager
def session(
    client: Any = None, scheduler: str | None = None, workers: int = 2
) -> Iterator[Session]:
    """A :class:`Session` for several DoEs on one cluster: on ``client`` (a distributed.Client,
    or a Session, kept open), else on the scheduler or a LocalCluster started when first used."""
    if isinstance(client, Session):
        yield client
        return
    own = Session(scheduler, workers, client)
    try:
        yield own
    finally:
        own.close()


class _Progress:
    """tqdm on a terminal, otherwise a line now and then (CI logs, nohup)."""

    def __init__(self, total: int, desc: str, enabled: bool | None, log: Callable[[str], None]):
        self.total, self.count, self.desc, self.log = total, 0, desc, log
        tty = sys.stderr.isatty() if enabled is None else enabled
        self.enabled = enabled is not False
        self.bar = None
        self.last_s = time.monotonic()
        if self.enabled and tty:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=desc, unit="sample", leave=False)

    def update(self, n: int, failed: int) -> None:
        self.count += n
        if self.bar is not None:
            self.bar.update(n)
            self.bar.set_postfix(failed=failed)
        elif self.enabled and (
            time.monotonic() - self.last_s >= PROGRESS_EVERY_S or self.count == self.total
        ):
            self.last_s = time.monotonic()
            self.log(f"{self.desc}: {self.count}/{self.total} done, {failed} failed")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _execute(
    client: Any,
    fn: Callable,
    task: Any,
    units: list[Any],
    payload: Callable[[Any], Any],
    on_done: Callable[[Any, Any, int], list[Any]],
) -> None:
    """Run ``fn(task, payload(unit), attempt)`` on the cluster for every unit; as each completes
    call ``on_done(unit, result or the exception that ended it, attempt)``, which stores it and
    returns the units to try again. The first tries go in one ``map`` (one graph for the
    scheduler), results come gathered by ``as_completed``: ~4 ms of Dask per task, not ~6."""
    from distributed import as_completed

    first = client.map(
        fn, [task] * len(units), [payload(u) for u in units], [1] * len(units), pure=False
    )
    pending: dict[str, tuple[Any, int]] = {f.key: (u, 1) for f, u in zip(first, units)}
    # on the client's own loop: by default as_completed tracks futures on the default client's
    # loop, and with a second client in the process (another cluster) it then waits for ever
    futures = as_completed(first, loop=client.loop, with_results=True, raise_errors=False)
    for future, result in futures:
        unit, attempt = pending.pop(future.key)
        if future.status == "error":  # the task never ran to its end (its worker died, say)
            result = result[1]  # (type, exception, traceback)
        future.release()
        for again in on_done(unit, result, attempt):
            retry = client.submit(fn, task, payload(again), attempt + 1, pure=False)
            pending[retry.key] = (again, attempt + 1)
            futures.add(retry)


# ------------------------------------------------------------------ samples


def run_doe(
    task: Any,
    samples: Sequence[dict],
    out_dir: str | Path,
    *,
    scheduler: str | None = None,
    workers: int = 2,
    batch_size: int = 1,
    retries: int = 1,
    progress: bool | None = None,
    desc: str = "DoE",
    log: Callable[[str], None] = print,
    client: Any = None,
) -> Report:
    """Run every sample not yet stored in out_dir; store each result as its batch completes.

    scheduler / workers: see :func:`connect`; client: a running distributed.Client or a
    :class:`Session` to use instead (kept open: several DoEs can share one cluster).
    progress: None = a bar on a terminal, lines otherwise; False = silent. Failures are in the
    Report, they do not raise."""
    t0 = time.perf_counter()
    if batch_size < 1 or retries < 0:
        raise DoeError("batch_size must be >= 1 and retries >= 0")
    samples = check_samples(samples)
    out_dir = Path(out_dir)
    finished = open_samples(out_dir, samples)
    todo = [s for s in samples if s["id"] not in finished]
    report = Report(total=len(samples), skipped=len(samples) - len(todo))
    if todo:
        bar = _Progress(len(todo), desc, progress, log)
        writer = SampleWriter(out_dir)
        by_id = {s["id"]: s for s in todo}

        def on_done(batch: list[dict], result: Any, attempt: int) -> list[list[dict]]:
            if isinstance(result, Exception):
                result = [failed_line(s["id"], result, attempt) for s in batch]
            final = attempt > retries
            lines = [line for _, ok, line in result if ok or final]
            writer.write(lines)
            for sid, ok, line in result:
                if ok:
                    report.done += 1
                elif final:
                    report.failed[sid] = _error_of(line)
            bar.update(len(lines), len(report.failed))
            again = [by_id[sid] for sid, ok, _ in result if not ok and not final]
            return _chunks(again, batch_size)

        try:
            with session(client, scheduler, workers) as ses:
                cl = ses.client
                report.workers = len(cl.scheduler_info(n_workers=-1)["workers"])
                _execute(cl, run_batch, task, _chunks(todo, batch_size), lambda b: b, on_done)
        finally:
            writer.close()
            bar.close()
    report.wall_s = time.perf_counter() - t0
    return report


def _error_of(line: str) -> str:
    return json.loads(line)["error"]


def _chunks(items: list, size: int) -> list[list]:
    return [items[i : i + size] for i in range(0, len(items), size)]


# ------------------------------------------------------------------ rows (vectorized)


def run_rows(
    x: Any,
    make: Callable[[], Callable],
    columns: Sequence[str],
    out_dir: str | Path,
    *,
    batch_size: int | None = None,
    meta: dict[str, Any] | None = None,
    scheduler: str | None = None,
    workers: int = 2,
    retries: int = 1,
    progress: bool | None = None,
    desc: str = "DoE",
    log: Callable[[str], None] = print,
    client: Any = None,
) -> tuple[np.ndarray, Report]:
    """A DoE table through the executor, stored per batch in out_dir (restartable): x (n, k)
    -> (y (n,) in row order, NaN where a row failed; the Report, failures as {"row 17": error}).
    batch_size: rows per task and stored batch; None: :func:`task_rows` from the table's size
    and ``make.row_cost_s`` (seconds per row, if the factory says). meta: what else makes this
    DoE (e.g. the simulator's source hash): a folder of another is refused. The other options
    as :func:`run_doe`."""
    t0 = time.perf_counter()
    x = np.asarray(x, float)
    if batch_size is None:
        batch_size = task_rows(len(x), getattr(make, "row_cost_s", None))
    if batch_size < 1 or retries < 0:
        raise DoeError("batch_size must be >= 1 and retries >= 0")
    store = RowStore(out_dir, x, columns, batch_size, meta)
    todo = store.pending()
    n_todo = sum(len(rows) for _, rows in todo)
    report = Report(total=len(store.x), skipped=len(store.x) - n_todo)
    if todo:
        bar = _Progress(n_todo, desc, progress, log)
        n_failed = 0

        def payload(unit: tuple[int, np.ndarray]) -> np.ndarray:
            start, _ = store.bounds(unit[0])
            return store.x[start + unit[1]]

        def on_done(unit: tuple[int, np.ndarray], result: Any, attempt: int) -> list[Any]:
            nonlocal n_failed
            batch, rows = unit
            if isinstance(result, Exception):
                text = one_line(result)
                result = (np.full(len(rows), np.nan), dict.fromkeys(range(len(rows)), text))
            y, errors = result
            if errors and attempt <= retries:  # store the good rows now, try the others again
                keep = np.array([i not in errors for i in range(len(rows))])
                if keep.any():
                    store.store(batch, rows[keep], y[keep], {}, attempt)
                report.done += int(keep.sum())
                bar.update(int(keep.sum()), n_failed)
                return [(batch, rows[~keep])]
            store.store(batch, rows, y, errors, attempt)
            report.done += len(rows) - len(errors)
            n_failed += len(errors)
            bar.update(len(rows), n_failed)
            return []

        try:
            with session(client, scheduler, workers) as ses:
                cl = ses.client
                report.workers = len(cl.scheduler_info(n_workers=-1)["workers"])
                task = ArrayTask(make, columns, "y")
                _execute(cl, run_array_batch, task, todo, payload, on_done)
        finally:
            store.flush()
            bar.close()
    y, failed = store.results()
    report.failed = {f"row {i}": text for i, text in failed.items()}
    report.wall_s = time.perf_counter() - t0
    return y, report


def task_rows(n_rows: int, row_cost_s: float | None) -> int:
    """Rows per task for a table of n_rows whose rows cost row_cost_s each (None: unknown, then
    DEFAULT_TASK_ROWS): n_rows / TASKS_WANTED, held between TASK_MIN_S and TASK_MAX_S of work,
    at most the table. It depends on the table and the row cost only, never on the workers: a
    DoE restarted on another cluster finds its stored batches."""
    if row_cost_s is None or not row_cost_s > 0:
        return max(1, min(n_rows, DEFAULT_TASK_ROWS))
    lo, hi = math.ceil(TASK_MIN_S / row_cost_s), math.ceil(TASK_MAX_S / row_cost_s)
    return max(1, min(n_rows, max(lo, min(hi, math.ceil(n_rows / TASKS_WANTED)))))


def evaluate_rows(
    x: Any,
    make: Callable[[], Callable],
    columns: Sequence[str],
    out_dir: str | Path,
    **run_kw: Any,
) -> np.ndarray:
    """:func:`run_rows` for a DoE that needs every row: x (n, k) -> (n,) float in row order;
    DoeError naming the failed rows if any failed."""
    y, report = run_rows(x, make, columns, out_dir, **run_kw)
    if report.failed:
        first = next(iter(report.failed.items()))
        raise DoeError(f"{len(report.failed)} DoE rows failed, first {first[0]}: {first[1]}")
    return y
