"""The epoch closer, one for every front end: the filter's step on the epoch's reading, the estimate out
(:class:`~.events.EstimateReady`) as soon as its mean is known, then the body's angles and sigma, the
faults and the state.

Two calls, so that what must not wait does not: :meth:`EpochCloser.step` (the filter, the estimate
out), then whatever the caller releases that was held for the estimate (the emulator's truth), then
:meth:`EpochCloser.result` (the sigma with its floors, the faults, the :class:`~.results.EpochResult`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdins.protocol.units import ARCSEC_TO_RAD, DEG_TO_RAD

from .body import body_angles, body_sigma, in_domain
from .config import ServiceConfig
from .erection import Estimate
from .events import EstimateReady, Event
from .faults import Fault, state_of
from .filters import OneRunFilter
from .ledger import EpochCounts
from .model import ALPHA, GAMMA, azimuth_floor_rad
from .results import EpochResult

FloatArray = NDArray[np.floating[Any]]


@dataclass
class Stepped:
    """An epoch after the filter's step: what :meth:`EpochCloser.result` finishes."""

    est: Estimate
    updated: bool  # False: no sample of the epoch arrived (a predict only)
    body: FloatArray  # the body's angles, rad
    m: FloatArray  # the reading, m/s
    q_extra: FloatArray | None
    r_extra: FloatArray | None
    mat_12: FloatArray


@dataclass(frozen=True)
class Context:
    """What the close needs from the rest of the service, as of this epoch.

    Attributes
    ----------
    latitude_deg : float, deg
    sample_index : int
        The epoch's last sample (the wire's index).
    samples_per_epoch : int or None
        The stream's samples in an epoch (more than half of them lost: FAULT stale_input).
    tilt_floor_rad, level_floor_rad : float, rad
        Sigma floors on the level: accelerometers standing on a count; a bias ``b`` is a tilt ``b/g``.
    heading_known : bool
        False: the azimuth is not known (its sigma is then pi).
    link_down : bool
    frames : dict
        The receiver's counts by class (the JSON's ``frames``).
    rx_counts : (int, int, int, int)
        For ERECT_Status and ERECT_Counters (:attr:`~.results.EpochResult.rx_counts`).
    feed : dict or None
        A feed's summary (the JSON's ``feed``).
    control : dict or None
        The control frames' counts (the JSON's ``control``).
    """

    latitude_deg: float
    sample_index: int
    samples_per_epoch: int | None
    tilt_floor_rad: float
    level_floor_rad: float
    heading_known: bool
    link_down: bool
    frames: dict[str, int]
    rx_counts: tuple[int, int, int, int]
    feed: dict[str, Any] | None
    control: dict[str, Any] | None = None


