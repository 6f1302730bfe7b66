"""An epoch's result and its two encodings: a JSON line (:meth:`EpochResult.to_json`) and the
``ERECT_*`` frames' signal values (:func:`erect_signals`; the service adds the alive counters)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import can
import numpy as np
from numpy.typing import NDArray

from sdins.protocol.codec import Codec
from sdins.protocol.contract import EPOCH_MODULO, EPOCH_TAG_MODULO, REJECTED_MAX, RX_COUNTER_MODULO, State
from sdins.protocol.e2e import E2ESender
from sdins.protocol.json_types import JsonObject
from sdins.protocol.secoc import OutputSigner
from sdins.protocol.units import MERU_TO_RAD_S, RAD_TO_ARCSEC

from .model import ALPHA, GAMMA, STATE_NAMES

FloatArray = NDArray[np.floating[Any]]
ANGLE_NAMES = STATE_NAMES[ALPHA : GAMMA + 1]  # ("alpha", "beta", "gamma")
FLOOR_ALPHA_MAX_ARCSEC = 167772.15  # ERECT_AzimuthState.FLOOR_ALPHA's largest value (a pole's infinite floor)


@dataclass
class EpochResult:
    """One epoch's output (what goes on the bus, into the JSON lines and into rerun)."""

    epoch: int
    t_s: float
    sample_index: int
    state: State
    updated: bool
    est_body_rad: FloatArray
    sigma_body_rad: FloatArray
    x: FloatArray
    sigma_x: FloatArray
    m: FloatArray
    innovation: FloatArray | None
    nis: float | None
    q_extra: FloatArray | None
    r_extra: FloatArray | None
    imputed_dv: int
    imputed_dtheta: int
    lost_samples: int
    frames: dict[str, int]
    faults: list[str]
    truth_rad: FloatArray | None = None
    truth_drift_rad_s: FloatArray | None = None
    truth_lag_samples: int = 0  # the truth seen is this many samples older than the epoch (a held body: exact)
    feed: dict[str, Any] | None = None  # a feed profile's stream: the profile, heading source, frame counts
    control: dict[str, Any] | None = None  # the control frames: authenticated or not, obeyed, refused by verdict
    sway: dict[str, Any] | None = None  # the adaptive filter: the sway identified (fn, tau, sigma_v, 1-sigma)
    azimuth_floor_rad: float = float("inf")  # the sigma the azimuth is heading to (gyrocompassing)
    azimuth_converged: bool = False
    heading_known: bool = True
    #: the receiver's counts at the close, for ERECT_Status and ERECT_Counters: (rejected, wrong CRC,
    #: wrong sequence, lost by the E2E counters)
    rx_counts: tuple[int, int, int, int] = (0, 0, 0, 0)

    def to_json(self) -> JsonObject:
        arcsec = angles_arcsec
        out: JsonObject = {
            "epoch": self.epoch,
            "t_s": self.t_s,
            "sample_index": self.sample_index,
            "state": self.state.name,
            "updated": self.updated,
            "est_arcsec": arcsec(self.est_body_rad),
            "sigma_arcsec": arcsec(self.sigma_body_rad),
            "truth_arcsec": arcsec(self.truth_rad),
            "truth_lag_samples": self.truth_lag_samples,
            "truth_drift_meru": None
            if self.truth_drift_rad_s is None
            else {n: float(d / MERU_TO_RAD_S) for n, d in zip(("dx", "dy", "dz"), self.truth_drift_rad_s, strict=True)},
            "m_mps": [float(self.m[0]), float(self.m[1])],
            "innovation_mps": None if self.innovation is None else [float(v) for v in self.innovation],
            "nis": self.nis,
            "q_extra": None if self.q_extra is None else [float(v) for v in self.q_extra],
            "r_extra": None if self.r_extra is None else [float(v) for v in self.r_extra],
            "frame1_x": [float(v) for v in self.x],
            "frame1_sigma": [float(v) for v in self.sigma_x],
            "imputed": {"dv": self.imputed_dv, "dtheta": self.imputed_dtheta, "lost_samples": self.lost_samples},
            "frames": self.frames,
            "faults": self.faults,
        }
        if self.feed is not None:
            out["feed"] = self.feed
        if self.control is not None:
            out["control"] = self.control
        out["azimuth"] = {
            "converged": self.azimuth_converged,
            "heading_known": self.heading_known,
            "sigma_arcsec": float(self.sigma_body_rad[0] * RAD_TO_ARCSEC),
            "floor_arcsec": (
                float(self.azimuth_floor_rad * RAD_TO_ARCSEC) if math.isfinite(self.azimuth_floor_rad) else None
            ),  # a pole: no floor
        }
        if self.sway is not None:
            out["sway"] = self.sway
        return out


