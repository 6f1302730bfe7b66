"""A feed profile's frames and a serial profile's datagrams from the emulator's samples (the IMUs a
user plugs in, as :mod:`sdins.protocol.feeds` and :mod:`sdins.protocol.serial` speak them), with the
contract's truth frames beside them as the native builder sends them."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdins.protocol.codec import Codec, MessageCodec
from sdins.protocol.contract import (
    TRUTH_SAMPLE_MODULO,
)
from sdins.protocol.feeds import FeedEncoder, FeedProfile
from sdins.protocol.units import RAD_S_TO_MERU, RAD_TO_ARCSEC

from .imu import ImuSamples
from .scenario import Scenario
from .wire import FaultLog, Frame


class FeedFrameBuilder:
    """Encodes samples into a feed profile's frames (:mod:`sdins.protocol.feeds`), with the truth side
    channel of the contract as the native builder sends it.

    The IMU's body-axis samples go to the sensor's axes through ``mount.T`` (``body = mount @ sensor``);
    rate feeds get the mean rate over the sample (increment / T), increment feeds the increment.

    Parameters
    ----------
    scenario : Scenario
    codec : Codec
    profile : FeedProfile
    mount : ndarray, shape (3, 3), optional
        The profile's by default.
    """

    def __init__(
        self,
        scenario: Scenario,
        codec: Codec,
        profile: FeedProfile,
        mount: NDArray[np.floating[Any]] | None = None,
        source: int | None = None,
    ) -> None:
        self.sc = scenario
        self.profile = profile
        self.encoder = FeedEncoder(profile, source)
        self.mount = np.array(profile.mount if mount is None else mount, dtype=float)
        self.truth = codec["EMU_Truth"]
        self.truth_az = codec["EMU_TruthAzimuth"]
        self.truth_drift = codec["EMU_TruthDrift"]
        self.log = FaultLog()

    def build(self, s: ImuSamples) -> list[Frame]:
        T = self.sc.period_s
        to_sensor = self.mount.T
        gyro = s.dtheta_rad @ to_sensor.T  # each row: mount.T @ dtheta_b
        accel = s.dv_mps @ to_sensor.T
        if self.profile.gyro.quantity == "rate":
            gyro = gyro / T
        if self.profile.accel.quantity == "rate":
            accel = accel / T
        frames: list[Frame] = []
        every = self.sc.truth_every
        for j in range(s.k.size):
            k = int(s.k[j])
            if (k + 1) % every == 0 and np.isfinite(s.truth_angles_rad[j, 0]):  # (a recording has no truth)
                frames += truth_frames(self.truth, self.truth_az, self.truth_drift, s, j)
            for fid, data, ext in self.encoder.frames(k, float(s.t_end_s[j]), gyro[j], accel[j]):
                frames.append(Frame(k, fid, data, True, ext))
        return frames


def truth_frames(
    truth: MessageCodec, truth_az: MessageCodec, truth_drift: MessageCodec, s: ImuSamples, j: int
) -> list[Frame]:
    """The contract's truth side channel for sample ``j`` of ``s`` (``EMU_Truth``, ``EMU_TruthAzimuth``,
    ``EMU_TruthDrift``; never faulted): a feed's frames carry it beside the IMU's on a CAN bus, a
    serial feed's in-process runs for scoring (a serial line has none)."""
    k = int(s.k[j])
    ang = s.truth_angles_rad[j] * RAD_TO_ARCSEC
    drift = s.truth_drift_rad_s[j] * RAD_S_TO_MERU
    ts = k % TRUTH_SAMPLE_MODULO
    return [
        Frame(
            k,
            truth.frame_id,
            truth.encode({"TRUE_BETA": ang[1], "TRUE_GAMMA": ang[2], "TruthSample": ts}, saturate=True),
            False,
        ),
        Frame(k, truth_az.frame_id, truth_az.encode({"TRUE_ALPHA": ang[0], "TruthSample": ts}, saturate=True), False),
        Frame(
            k,
            truth_drift.frame_id,
            truth_drift.encode(
                {"TRUE_DX": drift[0], "TRUE_DY": drift[1], "TRUE_DZ": drift[2], "TruthSample": ts}, saturate=True
            ),
            False,
        ),
    ]


