"""What an epoch gathered, counted one way for every front end: samples received and imputed, losses,
frames, and the noise the imputed data owes the filter.

A :class:`~.pairing.Sample` stands for ``span`` samples of the stream (a feed's imputed sample over a
hole: the hole's; the contract's: one each). Every lost velocity increment is within half a quantum of
what was imputed (``(q/2)^2`` on m1 and m2 per sample); a long gap adds, once, the sway's unpredictable
change over it and an attitude uncertainty (:func:`gap_noise`). That noise stays *uncharged* while the
IMU's running sums may still recover the loss (a sync clears it; until then each epoch's reading is
off by it: ``r_extra``), and becomes process noise (``q_extra``) once it cannot be recovered: the
first sums seen mid-stream, or a front end without running sums (:meth:`EpochLedger.charge`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdins.protocol.units import DEG_TO_RAD, TWO_PI

from .model import ALPHA, GAMMA, M1, M2, N_STATES
from .pairing import SHORT_MEAN
from .samples import Sample

FloatArray = NDArray[np.floating[Any]]
LONG_GAP = 2 * SHORT_MEAN  # samples: a gap longer than this is charged the sway's change over it


def gap_noise(gap: int, period_s: float, sway: tuple[float, float, float], attitude_sigma_deg: float) -> FloatArray:
    """Variances the filter needs when ``gap`` samples were lost and not (yet) recovered.

    Parameters
    ----------
    gap : int
        Samples lost.
    period_s : float, s
        The stream's sample period.
    sway : (float, float, float)
        The sway the filter works with: fn (Hz), tau (s), sigma_v (m/s).
    attitude_sigma_deg : float, deg
        What the body may have rotated unseen over a long gap, 1 sigma per axis.

    Returns
    -------
    ndarray, shape (12,)
        Variances by state: ``Var(v(t + d) - v(t))`` on m1 and m2, the attitude's on alpha..gamma.
    """
    extra = np.zeros(N_STATES)
    d = gap * period_s
    fn, tau, sigma_v = sway
    corr = math.exp(-d / tau) * math.cos(TWO_PI * fn * d)
    extra[M1] = extra[M2] = 2.0 * sigma_v**2 * (1.0 - corr)  # Var(v(t + d) - v(t)) per axis
    extra[ALPHA : GAMMA + 1] = (attitude_sigma_deg * DEG_TO_RAD) ** 2
    return extra


def bridge_noise(var_b: FloatArray, mat_12: FloatArray) -> FloatArray:
    """A bridge's body-axis variances (6,: the angle increment's, rad^2, then the velocity
    increment's, (m/s)^2) as the states' it disturbs, shape (12,): the angle's on the tilt
    (alpha, beta, gamma about frame 1's x, y, z), the velocity's on the integrators (m1 on z1, m2 on
    y1); each the diagonal of ``mat_12 diag(var) mat_12'``."""
    sq = mat_12 * mat_12
    out = np.zeros(N_STATES)
    out[ALPHA : GAMMA + 1] = sq @ var_b[:3]
    v = sq @ var_b[3:]
    out[M1], out[M2] = v[2], v[1]
    return out


@dataclass
class EpochCounts:
    """One epoch's counts (what its result reports)."""

    received: int = 0
    imputed_dv: int = 0
    imputed_dtheta: int = 0
    lost: int = 0  # samples of which nothing arrived
    q_extra: Any = field(default_factory=lambda: np.zeros(N_STATES))  # ndarray, shape (12,)
    frames_total: int = 0
    frames_rejected: int = 0
    status_rejected: int = 0
    bridge_q: Any = None  # ndarray, shape (6,), body axes: what a feed's bridges lost for good (None: nothing)


class EpochLedger:
    """The open epoch's counts and the imputed data's noise not yet charged.

    Parameters
    ----------
    quantum_mps : float, m/s
        One velocity count (the accelerometers' resolution).
    gap_noise : callable
        ``gap_noise(gap) -> ndarray, shape (12,)``: a long gap's variances (:func:`gap_noise` with the
        stream's period and the sway of the moment).
    """

    def __init__(self, quantum_mps: float, gap_noise: Callable[[int], FloatArray]) -> None:
        self.quantum_mps = quantum_mps
        self._gap_noise = gap_noise
        self.counts = EpochCounts()
        self.uncharged = np.zeros(N_STATES)  # a running sum (a list would grow on a lossy stream)
        self.has_uncharged = False
        self._gap_left = 0  # imputed samples left in the current long gap
        self.bridge_r: FloatArray | None = None  # body axes, (6,): a running sum's hole not taken back yet

    def tally(self, s: Sample) -> int:
        """One sample into the epoch; returns the stream's samples it stands for."""
        c = self.counts
        if s.imputed_dv or s.imputed_dtheta:
            c.imputed_dv += int(s.imputed_dv)
            c.imputed_dtheta += int(s.imputed_dtheta)
            if s.imputed_dv and s.imputed_dtheta:
                c.lost += s.span
            if s.bridge_var is not None:  # a feed's bridge: what it owes comes piece by piece (:meth:`bridged`)
                return s.span if s.imputed_dv and s.imputed_dtheta else 1
            if s.imputed_dv:  # a lost count: within half a quantum
                self.uncharged[M1] += (0.5 * self.quantum_mps) ** 2 * s.span
                self.uncharged[M2] += (0.5 * self.quantum_mps) ** 2 * s.span
                self.has_uncharged = True
            if s.gap > LONG_GAP:  # a long gap: its noise once, at its first sample
                if self._gap_left <= 0:
                    self.uncharged += self._gap_noise(s.gap)
                    self.has_uncharged = True
                    self._gap_left = s.gap
                self._gap_left -= s.span
        else:
            c.received += 1
        if s.synced and self.has_uncharged:  # the IMU's sums recovered everything lost up to here
            self.uncharged = np.zeros(N_STATES)
            self.has_uncharged = False
        elif s.baseline:  # the first sums mid-stream: what was imputed is lost for good
            self.charge()
        return s.span if s.imputed_dv and s.imputed_dtheta else 1

    def bridged(self, piece: Sample) -> None:
        """A piece of a bridged sample (:mod:`.bridge`), in the epoch it is carried in: what was lost for
        good is this epoch's process noise; what a running sum takes back later is the readings'
        extra variance until it does (the piece that ``recovers``)."""
        var = piece.bridge_var
        if var is not None:
            if piece.persists:
                c = self.counts
                c.bridge_q = var.copy() if c.bridge_q is None else c.bridge_q + var
            else:
                self.bridge_r = var.copy() if self.bridge_r is None else self.bridge_r + var
        if piece.recovers:
            self.bridge_r = None

    @property
    def bridge_owed(self) -> bool:
        """The open epoch owes something for a feed's bridges (process noise or a reading's variance)."""
        return self.counts.bridge_q is not None or self.bridge_r is not None

    def charge(self) -> None:
        """The uncharged noise can no longer be recovered: it becomes the epoch's process noise."""
        if self.has_uncharged:
            self.counts.q_extra = self.counts.q_extra + self.uncharged
            self.uncharged = np.zeros(N_STATES)
            self.has_uncharged = False

    def extras(self, mat_12: FloatArray | None = None) -> tuple[FloatArray | None, FloatArray | None]:
        """The epoch's ``(q_extra, r_extra)``: process noise charged, and the readings' extra variance
        (m1, m2) of what is lost but not recovered yet; None where there is none. ``mat_12`` (frame 1
        from the body, the epoch's end) turns a feed's bridges' body-axis variances into the states'
        (:func:`bridge_noise`)."""
        r_extra: FloatArray | None = self.uncharged[M1 : M2 + 1].copy() if self.has_uncharged else None
        q_extra: FloatArray | None = self.counts.q_extra if self.counts.q_extra.any() else None
        c = self.counts
        if (c.bridge_q is not None or self.bridge_r is not None) and mat_12 is not None:
            if c.bridge_q is not None:
                q = bridge_noise(c.bridge_q, mat_12)
                q_extra = q if q_extra is None else q_extra + q
            if self.bridge_r is not None:
                r = bridge_noise(self.bridge_r, mat_12)[M1 : M2 + 1]
                r_extra = r if r_extra is None else r_extra + r
        return q_extra, r_extra

    def next_epoch(self) -> EpochCounts:
        """The closed epoch's counts; a new epoch opens (the uncharged noise carries on)."""
        closed, self.counts = self.counts, EpochCounts()
        return closed
