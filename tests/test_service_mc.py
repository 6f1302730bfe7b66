"""Monte Carlo acceptance of the service (``-m slow``; CI runs them after ``make test``).

End to end: emulator -> bus -> service, scored against the emulator's truth channel.
"""

from __future__ import annotations

import numpy as np
import pytest

from sdins.emulator.scenario import Faults, load_scenario
from sdins.tools.harness import run_scenario

pytestmark = pytest.mark.slow


def _mc(scenario, seeds, duration, via="direct"):  # type: ignore[no-untyped-def]
    errs, sig = [], None
    for s in seeds:
        r = run_scenario(scenario, s, duration, via=via)
        e = r.errors()
        assert e.shape[0] >= duration - 1
        errs.append(e[: int(duration)])
        sig = r.sigmas()[: int(duration)]
    e = np.array(errs)
    return np.sqrt(np.nanmean(e**2, axis=0)), sig


@pytest.mark.parametrize("name", ["baseline", "large-tilt"])
def test_paper_mode_end_to_end_on_the_virtual_bus_rms_within_15_percent_of_sigma(name: str) -> None:
    # 300 runs over the virtual bus at a 10 Hz IMU (the bus's cost per frame keeps 100 Hz out of a test):
    # the RMS of 300 runs has a 4 % sampling error, so 15 % is about 4 of them. (Two disjoint sets of 150
    # runs gave gamma 1.20 and 1.03 at 60 s: 150 runs are too few for a 15 % test.)
    sc = load_scenario(name).replace(rate_hz=10.0, truth_rate_hz=10.0, accum_rate_hz=10.0)
    rms, sig = _mc(sc, range(1000, 1300), 121.0, via="virtual")
    for t in (30, 60, 120):
        ratio = rms[t - 1, 1:] / sig[t - 1, 1:]
        assert np.all(np.abs(ratio - 1) <= 0.15), f"{name} at {t} s: RMS/sigma (beta, gamma) = {ratio}"


@pytest.fixture(scope="module")
def paper_rms_60() -> np.ndarray:
    rms, _ = _mc(load_scenario("baseline"), range(2000, 2060), 61.0)
    return rms[59, 1:]


def test_pad_mode_rms_at_60_s_at_most_1_2_times_paper_mode(paper_rms_60: np.ndarray) -> None:
    # rocking 0.1 deg at 0.25 Hz (both horizontal axes, twist 0.02 deg), the paper's translational sway,
    # 100 Hz, no accelerometer bias; 60 seeds, the same as the paper-mode reference
    rms, _ = _mc(load_scenario("pad-default"), range(2000, 2060), 61.0)
    ratio = rms[59, 1:] / paper_rms_60
    assert np.all(ratio <= 1.2), f"pad / paper RMS at 60 s = {ratio}"


def test_ten_percent_frame_loss_rms_at_most_1_2_times_loss_free(paper_rms_60: np.ndarray) -> None:
    rms, _ = _mc(load_scenario("baseline").replace(faults=Faults(drop_rate=0.1)), range(2000, 2060), 61.0)
    ratio = rms[59, 1:] / paper_rms_60
    assert np.all(ratio <= 1.2), f"lossy / loss-free RMS at 60 s = {ratio}"
