"""filter_service.config: validation, TOML loading and presets."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from sdins.filter_service.config import PRESETS, ErectionConfig, preset


@pytest.mark.parametrize(
    ("field", "value", "unit"),
    [
        ("sway_tau_s", 0.0, " s"),
        ("sway_tau_s", -5.0, " s"),
        ("quantum_mps", 0.0, "m/s"),
        ("quantum_mps", -0.02, "m/s"),
        ("latitude_deg", 90.5, "deg"),
        ("latitude_deg", -91.0, "deg"),
        ("dt_s", 0.0, " s"),
        ("dt_s", float("nan"), " s"),
        ("sigma_drift_meru", -0.1, "meru"),
        ("sigma_sway_mps", float("inf"), "m/s"),
        ("latitude_deg", float("nan"), "deg"),
        ("sway_freq_hz", -0.25, "Hz"),
        ("sigma_misalignment_deg", 0.0, "deg"),
    ],
)
def test_out_of_range_field_names_field_and_unit(field: str, value: float, unit: str) -> None:
    with pytest.raises(ValueError) as info:
        ErectionConfig(**{field: value})
    message = str(info.value)
    assert field in message and re.search(rf"(?<![\w/]){re.escape(unit.strip())}\b", message), message


def test_unknown_drift_model_and_wrong_types() -> None:
    with pytest.raises(ValueError, match="drift_model must be one of constant, wiener"):
        ErectionConfig(drift_model="markov")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"dt_s must be a number \(s\)"):
        ErectionConfig(dt_s="1")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="latitude_deg must be a number"):
        ErectionConfig(latitude_deg=True)


def test_toml_top_level_and_table(tmp_path: Path) -> None:
    p = tmp_path / "a.toml"
    p.write_text('sway_tau_s = 20.0\ndrift_model = "wiener"\n')
    cfg = ErectionConfig.from_toml(p)
    assert cfg.sway_tau_s == 20.0 and cfg.drift_model == "wiener" and cfg.dt_s == 1.0
    p.write_text('[erection]\npreset = "fn-0.2"\ndt_s = 0.5\n')
    cfg = ErectionConfig.from_toml(p)
    assert cfg.sway_freq_hz == 0.2 and cfg.dt_s == 0.5


def test_toml_unknown_key_is_refused_by_name(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text("sway_tau = 20.0\n")
    with pytest.raises(ValueError, match=r"unknown key\(s\) 'sway_tau'.*sway_tau_s"):
        ErectionConfig.from_toml(p)
    p.write_text("[erection]\ndt_s = 1.0\n[other]\nx = 1\n")
    with pytest.raises(ValueError, match="'other'"):
        ErectionConfig.from_toml(p)


def test_toml_bad_value_and_bad_syntax(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text("sway_tau_s = -1.0\n")
    with pytest.raises(ValueError, match="sway_tau_s must be > 0 s"):
        ErectionConfig.from_toml(p)
    p.write_text("sway_tau_s = = 1\n")
    with pytest.raises(ValueError, match="not valid TOML"):
        ErectionConfig.from_toml(p)
    p.write_text('preset = "nope"\n')
    with pytest.raises(ValueError, match="unknown preset 'nope'"):
        ErectionConfig.from_toml(p)


def test_presets_are_the_paper_cases() -> None:
    assert set(PRESETS) == {"baseline", "large-tilt", "fn-0.2", "tau-20", "wiener", "adaptive"}
    assert preset("baseline") == ErectionConfig()
    assert preset("fn-0.2").sway_freq_hz == 0.2
    assert preset("tau-20").sway_tau_s == 20.0
    assert preset("wiener").drift_model == "wiener"
    assert preset("large-tilt") == ErectionConfig()  # only the truth differs
    with pytest.raises(ValueError, match="expected one of"):
        preset("tau-2")


@pytest.mark.parametrize("p", [0.6, 0.9, 0.95, 0.99, 0.999, 0.9999])
def test_the_nis_bound_is_scipys_chi2_quantile_with_two_degrees_of_freedom(p: float) -> None:
    """The closed form ``-2 ln(1 - p)`` against scipy's ``chi2.ppf(p, 2)``: equal to 4 ulps (1e-15
    relative; the two round differently in the last bit), for the bound the NIS is judged by."""
    from scipy import stats

    from sdins.filter_service.config import ServiceConfig

    got = ServiceConfig(nis_probability=p).nis_bound
    assert got == pytest.approx(float(stats.chi2.ppf(p, 2)), rel=1e-15, abs=0.0), p
