"""What ``sdins demo`` draws of a run: its JSON lines read back, and the PNG of the timelines
(errors against the truth and sigma, beta and gamma, log scale) with where each stays inside 10 arcsec."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sdins.filter_service.config import ServiceConfig

from .summary import load_jsonl


def read_rows(path: Path) -> list[dict[str, Any]]:
    try:
        return load_jsonl(path)
    except (OSError, ValueError):  # not there yet, or a line half written
        return []


def _stays_inside(t: Any, err: Any, bound: float = 10.0) -> float | None:
    """The first time from which |err| stays inside ``bound`` to the end (None: never)."""
    import numpy as np

    inside = np.abs(err) <= bound  # (NaN: unscored, counts as outside)
    if not inside.size or not inside[-1]:
        return None
    last_out = np.flatnonzero(~inside)
    return float(t[last_out[-1] + 1]) if last_out.size else float(t[0])


def timelines_png(rows: list[dict[str, Any]], path: Path) -> None:
    """Errors with +-3 sigma, the integrators, and NIS with the state, against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    t = np.array([r["t_s"] for r in rows])
    fig, axes = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    for ax, name in zip(axes[:2], ("beta", "gamma"), strict=True):
        err = np.array(
            [np.nan if not r["truth_arcsec"] else r["est_arcsec"][name] - r["truth_arcsec"][name] for r in rows]
        )
        sig = np.array([r["sigma_arcsec"][name] for r in rows])
        ax.fill_between(t, -3 * sig, 3 * sig, color="C1", alpha=0.25, label="+-3 sigma")
        ax.plot(t, err, "C0-", lw=1.0, label=f"{name} error (estimate - truth)")
        ax.axhline(10, color="r", ls=":", lw=0.8, label="+-10 arcsec")
        ax.axhline(-10, color="r", ls=":", lw=0.8)
        stays = _stays_inside(t, err)
        if stays is not None:
            ax.axvline(stays, color="k", ls="--", lw=0.8, label=f"inside 10 arcsec from {stays:g} s on")
        ax.set_yscale("symlog", linthresh=10)
        ax.set_ylabel("arcsec")
        ax.legend(loc="upper right")
        ax.grid(True, alpha=0.3)
    m = np.array([r["m_mps"] for r in rows])
    axes[2].plot(t, m[:, 0], label="m1 (z1)")
    axes[2].plot(t, m[:, 1], label="m2 (y1)")
    axes[2].set_ylabel("m/s")
    axes[2].legend(loc="best")
    axes[2].grid(True, alpha=0.3)
    nis = np.array([np.nan if r["nis"] is None else r["nis"] for r in rows])
    axes[3].semilogy(t, nis, "C2.", ms=3, label="NIS (2 dof)")
    axes[3].axhline(ServiceConfig().nis_bound, color="r", ls=":", lw=0.8, label="99.9 % bound")
    states = {"WAITING": 0, "ALIGNING": 1, "CONVERGED": 2, "FAULT": 3}
    ax2 = axes[3].twinx()
    ax2.step(t, [states[r["state"]] for r in rows], "k-", where="post", lw=0.8)
    ax2.set_yticks(list(states.values()), list(states))
    axes[3].set_xlabel("time [s]")
    axes[3].legend(loc="upper left")
    axes[3].grid(True, alpha=0.3)
    fig.suptitle("sdins demo: body angles against the emulator's truth")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def import_plotting() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot
