"""A serial HIL run ends as it should and is scored (``make test-slow``): each shipped serial profile,
emulated over a serial pty for 40 s (at 4x) with its truth beside the line (``--truth udp:PORT``) and
read by ``sdins filter --truth``: both ends status 0, every sample processed, ``ended: end_of_stream``,
and every epoch after the coarse window scored against the side channel's truth, within 3.5 sigma. A
recorded IMU played back (``--samples``, no truth) ends on the quiet line: ``--idle-exit``, status 0."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from timing import wall_s

from sdins.filter_service.monitor import free_port

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "sdins.tools.cli"]
BROAD_03 = ROOT / "tests" / "data" / "broad" / "03_undisturbed_slow_rotation_C_rest.npz"
RATES = {"stim300": 250, "stim300-integrated": 250, "kvh-1750": 250, "xsens-xbus": 100}
COARSE_S = 10  # the coarse window: the fine filter's epochs are scored from there
BOUND_SIGMA = 3.5


def _run(emulate: list[str], filt: list[str], tmp: Path) -> tuple[subprocess.CompletedProcess[str], str, int]:
    """The emulator and the filter on one serial pty; the filter's result, the emulator's stdout and status."""
    link = tmp / "imu"
    emu = subprocess.Popen([*CLI, "emulate", "--bus", f"serial-pty:{link}", *emulate, "--quiet"], cwd=ROOT,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert emu.stdout is not None
        line = emu.stdout.readline()
        assert line.startswith("pty: "), line
        done = subprocess.run([*CLI, "filter", "--bus", f"serial:{link}", *filt, "--quiet"], cwd=ROOT,
                              capture_output=True, text=True, timeout=wall_s(120.0))  # fmt: skip
        out, _ = emu.communicate(timeout=wall_s(30.0))
    finally:
        if emu.poll() is None:
            emu.kill()
            emu.communicate()
    return done, out, emu.returncode


def _epochs(path: Path) -> list[dict[str, Any]]:
    return [e for e in map(json.loads, path.read_text().splitlines()) if "epoch" in e]


@pytest.mark.parametrize("feed", RATES)
def test_a_serial_run_with_its_truth_beside_ends_clean_and_is_scored(feed: str, tmp_path: Path) -> None:
    port, rate = free_port(udp=True), str(RATES[feed])
    out = tmp_path / "f.jsonl"
    common = ["--feed", feed, "--rate", rate]
    emulate = [*common, "--scenario", "pad-default", "--seed", "9", "--duration", "40", "--speed", "4",
               "--truth", f"udp:{port}"]  # fmt: skip
    done, emu_out, emu_status = _run(emulate, [*common, "--truth", f"udp:{port}", "--out", str(out)], tmp_path)
    assert done.returncode == 0, done.stderr
    assert emu_status == 0, emu_out
    n = 40 * int(rate)
    assert f"ended: end_of_stream (complete: {n} samples sent, {n} processed)" in done.stdout, done.stdout
    epochs = _epochs(out)
    assert len(epochs) == 40
    for e in epochs[COARSE_S:]:
        assert e["truth_arcsec"] is not None and e["truth_lag_samples"] == 0, e["epoch"]
        for axis in ("beta", "gamma"):
            err = e["est_arcsec"][axis] - e["truth_arcsec"][axis]
            assert abs(err) < BOUND_SIGMA * e["sigma_arcsec"][axis], (feed, e["epoch"], axis, err)


@pytest.mark.parametrize("feed", RATES)
def test_a_recorded_imu_played_on_a_serial_line_ends_on_the_quiet_line(feed: str, tmp_path: Path) -> None:
    out = tmp_path / "f.jsonl"
    rate = RATES[feed]
    common = ["--feed", feed, "--rate", str(rate)]
    emulate = [*common, "--samples", str(BROAD_03), "--speed", "4"]
    done, emu_out, emu_status = _run(emulate, [*common, "--idle-exit", "2", "--out", str(out)], tmp_path)
    assert done.returncode == 0, done.stderr
    assert emu_status == 0, emu_out
    assert "ended: idle" in done.stdout, done.stdout
    samples = int(45.696 * rate)  # (the recording's 45.696 s at the profile's rate)
    assert f"samples {samples}," in done.stdout, done.stdout
    assert all(e["truth_arcsec"] is None for e in _epochs(out))  # (a recording has no truth)


def test_the_demo_of_a_serial_imu_writes_its_summary_and_plots_with_the_errors(tmp_path: Path) -> None:
    """``sdins demo --feed stim300`` (the emulator on a serial pty, its truth on a loopback UDP port):
    status 0, every epoch after the coarse window scored within 3.5 sigma, the summary's rows with the
    final errors the JSON gives, the timelines' PNG drawn (a PNG's signature; its pixels are not judged)."""
    out = tmp_path / "demo"
    done = subprocess.run(
        [*CLI, "demo", "--feed", "stim300", "--scenario", "pad-default", "--duration", "40", "--speed", "8",
         "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=wall_s(120.0),
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    epochs = _epochs(out / "demo.jsonl")
    assert len(epochs) == 40
    for e in epochs[COARSE_S:]:
        for axis in ("beta", "gamma"):
            err = e["est_arcsec"][axis] - e["truth_arcsec"][axis]
            assert abs(err) < BOUND_SIGMA * e["sigma_arcsec"][axis], (e["epoch"], axis, err)
    summary = (out / "summary.md").read_text(encoding="utf-8")
    assert "over a serial pty" in summary and "feed stim300" in summary, summary
    last = epochs[-1]
    for axis in ("beta", "gamma"):
        err = last["est_arcsec"][axis] - last["truth_arcsec"][axis]
        assert f"| {axis} |" in summary and f"| {err:+.2f} | {last['sigma_arcsec'][axis]:.2f} |" in summary, summary
    assert (out / "demo_timelines.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
