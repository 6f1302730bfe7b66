"""The adaptive filters, one run and a batch, with :class:`~sdins.filter_service.erection.ErectionFilter`'s API
over a :class:`~.bank.SwayBank`."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config import ErectionConfig
from ..erection import Estimate, _reading
from ..kalman import check_extra
from ..model import N_STATES
from .bank import SwayBank
from .grid import SwayIdentified

FloatArray = NDArray[np.floating[Any]]
BoolArray = NDArray[np.bool_]


_warm = False


def _warm_one_run_kernels() -> None:
    """Load the one-run kernels (compiled or from numba's cache) once per process, before a first
    reading waits on them."""
    global _warm
    if _warm:
        return
    tiny = SwayBank(
        ErectionConfig(
            sway_model="adaptive", adaptive_fn_max_hz=0.05, adaptive_tau_max_s=10.0, adaptive_sigma_max_mps=0.05
        ),
        1,
        parallel=False,
    )
    tiny.advance(np.zeros((1, 2)))
    tiny.mean(0)
    tiny.mixture()
    tiny.identified(0)
    _warm = True


class AdaptiveErectionFilter:
    """The erection filter for one run when the sway is not known: :class:`ErectionFilter`'s API
    (``step``, ``predict``, ``x``, ``P``, ``estimate``, ``zero_states``) over a :class:`SwayBank`.

    Parameters
    ----------
    config : ErectionConfig
        Its ``adaptive_*`` ranges; ``sway_freq_hz``, ``sway_tau_s`` and ``sigma_sway_mps`` are not used.
    """

    def __init__(self, config: ErectionConfig) -> None:
        self.config = config
        self.bank = SwayBank(config, 1, parallel=False)
        self.model = self.bank.model
        self._dt = self.bank.dt
        self.reset()

    @property
    def n_models(self) -> int:
        return self.bank.n_models

    def reset(self) -> None:
        self.bank.reset()
        self._x, self._P = self._mixture()
        _warm_one_run_kernels()
        self.bank.prepare()  # epoch 1's covariances now: the first reading is as quick as the rest

    def _mixture(self) -> tuple[FloatArray, FloatArray]:
        xm, Pm = self.bank.mixture(full=True)
        x, P = xm[0].copy(), Pm[0].copy()
        x.setflags(write=False)
        P.setflags(write=False)
        return x, P

    @property
    def epoch(self) -> int:
        return self.bank.epoch

    @property
    def t_s(self) -> float:
        return self.bank.epoch * self._dt

    @property
    def x(self) -> FloatArray:
        return self._x.copy()

    @property
    def P(self) -> FloatArray:
        return self._P.copy()

    def estimate(self) -> Estimate:
        return Estimate(self.epoch, self.t_s, self._x, self._P)

    def sway(self) -> SwayIdentified:
        """The sway found so far (:meth:`identified`; the plain filter's is None)."""
        return self.bank.identified(0)

    def identified(self) -> SwayIdentified:
        """The sway identified so far (see :class:`SwayIdentified`)."""
        return self.bank.identified(0)

    def prepare(self) -> None:
        """Compute the next epoch's covariances and predicted states now (between epochs, off the latency
        path; see :meth:`SwayBank.prepare`)."""
        self.bank.prepare()

    def _advance(
        self,
        z: FloatArray | None,
        q_extra: FloatArray | None,
        r_extra: tuple[float, float],
        on_mean: Callable[[FloatArray], None] | None = None,
    ) -> Estimate:
        _, S, innov, nis = self.bank.advance(None if z is None else z[None, :], q_extra, r_extra)
        if on_mean is not None:
            on_mean(self.bank.mean(0))
        self._x, self._P = x, P = self._mixture()
        if z is None:
            return self.estimate()
        return Estimate(self.epoch, self.t_s, x, P, innov[0], S[0], float(nis[0]))

    def predict(self, q_extra: ArrayLike | None = None) -> Estimate:
        """Advance one epoch with no reading (the models' weights unchanged)."""
        return self._advance(None, check_extra(q_extra, N_STATES, "q_extra"), (0.0, 0.0))

    def step(
        self,
        y: ArrayLike,
        q_extra: ArrayLike | None = None,
        r_extra: ArrayLike | None = None,
        *,
        on_mean: Callable[[FloatArray], None] | None = None,
    ) -> Estimate:
        """Advance one epoch and use the readings ``y = (m1, m2)``, m/s (see :meth:`ErectionFilter.step`).

        ``on_mean``, if given, is called with the new mixture mean x, shape (12,), as soon as it is known,
        before the covariance is summed over the models (a service sends its estimate then); it is the
        returned estimate's x, bit for bit."""
        z = _reading(y, (2,))
        if not np.all(np.isfinite(z)):
            raise ValueError(f"reading y must be finite, got {z.tolist()} m/s; filter state unchanged")
        qx = check_extra(q_extra, N_STATES, "q_extra")
        rx = check_extra(r_extra, 2, "r_extra")
        r = (0.0, 0.0) if rx is None else (float(rx[0]), float(rx[1]))
        return self._advance(z, qx, r, on_mean)

    def zero_states(self, states: slice) -> FloatArray:
        """Feed the mixture's ``x[states]`` back: every model's states move by it, the mixture's go to zero;
        returns the values that were there."""
        taken = self._x[states].copy()
        self.bank.shift(states, taken[None, :])
        self._x, self._P = self._mixture()
        return taken


class AdaptiveErectionFilterBatch:
    """N runs of the adaptive filter at once: :class:`ErectionFilterBatch`'s ``step``, ``x`` (N, 12) and
    ``P`` (N, 12, 12), one covariance per run (the mixture's weights differ between runs)."""

    def __init__(self, config: ErectionConfig, n_runs: int = 1) -> None:
        self.config = config
        self.bank = SwayBank(config, n_runs)
        self.model = self.bank.model
        self.n_runs = self.bank.n_runs

    @property
    def n_models(self) -> int:
        return self.bank.n_models

    def reset(self) -> None:
        self.bank.reset()

    @property
    def epoch(self) -> int:
        return self.bank.epoch

    @property
    def t_s(self) -> float:
        return self.bank.epoch * self.bank.dt

    @property
    def shared_covariance(self) -> bool:
        return False

    @property
    def x(self) -> FloatArray:
        return self.bank.mixture(full=False)[0].copy()

    @property
    def P(self) -> FloatArray:
        return self.bank.mixture(full=True)[1].copy()

    def P_theta(self) -> FloatArray:
        """The (alpha, beta, gamma) block of every run's P, shape (N, 3, 3): cheaper than ``P``."""
        return self.bank.mixture(full=False)[1][:, :3, :3].copy()

    def predict(self) -> None:
        self.bank.advance(None)

    def step(self, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Use every run's readings (N, 2), m/s; returns the innovations (N, 2) and their covariances
        (N, 2, 2) (the mixture's). ``ValueError`` naming the runs with a non-finite reading."""
        z = _reading(y, (self.n_runs, 2))
        bad = ~np.all(np.isfinite(z), axis=1)
        if bad.any():
            rows = np.flatnonzero(bad)
            raise ValueError(
                f"readings must be finite; non-finite in run(s) {rows[:10].tolist()}"
                f"{' ...' if rows.size > 10 else ''}; no run changed"
            )
        _, S, innov, _ = self.bank.advance(np.ascontiguousarray(z))
        return innov, S

    def identified(self, run: int) -> SwayIdentified:
        return self.bank.identified(run)
