"""Running a campaign: its tasks, the chunks kept in the output folder, and the engines.

Engines: an embedded Dask ``LocalCluster`` (the default: one single-threaded worker process per
core), an existing Dask cluster (``scheduler="tcp://HOST:PORT"``), or ``workers=0``, this process
alone (no Dask). Every finished chunk is written to ``DIR/chunks/`` at once (atomically), so a
campaign that was stopped resumes where it stopped; the totals add the chunks in chunk order, so
the numbers are the same on every engine and any number of workers.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from contextlib import ExitStack, suppress
from pathlib import Path
from typing import Any

from .chunks import CAMPAIGN_FILE, RUN_INFO, ChunkStore, plan
from .report import write_report
from .spec import Spec
from .stats import CellStats, RunInfo, aggregate
from .work import CellSums, Task, run_task

log = logging.getLogger(__name__)


class ChunkFailedError(RuntimeError):
    """A chunk raised on its worker: its key and the worker's error (the chunks done are kept)."""


class Engine:
    """Where tasks run: this process (``workers=0``), an embedded local Dask cluster, or a Dask cluster at
    ``scheduler``. Opened (connected, started) before anything is written; a context manager."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None, connect_timeout_s: float = 10.0):
        if scheduler is not None and workers is not None:
            raise ValueError("--workers sizes the embedded cluster; the cluster at --scheduler has its own workers")
        if workers is not None and workers < 0:
            raise ValueError(f"workers must be >= 0, got {workers}")
        self.scheduler, self.timeout = scheduler, connect_timeout_s
        self.workers = (os.cpu_count() or 1) if workers is None else workers
        self.name = "this process" if scheduler is None and self.workers == 0 else ""
        self._client: Any = None
        self._cluster: Any = None

    def __enter__(self) -> Engine:
        if self.name:  # this process
            return self
        from distributed import Client, LocalCluster

        if self.scheduler is not None:
            try:
                self._client = Client(self.scheduler, timeout=self.timeout)
            except (OSError, TimeoutError) as exc:
                raise ValueError(
                    f"the Dask scheduler at {self.scheduler} does not answer within {self.timeout:g} s "
                    f"({type(exc).__name__})"
                ) from None
            self.workers = len(self._client.scheduler_info().get("workers", {}))
            self.name = f"dask cluster at {self.scheduler}"
            return self
        threads = max(1, (os.cpu_count() or 1) // self.workers)
        # the worker processes start with Ctrl-C ignored (they inherit it): a terminal's Ctrl-C reaches the
        # whole process group, and it is this process that stops the campaign and closes the cluster
        main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            self._cluster = LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=":0",
                silence_logs=logging.ERROR,
                env={"NUMBA_NUM_THREADS": str(threads)},
            )
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
        self._client = Client(self._cluster)
        self.name = "embedded dask cluster"
        return self

    def __exit__(self, *exc: object) -> None:
        if self._client is not None:
            with suppress(Exception):
                self._client.close()
        if self._cluster is not None:
            with suppress(Exception):
                self._cluster.close()

    def run(self, todo: list[Task], prefix: str, on_done: Callable[[Task, dict[int, CellSums]], None]) -> float:
        """Compute ``todo``, calling ``on_done`` with each result as it comes back; seconds taken."""
        t0 = time.perf_counter()
        if self._client is None:
            for task in todo:
                try:
                    sums = run_task(task)
                except Exception as exc:
                    raise ChunkFailedError(f"chunk {task.key} failed: {type(exc).__name__}: {exc}") from exc
                on_done(task, sums)
            return time.perf_counter() - t0
        from distributed import as_completed

        futures = {self._client.submit(run_task, task, key=f"{prefix}-{task.key}"): task for task in todo}
        try:
            for fut in as_completed(futures):
                try:
                    sums = fut.result()
                except Exception as exc:
                    raise ChunkFailedError(
                        f"chunk {futures[fut].key} failed on {self.name}: {type(exc).__name__}: {exc}"
                    ) from exc
                on_done(futures[fut], sums)
        except BaseException:
            with suppress(Exception):
                self._client.cancel(list(futures))
            raise
        return time.perf_counter() - t0


def run_campaign(
    spec: Spec,
    out: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    connect_timeout_s: float = 10.0,
    progress: bool = True,
    monitor: Any = None,
) -> tuple[list[CellStats], RunInfo]:
    """Plan, compute (what is not in ``out`` yet), aggregate and write the campaign's results.

    ``monitor`` (a :class:`~sdins.filter_service.monitor.CampaignMonitor`) is told the plan and each
    chunk done, for its ``/metrics`` and ``/status``.

    Returns
    -------
    stats : list of CellStats
        One per cell, in grid order.
    info : RunInfo
    """

    out = Path(out)
    cells = spec.cells()
    tasks = plan(spec, cells)
    store = ChunkStore(out, spec)
    todo = [t for t in tasks if not store.done(t)]
    if monitor is not None:
        monitor.start(len(tasks), len(tasks) - len(todo), sum(t.run_epochs for t in todo))
    engine = Engine(scheduler, workers, connect_timeout_s)
    seconds = 0.0
    with ExitStack() as stack:
        shown = None
        try:
            if todo:  # a scheduler that does not answer fails here, before any file is written
                stack.enter_context(engine)
            store.create()
            shown = _Progress(tasks, todo, len(cells), monitor, bar=progress)

            def on_done(task: Task, sums: dict[int, CellSums]) -> None:
                store.save(task, sums)
                shown.done(task)

            if todo:
                seconds = engine.run(todo, f"sdins-campaign-{spec.digest()}", on_done)
        except (KeyboardInterrupt, ChunkFailedError) as exc:
            if shown is not None:
                shown.close()
            kept = sum(store.done(t) for t in tasks)
            why = "stopped" if isinstance(exc, KeyboardInterrupt) else "stopped on a failed chunk"
            log.warning("%s: %d of %d chunks kept in %s; the same command resumes", why, kept, len(tasks), store.dir)
            raise
        finally:
            if shown is not None:
                shown.close()
    told, info = _account(store, engine, tasks, todo, seconds)
    stats = aggregate(spec, cells, tasks, store)
    info.written = [CAMPAIGN_FILE, *write_report(out, spec, stats, told)]
    return stats, info


class _Progress:
    """A campaign's progress: the chunks done (a tqdm bar on stderr, with the cells whose every chunk
    is in) and its monitor told each one."""

    def __init__(self, tasks: list[Task], todo: list[Task], n_cells: int, monitor: Any, *, bar: bool) -> None:
        self.left_by_truth: dict[str, int] = {}
        for t in todo:
            self.left_by_truth[t.truth_digest] = self.left_by_truth.get(t.truth_digest, 0) + 1
        self.done_cells = {i for t in tasks if t.truth_digest not in self.left_by_truth for i, _ in t.cells}
        self.n_cells = n_cells
        self.monitor = monitor
        self.bar: Any = None
        if bar:
            from tqdm import tqdm

            self.bar = tqdm(
                total=len(tasks),
                initial=len(tasks) - len(todo),
                unit="chunk",
                desc="campaign",
                file=sys.stderr,
                dynamic_ncols=True,
            )
            self.bar.set_postfix_str(f"cells {len(self.done_cells)}/{n_cells}")

    def done(self, task: Task) -> None:
        self.left_by_truth[task.truth_digest] -= 1
        if self.left_by_truth[task.truth_digest] == 0:
            self.done_cells.update(i for i, _ in task.cells)
        if self.monitor is not None:
            self.monitor.chunk_done(task.run_epochs)
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix_str(f"cells {len(self.done_cells)}/{self.n_cells}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _account(
    store: ChunkStore, engine: Engine, tasks: list[Task], todo: list[Task], seconds: float
) -> tuple[RunInfo, RunInfo]:
    """The account of this call's computing (saved when it computed), and what the summary says of
    it: this call's, or (nothing left) the run's that did it."""
    account = store.dir / RUN_INFO
    info = RunInfo(
        engine.name if todo else "nothing left to compute",
        engine.workers if todo else 0,
        len(tasks),
        len(tasks) - len(todo),
        sum(t.run_epochs for t in todo),
        seconds,
    )
    told = info
    if todo:
        info.save(account)
    elif (earlier := RunInfo.load(account)) is not None:
        told = earlier
    return told, info
