"""The erection service's core: frames in, epochs out. No I/O here, so live runs and replays share it.

The pipeline, one way (``docs/architecture.md`` draws it):

1. an item is sorted once: control (the configured ID), the IMU's (:attr:`ErectionService.imu`, its
   front end, whichever it is: a feed profile's, :func:`~.fronts.front_end` by its link, or the
   contract's own, :class:`~.front_native.NativeFront`, E2E by the
   :class:`~sdins.protocol.receive.ReceiveClassifier`), the emulator's truth (to the
   :class:`~.scoring.TruthScorer`), or the contract's other frames;
2. the front end turns its items into :class:`~.samples.Sample` s (body axes, losses imputed);
3. each sample is counted into the open epoch (:class:`~.ledger.EpochLedger`), cut where epochs end
   (:mod:`.epochs`: counted in samples, or on time for a feed) and carried by the strapdown;
4. an epoch's end goes to the :class:`~.closer.EpochCloser`: the filter's step, the estimate to the
   sinks at once (:class:`~.events.EstimateReady`), then the body's angles, sigma and faults in an
   :class:`~.results.EpochResult`, scored against the truth, to the sinks (:class:`~.events.EpochClosed`)
   and returned by :meth:`ErectionService.handle`. Every output is a :class:`~.sink.Sink`, pushed to.

A feed's stream first fills a coarse window (:mod:`.levelling`), then starts frame (1) on its answer.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import can
import numpy as np
from numpy.typing import NDArray

from sdins.protocol.codec import Codec
from sdins.protocol.contract import ERECT_CONTROL_SECURED_ID, Command, Reason, State
from sdins.protocol.receive import FrameClass, ReceiveClassifier
from sdins.protocol.secoc import FreshnessVerifier, OutputSigner
from sdins.protocol.units import GRAVITY_MPS2, MICRO_G_TO_MPS2

from .closer import Context, EpochCloser
from .config import ErectionConfig, ServiceConfig
from .control import ControlReader
from .epochs import Carrier, CountedEpochs, TimedEpochs, samples_per_epoch
from .faults import Fault
from .feed_setup import FeedSetup, with_wire_noise
from .filters import OneRunFilter, erection_filter, sway_in_use
from .front_native import NativeFront
from .fronts import FeedFront, FrontEnd, front_end
from .health import InputHealth
from .ledger import EpochLedger, gap_noise
from .levelling import CoarseWindow, Levelled, feed_summary
from .results import EpochResult
from .samples import Sample
from .scoring import TruthScorer
from .shadow import LossShadow
from .sink import EventRoute, Sink
from .strapdown import Strapdown

FloatArray = NDArray[np.floating[Any]]


class ErectionService(InputHealth, EventRoute):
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
    control_verifier : FreshnessVerifier, optional
        The control key's: only authenticated ``ERECT_ControlSecured`` frames are obeyed
        (:mod:`sdins.protocol.secoc`). None: ``ERECT_Control`` on ``control_id``, unauthenticated.
    output_signer : OutputSigner, optional
        The output key's: the outputs put an ``ERECT_Authenticator`` after each frame it signs.
    sinks : sequence of Sink, optional
        Where the outputs go (:mod:`.sink`): every event, in order (:meth:`attach` adds one later).
    max_epochs : int, optional
        The run's last epoch: after this many closed, the service takes nothing more (:attr:`done`).
    """

    def __init__(
        self,
        config: ErectionConfig | None = None,
        service: ServiceConfig | None = None,
        codec: Codec | None = None,
        feed: FeedSetup | None = None,
        control_verifier: FreshnessVerifier | None = None,
        output_signer: OutputSigner | None = None,
        sinks: Sequence[Sink] = (),
        max_epochs: int | None = None,
    ) -> None:
        if max_epochs is not None and max_epochs < 0:
            raise ValueError(f"max_epochs must be >= 0, got {max_epochs!r}")
        self.sinks: list[Sink] = list(sinks)
        self.max_epochs = max_epochs
        self.epochs_closed = 0  # epochs closed (and sent to the sinks) since the service was made
        self.config = config if config is not None else ErectionConfig()
        self.settings = service if service is not None else ServiceConfig()
        self.codec = codec if codec is not None else Codec.load()
        self.feed = feed
        self._ids = {n: self.codec[n].frame_id for n in self.codec.messages}
        self.front: FeedFront | None = None  # a feed profile's front end (None: the contract's own frames)
        self._tilt_floor = 0.0  # rad: the level's floor of accelerometers standing on a count (a feed's)
        if feed is not None:
            self._feed_config = self.config  # the user's (the profile's grade), before the wire's noise
            self.config, self._tilt_floor = with_wire_noise(self.config, feed.profile)
            self.front = front_end(feed, set(self._ids.values()))
        self.rx = ReceiveClassifier(self.codec)
        self.closer = EpochCloser(self.settings, self._emit)
        self.scorer = TruthScorer(self._ids, self.rx)
        quantum = self.config.quantum_mps if feed is None else None  # (a feed's readings have their own)
        self.native = NativeFront.from_codec(
            self.codec, quantum, self.config.dt_s, self.settings.max_index_jump_s, self.rx, self._status_refused
        )
        #: The IMU's front end, whichever it is: a feed profile's, or the contract's own frames'.
        self.imu: FrontEnd[Any] = self.front if self.front is not None else self.native
        self.control = ControlReader(self.codec, control_verifier)
        self.output_signer = output_signer  # the outputs' (:class:`~.results.ErectFrames` signs with it)
        self.content_rejected = 0  # E2E-valid frames whose content the service refuses (counted in rx too)
        self.filter: OneRunFilter = erection_filter(self.config)
        self.levelled: Levelled | None = None  # a feed's coarse window, levelled (None: not yet)
        self.feed_problem: str | None = None  # why a feed's stream is not taken (FAULT no_feed_frames)
        self.events: list[tuple[str, str]] = []  # (kind, text) found between epochs: every one, in order
        self.end_of_stream: dict[str, Any] | None = None  # EMU_EndOfStream's values once it came
        self.link_down: str | None = None  # why the link is down (FAULT link_lost), None while it is up
        self._first_tick: float | None = None
        self.no_input_reported = False
        self.running = self.settings.autostart
        self.state = State.WAITING
        self._prepare_next = False
        self._level_floor = self.config.accel_bias_ug * MICRO_G_TO_MPS2 / GRAVITY_MPS2  # rad (b/g)
        self._reset_stream()

    @property
    def samples_per_epoch(self) -> int | None:
        """The stream's samples in an epoch (None before the stream started)."""
        return None if self.carrier is None else self.carrier.clock.samples_per_epoch

    # -- lifecycle ----------------------------------------------------------------------------------
    def _reset_stream(self) -> None:
        self._take_held()  # (the old stream's)
        self.filter.reset()
        self.imu.reset()
        self.ledger = EpochLedger(self.config.quantum_mps, self._gap_noise)
        self.closer.nis_high = 0
        self.carrier: Carrier | None = None  # frame (1) and the epochs' ends (None: the stream not started)
        self.n_samples = 0  # the stream's samples processed since sample 0
        self._faults: set[Fault] = set()
        self.shadow = LossShadow()  # a feed's filter without what its bridges owed (once one did)
        self._last_sample_time: float | None = None
        self._last_wire_index = 0
        self.window: CoarseWindow | None = None  # a feed's coarse window (None: the contract's, or levelled)
        if self.front is not None:
            self.window = CoarseWindow(self.settings.coarse_level_s, self._feed_config, self.front.setup, self.front)
            self.levelled = None

    def reset(self) -> None:
        """RESET: the filter back to its prior; sample 0 is the next one received."""
        self._reset_stream()
        self.rx.reset_sequence()
        if self.running:
            self.state = State.ALIGNING

    # -- frames -------------------------------------------------------------------------------------
    def handle(self, item: object) -> list[EpochResult]:
        """Process one item of the link (a CAN frame; a serial line's read; a front end's own kind);
        returns the epochs it closed (usually none).

        Raises
        ------
        ValueError
            For an item that is no CAN frame and that no front end takes.
        """
        if self.done:
            return []
        if self._prepare_next:  # the item after an epoch's: its covariances ahead, off the latency path
            self._prepare_next = False
            self.filter.prepare()
        msg = item if isinstance(item, can.Message) else None
        if msg is not None and not msg.is_extended_id:  # (control first: its ID may be any the user set)
            if msg.arbitration_id == self.settings.control_id:
                return self._handle_control(msg)
            if msg.arbitration_id == ERECT_CONTROL_SECURED_ID and self.control.authenticated:
                return self._handle_control(msg, secured=True)
        if self.imu.takes(item):  # (the IMU's: a feed's frames or reads, or the contract's IMU frames)
            return self._handle_front(item)
        if msg is None:
            raise ValueError(f"a {type(item).__name__} item, and no front end takes it (a feed profile of its link?)")
        if self.scorer.is_truth(msg):  # the emulator's truth, to its own listener: off the estimate's path
            if self._closing_sample_next():
                self.scorer.hold(msg)  # the truth of the sample that closes an epoch: once the estimate is out
            else:
                self.scorer.take([msg], self.ledger.counts)
            return []
        return self._handle_contract(msg)

    def _closing_sample_next(self) -> bool:
        """True when the next sample of the contract's stream closes an epoch."""
        n = self.samples_per_epoch
        return self.feed is None and n is not None and self.n_samples % n == n - 1

    def _take_held(self) -> None:
        """The truth frames held back (:meth:`handle`), checked and stored now, in their order."""
        if held := self.scorer.release():
            self.scorer.take(held, self.ledger.counts)

    def _handle_contract(self, msg: can.Message) -> list[EpochResult]:
        """A frame of the contract's IDs that is not the IMU front end's (nor control): E2E-checked and
        counted, then an ``EMU_EndOfStream`` kept; the rest is not the service's to use (a feed's run:
        the contract's IMU frames are not its stream)."""
        r = self.rx.classify(msg)
        counts = self.ledger.counts
        counts.frames_total += 1
        if not r.frame_class.accepted or r.values is None:
            if r.frame_class not in (FrameClass.REPEATED,):
                counts.frames_rejected += 1
            return []
        name, v = r.message, r.values
        if name == "ERECT_Control":  # a control frame from an ID other than the configured one
            self.control.elsewhere += 1
        elif name == "EMU_EndOfStream":
            self.end_of_stream = {
                "reason": "COMPLETE" if int(v["Reason"]) == Reason.COMPLETE else "STOPPED",
                "samples": int(v["Samples"]),
            }
        return []

    def _handle_front(self, item: object) -> list[EpochResult]:
        """An item the IMU's front end takes: read, counted, and (running) what it gave into samples."""
        r = self.imu.read(item)
        counts = self.ledger.counts
        counts.frames_total += r.frames
        counts.frames_rejected += r.refused  # (the front end's: DLC, CRC, E2E, checksum, value)
        if not self.running or not r.readings:
            return []
        samples = self.imu.samples(r.readings)
        if not samples:
            return []
        self._last_sample_time = r.time_s  # (a sample came: the stale-input check's and the latency's time)
        return self._take(samples)

    def _status_refused(self) -> None:
        """An ``IMU_Status`` that passed E2E but cannot be used (:class:`~.front_native.NativeFront`)."""
        self.content_rejected += 1
        counts = self.ledger.counts
        counts.frames_rejected += 1
        counts.status_rejected += 1

    def finish(self) -> list[EpochResult]:
        """The end of the stream: release the samples still waiting for frames (imputed)."""
        if self.done:
            return []
        self._take_held()
        if not self.running:
            return []
        out = self._take(self.imu.flush_readings())
        out += self._take(self.imu.flush_losses())  # the last losses, found now
        if self.window is not None and self.window.samples:  # shorter than the window: level on what came
            out += self._level_coarsely()
        return out

    def _handle_control(self, msg: can.Message, secured: bool = False) -> list[EpochResult]:
        control = self.control
        cmd = control.secured(msg) if secured else control.command(msg)
        if cmd is None and (text := control.refusal_to_tell(msg)) is not None:
            self.report("control_refused", text)
        if cmd is None:
            return []
        if cmd == Command.START and not self.running:
            self.running = True
            self._reset_stream()
            self.state = State.ALIGNING
        elif cmd == Command.RESET:
            self.reset()
        elif cmd == Command.STOP:
            self.running = False
            self.state = State.WAITING
        else:  # (START while running: nothing to do, and nothing to say)
            return []
        how = "signed (ERECT_ControlSecured)" if secured else f"unauthenticated (ID 0x{msg.arbitration_id:03X})"
        self.report("control", f"{cmd.name} obeyed, {how}")
        return []

    # -- the stream's start -------------------------------------------------------------------------
    def _start_counted(self) -> None:
        """The contract's stream: its period known, epochs of N samples, frame (1) on frame 0."""
        period = self.native.period_s
        clock = CountedEpochs(samples_per_epoch(self.config.dt_s, period))
        assert period is not None
        self.carrier = Carrier(clock, Strapdown(self.config.latitude_deg, period))
        self.native.running = True
        self.state = State.ALIGNING

    def _take(self, samples: list[Sample]) -> list[EpochResult]:
        """The front end's samples, by the stream's start: a feed's into its coarse window until it
        levels; the contract's start frame (1) on the first (its period known); then run."""
        if not samples:
            return []
        if self.window is not None:
            return self._level_coarsely() if self.window.add(samples) else []
        if self.carrier is None:
            self._start_counted()
        return self._run(samples)

    def _level_coarsely(self) -> list[EpochResult]:
        """The coarse window is full: level, start frame (1) there, then run the window's samples."""
        assert self.feed is not None and self.window is not None
        lev, window = self.window.level()
        self.config, self._tilt_floor = lev.config, lev.tilt_floor_rad
        self.ledger.quantum_mps = self.config.quantum_mps  # (the readings' quantum, as they round)
        if lev.coarse is None:  # FAULT coarse_level; the window fills again
            if self.feed_problem != lev.problem:
                self.report(Fault.COARSE_LEVEL.value, str(lev.problem))
            self.feed_problem = lev.problem
            self._faults.add(Fault.COARSE_LEVEL)
            self.state = State.FAULT
            return []
        self.levelled, self.window = lev, None
        self.feed_problem = None  # levelled: whatever stood in the way before is gone
        self.filter = erection_filter(self.config)
        T = self.feed.profile.period_s
        strapdown = Strapdown(self.config.latitude_deg, T)
        strapdown.start_at(lev.coarse.mat_0b)
        self.carrier = Carrier(TimedEpochs(self.config.dt_s, T), strapdown, lev.coarse.gyro_bias_b)
        self.carrier.on_bridged = self.ledger.bridged
        self.state = State.ALIGNING
        return self._run(window)

    # -- samples and epochs -------------------------------------------------------------------------
    def _run(self, samples: list[Sample]) -> list[EpochResult]:
        """Samples through the ledger and the carrier; the epochs they close."""
        carrier = self.carrier
        assert carrier is not None
        out: list[EpochResult] = []
        for s in samples:
            if self.done:  # (the run's last epoch closed: the rest is left alone, not even counted)
                break
            self.n_samples += self.ledger.tally(s)
            self._last_wire_index = s.index
            for _ in carrier.carry(s):
                if self.done:
                    break
                if carrier.clock.charges_each_epoch:
                    self.ledger.charge()
                out.append(self._close_epoch())
                if carrier.clock.feeds_back and carrier.feed_back(self.filter):
                    self.shadow.fed_back()
        return out

    def _gap_noise(self, gap: int) -> FloatArray:
        """Variances the filter needs when ``gap`` samples were lost and not (yet) recovered."""
        # the stream's sample period: a feed's profile's (its pairer never hears an IMU_Status)
        T = self.front.profile.period_s if self.front is not None else (self.native.period_s or self.config.dt_s)
        return gap_noise(gap, T, sway_in_use(self.filter, self.config), self.settings.gap_attitude_sigma_deg)

    def _close_epoch(self) -> EpochResult:
        assert self.carrier is not None
        sd, counts = self.carrier.strapdown, self.ledger.counts
        extras = self.ledger.extras(sd.mat_12)
        if self.front is not None and self.ledger.bridge_owed:
            self.shadow.start(self.filter)  # (once: the filter as it was before the bridges owed anything)
        m = sd.m.copy()
        stepped = self.closer.step(self.filter, m, sd.mat_12, counts, extras, self._last_sample_time)
        self._take_held()  # the truth of this epoch's last sample, held back until the estimate was out
        coarse = None if self.levelled is None else self.levelled.coarse
        heading_known = coarse is None or coarse.heading != "unknown"
        ctx = Context(
            latitude_deg=self.config.latitude_deg,
            sample_index=self._last_wire_index,
            samples_per_epoch=self.samples_per_epoch,
            tilt_floor_rad=self._tilt_floor if self.feed is not None else 0.0,
            level_floor_rad=self._level_floor,
            heading_known=heading_known,
            link_down=self.link_down is not None,
            frames=self.rx.summary(),
            rx_counts=self.rx.counters(self.control.rejected_total),
            feed=None if self.front is None else feed_summary(self.front, self.levelled),
            control=self.control.summary() if self.control.authenticated or self.control.frames else None,
        )
        result, self._faults = self.closer.result(stepped, counts, self.filter, ctx)
        if self.shadow.filter is not None:
            self.shadow.share(result, m, counts.received > 0, self.ledger.extras(), sd.mat_12, ctx)
        self.state = result.state
        self.scorer.score(result)
        self._prepare_next = True
        self.ledger.next_epoch()
        self._closed(result)
        return result
