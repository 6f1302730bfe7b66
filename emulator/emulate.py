"""The IMU emulator's run loop (``sdins emulate`` is its command line, :mod:`sdins.tools.commands.emulate`).

Samples are paced to deadlines (``time.perf_counter_ns``; sample k is due at ``start + (k+1) T / K``,
i.e. ``due += period`` without drift), or sent as fast as the bus takes them with ``--fast``. A
producer thread generates the samples ahead of the deadlines. The run ends with ``EMU_EndOfStream``
(the samples sent, and whether the run was complete), after which a service knows it has everything;
on a pty the emulator then waits (a few seconds at most) until the peer has read it all. Ctrl-C and
SIGTERM stop after the current sample's frames (nothing half-sent) within a second, and the bus is
shut down.
"""

from __future__ import annotations

import logging
import math
import queue
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import numpy as np
from numpy.typing import NDArray

from sdins.protocol.codec import Codec
from sdins.protocol.contract import Reason
from sdins.protocol.feeds import FeedProfile
from sdins.protocol.progress import Progress
from sdins.protocol.serial.profile import BITS_PER_BYTE_ON_THE_LINE, SerialProfile

from .frames import FrameSource
from .intruder import Intruder
from .recorded import RecordedImu, RecordedSamples
from .scenario import Scenario
from .stats import EmulatorStats, check_wire_quanta
from .wire import Frame

log = logging.getLogger(__name__)

SEND_RETRY_S = 1.0  # how long a refused send (a full transmit queue) is retried before it counts as failed
DRAIN_S = (5.0, 0.3)  # how long the pty waits for the peer to read everything: after a run, after Ctrl-C


