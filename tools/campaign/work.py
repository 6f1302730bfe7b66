"""One chunk of a campaign: the truth of a group of cells for ``n`` runs, every cell's filter over it,
and the sums that make the cell's statistics (no engine, no files: a pure function of its task).

A task is one truth (the cells that share it) and one chunk of runs. Its random draws come from
``SeedSequence([seed, *digest(truth), chunk])`` only, so a chunk's numbers are the same on whichever
worker, engine or machine computes it; the cell's totals add the chunks in chunk order.

The paper model's truth is :func:`sdins.emulator.paper_truth.simulate_paper_truth` (RK4 and exact OU
sampling, written apart from the filter's Van Loan discretisation); the pad model's is the emulator's
rocking pad at 100 Hz through the whole service (:func:`sdins.tools.harness.run_scenario`), one run at
a time.
"""

from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdins.emulator.paper_truth import PaperTruthParams, simulate_paper_truth
from sdins.filter_service.adaptive import AdaptiveErectionFilterBatch
from sdins.filter_service.config import ErectionConfig
from sdins.filter_service.filters import erection_filter_batch
from sdins.filter_service.model import BETA, GAMMA
from sdins.protocol.units import ARCSEC_TO_RAD, GRAVITY_MPS2, MICRO_G_TO_MPS2

FloatArray = NDArray[np.floating[Any]]

#: numba's parallel pool is not re-entrant across threads: one chunk computes at a time per process
#: (a Dask worker with several threads runs its chunks one after the other).
_COMPUTE = threading.Lock()


@dataclass(frozen=True)
class Task:
    """One truth and one chunk of runs, and the filters (cells) to run over it.

    Attributes
    ----------
    key : str
        ``{truth digest}-{chunk}``: the chunk's file name and its Dask key.
    seed : int
    truth_model : {"paper", "pad"}
    truth : PaperTruthParams
    truth_digest : str
        16 hex digits (:attr:`Cell.truth_key`).
    chunk : int
    n_runs : int
    n_epochs : int
        Epochs per run.
    every : int
        Epochs between reported rows.
    bound_rad : float, rad
    cells : tuple of (int, ErectionConfig)
        The cells' indices and filter configs.
    """

    key: str
    seed: int
    truth_model: str
    truth: PaperTruthParams
    truth_digest: str
    chunk: int
    n_runs: int
    n_epochs: int
    every: int
    bound_rad: float
    cells: tuple[tuple[int, ErectionConfig], ...]

    @property
    def run_epochs(self) -> int:
        return self.n_runs * self.n_epochs * len(self.cells)

    def seed_sequence(self) -> np.random.SeedSequence:
        words = [int(self.truth_digest[i : i + 8], 16) for i in range(0, 16, 8)]
        return np.random.SeedSequence([self.seed, *words, self.chunk])