class EpochCloser:
    """Closes epochs for one service (its NIS run is kept across epochs).

    Parameters
    ----------
    settings : ServiceConfig
        The fault thresholds and the convergence bounds.
    emit : callable
        Where each epoch's :class:`~.events.EstimateReady` goes, as soon as the filter has the mean
        (the service's sinks).
    """

    def __init__(self, settings: ServiceConfig, emit: Callable[[Event], None]) -> None:
        self.settings = settings
        self.emit = emit
        self.nis_high = 0  # epochs in a row with the NIS above its bound

    def step(
        self,
        filt: OneRunFilter,
        m: FloatArray,
        mat_12: FloatArray,
        counts: EpochCounts,
        extras: tuple[FloatArray | None, FloatArray | None],
        sample_time_s: float | None,
    ) -> Stepped:
        """The filter's step on the reading ``m`` (a predict when no sample arrived); the estimate out
        as soon as its mean is known (the adaptive bank's: before its covariance). ``sample_time_s``:
        when the epoch's closing sample arrived (the estimate's latency runs from it)."""
        q_extra, r_extra = extras
        sent = -1  # the epoch whose estimate went out
        est: Estimate
        if counts.received == 0:
            est = filt.predict(q_extra)  # a missing epoch: no sample of it arrived
        else:

            def on_mean(x: FloatArray) -> None:
                nonlocal sent
                self.emit(EstimateReady(filt.epoch, body_angles(x, mat_12), sample_time_s))
                sent = filt.epoch

            est = filt.step(m, q_extra, r_extra, on_mean=on_mean)
        body = body_angles(est.x, mat_12)
        if sent != est.epoch:  # (a predict: no mean went out)
            self.emit(EstimateReady(est.epoch, body, None))
        return Stepped(est, counts.received > 0, body, m, q_extra, r_extra, mat_12)

    def result(
        self, s: Stepped, counts: EpochCounts, filt: OneRunFilter, ctx: Context
    ) -> tuple[EpochResult, set[Fault]]:
        """The epoch's result and the faults found in it."""
        est = s.est
        sigma_body = body_sigma(est.x, est.P, s.mat_12)
        if not ctx.heading_known:
            sigma_body = sigma_body.copy()
            sigma_body[0] = math.pi  # the azimuth is not known: said so, with a sigma that says it
        for floor in (ctx.tilt_floor_rad, ctx.level_floor_rad):
            if floor > 0.0:  # a level no reading can refine
                sigma_body = sigma_body.copy()
                sigma_body[1:] = np.hypot(sigma_body[1:], floor)
        ident = filt.sway()
        sway = None if ident is None else ident.as_dict()
        faults = self._faults(est, s.updated, counts, ctx)
        conv = self.settings.converged_arcsec * ARCSEC_TO_RAD
        az_floor = azimuth_floor_rad(np.asarray(est.P), ctx.latitude_deg * DEG_TO_RAD)
        az_reach = self.settings.azimuth_converged_ratio * az_floor
        az_converged = bool(ctx.heading_known and not faults and sigma_body[0] <= az_reach)
        # adaptive: a sigma to stand behind only while the sway found is inside the ranges it was given
        trusted = sway is None or not sway["at_edge"]
        state = state_of(faults, converged=bool(sigma_body[1] <= conv and sigma_body[2] <= conv and trusted))
        result = EpochResult(
            epoch=est.epoch,
            t_s=est.t_s,
            sample_index=ctx.sample_index,
            state=state,
            updated=s.updated,
            est_body_rad=s.body,
            sigma_body_rad=sigma_body,
            x=np.array(est.x),
            sigma_x=est.sigma,
            m=s.m,
            innovation=None if est.innovation is None else np.array(est.innovation),
            nis=est.nis,
            q_extra=None if s.q_extra is None else s.q_extra.copy(),
            r_extra=None if s.r_extra is None else s.r_extra.copy(),
            imputed_dv=counts.imputed_dv,
            imputed_dtheta=counts.imputed_dtheta,
            lost_samples=counts.lost,
            frames=ctx.frames,
            faults=sorted(f.value for f in faults),
            feed=ctx.feed,
            control=ctx.control,
            sway=sway,
            azimuth_floor_rad=az_floor,
            azimuth_converged=az_converged,
            heading_known=ctx.heading_known,
            rx_counts=ctx.rx_counts,
        )
        return result, faults

    def _faults(self, est: Estimate, updated: bool, counts: EpochCounts, ctx: Context) -> set[Fault]:
        st = self.settings
        samples_per_epoch = ctx.samples_per_epoch or 1
        faults: set[Fault] = set()
        self.nis_high = self.nis_high + 1 if est.nis is not None and est.nis > st.nis_bound else 0
        if self.nis_high >= st.nis_epochs:
            faults.add(Fault.NIS)
        if not updated:
            faults.add(Fault.MISSING_EPOCH)
        if counts.frames_total and counts.frames_rejected / counts.frames_total > st.max_bad_fraction:
            faults.add(Fault.BAD_FRAMES)
        if counts.lost > 0.5 * samples_per_epoch:
            faults.add(Fault.STALE_INPUT)
        if counts.status_rejected:
            faults.add(Fault.IMU_STATUS)
        if not in_domain(np.asarray(est.x[ALPHA : GAMMA + 1])):
            faults.add(Fault.DIVERGED)
        if ctx.link_down:
            faults.add(Fault.LINK_LOST)
        return faults
