"""Monte Carlo of every shipped feed profile and a user's own, end to end (emulator -> feed frames ->
service), at each profile's resolution and grade (``-m slow``; CI runs it after ``make test``).

The emulated IMU's gyro drift, angle and velocity random walks are drawn at the profile's ``[grade]``,
its readings rounded to the profile's counts, the frames timed with a 2 ms arrival jitter; the filter is
told the same grade (:func:`feed_filter_config`) and adds the feed's resolution itself. The bar is the
issue's: RMS(error / sigma) of beta and gamma within 0.7-1.35 at 60 and 120 s. With 40 runs the RMS
has a sampling error of about 11 %, so the bar is 2.7 of those below 1 and 3.2 above.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from acme_imu import USER_DBC, USER_PROFILE

from sdins.emulator.scenario import load_scenario
from sdins.filter_service.feed import FeedSetup, feed_filter_config
from sdins.protocol.feeds import SHIPPED, load_profile
from sdins.tools.harness import run_scenario

pytestmark = pytest.mark.slow
RUNS = 40
BAR = (0.7, 1.35)
SCENARIO = "pad-default"  # the swaying, rocking pad


def _mc(path: str | Path) -> dict[int, np.ndarray]:
    p = load_profile(path)
    sc = load_scenario(SCENARIO)
    g = p.grade
    imu = dataclasses.replace(sc.imu, gyro_drift_sigma_meru=g.get("sigma_drift_meru", 0.0),
                              gyro_arw_deg_rt_h=g.get("gyro_arw_deg_rt_h", 0.0),
                              accel_vrw_mps_rt_h=g.get("accel_vrw_mps_rt_h", 0.0))  # fmt: skip
    sc = dataclasses.replace(sc, rate_hz=1.0 / p.period_s, imu=imu)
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


def test_user_profile_monte_carlo_is_consistent(tmp_path: Path) -> None:
    (tmp_path / "acme.dbc").write_text(USER_DBC)
    (tmp_path / "acme.toml").write_text(USER_PROFILE)
    _check("acme (user)", _mc(tmp_path / "acme.toml"))
