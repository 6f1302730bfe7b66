"""The bank of sway models: every model of the grid run at once, weighted by the likelihood of its
innovations, pruned where it falls far behind."""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sdins.protocol.errors import FilterError

from ..config import ErectionConfig
from ..model import N_STATES, ErectionModel
from ..riccati import phi_pattern
from .grid import EDGE_MASS, PRUNE_NATS, SwayGrid, SwayIdentified
from .kernels import (
    _add_model_s,
    _identify,
    _mean,
    _mixture_one,
    _mixture_par,
    _predict_run,
    _riccati_one,
    _riccati_par,
    _runs_epoch_one,
    _runs_epoch_par,
    _update_run,
)

FloatArray = NDArray[np.floating[Any]]
BoolArray = NDArray[np.bool_]


class Covariances(NamedTuple):
    """One epoch's covariances and gains, per model (the same for every run: they do not depend on the
    readings)."""

    P: FloatArray  # (K, 12, 12): after the epoch
    K: FloatArray  # (K, 12, 2): the gains
    Si: FloatArray  # (K, 2, 2): S^-1
    logdet: FloatArray  # (K,): log det S


class Prepared(NamedTuple):
    """The next epoch's covariances, computed between epochs (:meth:`SwayBank.prepare`)."""

    epoch: int
    cov: Covariances


class Ahead(NamedTuple):
    """One run's next epoch predicted between epochs: the states, the weights before the reading, the
    predicted reading, its covariance's spread part, the whole of it with the prepared S_k, and the
    prepared S^-1 it was made with."""

    epoch: int
    x: FloatArray
    w: FloatArray
    pred: FloatArray
    spread: FloatArray
    S_full: FloatArray
    Si_used: FloatArray


class Phases(NamedTuple):
    """cos and sin of wn t_i and of wn t_(i-1) for every model, kept for the epoch i they were made for."""

    epoch: int
    c: FloatArray
    s: FloatArray
    cp: FloatArray
    sp: FloatArray