def angles_arcsec(v: FloatArray | None) -> dict[str, float] | None:
    """The body's angles (alpha, beta, gamma) ``v``, rad, by name in arcsec (the JSON's); None for None."""
    if v is None:
        return None
    return {n: float(a * RAD_TO_ARCSEC) for n, a in zip(ANGLE_NAMES, v, strict=True)}


def estimate_signals(epoch: int, est_body_rad: FloatArray) -> dict[str, float | int]:
    """ERECT_Estimate's signal values: the epoch's tag and the body's beta and gamma, arcsec."""
    est = est_body_rad * RAD_TO_ARCSEC
    return {"EpochTag": epoch % EPOCH_TAG_MODULO, "EST_BETA": est[1], "EST_GAMMA": est[2]}


def erect_signals(
    r: EpochResult, *, rejected: int, wrong_crc: int, wrong_sequence: int, lost: int
) -> list[tuple[str, dict[str, float | int]]]:
    """The signal values of an epoch's ERECT frames, in the order they are sent (ERECT_Estimate first)."""
    tag = r.epoch % EPOCH_TAG_MODULO
    est = r.est_body_rad * RAD_TO_ARCSEC
    sig = r.sigma_body_rad * RAD_TO_ARCSEC
    return [
        ("ERECT_Estimate", estimate_signals(r.epoch, r.est_body_rad)),
        ("ERECT_Sigma", {"EpochTag": tag, "SIG_BETA": sig[1], "SIG_GAMMA": sig[2]}),
        ("ERECT_Azimuth", {"EpochTag": tag, "EST_ALPHA": est[0], "SIG_ALPHA": sig[0]}),
        (
            "ERECT_Status",
            {
                "State": int(r.state),
                "Epoch": r.epoch % EPOCH_MODULO,
                "NIS": r.nis if r.nis is not None else 0.0,
                "Rejected": min(rejected, REJECTED_MAX),
            },
        ),
        (
            "ERECT_Counters",
            {
                "WrongCrc": wrong_crc % RX_COUNTER_MODULO,
                "WrongSequence": wrong_sequence % RX_COUNTER_MODULO,
                "Lost": lost % RX_COUNTER_MODULO,
            },
        ),
        (
            "ERECT_AzimuthState",
            {
                "EpochTag": tag,
                "AzimuthConverged": int(r.azimuth_converged),
                "HeadingKnown": int(r.heading_known),
                "FLOOR_ALPHA": min(r.azimuth_floor_rad * RAD_TO_ARCSEC, FLOOR_ALPHA_MAX_ARCSEC),
            },
        ),
    ]


class ErectFrames:
    """The ERECT frames of the service's results, each with its alive counter (E2E profile 1): what the
    run loops' outputs encode, so that results flow one way, from the service to the bus.

    Parameters
    ----------
    codec : Codec
    signer : OutputSigner, optional
        The output key's: :meth:`signed` puts an ``ERECT_Authenticator`` after each frame it signs.
    """

    def __init__(self, codec: Codec, signer: OutputSigner | None = None) -> None:
        self.codec = codec
        self.sender = E2ESender()
        self.signer = signer
        self._ids = {n: codec[n].frame_id for n in codec.messages}
        self._auth_id = codec["ERECT_Authenticator"].frame_id

    def signed(self, msgs: list[can.Message]) -> list[can.Message]:
        """``msgs`` in order, each frame the signer signs followed by its ``ERECT_Authenticator`` (no
        signer: ``msgs`` as they are)."""
        if self.signer is None:
            return msgs
        out = []
        for m in msgs:
            out.append(m)
            data = self.signer.companion(m.arbitration_id, bytes(m.data))
            if data is not None:
                out.append(can.Message(arbitration_id=self._auth_id, data=data, is_extended_id=False))
        return out

    def estimate(self, epoch: int, est_body_rad: FloatArray) -> can.Message:
        """An epoch's ERECT_Estimate (the body's angles, rad), with its alive counter."""
        name = "ERECT_Estimate"
        values = estimate_signals(epoch, est_body_rad)
        return self.codec.encode_frame(name, values, counter=self.sender.next(self._ids[name]), saturate=True)

    def frames(self, r: EpochResult, *, estimate: bool = True) -> list[can.Message]:
        """ERECT_Estimate, ERECT_Sigma, ERECT_Azimuth, ERECT_Status, ERECT_Counters and ERECT_AzimuthState of
        an epoch, each with its alive counter; without ERECT_Estimate when ``estimate`` is False (it went
        out already, at the epoch's :class:`~.events.EstimateReady`)."""
        rejected, wrong_crc, wrong_sequence, lost = r.rx_counts
        signals = erect_signals(r, rejected=rejected, wrong_crc=wrong_crc, wrong_sequence=wrong_sequence, lost=lost)
        return [
            self.codec.encode_frame(name, values, counter=self.sender.next(self._ids[name]), saturate=True)
            for name, values in signals
            if estimate or name != "ERECT_Estimate"
        ]
