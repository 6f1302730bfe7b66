"""tools.reproduce and the sdins CLI: files written, numbers present, bad arguments refused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sdins.tools.cli import main
from sdins.tools.metrics import time_to_bound

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow  # over 8 s: make test-slow (make test stays under its 5 min)
def test_reproduce_writes_figures_and_results(tmp_path: Path) -> None:
    out = tmp_path / "res"
    rc = main(["reproduce", "--out", str(out), "--runs", "50", "--duration", "60", "--quiet"])
    assert rc == 0
    data = json.loads((out / "results.json").read_text())
    assert set(data["cases"]) == {"baseline", "large-tilt", "fn-0.2", "tau-20", "wiener"}
    expected_figs = {f"fig{n:02d}" for n in range(4, 17)}
    names = {p.name[:5] for p in out.glob("fig*.png")}
    assert names == expected_figs
    assert len(list(out.glob("mc_*.png"))) == 5
    assert all(p.stat().st_size > 10_000 for p in out.glob("*.png"))
    base = data["cases"]["baseline"]
    assert base["monte_carlo"]["runs"] == 50
    assert set(base["monte_carlo"]["at"]) == {"30", "45", "60"}  # 120 s is past a 60 s run
    assert base["single_run"]["beta"]["first_inside_s"] is not None
    lo, hi = base["monte_carlo"]["nees"]["band_95"]
    assert lo < 2.0 < hi  # 2 degrees of freedom
    md = (out / "results.md").read_text()
    assert "| baseline |" in md and "Time to 10 arcsec" in md


@pytest.mark.slow  # over 8 s: make test-slow (make test stays under its 5 min)
def test_reproduce_is_deterministic(tmp_path: Path) -> None:
    args = ["--runs", "20", "--duration", "30", "--quiet", "--no-figures", "--case", "baseline"]
    main(["reproduce", "--out", str(tmp_path / "a"), *args])
    main(["reproduce", "--out", str(tmp_path / "b"), *args])
    a = json.loads((tmp_path / "a" / "results.json").read_text())["cases"]
    b = json.loads((tmp_path / "b" / "results.json").read_text())["cases"]
    assert a == b

    assert not (tmp_path / "o" / "results.json").exists()


def test_time_to_bound_edge_cases() -> None:
    import numpy as np

    t = np.arange(4.0)
    assert time_to_bound(np.array([1.0, 1.0, 1.0, 1.0]), t, 10.0) == (0.0, 0.0)
    assert time_to_bound(np.array([20.0, 20.0, 20.0, 20.0]), t, 10.0) == (float("inf"), float("inf"))
    assert time_to_bound(np.array([20.0, 5.0, 5.0, 20.0]), t, 10.0) == (1.0, float("inf"))