class SwayBank:
    """The engine: every model's covariance (shared by the runs) and every run's alive models' states.

    Parameters
    ----------
    config : ErectionConfig
        Its ``adaptive_*`` ranges make the grid; the rest (latitude, drift, quantum, dt) is common.
    n_runs : int
    parallel : bool, optional
        Run the kernels on numba's pool across cores (default: when ``n_runs > 1``); one run's kernels
        stay on the calling thread.
    """

    def __init__(self, config: ErectionConfig, n_runs: int, *, parallel: bool | None = None) -> None:
        if isinstance(n_runs, bool) or not isinstance(n_runs, (int, np.integer)) or n_runs < 1:
            raise ValueError(f"n_runs must be a positive integer, got {n_runs!r}")
        self.config = config
        self.grid = SwayGrid.from_config(config)
        self.n_runs = int(n_runs)
        par = self.n_runs > 1 if parallel is None else parallel
        self._riccati = _riccati_par if par else _riccati_one
        self._runs_epoch = _runs_epoch_par if par else _runs_epoch_one
        self._mixture = _mixture_par if par else _mixture_one
        g = self.grid
        base = ErectionModel(config.replace(sigma_sway_mps=1.0))  # the sway-free part is common
        self.model = base
        self.dt = base.dt
        self._phi8 = np.ascontiguousarray(base.phi_const[:8, :8])  # the states' propagation (kernels)
        self._phi_base = np.zeros((N_STATES, N_STATES))  # the common 8-state block; the sway's is each model's
        self._phi_base[:8, :8] = base.phi_const[:8, :8]
        self._q_base = np.zeros((N_STATES, N_STATES))
        self._q_base[:8, :8] = base.q_const[:8, :8]
        self._nz = phi_pattern(self._phi_base)
        self._a = np.exp(-self.dt / g.tau_s)  # Phi44 = exp(-dt/tau) I4 (eq. 35)
        self._qs = g.sigma_v_mps**2 * -np.expm1(-2.0 * self.dt / g.tau_s)  # Q44 (eq. 38), exact OU
        self._wn = 2.0 * math.pi * g.fn_hz
        r = base.R
        self._r = (float(r[0, 0]), float(r[0, 1]), float(r[1, 1]))
        k = g.n_models
        P0 = np.zeros((k, N_STATES, N_STATES))
        P0[:] = base.P0
        for i in range(8, 12):
            P0[:, i, i] = g.sigma_v_mps**2
        self._P0 = P0
        self._log_tau, self._log_sig = np.log(g.tau_s), np.log(g.sigma_v_mps)
        edges = []  # a model on the low or high edge of a range that has more than one value
        for vals, axis in ((g.fn_hz, g.axes[0]), (g.tau_s, g.axes[1]), (g.sigma_v_mps, g.axes[2])):
            if axis.size > 1:
                edges += [vals == axis[0], vals == axis[-1]]
        self._edges = np.ascontiguousarray(np.stack(edges, axis=1) if edges else np.zeros((k, 0), dtype=np.bool_))
        self.reset()

    @property
    def n_models(self) -> int:
        return self.grid.n_models

    def reset(self) -> None:
        k = self.n_models
        self.P_models: FloatArray = self._P0.copy()
        self._P_spare: FloatArray = self._P0.copy()  # the next epoch's covariances are written here, then swapped
        self.x_models: FloatArray = np.zeros((self.n_runs, k, N_STATES))
        self.log_like = np.tile(self.grid.log_prior, (self.n_runs, 1))
        self.alive = np.ones((self.n_runs, k), dtype=np.bool_)
        self.epoch = 0
        self._mix: tuple[FloatArray, FloatArray] | None = None
        self._mix_full = False
        self._prepared: Prepared | None = None
        # one run: the next epoch's predicted states (:meth:`prepare`), written in a second buffer
        self._x_spare: FloatArray | None = np.zeros_like(self.x_models) if self.n_runs == 1 else None
        self._ahead: Ahead | None = None
        self._phases: Phases | None = None

    def _cs_of(self, i: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """cos, sin of wn t_i and of wn t_(i-1) for every model (kept for the epoch they were made for)."""
        ph = self._phases
        if ph is None or ph.epoch != i:
            t, tp = i * self.dt, (i - 1) * self.dt
            wn = self._wn
            ph = self._phases = Phases(i, np.cos(wn * t), np.sin(wn * t), np.cos(wn * tp), np.sin(wn * tp))
        return ph.c, ph.s, ph.cp, ph.sp

    def models_in_use(self) -> NDArray[np.intp]:
        """Indices of the models alive in any run."""
        return np.flatnonzero(self.alive.any(axis=0))

    def _covariances(
        self, i: int, update: bool, q_extra: FloatArray | None, r_extra: tuple[float, float]
    ) -> Covariances:
        k = self.n_models
        c, s, cp, sp = self._cs_of(i)
        qx = np.zeros(N_STATES) if q_extra is None else q_extra
        r11, r12, r22 = self._r
        out, Kg, Si, logdet = self._P_spare, np.zeros((k, N_STATES, 2)), np.zeros((k, 2, 2)), np.zeros(k)
        self._riccati(
            self.P_models,
            out,
            Kg,
            Si,
            logdet,
            self.models_in_use(),
            self._phi_base,
            self._q_base,
            self._nz,
            self._a,
            self._qs,
            c,
            s,
            cp,
            sp,
            r11 + r_extra[0],
            r12,
            r22 + r_extra[1],
            update,
            qx,
        )
        return Covariances(out, Kg, Si, logdet)

    def prepare(self) -> None:
        """Compute the next epoch's covariances and gains now (they do not depend on the readings) and,
        for one run, its predicted states ``x = Phi x`` and predicted reading: :meth:`advance` with a
        reading and no extras then only corrects the states. A service calls this between epochs, off
        the latency path."""
        nxt = self.epoch + 1
        if self._prepared is None or self._prepared.epoch != nxt:
            self._prepared = Prepared(nxt, self._covariances(nxt, True, None, (0.0, 0.0)))
        if self.n_runs == 1 and (self._ahead is None or self._ahead.epoch != nxt):
            x, wk, pred, spread = self._predict_one(nxt)
            Si = self._prepared.cov.Si
            Spred = spread.copy()
            _add_model_s(self.alive, 0, Si, wk, Spred)  # with the covariances prepared
            self._ahead = Ahead(nxt, x, wk, pred, spread, Spred, Si)

    def _predict_one(self, i: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """One run's epoch ``i`` predicted into the spare buffer: (x, weights, reading, its covariance's
        spread part); the states in :attr:`x_models` unchanged."""
        assert self._x_spare is not None
        c, s, cp, sp = self._cs_of(i)
        wk, pred, Spred = np.empty(self.n_models), np.empty((1, 2)), np.empty((1, 2, 2))
        _predict_run(
            self.x_models,
            self._x_spare,
            self.log_like,
            self.alive,
            0,
            self._phi8,
            self._a,
            c,
            s,
            cp,
            sp,
            wk,
            pred,
            Spred,
        )
        return self._x_spare, wk, pred, Spred

    def advance(
        self, z: FloatArray | None, q_extra: FloatArray | None = None, r_extra: tuple[float, float] = (0.0, 0.0)
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """One epoch for every run; ``z`` (N, 2) m/s, or None for a predict-only epoch.

        Returns the mixture's predicted reading (N, 2), its covariance (N, 2, 2), the innovation
        (N, 2) and the NIS (N,), the last two NaN for a predict-only epoch. The states change only
        when every number came out finite (else ``ValueError``, nothing changed).
        """
        i = self.epoch + 1
        update = z is not None
        prep, self._prepared = self._prepared, None
        if prep is not None and prep.epoch == i and update and q_extra is None and r_extra == (0.0, 0.0):
            P_new, Kg, Si, logdet = prep.cov
        else:
            P_new, Kg, Si, logdet = self._covariances(i, update, q_extra, r_extra)
        n = self.n_runs
        innov, nis = np.full((n, 2), np.nan), np.full(n, np.nan)
        zz = np.zeros((n, 2)) if z is None else z
        pred: FloatArray
        Spred: FloatArray
        if n == 1:
            # one run: predicted into the spare buffer (ahead, by prepare, or now), corrected there with
            # the weights on copies, all kept only when finite (the states need no copy)
            ahead, self._ahead = self._ahead, None
            if ahead is not None and ahead.epoch == i:
                x_new, wk, pred, Spred = ahead.x, ahead.w, ahead.pred, ahead.spread
                if update and Si is ahead.Si_used:  # the covariances prepared with it were used
                    Spred = ahead.S_full
                elif update:
                    Spred = Spred.copy()
                    _add_model_s(self.alive, 0, Si, wk, Spred)
            else:
                x_new, wk, pred, Spred = self._predict_one(i)
                if update:
                    _add_model_s(self.alive, 0, Si, wk, Spred)
            rows = np.flatnonzero(self.alive[0])
            ll, alive = self.log_like.copy(), self.alive.copy()
            if update:
                _update_run(x_new, ll, alive, 0, zz, Kg, Si, logdet, PRUNE_NATS, pred, Spred, innov, nis)
            if not (np.isfinite(ll[0, rows]).all() and np.isfinite(pred).all()):
                raise FilterError("filter update produced a non-finite state; filter state unchanged")
            self._x_spare, self.x_models = self.x_models, x_new
            self.log_like, self.alive = ll, alive
        else:  # a batch (readings checked finite) in place, as its states are large
            c, s, cp, sp = self._cs_of(i)
            pred, Spred = np.empty((n, 2)), np.empty((n, 2, 2))
            self._runs_epoch(
                self.x_models,
                self.log_like,
                self.alive,
                zz,
                self._phi8,
                self._a,
                c,
                s,
                cp,
                sp,
                Kg,
                Si,
                logdet,
                update,
                PRUNE_NATS,
                pred,
                Spred,
                innov,
                nis,
            )
        self._P_spare, self.P_models = self.P_models, P_new
        self.epoch = i
        self._mix = None
        return pred, Spred, innov, nis

    def mixture(self, full: bool = True) -> tuple[FloatArray, FloatArray]:
        """The mixture's x (N, 12) and P (N, 12, 12); with ``full`` False only P's (alpha, beta, gamma)
        block is filled (the rest zero), which is what a Monte Carlo scores."""
        if self._mix is None or (full and not self._mix_full):
            n = self.n_runs
            xm, Pm = np.empty((n, N_STATES)), np.zeros((n, N_STATES, N_STATES))
            self._mixture(self.x_models, self.log_like, self.alive, self.P_models, xm, Pm, full)
            self._mix, self._mix_full = (xm, Pm), full
        return self._mix

    def mean(self, run: int = 0) -> FloatArray:
        """Run ``run``'s mixture mean x, shape (12,), alone: the same numbers as :meth:`mixture`'s x,
        without the covariance's sums over every model's P (an estimate goes out before them)."""
        out = np.empty(N_STATES)
        _mean(self.x_models, self.log_like, self.alive, run, out)
        return out

    def shift(self, states: slice, by: FloatArray) -> None:
        """Subtract ``by`` (N, len(states)) from ``states`` of every model of every run (the mixture's
        estimate fed back: an error-state reset; the covariances are unchanged)."""
        self.x_models[:, :, states] -= by[:, None, :]
        self._mix = None
        self._ahead = None  # predicted from the states before the shift

    def identified(self, run: int = 0) -> SwayIdentified:
        """The sway the readings of ``run`` point to."""
        out = np.empty(7)
        _identify(self.log_like, self.alive, run, self.grid.fn_hz, self._log_tau, self._log_sig, self._edges, out)
        fn, lt, ls, v_fn, v_lt, v_ls, edge = out.tolist()
        return SwayIdentified(
            fn,
            math.sqrt(v_fn),
            math.exp(lt),
            math.exp(math.sqrt(v_lt)),
            math.exp(ls),
            math.exp(math.sqrt(v_ls)),
            int(self.alive[run].sum()),
            edge > EDGE_MASS,
        )
