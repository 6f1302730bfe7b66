"""Figures in the paper's form: (a) estimate and truth, (b) |error| in arcsec on a log axis."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from sdins.protocol.units import RAD_S_TO_MERU, RAD_TO_ARCSEC

FloatArray = NDArray[np.floating[Any]]
BOUND_ARCSEC = 10.0


def angle_figure(
    path: Path,
    title: str,
    t: FloatArray,
    truth_rad: FloatArray,
    est_rad: FloatArray,
    sigma_rad: FloatArray,
    symbol: str,
) -> None:
    """(a) estimate and truth, (b) |error| with the filter's 1-sigma, arcsec, log axis."""
    fig, (ax_a, ax_b) = plt.subplots(2, 1, figsize=(7, 7), sharex=True)
    ax_a.plot(t, truth_rad * RAD_TO_ARCSEC, "k-", lw=1.2, label=f"true {symbol}")
    ax_a.plot(t[1:], est_rad[1:] * RAD_TO_ARCSEC, "o-", ms=2.5, lw=0.8, label=f"estimated {symbol}")
    ax_a.set_ylabel(f"{symbol} [arcsec]")
    ax_a.set_title(f"{title}\n(a) estimate and truth")
    ax_a.legend(loc="best")
    ax_a.grid(True, alpha=0.3)
    err = np.abs(est_rad - truth_rad)[1:] * RAD_TO_ARCSEC
    ax_b.semilogy(t[1:], np.maximum(err, 1e-3), "-", lw=1.0, label=f"|{symbol} error|")
    ax_b.semilogy(t[1:], sigma_rad[1:] * RAD_TO_ARCSEC, "--", lw=1.0, label="filter 1-sigma")
    ax_b.axhline(BOUND_ARCSEC, color="r", lw=0.8, ls=":", label=f"{BOUND_ARCSEC:g} arcsec")
    ax_b.set_xlabel("time [s]")
    ax_b.set_ylabel("|error| [arcsec]")
    ax_b.set_title("(b) estimation error")
    ax_b.legend(loc="upper right")
    ax_b.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def monte_carlo_figure(
    path: Path, title: str, t: FloatArray, rms_rad: FloatArray, sigma_rad: FloatArray, n_runs: int
) -> None:
    """RMS error over runs beside the filter's sigma, beta and gamma, arcsec, log axis."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k, (name, color) in enumerate((("beta", "C0"), ("gamma", "C1")), start=1):
        ax.semilogy(t[1:], rms_rad[1:, k] * RAD_TO_ARCSEC, "-", color=color, label=f"RMS {name} error")
        ax.semilogy(t[1:], sigma_rad[1:, k] * RAD_TO_ARCSEC, "--", color=color, label=f"filter sigma {name}")
    ax.axhline(BOUND_ARCSEC, color="r", lw=0.8, ls=":")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("[arcsec]")
    ax.set_title(f"{title}: Monte Carlo, {n_runs} runs")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def integrator_figure(path: Path, t: FloatArray, m_true: FloatArray, reading: FloatArray) -> None:
    """Figure 4: the y1 velocity-integrator output m2, true and quantized."""
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(t, m_true, "k-", lw=0.8, label="m2 (true integrator output, at the epochs)")
    ax.plot(t, reading, "C0o", ms=3, label="quantized reading")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("m2 [m/s]")
    ax.set_title("Fig. 4: y1 integrator output, gamma(t0) = 0.5 deg")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def quantization_figure(path: Path, t: FloatArray, r: FloatArray, q: float) -> None:
    """Figure 5: quantization noise, uniform in [-q/2, q/2]."""
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(t, r, "o", ms=3)
    for level in (-q / 2, q / 2):
        ax.axhline(level, color="r", ls=":", lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("r [m/s]")
    ax.set_title(f"Fig. 5: quantization noise (q = {q:g} m/s)")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def drift_figure(path: Path, t: FloatArray, drift_rad_s: FloatArray) -> None:
    """Figure 14: the gyro drift as a Wiener process, meru."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for k, name in enumerate(("dx", "dy", "dz")):
        ax.plot(t, drift_rad_s[:, k] * RAD_S_TO_MERU, label=name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("drift [meru]")
    ax.set_title("Fig. 14: gyro drift as a Wiener process")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
