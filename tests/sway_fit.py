"""Fitting a damped-harmonic random process (eq. 16) to a sampled series, by Whittle likelihood.

The autocovariance ``R(D) = sigma^2 exp(-|D|/tau) cos(2 pi fn D)`` sampled every ``dt`` has the
discrete spectral density ``f(w) = sigma^2/2 [P(w - phi) + P(w + phi)]`` with
``P(u) = (1 - r^2) / (1 - 2 r cos u + r^2)``, ``r = exp(-dt/tau)``, ``phi = 2 pi fn dt``; the Whittle
estimate minimises ``sum(log f + I / f)`` over the periodogram ``I`` (asymptotically efficient).
Several independent series of the same process can be pooled.

>>> rng = np.random.default_rng(1)
>>> n = np.zeros((20000, 2)); r = np.exp(-0.1 / 5.0)
>>> for k in range(1, 20000): n[k] = r * n[k - 1] + np.sqrt(1 - r * r) * rng.standard_normal(2)
>>> t = np.arange(20000) * 0.1
>>> x = n[:, 0] * np.cos(2 * np.pi * 0.3 * t) + n[:, 1] * np.sin(2 * np.pi * 0.3 * t)
>>> fit = fit_damped_harmonic([x], 0.1, guess=(1.0, 5.0, 0.3))
>>> abs(fit.freq_hz - 0.3) < 0.01, abs(fit.sigma - 1.0) < 0.1
(True, True)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize


@dataclass(frozen=True)
class HarmonicFit:
    sigma: float
    tau_s: float
    freq_hz: float


def _spectrum(sigma: float, tau: float, fn: float, dt: float, w: NDArray[Any]) -> NDArray[Any]:
    r = math.exp(-dt / tau)
    phi = 2 * math.pi * fn * dt
    p = lambda u: (1 - r * r) / (1 - 2 * r * np.cos(u) + r * r)  # noqa: E731
    return 0.5 * sigma * sigma * (p(w - phi) + p(w + phi))


def fit_damped_harmonic(series: Sequence[NDArray[Any]], dt: float, guess: tuple[float, float, float]) -> HarmonicFit:
    """Whittle fit of (sigma, tau, fn) to one or more zero-mean series sampled every ``dt`` s."""
    grams = []
    for x in series:
        x = np.asarray(x, dtype=float) - np.mean(x)
        n = x.size
        spec = np.fft.rfft(x)
        w = 2 * np.pi * np.arange(spec.size) / n
        grams.append((w[1:], (np.abs(spec) ** 2 / n)[1:]))

    def nll(p: NDArray[Any]) -> float:
        sigma, tau, fn = math.exp(p[0]), math.exp(p[1]), p[2]
        total = 0.0
        for w, i in grams:
            f = _spectrum(sigma, tau, fn, dt, w)
            total += float(np.sum(np.log(f) + i / f))
        return total

    x0 = np.array([math.log(guess[0]), math.log(guess[1]), guess[2]])
    res = minimize(nll, x0, method="Nelder-Mead", options={"xatol": 1e-7, "fatol": 1e-9, "maxiter": 4000})
    return HarmonicFit(sigma=math.exp(res.x[0]), tau_s=math.exp(res.x[1]), freq_hz=float(res.x[2]))
