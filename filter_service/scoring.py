"""Scoring against the emulator's truth, off the estimate's path: the truth frames kept, and each
epoch's result given the truth at its last sample. Estimation never reads it.

The truth of the sample that closes an epoch arrives with that sample's frames; taking it then would
delay the estimate, so the service holds such frames back (:meth:`TruthScorer.hold`) and hands them
over once the estimate is out (:meth:`TruthScorer.release`), still in their order.
"""

from __future__ import annotations

import can
import numpy as np

from sdins.protocol.units import ARCSEC_TO_RAD, MERU_TO_RAD_S

from .results import EpochResult
from .truth import TruthStore

TRUTH_MESSAGES = ("EMU_Truth", "EMU_TruthAzimuth", "EMU_TruthDrift")


class TruthScorer:
    """The emulator's truth frames in, each epoch's result scored.

    Parameters
    ----------
    ids : dict of str to int
        The contract's 11-bit IDs by message name (the truth messages' are taken from it).
    """

    def __init__(self, ids: dict[str, int]) -> None:
        self.store = TruthStore()
        self.ids = frozenset(ids[n] for n in TRUTH_MESSAGES)
        self._held: list[can.Message] = []

    def is_truth(self, msg: can.Message) -> bool:
        """True for a frame on one of the truth messages' IDs."""
        return msg.arbitration_id in self.ids and not msg.is_extended_id

    def hold(self, msg: can.Message) -> None:
        """A truth frame that would delay an epoch's estimate: kept until :meth:`release`."""
        self._held.append(msg)

    def release(self) -> list[can.Message]:
        """The frames held back, in their order (none held from now on)."""
        held, self._held = self._held, []
        return held

    def add(self, name: str, values: dict[str, float]) -> None:
        """One decoded truth frame (E2E-valid)."""
        self.store.add(name, values)

    def score(self, result: EpochResult) -> None:
        """The truth at the epoch's last sample into ``result`` (angles, drift, and how old it is)."""
        truth, lag = self.store.at(result.sample_index)
        result.truth_lag_samples = lag
        if truth is not None and {"alpha", "beta", "gamma"} <= truth.keys():
            result.truth_rad = np.array([truth["alpha"], truth["beta"], truth["gamma"]]) * ARCSEC_TO_RAD
        if truth is not None and {"dx", "dy", "dz"} <= truth.keys():
            result.truth_drift_rad_s = np.array([truth["dx"], truth["dy"], truth["dz"]]) * MERU_TO_RAD_S