class Emulator:
    """Runs a scenario onto a bus.

    Parameters
    ----------
    scenario : Scenario
    bus : can.BusABC
    seed : int
    speed : float or None
        Real-time factor K (1 = real time); None sends as fast as the bus takes the frames.
    record : path, optional
        Also write every frame sent to this ``.log``/``.asc``/``.blf`` file.
    status : Progress, optional
        Where a one-line live status goes (the command line's stderr).
    feed : FeedProfile or SerialProfile, optional
        The IMU's profile (None: the native pulse-count frames).
    mount : ndarray, shape (3, 3), optional
        ``body = mount @ sensor`` (the profile's by default).
    samples : RecordedSamples, optional
        A recording played in place of the emulated pad (:mod:`.recorded`; a feed is needed).
    intruder : Intruder, optional
        Control frames of a node without the key, sent with the samples they are due by (a CAN bus).
    truth : can.BusABC, optional
        A serial IMU's side channel (:mod:`sdins.protocol.udp_frames`): the truth's frames, each before
        its sample's datagram, and ``EMU_EndOfStream`` after the last (the line itself carries none).
    """

    def __init__(
        self,
        scenario: Scenario,
        bus: can.BusABC,
        *,
        seed: int = 0,
        speed: float | None = 1.0,
        record: str | Path | None = None,
        status: Progress | None = None,
        codec: Codec | None = None,
        feed: FeedProfile | SerialProfile | None = None,
        mount: NDArray[np.floating[Any]] | None = None,
        samples: RecordedSamples | None = None,
        intruder: Intruder | None = None,
        truth: can.BusABC | None = None,
    ) -> None:
        if speed is not None and not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be > 0 (a real-time factor), got {speed!r}")
        self.scenario = scenario
        self.bus = bus
        self.codec = codec if codec is not None else Codec.load()
        if feed is None:
            check_wire_quanta(scenario, self.codec)
        elif not math.isclose(scenario.period_s, feed.period_s, rel_tol=1e-9):
            raise ValueError(
                f"scenario rate_hz = {scenario.rate_hz:g} Hz, but feed {feed.name!r} runs at "
                f"{1.0 / feed.period_s:g} Hz (period_s = {feed.period_s:g} s)"
            )
        self.speed = speed
        self.status = status
        self.source = FrameSource(scenario, self.codec, seed, feed=feed, mount=mount, samples=samples)
        self.stats = EmulatorStats(faults=self.source.log)
        self._stop = threading.Event()
        # a serial profile's datagrams go to bus.write (a SerialPty or port), its bytes at the line's time
        self.serial = isinstance(feed, SerialProfile)
        self._byte_ns = 1e9 * BITS_PER_BYTE_ON_THE_LINE / feed.baud if isinstance(feed, SerialProfile) else 0.0
        self._writer: Any = None
        if record is not None and isinstance(feed, SerialProfile):
            from sdins.protocol.serial.capture import CaptureWriter

            self._writer = CaptureWriter(record, feed.baud)
        elif record is not None:
            self._writer = can.Logger(str(record))
        self.on_sample: Callable[[int], None] | None = None
        if intruder is not None and self.serial:
            raise ValueError("the intruder's control frames go on a CAN bus, not a serial IMU's line")
        self.intruder = intruder
        if truth is not None and not self.serial:
            raise ValueError("the truth rides on the CAN bus already: a side channel is a serial IMU's")
        self.truth = truth
        self._wall_start: float | None = None
        self.duration_s: float | None = None

    def stop(self) -> None:
        """Ask the run to end after the current sample's frames."""
        self._stop.set()

    @property
    def stopping(self) -> bool:
        """Whether :meth:`stop` was called (or the run ended)."""
        return self._stop.is_set()

    def _chunks(self, n_samples: int, chunk: int, out: queue.Queue[list[Frame] | None]) -> None:
        try:
            done = 0
            while done < n_samples and not self._stop.is_set():
                m = min(chunk, n_samples - done)
                frames = self.source.next(m)
                done += m
                while not self._stop.is_set():
                    try:
                        out.put(frames, timeout=0.1)
                        break
                    except queue.Full:
                        continue
        finally:
            while True:  # the end marker, unless the consumer stopped (it no longer reads a full queue)
                try:
                    out.put(None, timeout=0.1)
                    break
                except queue.Full:
                    if self._stop.is_set():
                        break

    def _send(self, fr: Frame) -> bool:
        if self.serial:
            return self._write_datagram(fr)
        msg = can.Message(arbitration_id=fr.arbitration_id, data=fr.data, is_extended_id=fr.extended)
        if self.speed is None:  # a bus that keeps the sender's time (python-can's virtual one) sees scenario time
            msg.timestamp = self._record_time(fr.k)
        deadline = time.monotonic() + SEND_RETRY_S
        while True:
            try:
                self.bus.send(msg, timeout=SEND_RETRY_S)
                break
            except can.CanOperationError:
                if time.monotonic() > deadline:
                    self.stats.send_failed += 1
                    return False
                time.sleep(0.001)
        if self._writer is not None:
            msg.timestamp = self._record_time(fr.k)
            self._writer.on_message_received(msg)
        return True

    def _inject(self, k: int) -> None:
        """The intruder's frames due by sample ``k``'s end."""
        assert self.intruder is not None
        for what, msg in self.intruder.frames(k):
            try:
                self.bus.send(msg, timeout=SEND_RETRY_S)
            except can.CanOperationError:
                self.stats.send_failed += 1
                continue
            self.stats.injected += 1
            log.info("intruder: %s at sample %d", what, k)
            if self._writer is not None:
                msg.timestamp = self._record_time(k)
                self._writer.on_message_received(msg)

    def _write_datagram(self, fr: Frame) -> bool:
        """A serial datagram: on the line when its last byte would have left the wire (paced runs), then
        recorded with that time. The truth's frames are not the line's: they go to the side channel
        (:attr:`truth`), or nowhere."""
        if not fr.imu:
            return self._send_truth(can.Message(arbitration_id=fr.arbitration_id, data=fr.data, is_extended_id=False))
        if self.speed is not None:
            self._wait_until(time.perf_counter_ns() + round(len(fr.data) * self._byte_ns / self.speed))
        ok = bool(self.bus.write(fr.data))  # type: ignore[attr-defined]  # (a SerialPty or SerialWriter)
        if not ok:
            self.stats.send_failed += 1
        if self._writer is not None:
            self._writer.write(fr.data, self._record_time(fr.k))
        return ok

    def _record_time(self, k: int) -> float:
        """A recorded frame's time: the wall clock when paced; with ``--fast``, the run's start plus its
        sample's end in scenario time, so that a recording looks like the stream it emulates (a feed
        timed on arrival replays with its samples' spacing)."""
        if self.speed is not None or self._wall_start is None:
            return time.time()
        return self._wall_start + (k + 1) * self.scenario.period_s

    def run(self, duration_s: float) -> EmulatorStats:
        """Send ``duration_s`` of scenario time (or until :meth:`stop`)."""
        sc = self.scenario
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise ValueError(f"duration must be > 0 s, got {duration_s!r}")
        n_samples = round(duration_s * sc.rate_hz)
        if isinstance(self.source.imu, RecordedImu):  # (a recording ends where it ends)
            n_samples = min(n_samples, self.source.imu.n_samples)
            duration_s = min(duration_s, n_samples * sc.period_s)
        self.duration_s = duration_s
        chunk = max(1, min(n_samples, max(16, round(sc.rate_hz / 10))))  # 0.1 s, at least 16 samples
        q: queue.Queue[list[Frame] | None] = queue.Queue(maxsize=8)
        producer = threading.Thread(
            target=self._chunks, args=(n_samples, chunk, q), name="emulator-producer", daemon=True
        )
        old_switch = sys.getswitchinterval()
        if self.speed is not None:
            sys.setswitchinterval(2e-4)  # the producer must not hold the GIL across a deadline
        period_ns = None if self.speed is None else round(sc.period_s * 1e9 / self.speed)
        producer.start()
        start_ns = time.perf_counter_ns()
        self._wall_start = time.time()
        last_status = 0.0
        st = self.stats
        try:
            current_k = -1
            while True:
                frames = q.get()
                if frames is None:
                    break
                if self.truth is not None:  # a serial IMU's side channel: a chunk's truth ahead of its datagrams
                    frames = self._truth_first(frames)
                for fr in frames:
                    if fr.k != current_k:  # a new sample: its deadline first, then stop requests
                        if self._stop.is_set():
                            st.stopped_early = True
                            raise _StopRequestedError
                        current_k = fr.k
                        st.samples = fr.k + 1
                        if period_ns is not None:
                            due = start_ns + (fr.k + 1) * period_ns
                            self._wait_until(due)
                            st.lateness.add((time.perf_counter_ns() - due) / 1e3)
                        if self.on_sample is not None:
                            self.on_sample(fr.k)
                        if self.intruder is not None:
                            self._inject(fr.k)
                    if self._send(fr):
                        st.frames_sent += 1
                        if not fr.imu:
                            st.truth_frames += 1
                self._drain()
                now = time.monotonic()
                if self.status is not None and now - last_status > 0.5:
                    last_status = now
                    self._show_status()
        except _StopRequestedError:
            pass
        finally:
            self._stop.set()
            self._end_of_stream()
            producer.join(timeout=1)
            sys.setswitchinterval(old_switch)
            st.elapsed_s = (time.perf_counter_ns() - start_ns) / 1e9
            if self._writer is not None:
                self._writer.close() if self.serial else self._writer.stop()
            if self.status is not None:
                self._show_status(final=True)
        return st

    def _truth_first(self, frames: list[Frame]) -> list[Frame]:
        """A chunk's truth frames sent on the side channel now, ahead of the chunk's datagrams (a
        reader has each sample's truth before the sample, however the two links are scheduled); the
        datagrams returned."""
        st = self.stats
        for fr in frames:
            if not fr.imu and self._send_truth(
                can.Message(arbitration_id=fr.arbitration_id, data=fr.data, is_extended_id=False)
            ):
                st.truth_frames += 1  # (beside the line: frames_sent counts its datagrams)
        return [fr for fr in frames if fr.imu]

    def _send_truth(self, msg: can.Message) -> bool:
        """A frame on the serial IMU's side channel (False: there is none, or it failed)."""
        if self.truth is None:
            return False
        try:
            self.truth.send(msg)
        except can.CanError:
            self.stats.send_failed += 1
            return False
        return True

    def _end_of_stream(self) -> None:
        """``EMU_EndOfStream``: every frame of the run was sent before it (a serial line's on its side
        channel, after the line was drained)."""
        st = self.stats
        reason = Reason.STOPPED if st.stopped_early else Reason.COMPLETE
        msg = self.codec.encode_frame("EMU_EndOfStream", {"Reason": int(reason), "Samples": st.samples}, counter=0)
        if self.serial:
            drain = getattr(self.bus, "drain", None)
            if self.truth is not None and callable(drain):
                drain(DRAIN_S[0])  # (the reader has the line's last datagram before it hears the end)
            if self._send_truth(msg):
                st.truth_frames += 1
            return
        try:
            self.bus.send(msg, timeout=SEND_RETRY_S)
            st.frames_sent += 1
        except can.CanError:
            st.send_failed += 1
        if self._writer is not None:
            msg.timestamp = self._record_time(st.samples)
            self._writer.on_message_received(msg)

    def _drain(self) -> None:
        """Read and drop what others sent (once per chunk): an unread receive queue grows without
        bound on a virtual bus, and fills the pty link until the service's sends block."""
        if self.serial:
            return  # (an IMU does not read its line)
        try:
            while self.bus.recv(0) is not None:
                self.stats.frames_heard += 1
        except can.CanError:
            pass  # reading is a courtesy; sending is the job

    @staticmethod
    def _wait_until(due_ns: int) -> None:
        while True:
            left = due_ns - time.perf_counter_ns()
            if left <= 0:
                return
            if left > 1_000_000:
                time.sleep(min(left - 500_000, 100_000_000) / 1e9)  # sleep to within 0.5 ms, then spin
            elif left > 200_000:
                time.sleep(0)

    def _show_status(self, final: bool = False) -> None:
        st, sc = self.stats, self.scenario
        t = st.samples * sc.period_s
        total = f"/{self.duration_s:g}" if self.duration_s else ""
        f = st.faults
        faults = (
            f"drop {f.dropped} burst {f.burst_lost} silent {f.silenced} crc {f.bad_crc} dup {f.duplicated} "
            f"swap {f.reordered} restart {f.restarts}"
        )
        late = f" late p99 {st.lateness.percentile(99):.0f} us" if st.lateness.n else ""
        head = f"[emulate {sc.name}] t={t:8.2f}{total} s  samples {st.samples}  frames {st.frames_sent}"
        assert self.status is not None
        self.status.show(f"{head}  {faults}{late}   ")
        if final:
            self.status.end()


class _StopRequestedError(Exception):
    pass
