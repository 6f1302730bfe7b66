"""The erection service's core: frames in, epochs out. No I/O here, so live runs and replays share it.

Per frame: the receive classifier of :mod:`protocol` (every frame counted in one class), control from
the configured ID, IMU frames paired into samples (:mod:`filter_service.pairing`), the strapdown frame
carried by each sample (:mod:`filter_service.strapdown`). Epochs are counted in samples: with
``N = dt / T`` samples per epoch and sample 0 the first received, epoch ``i`` closes with sample
``i N - 1`` at ``t_i = i dt``; it runs one :meth:`ErectionFilter.step` on ``(m1, m2)`` (or a
``predict`` when no sample of the epoch arrived, flagged), and reports the *body's* exact angles:
frame (1)'s estimate as a rotation ``mat_01`` composed with the strapdown's ``mat_12``.

Imputed samples (lost frames) widen the filter's covariance: each lost velocity increment adds
``(q/2)^2`` to m1 and m2; a long gap adds the sway's unpredictable change over the gap and an
attitude uncertainty (the body may have rotated unseen).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np
from numpy.typing import NDArray

from sdins.protocol.attitude import mat_0b_from_angles
from sdins.protocol.codec import Codec
from sdins.protocol.contract import (
    Command,
    Reason,
    State,
)
from sdins.protocol.e2e import e2e_crc
from sdins.protocol.receive import FrameClass, ReceiveClassifier
from sdins.protocol.units import (
    ARCSEC_TO_RAD,
    DEG_TO_RAD,
    EARTH_RATE_RAD_S,
    GRAVITY_MPS2,
    MERU_TO_RAD_S,
    MICRO_G_TO_MPS2,
    RAD_TO_DEG,
    TWO_PI,
)

from .body import body_angles, body_sigma, in_domain
from .config import ErectionConfig, ServiceConfig
from .erection import Estimate
from .faults import Fault, state_of
from .feed_setup import BIAS_REMOVAL_MERU, Coarse, FeedSetup, coarse_level, with_wire_noise
from .filters import OneRunFilter, erection_filter
from .front_feed import CanFeedFront
from .front_native import IMU_MESSAGES, NativeFront
from .model import ALPHA, DRIFT, GAMMA, M1, M2, N_STATES, THETA, azimuth_floor_rad
from .pairing import SHORT_MEAN, Sample
from .results import EpochResult
from .sink import Sink
from .strapdown import Strapdown
from .truth import TruthStore

FloatArray = NDArray[np.floating[Any]]
STRAPDOWN_BATCH = 8  # samples carried through the strapdown at once (and at every epoch's end)
FEEDBACK_DRIFT_SIGN = 1.0  # theta' = -[w0] theta - d: a drift d in frame 1 is the gyros' excess rate


@dataclass
class _EpochAcc:
    """What an epoch gathered so far."""

    received: int = 0
    imputed_dv: int = 0
    imputed_dtheta: int = 0
    lost: int = 0
    q_extra: Any = field(default_factory=lambda: np.zeros(N_STATES))  # ndarray, shape (12,)
    frames_total: int = 0
    frames_rejected: int = 0
    status_rejected: int = 0


class ErectionService:
    """The erection service without I/O.

    Parameters
    ----------
    config : ErectionConfig
        The filter's configuration (paper baseline by default).
    service : ServiceConfig
    codec : Codec, optional
    feed : FeedSetup, optional
        A feed profile's stream instead of the native pulse counts (:mod:`filter_service.feed`):
        the profile's frames are decoded into samples on its time base, levelled coarsely, and
        epochs close on time. ``config`` is then the filter's for the feed's grade
        (:func:`~filter_service.feed_setup.feed_filter_config`); the feed's resolution is added to it.
    """

    def __init__(
        self,
        config: ErectionConfig | None = None,
        service: ServiceConfig | None = None,
        codec: Codec | None = None,
        feed: FeedSetup | None = None,
    ) -> None:
        self.config = config if config is not None else ErectionConfig()
        self.settings = service if service is not None else ServiceConfig()
        self.codec = codec if codec is not None else Codec.load()
        self.feed = feed
        self.front: CanFeedFront | None = None  # a feed profile's front end (None: the contract's own frames)
        if feed is not None:
            self._feed_config = self.config  # the user's (the profile's grade), before the wire's noise
            self.config, self._tilt_floor = with_wire_noise(self.config, feed.profile)
            self.front = CanFeedFront(feed, {self.codec[n].frame_id for n in self.codec.messages})
        self.rx = ReceiveClassifier(self.codec)
        self._ids = {n: self.codec[n].frame_id for n in self.codec.messages}
        #: Where the outputs go, one way (:class:`~.sink.Sink`): each epoch's estimate as soon as the filter
        #: has it, and the events found between epochs. None: nowhere (the events are kept in :attr:`events`).
        self.sink: Sink | None = None
        self._estimate_sent = -1  # the epoch whose estimate went to the sink
        self._control = self.codec["ERECT_Control"]
        self._q_dv = self.codec["IMU_DeltaVelocity"].spec.signal("DV_X").scale
        self._q_dth = self.codec["IMU_DeltaAngle"].spec.signal("DTH_X").scale
        if feed is None and not math.isclose(self.config.quantum_mps, self._q_dv, rel_tol=1e-12):
            # R (q^2/12) and the imputed-loss noise are the filter config's; the readings are the wire's counts
            raise ValueError(
                f"quantum_mps = {self.config.quantum_mps:g} m/s in the filter config, but the wire (sdins.dbc) "
                f"carries counts of {self._q_dv:g} m/s: set quantum_mps = {self._q_dv:g}"
            )
        self.control_rejected = 0
        self.control_frames = 0  # frames on the control ID, taken before the classifier
        self.content_rejected = 0  # E2E-valid frames whose content the service refuses (counted in rx too)
        self.native = NativeFront(self._q_dv, self._q_dth, self.config.dt_s, self.settings.max_index_jump_s)
        self.filter: OneRunFilter = erection_filter(self.config)
        self.coarse: Coarse | None = None
        self.feed_problem: str | None = None  # why a feed's stream is not taken (FAULT no_feed_frames)
        self.events: list[tuple[str, str]] = []  # (kind, text) found between epochs: every one, in order
        self.end_of_stream: dict[str, Any] | None = None  # EMU_EndOfStream's values once it came
        self.link_down: str | None = None  # why the link is down (FAULT link_lost), None while it is up
        self._first_tick: float | None = None
        self.no_input_reported = False
        self.running = self.settings.autostart
        self.state = State.WAITING
        self.truth = TruthStore()
        self._truth_ids = frozenset(self._ids[n] for n in ("EMU_Truth", "EMU_TruthAzimuth", "EMU_TruthDrift"))
        self._deferred: list[can.Message] = []  # truth frames held back while an epoch's estimate is due
        self._prepare_next = False
        _ = self.settings.nis_bound  # scipy.stats is imported now, not at the first epoch's close
        self._level_floor = self.config.accel_bias_ug * MICRO_G_TO_MPS2 / GRAVITY_MPS2  # rad (b/g)
        self._reset_stream()

    # -- lifecycle ----------------------------------------------------------------------------------
    def _reset_stream(self) -> None:
        self._take_deferred()  # (the old stream's)
        self.filter.reset()
        self.native.reset()
        # noise of imputed data not yet recovered by a sync: a running sum (a list would grow without
        # bound on a stream that has losses and no running-sum frames)
        self._uncharged = np.zeros(N_STATES)
        self._has_uncharged = False
        self.strapdown: Strapdown | None = None
        self.samples_per_epoch: int | None = None
        self.n_samples = 0  # samples processed since sample 0
        self._acc = _EpochAcc()
        self._nis_high = 0
        self._faults: set[Fault] = set()
        self._last_sample_time: float | None = None
        self._last_wire_index = 0
        self._gap_left = 0  # imputed samples left in the current long gap
        self._pending_samples: list[Sample] = []  # released, not yet through the strapdown
        if self.front is not None:
            self.front.reset()
            self._coarse_buf: list[Sample] | None = []  # the coarse window's samples (None once levelled)
            self._t_s = 0.0  # feed time since sample 0's start, s
            self.coarse = None

    def reset(self) -> None:
        """RESET: the filter back to its prior; sample 0 is the next one received."""
        self._reset_stream()
        self.rx.reset_sequence()
        if self.running:
            self.state = State.ALIGNING

    # -- frames -------------------------------------------------------------------------------------
    def handle(self, msg: can.Message) -> list[EpochResult]:
        """Process one received frame; returns the epochs it closed (usually none)."""
        if self._prepare_next:  # the frame after an epoch's: its covariances ahead, off the latency path
            self._prepare_next = False
            self.filter.prepare()
        if msg.arbitration_id == self.settings.control_id and not msg.is_extended_id:
            self.control_frames += 1
            return self._handle_control(msg)
        if self.front is not None and self.front.takes(msg):
            return self._handle_feed(msg)
        if msg.arbitration_id in self._truth_ids and not msg.is_extended_id and self._closing_sample_next():
            # the emulator's truth for the sample that closes an epoch: scored once the estimate is out
            self._deferred.append(msg)
            return []
        return self._handle_native(msg)

    def _closing_sample_next(self) -> bool:
        """True when the next sample of the contract's stream closes an epoch."""
        n = self.samples_per_epoch
        return self.feed is None and n is not None and self.n_samples % n == n - 1

    def _take_deferred(self) -> None:
        """The truth frames held back (:meth:`handle`), classified and stored now, in their order."""
        while self._deferred:
            frames, self._deferred = self._deferred, []
            for msg in frames:
                self._handle_native(msg)

    def _handle_native(self, msg: can.Message) -> list[EpochResult]:
        """A frame of the contract's IDs (not a control frame): classified, then used."""
        r = self.rx.classify(msg)
        self._acc.frames_total += 1
        if not r.frame_class.accepted or r.values is None:
            if r.frame_class not in (FrameClass.REPEATED,):
                self._acc.frames_rejected += 1
            return []
        name, v = r.message, r.values
        if name == "ERECT_Control":  # a control frame from an ID other than the configured one
            self.control_rejected += 1
            return []
        if name in ("EMU_Truth", "EMU_TruthAzimuth", "EMU_TruthDrift"):
            self.truth.add(name, v)
            return []
        if name == "EMU_EndOfStream":
            self.end_of_stream = {
                "reason": "COMPLETE" if int(v["Reason"]) == Reason.COMPLETE else "STOPPED",
                "samples": int(v["Samples"]),
            }
            return []
        if not self.running or self.feed is not None:  # a feed's stream: the contract's IMU frames are not it
            return []
        if name not in IMU_MESSAGES:
            return []
        samples, status = self.native.frame(name, v)
        if status == "restarted":  # the IMU restarted behind the last sample: its E2E sequence too
            self.rx.reset_sequence()
        elif status is not None:  # an IMU_Status that passed E2E but cannot be used
            self.content_rejected += 1
            self._acc.frames_rejected += 1
            self._acc.status_rejected += 1
            return []
        if samples:
            self._last_sample_time = msg.timestamp
            return self._process(samples)
        return []

    def finish(self) -> list[EpochResult]:
        """The end of the stream: release the samples still waiting for frames (imputed)."""
        self._take_deferred()
        if not self.running:
            return []
        if self.front is not None:
            out = self._feed_samples(self.front.flush_readings())
            out += self._feed_samples(self.front.flush_losses())  # the last losses, found now
            if self._coarse_buf:  # a stream shorter than the coarse window: level on what came
                out += self._level_coarsely()
            return out
        samples = self.native.flush()
        return self._process(samples) if samples else []

    # -- a feed profile's stream ----------------------------------------------------------------------
    def _handle_feed(self, msg: can.Message) -> list[EpochResult]:
        assert self.front is not None
        self._acc.frames_total += 1
        readings, refused = self.front.frame(msg)
        if refused:
            self._acc.frames_rejected += 1  # the profile's frame, refused (DLC, CRC, source, value)
        if not self.running or not readings:
            return []
        self._last_sample_time = msg.timestamp
        return self._feed_samples(self.front.samples(readings))

    def _feed_samples(self, samples: list[Sample]) -> list[EpochResult]:
        if not samples:
            return []
        if self._coarse_buf is not None:
            self._coarse_buf += samples
            if sum(s.duration_s for s in self._coarse_buf) < self.settings.coarse_level_s:
                return []
            return self._level_coarsely()
        return self._process_timed(samples)

    def _level_coarsely(self) -> list[EpochResult]:
        """The coarse window is full: level, start frame (1) there, then run the window's samples."""
        assert self.feed is not None and self._coarse_buf is not None
        buf, self._coarse_buf = self._coarse_buf, None
        f_b = np.sum([s.dv for s in buf], axis=0)
        up_b = f_b / (float(np.linalg.norm(f_b)) or 1.0)
        sampler = self.front.sampler if self.front is not None else None
        assert sampler is not None
        rounding = {"gyro": sampler.rounding("gyro"), "accel": sampler.rounding("accel", up_b)}
        tau = {"gyro": sampler.rounding_time_s("gyro"), "accel": sampler.rounding_time_s("accel", up_b)}
        self._rounding = {**rounding, "gyro_s": round(tau["gyro"], 6), "accel_s": round(tau["accel"], 6)}
        cfg, self._tilt_floor = with_wire_noise(self._feed_config, self.feed.profile, rounding, tau)
        self.config = cfg
        remove = self.feed.remove_gyro_bias
        if remove is None:
            remove = cfg.sigma_drift_meru > BIAS_REMOVAL_MERU
        try:
            coarse = coarse_level(buf, cfg, self.feed, remove)
        except ValueError as exc:
            if self.feed_problem != str(exc):
                self._event(Fault.COARSE_LEVEL.value, str(exc))
            self.feed_problem = str(exc)
            self._faults.add(Fault.COARSE_LEVEL)
            self.state = State.FAULT
            self._coarse_buf = []  # try again on the next window
            return []
        self.coarse = coarse
        self.feed_problem = None  # levelled: whatever stood in the way before is gone
        sigma_drift = cfg.sigma_drift_meru
        if coarse.heading == "unknown":  # the horizontal earth rate is then removed along a wrong north
            omega_h = EARTH_RATE_RAD_S * math.cos(cfg.latitude_deg * DEG_TO_RAD)
            sigma_drift = math.hypot(sigma_drift, omega_h / MERU_TO_RAD_S)
        tilt_deg = max(coarse.sigma_tilt_rad * RAD_TO_DEG, 1e-6)
        az_deg = min(coarse.sigma_heading_rad * RAD_TO_DEG, 180.0) if coarse.heading != "unknown" else tilt_deg
        self.config = cfg.replace(
            sigma_misalignment_deg=tilt_deg, sigma_azimuth_deg=az_deg, sigma_drift_meru=sigma_drift
        )
        self.filter = erection_filter(self.config)
        T = self.feed.profile.period_s
        self.samples_per_epoch = max(1, round(self.config.dt_s / T))
        self.strapdown = Strapdown(self.config.latitude_deg, T)
        self.strapdown.start_at(coarse.mat_0b)
        self._gyro_bias_b = coarse.gyro_bias_b.copy()
        self.state = State.ALIGNING
        return self._process_timed(buf)

    def _process_timed(self, samples: list[Sample]) -> list[EpochResult]:
        """Epochs close on time: a sample across an epoch's end is split there (its increments shared
        in proportion to time, the rates being constant over a sample), so ``t_s`` is exact."""
        assert self.coarse is not None and self.strapdown is not None
        out: list[EpochResult] = []
        dt = self.config.dt_s
        bias = self._gyro_bias_b
        acc = self._acc
        for s in samples:
            d = s.duration_s
            dth = s.dtheta - bias * d
            dv = s.dv
            if s.imputed_dv or s.imputed_dtheta:
                acc.imputed_dv += int(s.imputed_dv)
                acc.imputed_dtheta += int(s.imputed_dtheta)
                if s.imputed_dv and s.imputed_dtheta:
                    acc.lost += max(1, s.gap)
                if s.imputed_dv:  # a held rate: off by the sway's change over the hole, at most
                    q = self.config.quantum_mps
                    self._uncharged[M1] += (0.5 * q) ** 2 * max(1, s.gap)
                    self._uncharged[M2] += (0.5 * q) ** 2 * max(1, s.gap)
                    self._has_uncharged = True
                if s.gap > 2 * SHORT_MEAN:
                    self._uncharged += self._gap_noise(s.gap)
                    self._has_uncharged = True
            else:
                acc.received += 1
            self._last_wire_index = s.index
            self.n_samples += max(1, s.gap) if (s.imputed_dv and s.imputed_dtheta) else 1
            while d > 0.0:
                boundary = (self.filter.epoch + 1) * dt
                left = boundary - self._t_s
                if d < left - 1e-9 * dt:
                    self._pending_samples.append(Sample(s.index, dth, dv, duration_s=d))
                    self._t_s += d
                    break
                f = left / d if d > 0 else 1.0
                self._pending_samples.append(Sample(s.index, dth * f, dv * f, duration_s=left))
                dth, dv, d = dth * (1.0 - f), dv * (1.0 - f), d - left
                self._t_s = boundary
                self._flush_strapdown()
                if self._has_uncharged:  # a feed has no running sums: what was imputed stays off
                    acc.q_extra = acc.q_extra + self._uncharged
                    self._uncharged = np.zeros(N_STATES)
                    self._has_uncharged = False
                out.append(self._close_epoch())
                self._feed_back()
                bias = self._gyro_bias_b
                acc = self._acc
                if d <= 1e-12 * dt:
                    break
            if len(self._pending_samples) >= STRAPDOWN_BATCH:
                self._flush_strapdown()
        return out

    def _feed_back(self) -> None:
        """After an epoch, the estimated tilt and drift go into the strapdown (frame 1 turned onto the
        estimate of frame 0, the drift taken off the gyros) and their states back to zero: frame (1)
        stays within the paper's small angles however far a poor gyro would carry it."""
        assert self.strapdown is not None
        theta = np.asarray(self.filter.x[ALPHA : GAMMA + 1])
        if not in_domain(theta):
            return
        mat_12 = self.strapdown.mat_12
        drift_1 = self.filter.zero_states(DRIFT)
        self._gyro_bias_b = self._gyro_bias_b + FEEDBACK_DRIFT_SIGN * (mat_12.T @ drift_1)
        self.filter.zero_states(THETA)
        self.strapdown.start_at(mat_0b_from_angles(*theta) @ mat_12)

    def feed_summary(self) -> dict[str, Any]:
        """The feed's counts and the coarse levelling's answer (in every epoch's JSON ``feed``)."""
        assert self.front is not None
        c = self.coarse
        out = self.front.summary()
        if c is not None:
            out["heading"] = c.heading
            out["rounding"] = self._rounding
            out["coarse"] = {
                "window_s": round(c.window_s, 6),
                "sigma_tilt_arcsec": c.sigma_tilt_rad / ARCSEC_TO_RAD,
                "sigma_heading_deg": c.sigma_heading_rad * RAD_TO_DEG,
                "gyro_bias_deg_s": (c.gyro_bias_b * RAD_TO_DEG).tolist(),
            }
        return out

    def _handle_control(self, msg: can.Message) -> list[EpochResult]:
        data = bytes(msg.data) if msg.data is not None else b""
        if msg.is_remote_frame or msg.is_error_frame or msg.is_fd or len(data) != self._control.length:
            self.control_rejected += 1
            return []
        if data[0] != e2e_crc(msg.arbitration_id, data):
            self.control_rejected += 1
            return []
        cmd = int(self._control.decode(data)["Command"])
        if cmd == Command.START:
            if not self.running:
                self.running = True
                self._reset_stream()
                self.state = State.ALIGNING
        elif cmd == Command.RESET:
            self.reset()
        elif cmd == Command.STOP:
            self.running = False
            self.state = State.WAITING
        else:
            self.control_rejected += 1
        return []

    # -- samples and epochs -------------------------------------------------------------------------
    def _start(self) -> None:
        period = self.native.period_s
        if period is None or period <= 0:
            raise ValueError("the IMU's sample period is unknown")
        n = self.config.dt_s / period
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ValueError(f"the epoch ({self.config.dt_s} s) is not a whole number of samples of {period} s")
        self.samples_per_epoch = round(n)
        self.strapdown = Strapdown(self.config.latitude_deg, period)
        self.native.running = True
        self.state = State.ALIGNING

    def _process(self, samples: list[Sample]) -> list[EpochResult]:
        if self.strapdown is None:
            self._start()
        assert self.strapdown is not None and self.samples_per_epoch is not None
        out: list[EpochResult] = []
        q = self.config.quantum_mps
        N = self.samples_per_epoch
        start = 0
        while start < len(samples):
            to_close = N - (self.n_samples % N)
            part = samples[start : start + to_close]
            start += len(part)
            self._pending_samples += part
            if len(self._pending_samples) >= STRAPDOWN_BATCH:
                self._flush_strapdown()
            acc = self._acc
            for s in part:
                if s.imputed_dv or s.imputed_dtheta:
                    acc.imputed_dv += int(s.imputed_dv)
                    acc.imputed_dtheta += int(s.imputed_dtheta)
                    if s.imputed_dv and s.imputed_dtheta:
                        acc.lost += 1
                    if s.imputed_dv:
                        self._uncharged[M1] += (0.5 * q) ** 2  # a lost count: within half a quantum
                        self._uncharged[M2] += (0.5 * q) ** 2
                        self._has_uncharged = True
                    if s.gap > 2 * SHORT_MEAN:  # a long gap: its noise once, at its first sample
                        if self._gap_left == 0:
                            self._uncharged += self._gap_noise(s.gap)
                            self._has_uncharged = True
                            self._gap_left = s.gap
                        self._gap_left -= 1
                else:
                    acc.received += 1
                if s.synced and self._has_uncharged:  # the IMU's sums recovered everything lost up to here
                    self._uncharged = np.zeros(N_STATES)
                    self._has_uncharged = False
                elif s.baseline and self._has_uncharged:  # first sums mid-stream: the imputed is lost for good
                    acc.q_extra = acc.q_extra + self._uncharged
                    self._uncharged = np.zeros(N_STATES)
                    self._has_uncharged = False
                self._last_wire_index = s.index
            self.n_samples += len(part)
            if self.n_samples % N == 0:
                self._flush_strapdown()
                out.append(self._close_epoch())
        return out

    def _flush_strapdown(self) -> None:
        """Carry the frame over the samples received since the last flush (batched: cheaper)."""
        if self._pending_samples and self.strapdown is not None:
            batch = self._pending_samples
            self._pending_samples = []
            durations = None if self.feed is None else np.array([s.duration_s for s in batch])
            self.strapdown.process(np.array([s.dtheta for s in batch]), np.array([s.dv for s in batch]), durations)

    def _sway_now(self) -> tuple[float, float, float]:
        """The sway the filter works with (fn Hz, tau s, sigma_v m/s): the config's, or the adaptive
        filter's identified one, its sigma_v taken at +1 sigma (a lost stretch is not under-charged)."""
        w = self.filter.sway()
        if w is not None:
            return w.fn_hz, w.tau_s, w.sigma_v_mps * w.sigma_v_factor
        cfg = self.config
        return cfg.sway_freq_hz, cfg.sway_tau_s, cfg.sigma_sway_mps

    def _gap_noise(self, gap: int) -> FloatArray:
        """Variances the filter needs when ``gap`` samples were lost and not (yet) recovered."""
        extra = np.zeros(N_STATES)
        # the stream's sample period: a feed's profile's (its pairer never hears an IMU_Status)
        T = self.front.profile.period_s if self.front is not None else (self.native.period_s or self.config.dt_s)
        d = gap * T
        fn, tau, sigma_v = self._sway_now()
        corr = math.exp(-d / tau) * math.cos(TWO_PI * fn * d)
        sway_var = 2.0 * sigma_v**2 * (1.0 - corr)  # Var(v(t + d) - v(t)) per axis
        extra[M1] = extra[M2] = sway_var
        extra[ALPHA : GAMMA + 1] = (self.settings.gap_attitude_sigma_deg * DEG_TO_RAD) ** 2
        return extra

    def _close_epoch(self) -> EpochResult:
        acc = self._acc
        assert self.strapdown is not None
        m = self.strapdown.m.copy()
        # lost data not recovered yet: this reading is off by it until the next sync corrects it
        r_extra = None
        if self._has_uncharged:
            r_extra = self._uncharged[M1 : M2 + 1].copy()
        q_extra = acc.q_extra if acc.q_extra.any() else None
        est: Estimate
        self._estimate_sent = -1
        if acc.received == 0:
            est = self.filter.predict(q_extra)  # a missing epoch: no sample of it arrived
            updated = False
        else:  # the estimate goes out as soon as the mean is known (the bank's: before its covariance)
            est = self.filter.step(m, q_extra, r_extra, on_mean=self._send_mean if self.sink else None)
            updated = True
        assert self.strapdown is not None
        body = body_angles(est.x, self.strapdown.mat_12)
        if self.sink is not None and self._estimate_sent != est.epoch:  # (a predict: no mean went out)
            self.sink.estimate(est.epoch, body)
            self._estimate_sent = est.epoch
        self._take_deferred()  # the truth of this epoch's last sample, held back until the estimate was out
        sigma_body = body_sigma(est.x, est.P, self.strapdown.mat_12)
        feed_info = None
        if self.feed is not None:
            feed_info = self.feed_summary()
            sigma_body = sigma_body.copy()
            if self.coarse is not None and self.coarse.heading == "unknown":
                sigma_body[0] = math.pi  # the azimuth is not known: said so, with a sigma that says it
            if self._tilt_floor > 0.0:  # accelerometers standing on a count: a level no reading can refine
                sigma_body[1:] = np.hypot(sigma_body[1:], self._tilt_floor)
        if self._level_floor > 0.0:  # an accelerometer bias b is a tilt b/g no reading separates
            sigma_body = sigma_body.copy()
            sigma_body[1:] = np.hypot(sigma_body[1:], self._level_floor)
        ident = self.filter.sway()
        sway = None if ident is None else ident.as_dict()
        self._prepare_next = True
        faults: set[Fault] = set()
        if est.nis is not None and est.nis > self.settings.nis_bound:
            self._nis_high += 1
        else:
            self._nis_high = 0
        if self._nis_high >= self.settings.nis_epochs:
            faults.add(Fault.NIS)
        if not updated:
            faults.add(Fault.MISSING_EPOCH)
        if acc.frames_total and acc.frames_rejected / acc.frames_total > self.settings.max_bad_fraction:
            faults.add(Fault.BAD_FRAMES)
        if acc.lost > 0.5 * (self.samples_per_epoch or 1):
            faults.add(Fault.STALE_INPUT)
        if acc.status_rejected:
            faults.add(Fault.IMU_STATUS)
        if not in_domain(np.asarray(est.x[ALPHA : GAMMA + 1])):
            faults.add(Fault.DIVERGED)
        if self.link_down is not None:
            faults.add(Fault.LINK_LOST)
        self._faults = faults
        conv = self.settings.converged_arcsec * ARCSEC_TO_RAD
        heading_known = not (self.feed is not None and self.coarse is not None and self.coarse.heading == "unknown")
        az_floor = azimuth_floor_rad(np.asarray(est.P), self.config.latitude_deg * DEG_TO_RAD)
        az_reach = self.settings.azimuth_converged_ratio * az_floor
        az_converged = bool(heading_known and not faults and sigma_body[0] <= az_reach)
        # adaptive: a sigma to stand behind only while the sway found is inside the ranges it was given
        trusted = sway is None or not sway["at_edge"]
        self.state = state_of(faults, converged=bool(sigma_body[1] <= conv and sigma_body[2] <= conv and trusted))
        truth, truth_lag = self.truth.at(self._last_wire_index)
        truth_rad = truth_drift = None
        if truth is not None and {"alpha", "beta", "gamma"} <= truth.keys():
            truth_rad = np.array([truth["alpha"], truth["beta"], truth["gamma"]]) * ARCSEC_TO_RAD
        if truth is not None and {"dx", "dy", "dz"} <= truth.keys():
            truth_drift = np.array([truth["dx"], truth["dy"], truth["dz"]]) * MERU_TO_RAD_S
        result = EpochResult(
            epoch=est.epoch,
            t_s=est.t_s,
            sample_index=self._last_wire_index,
            state=self.state,
            updated=updated,
            est_body_rad=body,
            sigma_body_rad=sigma_body,
            x=np.array(est.x),
            sigma_x=est.sigma,
            m=m,
            innovation=None if est.innovation is None else np.array(est.innovation),
            nis=est.nis,
            q_extra=None if q_extra is None else q_extra.copy(),
            r_extra=None if r_extra is None else r_extra.copy(),
            imputed_dv=acc.imputed_dv,
            imputed_dtheta=acc.imputed_dtheta,
            lost_samples=acc.lost,
            frames=self.rx.summary(),
            faults=sorted(f.value for f in faults),
            truth_rad=truth_rad,
            truth_drift_rad_s=truth_drift,
            truth_lag_samples=truth_lag,
            feed=feed_info,
            sway=sway,
            azimuth_floor_rad=az_floor,
            azimuth_converged=az_converged,
            heading_known=heading_known,
            rx_counts=(
                self.rx.rejected + self.control_rejected,
                self.rx.counts[FrameClass.WRONG_CRC],
                self.rx.counts[FrameClass.WRONG_SEQUENCE],
                self.rx.e2e.lost,
            ),
            estimate_sent=self._estimate_sent == est.epoch,
        )
        self._acc = _EpochAcc()
        return result

    def _send_mean(self, x: FloatArray) -> None:
        """The filter's ``on_mean``: this epoch's estimate to the sink from its mean (the adaptive bank's
        before its covariance is summed over the models)."""
        assert self.sink is not None
        epoch = self.filter.epoch
        assert self.strapdown is not None
        self.sink.estimate(epoch, body_angles(x, self.strapdown.mat_12))
        self._estimate_sent = epoch

    def _event(self, kind: str, detail: str) -> None:
        """A state change between epochs: kept, and to the sink."""
        self.events.append((kind, detail))
        if self.sink is not None:
            self.sink.event(kind, detail)

    # -- time ---------------------------------------------------------------------------------------
    def tick(self, now: float) -> bool:
        """Stale-input check at time ``now`` (the frames' time base); True when the state changed.

        Before any sample came, ``stale_s`` after the first tick without one is a FAULT ``stale_input``
        too (and :attr:`no_input_reported` is set once), so that a service on a silent bus says so.
        """
        if not self.running:
            return False
        if self._last_sample_time is None:
            if self._first_tick is None:
                self._first_tick = now
            if not self.no_input_reported and now - self._first_tick > self.settings.stale_s:
                self.no_input_reported = True
                self.state = State.FAULT
                self._faults.add(Fault.STALE_INPUT)
                if self.front is not None and self.front.other_frames + self._acc.frames_total > 0:
                    self._faults.add(Fault.NO_FEED_FRAMES)
                    self.feed_problem = self.front.no_frames_text(self.front.other_frames + self._acc.frames_total)
                return True
            return False
        if now - self._last_sample_time > self.settings.stale_s and self.state is not State.FAULT:
            self.state = State.FAULT
            self._faults.add(Fault.STALE_INPUT)
            return True
        return False

    @property
    def faults(self) -> list[str]:
        """The faults in force: the last epoch's, and those raised between epochs."""
        faults = self._faults | ({Fault.LINK_LOST} if self.link_down is not None else set())
        return sorted(f.value for f in faults)

    def lose_link(self, why: str) -> None:
        """The link is gone (FAULT ``link_lost`` until :meth:`restore_link`); the state is kept."""
        self.link_down = why
        self.state = State.FAULT

    def restore_link(self) -> None:
        """The link is back: the next epochs say whether the stream is sound again."""
        self.link_down = None
