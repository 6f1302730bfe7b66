"""Scoring against the emulator's truth, off the estimate's path: the truth frames' own listener. It
checks them (the contract's E2E, counted with every other frame), keeps them, and gives each epoch's
result the truth at its last sample. Estimation never reads it.

The truth of the sample that closes an epoch arrives with that sample's frames; taking it then would
delay the estimate, so the service holds such frames back (:meth:`TruthScorer.hold`) and hands them
over once the estimate is out (:meth:`TruthScorer.release`, then :meth:`TruthScorer.take`), still in
their order. They never go back through the service's own dispatch.
"""

from __future__ import annotations

import can
import numpy as np

from sdins.protocol.receive import FrameClass, ReceiveClassifier
from sdins.protocol.units import ARCSEC_TO_RAD, MERU_TO_RAD_S

from .ledger import EpochCounts
from .results import EpochResult
from .truth import TruthStore

TRUTH_MESSAGES = ("EMU_Truth", "EMU_TruthAzimuth", "EMU_TruthDrift")


class TruthScorer:
    """The emulator's truth frames in, each epoch's result scored.

    Parameters
    ----------
    ids : dict of str to int
        The contract's 11-bit IDs by message name (the truth messages' are taken from it).
    rx : ReceiveClassifier
        The service's receiver: a truth frame is checked and counted as every frame of the contract is.
    """

    def __init__(self, ids: dict[str, int], rx: ReceiveClassifier) -> None:
        self.rx = rx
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

    def take(self, frames: list[can.Message], counts: EpochCounts) -> None:
        """Truth frames checked (E2E) and the valid ones kept, in their order; each counted in the
        epoch's ``counts`` as every frame is (refused unless accepted or a repeat, whose data is known)."""
        for msg in frames:
            r = self.rx.classify(msg)
            counts.frames_total += 1
            if r.frame_class.accepted and r.values is not None and r.message in TRUTH_MESSAGES:
                self.store.add(r.message, r.values)
            elif r.frame_class is not FrameClass.REPEATED and not r.frame_class.accepted:
                counts.frames_rejected += 1

    def score(self, result: EpochResult) -> None:
        """The truth at the epoch's last sample into ``result`` (angles, drift, and how old it is)."""
        truth, lag = self.store.at(result.sample_index)
        result.truth_lag_samples = lag
        if truth is not None and {"alpha", "beta", "gamma"} <= truth.keys():
            result.truth_rad = np.array([truth["alpha"], truth["beta"], truth["gamma"]]) * ARCSEC_TO_RAD
        if truth is not None and {"dx", "dy", "dz"} <= truth.keys():
            result.truth_drift_rad_s = np.array([truth["dx"], truth["dy"], truth["dz"]]) * MERU_TO_RAD_S
