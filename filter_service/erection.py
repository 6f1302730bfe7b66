"""The erection Kalman filter: one run (:class:`ErectionFilter`) or N runs at once
(:class:`ErectionFilterBatch`).

>>> f = ErectionFilter()
>>> est = f.step((0.0, 0.0))
>>> est.epoch, est.t_s, est.x.shape, est.P.shape
(1, 1.0, (12,), (12, 12))
>>> f.step((float("nan"), 0.0))
Traceback (most recent call last):
...
ValueError: reading y must be finite, got [nan, 0.0] m/s; filter state unchanged
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sdins.protocol.errors import FilterError

from .config import ErectionConfig
from .fast_step import StepKernel, epoch_kernel
from .kalman import check_extra
from .model import ALPHA, BETA, GAMMA, N_STATES, ErectionModel

FloatArray = NDArray[np.floating[Any]]


class Estimate(NamedTuple):
    """The filter's output for one epoch (immutable; a named tuple, cheap to make at 1 kHz).

    Attributes
    ----------
    epoch : int
        Epoch index i (the reading at ``t_i = i dt``).
    t_s : float, s
    x : ndarray, shape (12,), SI (rad, rad/s, m/s), read-only
    P : ndarray, shape (12, 12), read-only
    innovation : ndarray, shape (2,), m/s, or None after a predict-only epoch
    S : ndarray, shape (2, 2), (m/s)^2, or None
    nis : float or None
        ``y' S^-1 y``, chi-square with 2 degrees of freedom when the filter is consistent.
    """

    epoch: int
    t_s: float
    x: FloatArray
    P: FloatArray
    innovation: FloatArray | None = None
    S: FloatArray | None = None
    nis: float | None = None

    @property
    def updated(self) -> bool:
        """True when a reading was used at this epoch (False for a predict-only epoch)."""
        return self.innovation is not None

    @property
    def alpha_rad(self) -> float:
        return float(self.x[ALPHA])

    @property
    def beta_rad(self) -> float:
        return float(self.x[BETA])

    @property
    def gamma_rad(self) -> float:
        return float(self.x[GAMMA])

    @property
    def sigma(self) -> FloatArray:
        """1-sigma of every state, shape (12,), SI."""
        return np.sqrt(np.diag(self.P))

    @property
    def sigma_alpha_rad(self) -> float:
        return float(np.sqrt(self.P[ALPHA, ALPHA]))

    @property
    def sigma_beta_rad(self) -> float:
        return float(np.sqrt(self.P[BETA, BETA]))

    @property
    def sigma_gamma_rad(self) -> float:
        return float(np.sqrt(self.P[GAMMA, GAMMA]))


def _reading(y: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    try:
        z = np.asarray(y, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"reading y must be numbers in m/s, got {y!r}") from exc
    if z.shape != shape:
        raise ValueError(f"reading y must have shape {shape} (m1, m2 in m/s), got {z.shape}")
    return z


_empty = np.empty
_FLOAT64 = np.dtype(np.float64)
# a named tuple from its fields at C speed (what Estimate._make does; its generated __new__ costs more)
_new_estimate = tuple.__new__


_warm = False


def _warm_kernel(f: ErectionFilter) -> None:
    """Load the compiled epoch (numba's cache, or a compile) once per process, at a filter's making: a
    service's first reading does not wait on it."""
    global _warm
    if _warm:
        return
    _warm = True
    x, P = f._x, f._P
    f.step((0.0, 0.0))
    f._x, f._P, f._epoch = x, P, 0


def _given_sway_only(config: ErectionConfig, name: str, adaptive: str) -> None:
    """A config that asks for the adaptive filter gets it or this error, never the plain filter."""
    if config.sway_model != "given":
        raise ValueError(
            f"{name} runs the sway model it is given; this config asks for sway_model = "
            f"{config.sway_model!r}: use sdins.filter_service.erection_filter(config) / "
            f"erection_filter_batch(config, n) or sdins.filter_service.{adaptive}"
        )


class ErectionFilter:
    """The paper's 12-state erection filter for one run.

    Parameters
    ----------
    config : ErectionConfig, optional
        Defaults to the paper baseline.
    """

    def __init__(self, config: ErectionConfig | None = None) -> None:
        self.config = config if config is not None else ErectionConfig()
        _given_sway_only(self.config, "ErectionFilter", "AdaptiveErectionFilter")
        self.model = ErectionModel(self.config)
        self._kernel = StepKernel(self.model)
        self._buf, self._nz = self._kernel.buffers
        self._dt = self.model.dt
        self.reset()
        _warm_kernel(self)

    def reset(self) -> None:
        """Back to epoch 0: x = 0, P = P0."""
        self._x: FloatArray = np.zeros(N_STATES)
        self._P: FloatArray = self.model.P0.copy()
        self._x.flags.writeable = False
        self._P.flags.writeable = False
        self._epoch = 0

    @property
    def epoch(self) -> int:
        return self._epoch

    @property
    def t_s(self) -> float:
        return self.model.epoch_time(self._epoch)

    @property
    def x(self) -> FloatArray:
        return self._x.copy()

    @property
    def P(self) -> FloatArray:
        return self._P.copy()

    def estimate(self) -> Estimate:
        """The current state as an :class:`Estimate` (no innovation); its arrays are read-only."""
        return Estimate(self._epoch, self.t_s, self._x, self._P)

    @staticmethod
    def _q_extra(q_extra: ArrayLike | None) -> FloatArray | None:
        return check_extra(q_extra, N_STATES, "q_extra")

    def predict(self, q_extra: ArrayLike | None = None) -> Estimate:
        """Advance one epoch with no reading (a missing epoch).

        Parameters
        ----------
        q_extra : array_like, shape (12,), optional
            Variances added to the diagonal of G Q G' for this epoch (lost or imputed IMU data).
        """
        x, P, ok = self._kernel.predict(self._x, self._P, self._epoch + 1, self._q_extra(q_extra))
        self._commit(x, P, ok)
        return self.estimate()

    def step(
        self,
        y: Sequence[float] | ArrayLike,
        q_extra: ArrayLike | None = None,
        r_extra: ArrayLike | None = None,
        *,
        on_mean: Callable[[FloatArray], None] | None = None,
    ) -> Estimate:
        """Advance one epoch and use the quantized integrator readings ``y = (m1, m2)``, m/s.

        ``q_extra`` (shape (12,), SI variances) is added to the diagonal of G Q G' for this epoch, and
        ``r_extra`` (shape (2,), (m/s)^2) to the diagonal of R (a reading known to be less exact).
        ``on_mean``, if given, is called with the new x, shape (12,), before the estimate is returned
        (the adaptive filter calls it before its covariance is summed: one interface for a service).

        Raises
        ------
        ValueError
            When ``y`` is not two finite numbers; the filter state is then unchanged.
        """
        t = type(y)
        if t is np.ndarray and y.dtype is _FLOAT64 and y.shape == (2,):  # type: ignore[union-attr]
            z1, z2 = y.tolist()  # type: ignore[union-attr]
        elif (t is tuple or t is list) and len(y) == 2:  # type: ignore[arg-type]
            try:
                z1, z2 = float(y[0]), float(y[1])  # type: ignore[index, arg-type]
            except (TypeError, ValueError) as exc:
                raise ValueError(f"reading y must be numbers in m/s, got {y!r}") from exc
        else:
            z1, z2 = _reading(y, (2,)).tolist()
        if z1 - z1 != 0.0 or z2 - z2 != 0.0:  # NaN or inf (math.isfinite, without two calls)
            raise ValueError(f"reading y must be finite, got [{z1!r}, {z2!r}] m/s; filter state unchanged")
        r = check_extra(r_extra, 2, "r_extra")
        r1, r2 = (0.0, 0.0) if r is None else r.tolist()
        i = self._epoch + 1
        x: FloatArray
        P: FloatArray
        innov: FloatArray
        S: FloatArray
        if q_extra is None:  # every epoch of a clean stream: the compiled epoch called directly
            x, P, innov, S = _empty(N_STATES), _empty((N_STATES, N_STATES)), _empty(2), _empty((2, 2))
            nis_value, ok = epoch_kernel(self._x, self._P, self._buf, self._nz, x, P, innov, S, i, True, z1, z2, r1, r2)
        else:
            qx = self._q_extra(q_extra)
            x, P, innov, S, nis_value, ok = self._kernel.step(self._x, self._P, i, z1, z2, qx, r1, r2)
        if not ok:  # the kernel's sum over x and P is not finite: a NaN, an inf, or an entry past use
            raise FilterError("filter update produced a non-finite state; filter state unchanged")
        x.setflags(write=False)  # shared with the Estimate handed out; never mutated in place
        P.setflags(write=False)
        self._x, self._P, self._epoch = x, P, i
        if on_mean is not None:
            on_mean(x)
        return _new_estimate(Estimate, (i, i * self._dt, x, P, innov, S, nis_value))

    def prepare(self) -> None:
        """Nothing to compute ahead (the adaptive filter's covariances are; see
        :meth:`AdaptiveErectionFilter.prepare`): a service calls it between epochs."""

    def sway(self) -> None:
        """The sway this filter found: None, it is told the sway (the adaptive filter's finds it)."""
        return None

    def zero_states(self, states: slice) -> FloatArray:
        """Set ``x[states]`` to zero (their estimate was fed back into what they describe, an error-state
        filter's reset: the covariance is unchanged); returns the values that were there."""
        x = self._x.copy()
        taken = x[states].copy()
        x[states] = 0.0
        x.setflags(write=False)
        self._x = x
        return taken

    def _commit(self, x: FloatArray, P: FloatArray, ok: bool) -> None:
        if not ok:  # the kernel's sum over x and P is not finite: a NaN, an inf, or an entry past use
            raise FilterError("filter update produced a non-finite state; filter state unchanged")
        x.setflags(write=False)  # shared with the Estimate handed out; never mutated in place
        P.setflags(write=False)
        self._x, self._P = x, P
        self._epoch += 1


class ErectionFilterBatch:
    """N independent runs of the erection filter at once.

    With the default initial covariance all runs share one ``P`` (the Riccati recursion does not
    depend on the readings), so the covariance and gain are computed once per epoch. Passing a
    per-run ``P0`` of shape (N, 12, 12) carries one covariance per run.

    Parameters
    ----------
    config : ErectionConfig, optional
    n_runs : int
    P0 : ndarray, shape (12, 12) or (n_runs, 12, 12), optional
    """

    def __init__(
        self,
        config: ErectionConfig | None = None,
        n_runs: int = 1,
        P0: FloatArray | None = None,
    ) -> None:
        if isinstance(n_runs, bool) or not isinstance(n_runs, (int, np.integer)) or n_runs < 1:
            raise ValueError(f"n_runs must be a positive integer, got {n_runs!r}")
        self.config = config if config is not None else ErectionConfig()
        _given_sway_only(self.config, "ErectionFilterBatch", "AdaptiveErectionFilterBatch")
        self.model = ErectionModel(self.config)
        self.n_runs = int(n_runs)
        if P0 is None:
            P0 = self.model.P0
        P0 = np.array(P0, dtype=float)
        if P0.shape not in ((N_STATES, N_STATES), (self.n_runs, N_STATES, N_STATES)):
            raise ValueError(f"P0 must have shape (12, 12) or ({self.n_runs}, 12, 12), got {P0.shape}")
        self._P0 = P0
        self._kernel = StepKernel(self.model)
        self.reset()

    def reset(self) -> None:
        self._x: FloatArray = np.zeros((self.n_runs, N_STATES))
        self._P: FloatArray = self._P0.copy()
        self._epoch = 0

    @property
    def epoch(self) -> int:
        return self._epoch

    @property
    def t_s(self) -> float:
        return self.model.epoch_time(self._epoch)

    @property
    def shared_covariance(self) -> bool:
        """True when every run carries the same covariance (stored once)."""
        return self._P.ndim == 2

    @property
    def x(self) -> FloatArray:
        """States, shape (N, 12)."""
        return self._x.copy()

    @property
    def P(self) -> FloatArray:
        """Covariances, shape (N, 12, 12) (a read-only broadcast view when shared)."""
        if self.shared_covariance:
            return np.broadcast_to(self._P, (self.n_runs, N_STATES, N_STATES))
        return self._P.copy()

    @property
    def P_shared(self) -> FloatArray:
        """The one shared covariance, shape (12, 12); ``ValueError`` when runs differ."""
        if not self.shared_covariance:
            raise ValueError("runs carry different covariances; use P")
        return self._P.copy()

    def predict(self) -> None:
        """Advance every run one epoch with no reading."""
        x, P, _, _, ok = self._kernel.batch(self._x, self._P, self._epoch + 1, None)
        self._commit(x, P, ok)

    def step(self, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Advance every run one epoch and use its readings.

        Parameters
        ----------
        y : array_like, shape (N, 2), m/s

        Returns
        -------
        innovation : ndarray, shape (N, 2), m/s
        S : ndarray, shape (2, 2) shared, or (N, 2, 2)

        Raises
        ------
        ValueError
            When ``y`` has the wrong shape or any reading is not finite (rows named); no run
            is changed.
        """
        z = _reading(y, (self.n_runs, 2))
        bad = ~np.all(np.isfinite(z), axis=1)
        if bad.any():
            rows = np.flatnonzero(bad)
            raise ValueError(
                f"readings must be finite; non-finite in run(s) {rows[:10].tolist()}"
                f"{' ...' if rows.size > 10 else ''}; no run changed"
            )
        x, P, innov, S, ok = self._kernel.batch(self._x, self._P, self._epoch + 1, z)
        self._commit(x, P, ok)
        return innov, S

    def _commit(self, x: FloatArray, P: FloatArray, ok: bool) -> None:
        if not ok:
            raise FilterError(f"epoch {self._epoch + 1}: non-finite state; no run changed")
        self._x, self._P = x, P
        self._epoch += 1
