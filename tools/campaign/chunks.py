"""A campaign's chunks: its tasks (the plan) and the finished chunks kept in ``DIR/chunks/`` (so a
campaign that was stopped resumes where it stopped)."""

from __future__ import annotations

import json
import os
from contextlib import suppress
from pathlib import Path
from typing import Any

import numpy as np

from .spec import Cell, Spec
from .work import CellSums, Task, bound_rad

CAMPAIGN_FILE = "campaign.json"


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
