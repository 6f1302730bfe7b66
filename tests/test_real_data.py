"""Real sensor data: the rest phase of two BROAD trials (tests/data/broad, CC BY 4.0), carried as
frames of the shipped ``xsens-mti-rates`` profile at the recording's 285.714 Hz, levelled by the service
and compared with the optical reference, beside the plain accelerometer average and VQF (a well-known
orientation filter, a test-only dependency) on the same samples."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import can
import numpy as np
import pytest

from sdins.filter_service.config import ServiceConfig
from sdins.filter_service.feed_setup import FeedSetup, feed_filter_config
from sdins.filter_service.service import ErectionService
from sdins.protocol.feeds import FeedEncoder, load_profile

DATA = Path(__file__).parent / "data" / "broad"
TRIALS = ("03_undisturbed_slow_rotation_C", "10_undisturbed_slow_translation_A")
# the consumer IMU's grade and the table it lies on (the README of tests/data/broad)
CONSUMER = Path(__file__).parents[1] / "examples" / "consumer.toml"  # (the shipped example is the grade)
CONFIG = tomllib.loads(CONSUMER.read_text(encoding="utf-8"))["erection"]
BAR_DEG = 0.3  # the bar: the reference itself is good to about 0.1 deg
REFERENCE_S = 1.0  # the reference is the mean of the last second of the rest


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def reference_up(d: dict[str, np.ndarray]) -> np.ndarray:
    """The optical reference's up (ENU z) in the sensor's axes, over the last second of the rest."""
    n = round(REFERENCE_S * float(d["sampling_rate"]))
    q = d["opt_quat"][-n:]
    q = q[np.all(np.isfinite(q), axis=1)]
    ups = np.array([_quat_to_mat(qi).T @ np.array([0.0, 0.0, 1.0]) for qi in q])
    return ups.mean(axis=0) / np.linalg.norm(ups.mean(axis=0))


def service_up(d: dict[str, np.ndarray]) -> tuple[np.ndarray, ErectionService, list]:
    """The service's level at the end of the rest: the frames of the ``xsens-mti-rates`` profile."""
    fs = float(d["sampling_rate"])
    profile = dataclasses.replace(load_profile("xsens-mti-rates"), period_s=1.0 / fs)  # the configured rate
    enc = FeedEncoder(profile)
    setup = FeedSetup(profile)
    service = ErectionService(feed_filter_config(profile, CONFIG), ServiceConfig(), feed=setup)
    epochs = []
    gyr, acc = d["imu_gyr"].astype(float), d["imu_acc"].astype(float)
    for k in range(gyr.shape[0]):
        t = (k + 1) / fs
        for fid, data, ext in enc.frames(k, t, gyr[k], acc[k]):
            epochs += service.handle(can.Message(arbitration_id=fid, data=data, is_extended_id=ext, timestamp=t))
    epochs += service.finish()
    beta, gamma = epochs[-1].est_body_rad[1], epochs[-1].est_body_rad[2]
    up_b = np.array([math.sqrt(1.0 - beta**2 - gamma**2), -gamma, beta])
    return setup.profile.mount.T @ up_b, service, epochs


def vqf_up(d: dict[str, np.ndarray]) -> np.ndarray:
    from vqf import VQF

    fs = float(d["sampling_rate"])
    out = VQF(1.0 / fs).updateBatch(
        np.ascontiguousarray(d["imu_gyr"], dtype=float), np.ascontiguousarray(d["imu_acc"], dtype=float)
    )
    return _quat_to_mat(out["quat6D"][-1]).T @ np.array([0.0, 0.0, 1.0])


def load(name: str) -> dict[str, np.ndarray]:
    with np.load(DATA / f"{name}_rest.npz") as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("name", TRIALS)
def test_real_trial_levels_within_bar_of_the_optical_reference(name: str) -> None:
    d = load(name)
    ref = reference_up(d)
    ours, service, epochs = service_up(d)
    mean_acc = d["imu_acc"].astype(float).mean(axis=0)
    err = {"sdins": _angle_deg(ours, ref), "accel mean": _angle_deg(mean_acc, ref), "vqf": _angle_deg(vqf_up(d), ref)}
    print(f"{name}: level error vs optical reference, deg: " + ", ".join(f"{k} {v:.3f}" for k, v in err.items()))
    assert err["sdins"] < BAR_DEG, err
    # the run was a real one: every sample through, the epochs on time at 285.714 Hz, no fault
    n = d["imu_gyr"].shape[0]
    assert service.front is not None and service.front.decoder.counts["samples"] == n
    assert epochs[-1].t_s == float(len(epochs)), "epochs close on time (t_s exact)"
    assert epochs[-1].feed is not None and epochs[-1].feed["heading"] == "unknown"  # consumer gyro: no gyrocompass
    assert not epochs[-1].faults, epochs[-1].faults
