"""Running a campaign: its tasks, the chunks kept in the output folder, and the engines.

Engines: an embedded Dask ``LocalCluster`` (the default: one single-threaded worker process per
core), an existing Dask cluster (``scheduler="tcp://HOST:PORT"``), or ``workers=0``, this process
alone (no Dask). Every finished chunk is written to ``DIR/chunks/`` at once (atomically), so a
campaign that was stopped resumes where it stopped; the totals add the chunks in chunk order, so
the numbers are the same on every engine and any number of workers.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from contextlib import suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .spec import Cell, Spec
from .work import CellSums, Task, bound_rad, run_task

log = logging.getLogger(__name__)

CAMPAIGN_FILE = "campaign.json"


class ChunkFailedError(RuntimeError):
    """A chunk raised on its worker: its key and the worker's error (the chunks done are kept)."""


CHUNKS = "chunks"
RUN_INFO = "run_info.json"  # how the chunks were computed (the account a finished campaign keeps)
TMP_SUFFIX = ".tmp.npz"  # a chunk being written (".KEY.tmp.npz"), renamed to "KEY.npz" once whole


def plan(spec: Spec, cells: list[Cell] | None = None) -> list[Task]:
    """Every task: one per truth (the cells sharing it) and chunk, in grid order."""
    cells = spec.cells() if cells is None else cells
    groups: dict[str, list[Cell]] = {}
    for c in cells:
        groups.setdefault(c.truth_key, []).append(c)
    tasks = []
    for digest, members in groups.items():
        first = members[0]
        dt = {c.config.dt_s for c in members}
        if len(dt) > 1:  # (dt_s is the truth's read-out period too: a dt_s axis splits the truth)
            raise ValueError(f"cells {[c.index for c in members]} share a truth but not dt_s")
        n_epochs, every = spec.epochs(first.config.dt_s)
        n_chunks = -(-spec.runs // spec.chunk_runs)
        for k in range(n_chunks):
            n = min(spec.chunk_runs, spec.runs - k * spec.chunk_runs)
            configs = tuple((c.index, c.config) for c in members)
            tasks.append(
                Task(
                    f"{digest}-{k:05d}",
                    spec.seed,
                    first.truth_model,
                    first.truth,
                    digest,
                    k,
                    n,
                    n_epochs,
                    every,
                    bound_rad(spec.bound_arcsec),
                    configs,
                )
            )
    return tasks


class ChunkStore:
    """The finished chunks of one campaign in ``DIR/chunks/``, one ``.npz`` file each."""

    def __init__(self, out: Path, spec: Spec) -> None:
        self.out, self.spec = out, spec
        self.dir = out / CHUNKS
        meta = out / CAMPAIGN_FILE
        if meta.exists():
            try:
                held = json.loads(meta.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise ValueError(f"{meta}: unreadable ({exc}); remove the folder or use another --out") from None
            if held.get("digest") != spec.digest():
                raise ValueError(
                    f"{out} holds another campaign (spec {held.get('digest')}, this one {spec.digest()}); "
                    "use another --out, or remove it to start again"
                )
        elif out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise ValueError(
                f"{out} is not an empty folder and holds no campaign; use an empty or new folder for --out"
            )

    def create(self) -> None:
        """Make the folder and record the spec (once)."""
        self.dir.mkdir(parents=True, exist_ok=True)
        for stale in self.dir.glob(f".*{TMP_SUFFIX}"):  # a half-written chunk of a run that was killed
            with suppress(OSError):
                stale.unlink()
        meta = self.out / CAMPAIGN_FILE
        if not meta.exists():
            tmp = meta.with_suffix(".tmp")
            held = {"digest": self.spec.digest(), "spec": self.spec.canonical()}
            tmp.write_text(json.dumps(held, indent=1), encoding="utf-8")
            os.replace(tmp, meta)

    def path(self, task: Task) -> Path:
        return self.dir / f"{task.key}.npz"

    def done(self, task: Task) -> bool:
        return self.path(task).exists()

    def save(self, task: Task, sums: dict[int, CellSums]) -> None:
        arrays: dict[str, Any] = {}
        for index, s in sums.items():
            arrays.update(s.as_arrays(f"c{index}_"))
        tmp = self.dir / f".{task.key}{TMP_SUFFIX}"
        try:
            np.savez(tmp, cells=np.array(sorted(sums)), **arrays)
            os.replace(tmp, self.path(task))
        except BaseException:  # Ctrl-C in the middle: no half file left behind
            with suppress(OSError):
                tmp.unlink()
            raise

    def load(self, task: Task) -> dict[int, CellSums]:
        with np.load(self.path(task)) as data:
            return {int(i): CellSums.from_arrays(data, f"c{int(i)}_") for i in data["cells"]}


@dataclass(frozen=True)
class CellStats:
    """One cell's statistics at the reported epochs (E of them).

    Attributes
    ----------
    t_s : ndarray, shape (E,), s
    rms_rad, sigma_rad : ndarray, shape (E, 2), rad
        RMS over the runs of the beta and gamma error, and of the reported sigma.
    beyond_3_sigma : ndarray, shape (E,)
        Share of runs with beta or gamma beyond 3 sigma.
    stay_s : ndarray, shape (runs,), s
        Per run, the time to stay inside the bound (``inf``: not inside at the end).
    """

    cell: Cell
    t_s: np.ndarray
    rms_rad: np.ndarray
    sigma_rad: np.ndarray
    beyond_3_sigma: np.ndarray
    stay_s: np.ndarray

    def stay_quantile(self, q: float) -> float:
        """The ``q`` quantile of the time to stay inside (a run's own value: ``inf`` stays ``inf``)."""
        return float(np.quantile(self.stay_s, q, method="inverted_cdf"))


def aggregate(spec: Spec, cells: list[Cell], tasks: list[Task], store: ChunkStore) -> list[CellStats]:
    """Each cell's totals, its chunks added in chunk order."""
    parts: dict[int, list[CellSums]] = {c.index: [] for c in cells}
    dt: dict[int, float] = {}
    for task in sorted(tasks, key=lambda t: (t.truth_digest, t.chunk)):
        for index, s in store.load(task).items():
            parts[index].append(s)
        for index, config in task.cells:
            dt[index] = config.dt_s * task.every
    out = []
    for c in cells:
        ps = parts[c.index]
        n = sum(p.n_runs for p in ps)
        err2, var, beyond = ps[0].sum_err2.copy(), ps[0].sum_var.copy(), ps[0].n_beyond.copy()
        for p in ps[1:]:
            err2 += p.sum_err2
            var += p.sum_var
            beyond += p.n_beyond
        t = dt[c.index] * np.arange(1, err2.shape[0] + 1)
        out.append(
            CellStats(c, t, np.sqrt(err2 / n), np.sqrt(var / n), beyond / n, np.concatenate([p.stay_s for p in ps]))
        )
    return out


@dataclass
class RunInfo:
    """How the computing went (for the summary and the benchmark)."""

    engine: str
    workers: int
    tasks: int
    resumed: int
    run_epochs: int  # computed in this call
    seconds: float  # from the first task submitted to the last one back
    written: list[str] = field(default_factory=list)  # the files the report wrote, in the output folder

    @property
    def run_epochs_per_s(self) -> float:
        return self.run_epochs / self.seconds if self.seconds > 0 else float("nan")

    def save(self, path: Path) -> None:
        """The computing's account, kept beside the chunks: a finished campaign run again reports it."""
        data = {k: getattr(self, k) for k in ("engine", "workers", "tasks", "resumed", "run_epochs", "seconds")}
        path.write_text(json.dumps(data), encoding="utf-8")

    @classmethod
    def load(cls, path: Path) -> RunInfo | None:
        try:
            return cls(**json.loads(path.read_text(encoding="utf-8")))
        except (OSError, ValueError, TypeError):
            return None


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
) -> tuple[list[CellStats], RunInfo]:
    """Plan, compute (what is not in ``out`` yet), aggregate and write the campaign's results.

    Returns
    -------
    stats : list of CellStats
        One per cell, in grid order.
    info : RunInfo
    """
    from .report import write_report

    out = Path(out)
    cells = spec.cells()
    tasks = plan(spec, cells)
    store = ChunkStore(out, spec)
    todo = [t for t in tasks if not store.done(t)]
    left_by_truth: dict[str, int] = {}
    for t in todo:
        left_by_truth[t.truth_digest] = left_by_truth.get(t.truth_digest, 0) + 1
    done_cells = {i for t in tasks if t.truth_digest not in left_by_truth for i, _ in t.cells}
    bar = None
    engine = Engine(scheduler, workers, connect_timeout_s)
    seconds = 0.0
    try:
        if todo:
            engine.__enter__()  # a scheduler that does not answer fails here, before any file is written
        store.create()
        if progress:
            from tqdm import tqdm

            bar = tqdm(
                total=len(tasks),
                initial=len(tasks) - len(todo),
                unit="chunk",
                desc="campaign",
                file=sys.stderr,
                dynamic_ncols=True,
            )
            bar.set_postfix_str(f"cells {len(done_cells)}/{len(cells)}")

        def on_done(task: Task, sums: dict[int, CellSums]) -> None:
            store.save(task, sums)
            left_by_truth[task.truth_digest] -= 1
            if left_by_truth[task.truth_digest] == 0:
                done_cells.update(i for i, _ in task.cells)
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"cells {len(done_cells)}/{len(cells)}")

        if todo:
            seconds = engine.run(todo, f"sdins-campaign-{spec.digest()}", on_done)
    except (KeyboardInterrupt, ChunkFailedError) as exc:
        if bar is not None:
            bar.close()
            bar = None
        kept = sum(store.done(t) for t in tasks)
        why = "stopped" if isinstance(exc, KeyboardInterrupt) else "stopped on a failed chunk"
        log.warning("%s: %d of %d chunks kept in %s; the same command resumes", why, kept, len(tasks), store.dir)
        raise
    finally:
        if bar is not None:
            bar.close()
        engine.__exit__(None, None, None)
    account = store.dir / RUN_INFO
    info = RunInfo(
        engine.name if todo else "nothing left to compute",
        engine.workers if todo else 0,
        len(tasks),
        len(tasks) - len(todo),
        sum(t.run_epochs for t in todo),
        seconds,
    )
    told = info  # what the summary says of the computing: this call's, or (nothing left) the run's that did it
    if todo:
        info.save(account)
    elif (earlier := RunInfo.load(account)) is not None:
        told = earlier
    stats = aggregate(spec, cells, tasks, store)
    info.written = [CAMPAIGN_FILE, *write_report(out, spec, stats, told)]
    return stats, info