@dataclass
class CellSums:
    """A chunk's contribution to one cell, at the reported epochs (E of them).

    Attributes
    ----------
    n_runs : int
    sum_err2 : ndarray, shape (E, 2), rad^2
        Sum over the runs of the squared beta and gamma error.
    sum_var : ndarray, shape (E, 2), rad^2
        Sum over the runs of the reported variance of beta and gamma.
    n_beyond : ndarray, shape (E,)
        Runs with beta or gamma beyond 3 sigma.
    stay_s : ndarray, shape (n_runs,), s
        Per run, the time from which beta and gamma both stay inside the bound to the run's end
        (``inf``: outside at the end).
    """

    n_runs: int
    sum_err2: FloatArray
    sum_var: FloatArray
    n_beyond: FloatArray
    stay_s: FloatArray

    def as_arrays(self, prefix: str) -> dict[str, FloatArray]:
        return {f"{prefix}{k}": np.asarray(v, dtype=float) for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_arrays(cls, data: Any, prefix: str) -> CellSums:
        return cls(
            int(data[f"{prefix}n_runs"]),
            *(np.asarray(data[f"{prefix}{k}"]) for k in ("sum_err2", "sum_var", "n_beyond", "stay_s")),
        )


class _Scorer:
    """Accumulates one cell's sums epoch by epoch (errors and sigmas of beta and gamma, rad)."""

    def __init__(self, n_runs: int, n_rows: int, every: int, dt_s: float, bound_rad: float, floor_rad: float):
        self.every, self.dt, self.bound, self.floor2 = every, dt_s, bound_rad, floor_rad**2
        self.sum_err2 = np.zeros((n_rows, 2))
        self.sum_var = np.zeros((n_rows, 2))
        self.n_beyond = np.zeros(n_rows)
        self.last_out = np.zeros(n_runs)  # epoch 0, the prior, is outside
        self.outside = np.ones(n_runs, dtype=bool)

    def add(self, i: int, err: FloatArray, var: FloatArray) -> None:
        """Epoch ``i`` (1-based): ``err`` (N, 2) rad, ``var`` (N, 2) or (2,) rad^2 before the floor."""
        var = var + self.floor2
        self.outside = np.any(np.abs(err) > self.bound, axis=1)
        self.last_out[self.outside] = i * self.dt
        if i % self.every:
            return
        row = i // self.every - 1
        self.sum_err2[row] = np.sum(err**2, axis=0)
        self.sum_var[row] = np.sum(np.broadcast_to(var, err.shape), axis=0)
        self.n_beyond[row] = np.count_nonzero(np.any(err**2 > 9.0 * var, axis=1))

    def sums(self) -> CellSums:
        stay = self.last_out + self.dt
        stay[self.outside] = np.inf
        return CellSums(self.last_out.size, self.sum_err2, self.sum_var, self.n_beyond, stay)


def _floor_rad(config: ErectionConfig) -> float:
    """The level floor b/g an accelerometer bias puts under the reported sigma (as the service does)."""
    return config.accel_bias_ug * MICRO_G_TO_MPS2 / GRAVITY_MPS2


def run_task(task: Task) -> dict[int, CellSums]:
    """Compute one task: each of its cells' sums over the chunk's runs."""
    with _COMPUTE:
        if task.truth_model == "pad":
            return _run_pad(task)
        return _run_paper(task)


def _run_paper(task: Task) -> dict[int, CellSums]:
    truth = simulate_paper_truth(task.truth, task.n_runs, task.n_epochs, seed=task.seed_sequence())
    n_rows = task.n_epochs // task.every
    out: dict[int, CellSums] = {}
    for index, config in task.cells:
        f = erection_filter_batch(config, task.n_runs)
        sc = _Scorer(task.n_runs, n_rows, task.every, config.dt_s, task.bound_rad, _floor_rad(config))
        adaptive = isinstance(f, AdaptiveErectionFilterBatch)
        for i in range(1, task.n_epochs + 1):
            f.step(truth.readings[:, i])
            err = (f.x[:, :3] - truth.theta[:, i])[:, [BETA, GAMMA]]
            if adaptive:
                var = np.diagonal(f.P_theta(), axis1=1, axis2=2)[:, [BETA, GAMMA]]  # type: ignore[union-attr]
            else:
                var = np.diag(f.P_shared)[[BETA, GAMMA]]  # type: ignore[union-attr]
            sc.add(i, err, var)
        out[index] = sc.sums()
    return out


def pad_scenario(truth: PaperTruthParams, rng: np.random.Generator) -> Any:
    """The emulator's rocking pad (``pad-default``) doing what ``truth`` says; the bias drawn from ``rng``."""
    from sdins.emulator.scenario import Misalignment, load_scenario

    sc = load_scenario("pad-default")
    if truth.theta0_deg is None:
        mis = Misalignment(alpha_deg=0.0, beta_deg=0.0, gamma_deg=0.0, random_sigma_deg=truth.sigma_misalignment_deg)
    else:
        a, b, g = truth.theta0_deg
        mis = Misalignment(alpha_deg=a, beta_deg=b, gamma_deg=g, random_sigma_deg=0.0)
    draw = rng.normal(0.0, truth.accel_bias_ug, 3) if truth.accel_bias_ug else np.zeros(3)
    bias = (float(draw[0]), float(draw[1]), float(draw[2]))  # micro-g, a draw per run
    imu = dataclasses.replace(
        sc.imu,
        gyro_drift_model=truth.drift_model,
        gyro_drift_sigma_meru=truth.sigma_drift_meru,
        gyro_arw_deg_rt_h=truth.gyro_arw_deg_rt_h,
        accel_vrw_mps_rt_h=truth.accel_vrw_mps_rt_h,
        accel_bias_ug=bias,
        accel_quantum_mps=truth.quantum_mps,
    )
    sway = dataclasses.replace(
        sc.sway, sigma_mps=truth.sigma_sway_mps, freq_hz=truth.sway_freq_hz, tau_s=truth.sway_tau_s
    )
    return dataclasses.replace(sc, latitude_deg=truth.latitude_deg, misalignment=mis, imu=imu, sway=sway)


def _run_pad(task: Task) -> dict[int, CellSums]:
    from sdins.tools.harness import run_scenario

    n_rows = task.n_epochs // task.every
    seeds = task.seed_sequence().spawn(task.n_runs)
    scorers = {
        index: _Scorer(task.n_runs, n_rows, task.every, config.dt_s, task.bound_rad, 0.0)
        for index, config in task.cells
    }
    errs: dict[int, list[FloatArray]] = {index: [] for index, _ in task.cells}
    vars_: dict[int, list[FloatArray]] = {index: [] for index, _ in task.cells}
    for ss in seeds:
        rng = np.random.default_rng(ss.spawn(1)[0])
        sc = pad_scenario(task.truth, rng)
        run_seed = int(ss.generate_state(1)[0])
        for index, config in task.cells:
            r = run_scenario(sc, run_seed, task.n_epochs * config.dt_s, config=config)
            e, s = r.errors()[: task.n_epochs, 1:], r.sigmas()[: task.n_epochs, 1:]
            if e.shape[0] < task.n_epochs or not np.all(np.isfinite(e)):
                raise RuntimeError(
                    f"task {task.key}: the service gave {e.shape[0]} of {task.n_epochs} epochs "
                    "with truth; the pad run is incomplete"
                )
            errs[index].append(e)
            vars_[index].append(s**2)  # the service's sigma already holds the accelerometer bias floor
    for index, _ in task.cells:
        e_all, v_all = np.stack(errs[index], axis=0), np.stack(vars_[index], axis=0)  # (N, T, 2)
        for i in range(1, task.n_epochs + 1):
            scorers[index].add(i, e_all[:, i - 1], v_all[:, i - 1])
    return {index: s.sums() for index, s in scorers.items()}


def bound_rad(bound_arcsec: float) -> float:
    return bound_arcsec * ARCSEC_TO_RAD
