"""Monte Carlo of every shipped feed profile and a user's own, end to end (emulator -> feed frames ->
service), at each profile's resolution and grade (``-m slow``; CI runs it after ``make test``).

The emulated IMU's gyro drift, angle and velocity random walks are drawn at the profile's ``[grade]``,
its readings rounded to the profile's counts, the frames timed with a 2 ms arrival jitter; the filter is
told the same grade (:func:`feed_filter_config`) and adds the feed's resolution itself. The bar is the
issue's: RMS(error / sigma) of beta and gamma within 0.7-1.35 at 60 and 120 s. With 40 runs the RMS
has a sampling error of about 11 %, so the bar is 2.7 of those below 1 and 3.2 above.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from acme_imu import USER_DBC, USER_PROFILE
from timing import wait_until

from sdins.emulator.scenario import load_scenario
from sdins.filter_service.feed_setup import FeedSetup, feed_filter_config
from sdins.protocol.feeds import SHIPPED, load_profile
from sdins.protocol.feeds.load import load_feed_profile
from sdins.protocol.feeds.names import SERIAL_SHIPPED
from sdins.protocol.serial.profile import with_rate
from sdins.tools.bench_loss import graded
from sdins.tools.harness import run_scenario

pytestmark = pytest.mark.slow
RUNS = 40
BAR = (0.7, 1.35)
SCENARIO = "pad-default"  # the swaying, rocking pad
SERIAL_RATES = dict.fromkeys(SERIAL_SHIPPED, 250.0) | {"xsens-xbus": 100.0}  # Hz: a rate each profile allows
STALL_S = 0.1  # the service's host stopped across processes: 2x the arrival jitter, within bosch-mm7's 15 periods


def _mc(path: str | Path, rate_hz: float | None = None) -> dict[int, np.ndarray]:
    p = load_feed_profile(path)
    if rate_hz is not None:
        p = with_rate(p, rate_hz)
    sc = graded(load_scenario(SCENARIO), p)
    z: dict[int, list[np.ndarray]] = {60: [], 120: []}
    for seed in range(2000, 2000 + RUNS):
        r = run_scenario(sc, seed, 121, config=feed_filter_config(p), feed=FeedSetup(p), jitter_s=0.002)
        e, s = r.errors(), r.sigmas()
        for t in z:
            z[t].append(e[t - 1, 1:] / s[t - 1, 1:])
    return {t: np.sqrt(np.mean(np.array(v) ** 2, axis=0)) for t, v in z.items()}


def _check(name: str, rms: dict[int, np.ndarray]) -> None:
    print(f"{name}: RMS(error/sigma) beta, gamma at 60 s {rms[60].round(2)}, at 120 s {rms[120].round(2)}")
    for t, ratio in rms.items():
        assert np.all((ratio >= BAR[0]) & (ratio <= BAR[1])), f"{name} at {t} s: RMS/sigma (beta, gamma) = {ratio}"


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_profile_monte_carlo_is_consistent(name: str) -> None:
    _check(name, _mc(name))


@pytest.mark.parametrize(("name", "rate_hz"), SERIAL_RATES.items())
def test_shipped_serial_profile_monte_carlo_is_consistent(name: str, rate_hz: float) -> None:
    """The serial IMUs' datagrams through the service as the line's bytes, at a rate their profile
    allows (250 Hz: the bar is the filter's, not the decoder's speed)."""
    _check(f"{name} at {rate_hz:g} Hz", _mc(name, rate_hz))


def test_user_profile_monte_carlo_is_consistent(tmp_path: Path) -> None:
    (tmp_path / "acme.dbc").write_text(USER_DBC)
    (tmp_path / "acme.toml").write_text(USER_PROFILE)
    _check("acme (user)", _mc(tmp_path / "acme.toml"))


@pytest.mark.parametrize("name", ["bosch-mm7", "xsens-mti", "xsens-mti-rates", "acme"])
def test_every_other_profile_across_processes_over_the_pty_slcan_link(name: str, tmp_path: Path) -> None:
    """The pty run of ``test_feeds.py`` (j1939) for the other profiles and the user's: ``sdins emulate --bus
    pty --feed P`` -> SLCAN -> ``sdins filter --bus slcan:PTY --feed P``, every epoch and every sample.
    Feeds timed on arrival run in real time; those with a device time 4x faster.

    After the first epoch, the service's host stalls for ``STALL_S`` (the process stopped, as a busy machine or a
    USB adapter's latency can do): twice the profiles' 50 ms of arrival jitter, so a feed timed on arrival
    alone would take samples for lost; these have a device time or a counter and lose none."""
    import json
    import signal
    import subprocess
    import sys
    import time

    if name == "acme":
        (tmp_path / "acme.dbc").write_text(USER_DBC)
        (tmp_path / "acme.toml").write_text(USER_PROFILE)
        feed = str(tmp_path / "acme.toml")
    else:
        feed = name
    p = load_profile(feed)
    speed = "1" if p.time == "arrival" else "4"
    n = round(12 / p.period_s)
    root = Path(__file__).resolve().parents[1]
    cli = [sys.executable, "-m", "sdins.tools.cli"]
    args = ["emulate", "--bus", "pty", "--feed", feed, "--duration", "12", "--speed", speed, "--quiet"]
    emu = subprocess.Popen([*cli, *args], cwd=root, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = emu.stdout.readline() if emu.stdout else ""
        assert line.startswith("pty: "), line
        out = tmp_path / "f.jsonl"
        filt = subprocess.Popen(
            [*cli, "filter", "--bus", f"slcan:{line.split()[1]}", "--feed", feed, "--out", str(out), "--quiet"],
            cwd=root,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            # the first epoch is out: the stream is running
            wait_until(lambda: out.exists() and '"epoch"' in out.read_text(), f"the first epoch in {out}", 30.0)
            filt.send_signal(signal.SIGSTOP)
            time.sleep(STALL_S)  # the stall itself (the stimulus, not a synchronisation)
            filt.send_signal(signal.SIGCONT)
            filt_out, filt_err = filt.communicate(timeout=90)
        finally:
            if filt.poll() is None:
                filt.kill()
        emu.communicate(timeout=30)
    finally:
        if emu.poll() is None:
            emu.kill()
    assert filt.returncode == 0 and emu.returncode == 0, filt_err
    epochs = [e for e in map(json.loads, out.read_text().splitlines()) if "epoch" in e]
    assert [e["epoch"] for e in epochs] == list(range(1, 13))
    feed_info = epochs[-1]["feed"]
    assert feed_info["frames"]["samples"] == n and feed_info["frames"]["frames"] == n * len(p.messages), feed_info
    assert feed_info["samples"].get("lost", 0) == 0, feed_info
    assert f"{n} samples sent, {n} processed" in filt_out, filt_out
