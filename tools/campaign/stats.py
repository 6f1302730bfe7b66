"""A campaign's numbers: each cell's statistics, added from its chunks in chunk order (the same on
every engine and any number of workers), and the account of how they were computed."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .chunks import ChunkStore
from .spec import Cell, Spec
from .work import CellSums, Task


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
