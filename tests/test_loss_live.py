"""Honest under loss across processes (``make test-slow``): the emulator loses 1 % of its frames (and a
0.3 s burst) on a real link, the service bridges them live, and its recording of what it received
replays to the same figures: the same samples bridged, the same gaps, the same level and sigma.

- j1939 over the pty SLCAN link at 1x (a feed timed on arrival needs real time): 40 s;
- stim300 over a serial pty at 6x: 30 epochs.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from timing import wall_s

from sdins.tools.cli import main

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "sdins.tools.cli"]
BOUND_SIGMA = 3.5


def _epochs(path: Path) -> list[dict[str, Any]]:
    return [e for e in map(json.loads, path.read_text().splitlines()) if "epoch" in e]


def _same_figures(live: list[dict[str, Any]], again: list[dict[str, Any]]) -> None:
    """The replay of what the live service received says what the live service said."""
    assert [e["sample_index"] for e in again] == [e["sample_index"] for e in live]
    for a, b in zip(again, live, strict=True):
        sa, sb = a["feed"]["samples"], b["feed"]["samples"]
        assert {k: sa.get(k) for k in ("bridged", "gaps", "lost", "imputed")} == {
            k: sb.get(k) for k in ("bridged", "gaps", "lost", "imputed")
        }, a["epoch"]
        for axis in ("beta", "gamma"):
            assert a["est_arcsec"][axis] == pytest.approx(b["est_arcsec"][axis], rel=1e-9, abs=1e-9), a["epoch"]
            assert a["sigma_arcsec"][axis] == pytest.approx(b["sigma_arcsec"][axis], rel=1e-9), a["epoch"]


def _live(emulate: list[str], filt: list[str], tmp: Path, wait_s: float) -> tuple[list[dict[str, Any]], Path]:
    """``sdins emulate EMULATE`` and, on the link it names, ``sdins filter FILT`` recording what it
    received: the filter's epochs and its recording (both processes end, however the test does)."""
    emu = subprocess.Popen([*CLI, "emulate", *emulate, "--quiet"], cwd=ROOT, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)  # fmt: skip
    live = tmp / "live.jsonl"
    rec = tmp / ("live.sdser" if any(a.startswith("serial") for a in emulate) else "in.log")
    try:
        assert emu.stdout is not None
        line = emu.stdout.readline()
        assert line.startswith("pty: "), line
        args = [a.replace("{pty}", line.split()[1]) for a in filt]
        done = subprocess.run([*CLI, "filter", *args, "--out", str(live), "--record-input", str(rec), "--quiet"],
                              cwd=ROOT, capture_output=True, text=True, timeout=wall_s(wait_s))  # fmt: skip
        assert done.returncode == 0, done.stderr
        emu.communicate(timeout=wall_s(30.0))
    finally:
        if emu.poll() is None:
            emu.kill()
            emu.wait()
    return _epochs(live), rec


def test_j1939_at_1_percent_loss_live_over_the_pty_is_its_replay(tmp_path: Path) -> None:
    emulate = ["--bus", "pty", "--feed", "j1939", "--scenario", "pad-default", "--seed", "8", "--duration", "40",
               "--speed", "1", "--drop", "0.01", "--burst", "25:0.3"]  # fmt: skip
    epochs, rec = _live(emulate, ["--bus", "slcan:{pty}", "--feed", "j1939"], tmp_path, 90.0)
    # (on a loaded host an incomplete reading read in a clump right after the one before is taken for a
    # duplicate: #21's limit, the same on main; then the stream is a sample short of its 40th epoch)
    assert len(epochs) in (39, 40), len(epochs)
    last = epochs[-1]
    samples = last["feed"]["samples"]
    assert samples["bridged"] > 30 and samples["gaps"]["10-99"] == 1, samples  # (the burst: 30 samples)
    for axis in ("beta", "gamma"):
        err = last["est_arcsec"][axis] - last["truth_arcsec"][axis]
        assert abs(err) < BOUND_SIGMA * last["sigma_arcsec"][axis], (axis, err, last["sigma_arcsec"][axis])
    again = tmp_path / "again.jsonl"
    assert main(["filter", "--replay", str(rec), "--feed", "j1939", "--out", str(again), "--quiet"]) == 0
    _same_figures(epochs, _epochs(again))


def test_stim300_at_1_percent_loss_live_over_a_serial_pty_is_its_replay(tmp_path: Path) -> None:
    link = tmp_path / "imu"
    emulate = ["--bus", f"serial-pty:{link}", "--feed", "stim300", "--rate", "250", "--scenario", "pad-default",
               "--seed", "8", "--duration", "600", "--speed", "6", "--peer-timeout", "1", "--drop", "0.01",
               "--burst", "12:0.3"]  # fmt: skip
    filt = ["--bus", f"serial:{link}", "--feed", "stim300", "--rate", "250", "--epochs", "30"]
    epochs, rec = _live(emulate, filt, tmp_path, 60.0)
    assert len(epochs) == 30
    samples = epochs[-1]["feed"]["samples"]
    assert samples["bridged"] == samples["lost"] > 75 and samples["gaps"]["10-99"] == 1, samples  # (75: the burst)
    again = tmp_path / "again.jsonl"
    argv = ["filter", "--replay", str(rec), "--feed", "stim300", "--rate", "250", "--out", str(again), "--epochs", "30"]
    assert main([*argv, "--quiet"]) == 0
    _same_figures(epochs, _epochs(again))