class SerialDatagramBuilder:
    """Encodes samples into a serial profile's datagrams (:mod:`sdins.protocol.serial`), one per sample
    (a :class:`~.wire.Frame` whose ``data`` is the datagram), and the truth side channel's CAN frames
    (``imu`` False) for a run in one process to score; the emulator never puts those on a serial line.

    Parameters
    ----------
    scenario : Scenario
    profile : SerialProfile
    mount : ndarray, shape (3, 3), optional
        ``body = mount @ sensor``; the profile's by default.
    """

    def __init__(
        self, scenario: Scenario, codec: Codec, profile: Any, mount: NDArray[np.floating[Any]] | None = None
    ) -> None:
        from sdins.protocol.serial.encode import SerialEncoder

        self.sc = scenario
        self.profile = profile
        self.encoder = SerialEncoder(profile)
        self.mount = np.array(profile.mount if mount is None else mount, dtype=float)
        self.truth, self.truth_az, self.truth_drift = (
            codec["EMU_Truth"],
            codec["EMU_TruthAzimuth"],
            codec["EMU_TruthDrift"],
        )
        self.log = FaultLog()
        self._held: dict[tuple[str, int], float] = {}  # a stuck axis's last value

    def build(self, s: ImuSamples) -> list[Frame]:
        T = self.sc.period_s
        to_sensor = self.mount.T
        gyro = s.dtheta_rad @ to_sensor.T  # each row: mount.T @ dtheta_b
        accel = s.dv_mps @ to_sensor.T
        if self.profile.gyro.quantity == "rate":
            gyro = gyro / T
        if self.profile.accel.quantity == "rate":
            accel = accel / T
        frames: list[Frame] = []
        every = self.sc.truth_every
        T = self.sc.period_s
        if self.sc.faults.stuck:
            for j in range(s.k.size):
                gyro[j], accel[j] = self._stuck(int(s.k[j]), gyro[j], accel[j])
        t = s.k * T
        invalid = np.zeros(s.k.size, dtype=bool)
        for w in self.sc.faults.status_invalid:
            invalid |= (w.at_s <= t) & (t < w.at_s + w.duration_s)
        self.log.status_invalid += int(np.count_nonzero(invalid))
        self.log.unreadable.update(int(k) for k in s.k[invalid])
        datagrams = self.encoder.datagrams(gyro, accel, invalid=invalid)  # (the chunk's at once)
        for j in range(s.k.size):
            k = int(s.k[j])
            if (k + 1) % every == 0 and np.isfinite(s.truth_angles_rad[j, 0]):  # (in-process scoring; not on the line)
                frames += truth_frames(self.truth, self.truth_az, self.truth_drift, s, j)
            frames.append(Frame(k, 0, datagrams[j]))
        return frames

    def _stuck(
        self, k: int, gyro: NDArray[np.floating[Any]], accel: NDArray[np.floating[Any]]
    ) -> tuple[NDArray[np.floating[Any]], NDArray[np.floating[Any]]]:
        """A stuck axis repeats its last value inside its window (``--stuck DTH_X:AT:DUR``)."""
        T, out = self.sc.period_s, {"DTH": gyro.copy(), "DV": accel.copy()}
        for st in self.sc.faults.stuck:
            kind, axis = st.axis.split("_")
            i = "XYZ".index(axis)
            if st.at_s <= k * T < st.at_s + st.duration_s and (kind, i) in self._held:
                out[kind][i] = self._held[(kind, i)]
                self.log.stuck_samples += 1
            else:
                self._held[(kind, i)] = out[kind][i]
        return out["DTH"], out["DV"]
