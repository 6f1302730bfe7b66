"""The 30-minute soak at twice the nominal load (a 1 kHz IMU), behind ``-m soak`` (``make soak``).

``SDINS_SOAK_S`` shortens it (default 1800 s); the table goes to ``results/soak.md`` (``SDINS_RESULTS``
overrides). What must hold: every frame received and none rejected, one epoch per second, resident
memory after the warm-up growing by less than 5 MB, and the epoch latency flat from the first window of
the run to the last.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from sdins.tools.soak import MIB, run_soak

pytestmark = pytest.mark.soak

SECONDS = float(os.environ.get("SDINS_SOAK_S", "1800"))
MAX_GROWTH_MIB = 5e6 / MIB  # the 5 MB


def test_soak_1khz_memory_flat_latency_flat_nothing_lost() -> None:
    out = Path(os.environ.get("SDINS_RESULTS", "results"))
    r = run_soak(SECONDS, rate_hz=1000.0, out_dir=out)
    print(r.markdown())
    assert r.frames_sent > 0.99 * SECONDS * 3000, f"emulator sent only {r.frames_sent} frames"
    assert r.frames_received == r.frames_sent, f"lost {r.frames_sent - r.frames_received} frames"
    assert r.frames_rejected == 0 and r.send_failed == 0 and r.reader_errors == 0
    assert abs(r.epochs - SECONDS) <= 1, f"{r.epochs} epochs in {SECONDS} s"
    assert r.rss_growth_mib < MAX_GROWTH_MIB, f"resident memory grew {r.rss_growth_mib:.2f} MiB after warm-up"
    w = [x for x in r.windows() if x["from_s"] >= r.warmup_s] or r.windows()[1:]
    first, last = w[0], w[-1]
    # Flat: the last window's median within 2x (or 0.5 ms) of the first's, its p99 within 2x (or 2 ms).
    # Bars generous for a 2-core machine whose other core runs the test's own threads.
    assert last["p50_ms"] <= max(2 * first["p50_ms"], first["p50_ms"] + 0.5), (first, last)
    assert last["p99_ms"] <= max(2 * first["p99_ms"], first["p99_ms"] + 2.0), (first, last)
    lat = np.array(r.latency_ms)
    slope_ms_per_h = np.polyfit(lat[:, 0], lat[:, 1], 1)[0] * 3600
    assert abs(slope_ms_per_h) * SECONDS / 3600 < 0.5, f"latency trend {slope_ms_per_h:+.3f} ms/h"
