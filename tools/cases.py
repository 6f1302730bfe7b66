"""The paper's simulated cases (section 3.2, figures 6-16) as filter presets plus their truth.

>>> CASES["large-tilt"].theta0_deg
(0.5, -2.0, 4.0)
>>> truth_params("tau-20").sway_tau_s
20.0
"""

from __future__ import annotations

from dataclasses import dataclass

from sdins.emulator.paper_truth import PaperTruthParams
from sdins.filter_service.config import ErectionConfig, preset


@dataclass(frozen=True)
class PaperCase:
    """One of the paper's cases.

    Attributes
    ----------
    name : str
        The filter preset of the same name.
    figures : tuple of int
        Paper figure numbers of the beta and gamma plots.
    theta0_deg : tuple of 3 floats, deg
        (alpha, beta, gamma) at t0 of the single run shown in the figures. The paper gives beta and
        gamma; alpha is not stated and is taken as 0.5 deg.
    mc_fixed_theta0 : bool
        Whether the Monte Carlo keeps ``theta0_deg`` (the case is about the initial angles), or draws
        the initial angles from the filter's initial covariance.
    description : str
    """

    name: str
    figures: tuple[int, int]
    theta0_deg: tuple[float, float, float]
    mc_fixed_theta0: bool
    description: str

    @property
    def config(self) -> ErectionConfig:
        return preset(self.name)


CASES: dict[str, PaperCase] = {
    c.name: c
    for c in (
        PaperCase("baseline", (6, 7), (0.5, 0.5, 0.5), False, "beta0 = gamma0 = 0.5 deg, random-constant drift"),
        PaperCase(
            "large-tilt",
            (8, 9),
            (0.5, -2.0, 4.0),
            True,
            "beta0 = -2 deg, gamma0 = 4 deg (far outside the filter's 0.5 deg sigma)",
        ),
        PaperCase("fn-0.2", (10, 11), (0.5, 0.5, 0.5), False, "sway natural frequency 0.2 Hz"),
        PaperCase("tau-20", (12, 13), (0.5, 0.5, 0.5), False, "sway correlation time 20 s"),
        PaperCase("wiener", (15, 16), (0.5, 0.5, 0.5), False, "gyro drift as a Wiener process"),
    )
}


def truth_params(
    name: str,
    *,
    theta0_deg: tuple[float, float, float] | None = None,
    substeps: int = 10,
) -> PaperTruthParams:
    """Truth parameters matching the named case's filter config (same physical model)."""
    cfg = CASES[name].config if name in CASES else preset(name)
    return PaperTruthParams(
        latitude_deg=cfg.latitude_deg,
        sigma_misalignment_deg=cfg.sigma_misalignment_deg,
        sigma_drift_meru=cfg.sigma_drift_meru,
        sigma_sway_mps=cfg.sigma_sway_mps,
        quantum_mps=cfg.quantum_mps,
        sway_freq_hz=cfg.sway_freq_hz,
        sway_tau_s=cfg.sway_tau_s,
        dt_s=cfg.dt_s,
        drift_model=cfg.drift_model,
        theta0_deg=theta0_deg,
        substeps=substeps,
    )
