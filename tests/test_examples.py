"""The shipped example files load, name every configuration key, and mean the paper baseline."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from sdins.filter_service.config import ErectionConfig

ROOT = Path(__file__).resolve().parents[1]


def test_the_example_filter_config_has_every_key_and_is_the_paper_baseline() -> None:
    path = ROOT / "examples" / "filter.toml"
    text = path.read_text(encoding="utf-8")
    for f in dataclasses.fields(ErectionConfig):
        assert f"\n{f.name} = " in text, f"examples/filter.toml lacks {f.name}"
    assert ErectionConfig.from_toml(path) == ErectionConfig()


def test_the_example_campaign_spec_is_valid_and_its_grid_is_what_it_says() -> None:
    from sdins.tools.campaign import Spec

    spec = Spec.from_toml(ROOT / "examples" / "campaign.toml")
    cells = spec.cells()
    assert [a.column for a in spec.axes()] == ["filter_sway_freq_hz", "truth_sway_freq_hz"]
    assert len(cells) == 6 and spec.runs == 2000 and spec.chunk_runs == 1000
    assert {c.truth.sway_freq_hz for c in cells} == {0.2, 0.25}
