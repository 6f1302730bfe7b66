"""A recorded IMU played back (``sdins emulate --samples``, :mod:`sdins.emulator.recorded`): the file
layouts, the increments cut at the profile's rate, refused files, and the BROAD trials (tests/data/broad,
CC BY 4.0) played through a serial and a CAN profile into the service, levelled against the optical
reference."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_real_data import CONSUMER, TRIALS, _angle_deg, load, reference_up
from timing import wall_s

from sdins.emulator.recorded import RecordedImu, load_samples
from sdins.protocol.feeds.load import load_feed_profile
from sdins.protocol.units import ARCSEC_TO_RAD
from sdins.tools.cli import main

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "sdins.tools.cli"]
DATA = ROOT / "tests" / "data" / "broad"
BAR_DEG = 0.3  # the issue's: within 0.3 deg of the optical reference
BETWEEN_DEG = 0.01  # the issue's: the two profiles level the same within 0.01 deg


def _write_npz(path: Path, t: np.ndarray, gyro: np.ndarray, accel: np.ndarray) -> Path:
    np.savez(path, t_s=t, imu_gyr=gyro, imu_acc=accel)
    return path


def test_a_recording_is_cut_at_any_rate_with_every_increment_kept(tmp_path: Path) -> None:
    """Samples at 285.714 Hz with uneven spacing (+-20 %), played at 500 and 100 Hz: each increment is
    the integral of the piecewise-constant rates over the profile's sample (checked against the
    integral written out sample by sample), the sums over the whole run are the recording's own to
    rounding (1e-12 relative: float sums), and the mount turns sensor axes into body axes."""
    rng = np.random.default_rng(4)
    n, fs = 2000, 285.714
    t = np.cumsum(rng.uniform(0.8, 1.2, n) / fs)
    gyro = rng.normal(0.0, 0.01, (n, 3))
    accel = np.array([0.1, -0.2, 9.8]) + rng.normal(0.0, 0.05, (n, 3))
    rec = load_samples(_write_npz(tmp_path / "r.npz", t, gyro, accel))
    start = t[0] - np.mean(np.diff(t))  # the first sample's interval is the mean one
    assert rec.t_s[0] == pytest.approx(t[0] - start, rel=1e-12)
    dt = np.diff(np.concatenate([[start], t]))
    mount = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # body x = sensor z

    def integral(rates: np.ndarray, a: float, b: float) -> np.ndarray:  # the rates held over each interval
        lo, hi = np.concatenate([[start], t[:-1]]), t
        overlap = np.clip(np.minimum(hi, b + start) - np.maximum(lo, a + start), 0.0, None)
        return (rates * overlap[:, None]).sum(axis=0)

    for rate in (500.0, 100.0):
        imu = RecordedImu(rec, 1.0 / rate, mount, np.random.default_rng(0))
        assert imu.n_samples == math.floor(rec.duration_s * rate)
        s = imu.generate(imu.n_samples)
        T = 1.0 / rate
        for j in (0, 1, 37, imu.n_samples - 1):
            np.testing.assert_allclose(mount.T @ s.dtheta_rad[j], integral(gyro, j * T, (j + 1) * T), atol=1e-15)
            np.testing.assert_allclose(mount.T @ s.dv_mps[j], integral(accel, j * T, (j + 1) * T), rtol=1e-12)
        end = imu.n_samples * T
        np.testing.assert_allclose(mount.T @ s.dv_mps.sum(axis=0), integral(accel, 0.0, end), rtol=1e-12)
        assert np.all(np.isnan(s.truth_angles_rad)), "a recording has no truth"
        with pytest.raises(ValueError, match="holds"):
            imu.generate(1)
    np.testing.assert_allclose((gyro * dt[:, None]).sum(axis=0), rec.gyro_rad_s.T @ np.diff(np.r_[0.0, rec.t_s]))


def test_a_csv_recording_reads_as_the_npz(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    t = np.arange(1, 101) / 200.0
    gyro, accel = rng.normal(0, 0.01, (100, 3)), rng.normal(0, 1.0, (100, 3))
    csv = tmp_path / "r.csv"
    np.savetxt(csv, np.column_stack([t, gyro, accel]), delimiter=",", fmt="%.17g",
               header="t_s,gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z", comments="")  # fmt: skip
    a, b = load_samples(csv), load_samples(_write_npz(tmp_path / "r.npz", t, gyro, accel))
    np.testing.assert_array_equal(a.t_s, b.t_s)
    np.testing.assert_array_equal(a.gyro_rad_s, b.gyro_rad_s)
    assert a.rate_hz == pytest.approx(200.0, rel=1e-12)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"t_s": None}, "expected arrays imu_gyr, imu_acc and t_s or sampling_rate"),
        ({"imu_gyr": np.zeros((10, 2))}, "expected t \\(M,\\), gyro and accel \\(M, 3\\)"),
        ({"t_s": np.r_[np.arange(1, 6), np.arange(5, 10)] / 100.0}, "the times must increase, sample 5"),
        ({"imu_acc": np.r_[np.zeros((3, 3)), [[0.0, np.nan, 0.0]], np.zeros((6, 3))]}, "sample 3: accel"),
        ({"imu_gyr": np.full((10, 3), 573.0)}, "beyond 100 \\(SI: rad/s"),  # (deg/s given as rad/s)
    ],
)
def test_a_bad_recording_is_refused_naming_what(tmp_path: Path, change: dict[str, Any], message: str) -> None:
    arrays: dict[str, Any] = {
        "t_s": np.arange(1, 11) / 100.0,
        "imu_gyr": np.zeros((10, 3)),
        "imu_acc": np.zeros((10, 3)),
    }
    arrays.update(change)
    path = tmp_path / "bad.npz"
    np.savez(path, **{k: v for k, v in arrays.items() if v is not None})
    with pytest.raises(ValueError, match=message):
        load_samples(path)
    (tmp_path / "bad.csv").write_text("time,gx\n1,2\n")
    with pytest.raises(ValueError, match="expected the header t_s,gyro_x"):
        load_samples(tmp_path / "bad.csv")


def _level_up(jsonl: Path, feed: str) -> tuple[np.ndarray, dict[str, Any]]:
    """The final level of a run's JSON lines as the up direction in the profile's sensor axes."""
    epochs = [e for e in map(json.loads, jsonl.read_text().splitlines()) if "epoch" in e]
    beta, gamma = (epochs[-1]["est_arcsec"][a] * ARCSEC_TO_RAD for a in ("beta", "gamma"))
    up_b = np.array([math.sqrt(1.0 - beta**2 - gamma**2), -gamma, beta])
    return load_feed_profile(feed).mount.T @ up_b, epochs[-1]


@pytest.mark.slow
@pytest.mark.parametrize("name", TRIALS)
def test_broad_played_through_stim300_and_j1939_levels_the_same(name: str, tmp_path: Path) -> None:
    """A BROAD trial's rest (285.714 Hz, a consumer IMU) played by ``sdins emulate --samples``: through
    ``stim300`` at 500 Hz across processes over the serial pty (paced, ``--speed 4``), and through
    ``j1939`` at its 100 Hz (``--fast`` onto a virtual bus, recorded, replayed); ``sdins filter`` told
    the consumer grade (``--config``) levels both within 0.3 deg of the optical reference and within
    0.01 deg of each other, every sample processed. (Both profiles mount the sensor's z up, as the
    BROAD sensor lay.)"""
    src = DATA / f"{name}_rest.npz"
    ref = reference_up(load(name))
    n_rec = load_samples(src)
    cfg = CONSUMER  # examples/consumer.toml, as docs/feeds.md's example gives it
    # stim300 over the pty, paced
    link, stim = tmp_path / "imu", tmp_path / "stim.jsonl"
    emu = subprocess.Popen(
        [*CLI, "emulate", "--bus", f"serial-pty:{link}", "--feed", "stim300", "--rate", "500", "--samples", str(src),
         "--speed", "4", "--peer-timeout", "1", "--quiet"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert emu.stdout is not None
        line = emu.stdout.readline()
        assert line.startswith("pty: "), line
        filt = subprocess.run(
            [*CLI, "filter", "--bus", f"serial:{link}", "--feed", "stim300", "--rate", "500", "--config", str(cfg),
             "--out", str(stim), "--idle-exit", "2", "--quiet"],
            cwd=ROOT, capture_output=True, text=True, timeout=wall_s(60.0),
        )  # fmt: skip
        e_out, e_err = emu.communicate(timeout=wall_s(30.0))
    finally:
        if emu.poll() is None:
            emu.kill()
            emu.wait()
    assert emu.returncode == 0, e_err
    n_stim = math.floor(n_rec.duration_s * 500.0 + 1e-9)
    assert f"emulated {n_stim} samples, sent {n_stim} datagrams" in e_out, e_out
    assert f"datagrams {n_stim}, samples {n_stim}" in filt.stdout, filt.stdout + filt.stderr
    # j1939, recorded and replayed
    blf, j = tmp_path / "j.blf", tmp_path / "j.jsonl"
    assert main(["emulate", "--bus", f"virtual:{name}", "--feed", "j1939", "--samples", str(src), "--fast",
                 "--record", str(blf), "--quiet"]) == 0  # fmt: skip
    assert main(["filter", "--replay", str(blf), "--feed", "j1939", "--config", str(cfg), "--out", str(j),
                 "--quiet"]) == 0  # fmt: skip
    up_s, last_s = _level_up(stim, "stim300")
    up_j, last_j = _level_up(j, "j1939")
    assert last_j["feed"]["samples"].get("lost", 0) == 0 and last_s["feed"]["samples"].get("lost", 0) == 0
    err = {"stim300": _angle_deg(up_s, ref), "j1939": _angle_deg(up_j, ref), "between": _angle_deg(up_s, up_j)}
    print(f"{name}: level vs the optical reference, deg: " + ", ".join(f"{k} {v:.4f}" for k, v in err.items()))
    assert err["stim300"] < BAR_DEG and err["j1939"] < BAR_DEG, err
    assert err["between"] < BETWEEN_DEG, err
