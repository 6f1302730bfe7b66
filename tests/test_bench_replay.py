"""``sdins bench --only replay``'s stage-by-stage figures, on a short recording of its own."""

from __future__ import annotations

from pathlib import Path

import pytest

from sdins.tools.bench_replay import record, stages
from sdins.tools.bench_report import stages_text


def test_a_j1939_replay_is_timed_stage_by_stage(tmp_path: Path) -> None:
    path, rate_hz = record("j1939", None, tmp_path, duration_s=3.0)  # (seeded: bench_replay.SEED)
    st = stages(path, "j1939", rate_hz, repeats=2)
    # (no time is compared with another: speed is the benchmark's to show, not a test's)
    assert st["decode_s"] > 0.0 and st["sample_s"] > 0.0 and st["service_s"] > 0.0, st
    assert abs(st["decode_s"] + st["sample_s"] + st["rest_s"] - st["service_s"]) < 1e-9, st  # (float sums)
    text = stages_text(**st)
    assert text.startswith(f"the service {st['service_s']:.2f} s: the decoder {st['decode_s']:.2f} s"), text


def test_a_serial_feed_or_no_run_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not a CAN feed profile"):
        stages(tmp_path / "none.log", "stim300", 500.0)
    with pytest.raises(ValueError, match="repeats must be >= 1, got 0"):
        stages(tmp_path / "none.log", "j1939", 100.0, repeats=0)
