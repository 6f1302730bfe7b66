"""Frames of a feed profile in, readings out: one :class:`Reading` per IMU sample, sensor axes, SI.

Every frame is counted in one class (:attr:`FeedDecoder.counts`): a sample's frame (``frames``), an ID
the profile does not know (``unknown_id``), a J1939 frame of the profile's PGN from another source
than the one locked (``other_source``), a wrong DLC, a CRC or counter that does not check, a value
that cannot be (``bad_value``), a frame its sample already has (``repeated_frame``; of two, the one
nearer the last sample's values is kept), a second time frame for one sample (``time_conflict``; the
one that follows the last sample's time is kept), data before any time frame (``no_time``). A frame is
judged before it is believed: a J1939 parameter in SAE J1939-71's ranges that mean no value
(``not_available`` 0xFF.., ``error_indicator`` 0xFE.., ``reserved_value`` 0xFB..0xFD..), one of the
profile's ``[invalid]`` raw values (``invalid_value``), a reading beyond the profile's ``[limits]``
of what an IMU on a pad can read (``beyond_limits``). Nothing here raises on a frame.

>>> import can
>>> from .profile_toml import load_profile
>>> dec = FeedDecoder(load_profile("j1939"))
>>> dec.feed(can.Message(arbitration_id=0x0CF02A80, data=bytes.fromhex("007D007D007D0005"), is_extended_id=True))
[]
>>> r, = dec.feed(can.Message(arbitration_id=0x08F02D80, data=bytes.fromhex("007D007DD5800000"),
...                           is_extended_id=True, timestamp=1.0))
>>> r.gyro.tolist(), [round(a, 6) for a in r.accel.tolist()], hex(dec.source)
([0.0, 0.0, 0.0], [0.0, 0.0, 9.81], '0x80')
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from typing import Any, cast

import can
import cantools.j1939
import numpy as np
from can.typechecking import CanFilter
from cantools.database.can import Message
from numpy.typing import NDArray

from ..crc import crc8
from .arrival import FASTEST_PACE, LeaderLearner, MeanStep
from .judge import FrameJudge
from .profile import FeedProfile
from .reading import Reading
from .unpack import compile_unpacker
from .values import SampleValues

FloatArray = NDArray[np.floating[Any]]
#: The classes every frame the decoder is given falls in, one each (:attr:`FeedDecoder.counts` has also
#: ``samples`` and ``incomplete``: of the readings).
FRAME_CLASSES = (
    "frames",
    "unknown_id",
    "other_source",
    "wrong_dlc",
    "bad_crc",
    "bad_value",
    "not_available",
    "error_indicator",
    "reserved_value",
    "invalid_value",
    "beyond_limits",
    "repeated_frame",
    "time_conflict",
    "no_time",
)
DUPLICATE_PERIODS = 0.1  # group = "arrival": a frame again within this many periods of its first: a duplicate
STEP_SAMPLES = 20  # group = "arrival", in a burst: a message's mean step is trusted once over this many samples
HOLD_FRAMES = 8192  # group = "arrival": a burst's frames held until the leader is known (a late start's queue) ...
HOLD_S = 1.0  # ... for at most this long after its first (learning takes 20 samples of a steady stream)
PENDING_SAMPLES = 2  # group = "counter": samples assembled at once (a frame may come after the next sample's)
J1939_PDU2_MIN_PF = 240  # PF >= 240: PDU2, the PS byte is part of the PGN (a group extension)


def j1939_pgn(can_id: int) -> int:
    """The parameter group number of a 29-bit J1939 ID (priority and source address dropped): cantools'
    ``j1939.pgn_from_frame_id`` in a few integer operations (this runs on every frame; cantools' takes
    about 100 us, through bitstruct; tests/test_feeds.py checks the two agree).

    >>> hex(j1939_pgn(0x0CF02A80)), hex(j1939_pgn(0x18EAFF00))
    ('0xf02a', '0xea00')
    """
    pgn = (can_id >> 8) & 0x3FFFF
    if ((pgn >> 8) & 0xFF) < J1939_PDU2_MIN_PF:
        pgn &= 0x3FF00  # PDU1: the PS byte is a destination address
    return pgn


def _off(v: dict[str, Any], ref: dict[str, Any]) -> float:
    """How far a frame's values ``v`` are from ``ref``'s: their |differences| summed (physical units)."""
    total = 0.0  # (a loop, not sum() of a generator: twice a sample, on every sample)
    for k, r in ref.items():
        total += abs(float(v[k]) - float(r))
    return total


class FeedDecoder:
    """Decodes one feed profile's frames into readings.

    Parameters
    ----------
    profile : FeedProfile
    source : int, optional
        J1939 only: the source address to take; by default the first one seen is locked.
    """

    def __init__(self, profile: FeedProfile, source: int | None = None) -> None:
        if source is not None and not 0 <= source <= 0xFD:
            raise ValueError(f"J1939 source address must be 0..253, got {source!r}")
        self.profile = profile
        self.source = source
        self.counts: Counter[str] = Counter()
        self._by_key: dict[int, Message] = {}
        for m in profile.db.messages:
            key = cantools.j1939.pgn_from_frame_id(m.frame_id) if profile.ids == "j1939" else m.frame_id
            self._by_key[key] = m
        self._needed = set(profile.messages)
        self._unpackers = {m.name: compile_unpacker(m) for m in profile.db.messages}
        self._judge = FrameJudge(profile)
        self._scaling: dict[str, list[tuple[str, Callable[[float, bool], float]]]] = {}
        self._last_values: dict[str, dict[str, Any]] = {}  # each message's values in the last sample given out
        self._group: dict[str, dict[str, float]] = {}
        self._open: dict[int, tuple[dict[str, dict[str, Any]], float]] = {}  # counter: (frames, last arrival)
        self._counter_out: int | None = None  # group = "counter": the last sample given out
        self._last_arrival = 0.0
        self._leaders = LeaderLearner(profile.period_s, len(self._needed))  # group = "arrival"
        self._held: list[tuple[str, dict[str, Any], float]] = []  # ... a burst's frames, until the leader is known
        self._seen_s = -math.inf  # ... when the last frame came, while the leader is not known
        self._prev_frame_s = -math.inf  # ... when the frame before this one came (in assembly order)
        self._gap_in: dict[str, float] = {}  # ... the gap before each frame of the sample being assembled
        self._steps = MeanStep(STEP_SAMPLES)  # ... each message's mean step between samples
        self._arrivals: dict[str, float] = {}  # group = "arrival": when each frame of the sample came
        self._values = SampleValues(profile, self.counts)  # a sample's frames' values to its reading
        self._j1939 = profile.ids == "j1939"  # (asked on every frame)
        self._extended = profile.ids != "standard"
        crc = profile.crc
        self._crc_byte = None
        if crc is not None:
            m0 = profile.db.get_message_by_name(profile.messages[0])
            sig = m0.get_signal_by_name(crc.signal)
            self._crc_byte = sig.start // 8

    def _scalings(self, m: Message) -> list[tuple[str, Callable[[float, bool], float]]]:
        """Message ``m``'s signals with their raw-to-physical conversion (cantools' ``raw_to_scaled``)."""
        scalings = self._scaling.get(m.name)
        if scalings is None:
            scalings = self._scaling[m.name] = [
                (s.name, cast("Callable[[float, bool], float]", s.conversion.raw_to_scaled)) for s in m.signals
            ]
        return scalings

    @property
    def extended(self) -> bool:
        """The profile's frames have 29-bit IDs (J1939's or its own)."""
        return self._extended

    def can_filters(self) -> list[CanFilter]:
        """The profile's frames as python-can receive filters (on SocketCAN, set in the kernel): each
        ID, or J1939's by parameter group (any priority and source address; a PDU1 group's
        destination byte too), so that a frame :meth:`message_for` knows is never filtered out.

        >>> from sdins.protocol.feeds.load import load_feed_profile
        >>> [hex(f["can_mask"]) for f in FeedDecoder(load_feed_profile("j1939")).can_filters()][:1]
        ['0x3ffff00']
        """
        out: list[CanFilter] = []
        for m in self.profile.db.messages:
            if self.profile.ids == "j1939":
                pgn = j1939_pgn(m.frame_id)
                mask = (0x3FFFF if (pgn >> 8) & 0xFF >= J1939_PDU2_MIN_PF else 0x3FF00) << 8  # (PGN bits)
                out.append({"can_id": m.frame_id & mask, "can_mask": mask, "extended": True})
            else:
                full = 0x1FFFFFFF if self.extended else 0x7FF
                out.append({"can_id": m.frame_id, "can_mask": full, "extended": self.extended})
        return out

    def message_for(self, msg: can.Message) -> Message | None:
        """The profile's message for a frame's ID, or None (an ID this profile does not know)."""
        if bool(msg.is_extended_id) != self._extended:
            return None
        return self._by_key.get(j1939_pgn(msg.arbitration_id) if self._j1939 else msg.arbitration_id)

    def feed(self, msg: can.Message) -> list[Reading]:
        """One received frame; returns the samples it completed (or ended incomplete)."""
        m = self.message_for(msg)
        if m is None or msg.is_remote_frame or msg.is_error_frame:
            self.counts["unknown_id"] += 1
            return []
        if self._j1939:
            sa = msg.arbitration_id & 0xFF
            if self.source is None:
                self.source = sa
            elif sa != self.source:
                self.counts["other_source"] += 1
                return []
        data = bytes(msg.data or b"")
        if len(data) != m.length:
            self.counts["wrong_dlc"] += 1
            return []
        crc = self.profile.crc
        if crc is not None and self._crc_byte is not None:
            b = self._crc_byte
            if crc8(data[:b] + data[b + 1 :], crc.poly, crc.init, crc.xorout) != data[b]:
                self.counts["bad_crc"] += 1
                return []
        unpack = self._unpackers[m.name]  # (compiled from the layout, checked against cantools: unpack.py)
        if unpack is not None:
            raw, values = unpack(data)
        else:
            try:
                # (numbers only: choices not decoded, and a feed profile's messages are not containers)
                raw = cast("dict[str, float]", m.decode(data, decode_choices=False, scaling=False))
            except Exception:  # cantools' own errors: a payload its layout cannot take
                self.counts["bad_value"] += 1
                return []
            # (scaled as cantools scales: each signal's conversion, once; the judge reads the raw integers too)
            values = {name: scale(raw[name], False) for name, scale in self._scalings(m) if name in raw}
        if (why := self._judge.why(m, raw, values)) is not None:
            self.counts[why] += 1  # the profile's frame, but no reading: never believed
            return []
        self.counts["frames"] += 1
        t = float(msg.timestamp)
        return self._assemble(m.name, values, t)

    # -- grouping ------------------------------------------------------------------------------------
    def _assemble(self, name: str, values: dict[str, Any], t: float) -> list[Reading]:
        p = self.profile
        if p.group == "arrival" and len(self._needed) > 1 and self.leader is None:
            self._leaders.frame(name, t)  # (may learn the leader: asked of the learner anew below)
            gap, self._seen_s = t - self._seen_s, t
            if self._held or gap < p.period_s / (FASTEST_PACE * len(self._needed)):  # a burst
                self._held.append((name, values, t))
                if self._leaders.leader is None and len(self._held) < HOLD_FRAMES and t - self._held[0][2] < HOLD_S:
                    return []
                return self._release()  # (a stream whose leader is never clear: as it comes, after HOLD_S)
        return self._assemble_frame(name, values, t)

    def _release(self) -> list[Reading]:
        """group = "arrival": the frames of a burst held while the leader was learnt, assembled now.
        Until a sample's first frame is known, a burst (a service that starts late reads the queue at
        once) cannot be cut into samples by time: a frame lost in it would join two samples' halves."""
        held, self._held = self._held, []
        out: list[Reading] = []
        for name, values, t in held:
            out += self._assemble_frame(name, values, t)
        return out

    def _assemble_frame(self, name: str, values: dict[str, Any], t: float) -> list[Reading]:
        p = self.profile
        if p.group == "counter":
            return self._assemble_counted(name, values, t)
        out: list[Reading] = []
        if p.group == "timestamp":
            assert p.time_signal is not None
            if name == p.time_signal.message:
                own = self._group.get(name)
                quick = t - self._last_arrival < DUPLICATE_PERIODS * p.period_s
                if own is not None and (
                    self._group.keys() == {name} or (quick and not self._values.follows(values, own))
                ):
                    # two times for one sample (a junk time frame among its frames): the one that follows the last
                    self.counts["frames"] -= 1
                    self.counts["time_conflict"] += 1
                    if self._values.closer_time(values, own):
                        self._group[name] = values
                    return out
                if self._group:
                    out += self._emit()
            elif name in self._group and t - self._arrivals[name] >= DUPLICATE_PERIODS * p.period_s:
                out += self._emit()  # a sample's data a period on: the next sample's, its time frame lost
            elif p.time_signal.message not in self._group:
                if not self._group and (
                    self._values.ticks is None or t - self._last_arrival < DUPLICATE_PERIODS * p.period_s
                ):
                    self.counts["frames"] -= 1
                    self.counts["no_time"] += 1  # data before any time frame, or at once after a whole sample
                    return out
                # (else the next sample's data, its time frame lost: a sample the sampler places by its neighbours)
            elif name in self._group:  # the same data twice in one sample: the one nearer the last sample's
                self.counts["frames"] -= 1
                self.counts["repeated_frame"] += 1
                if self._nearer_last(name, values, self._group[name]):
                    self._group[name] = values
                return out
        gap = math.inf
        if p.group == "arrival":
            gap, self._prev_frame_s = t - self._prev_frame_s, t
        if (
            p.group == "arrival"
            and name in self._group
            and t - self._arrivals[name] < DUPLICATE_PERIODS * p.period_s
            and not self._next_in_burst(name, values, gap)
        ):
            self.counts["frames"] -= 1  # the same frame again at once: a duplicate, not the next sample's
            self.counts["repeated_frame"] += 1
            if self._nearer_last(name, values, self._group[name]):
                self._group[name] = values
            return out
        if p.group == "arrival" and self._group and name == self.leader and name not in self._group:
            out += self._emit()  # the frame a sample starts with: the one before it ended without its own
        if name in self._group:  # the same frame again before the sample completed: it ended
            out += self._emit()
            if p.group == "timestamp":
                return out
        self._group[name] = values
        self._arrivals[name] = t
        self._gap_in[name] = gap
        self._last_arrival = t
        if self._needed <= self._group.keys():
            out += self._emit()
        return out

    def _next_in_burst(self, name: str, new: dict[str, Any], gap: float) -> bool:
        """group = "arrival": True when frame ``new`` of message ``name``, come again at once, is the next
        sample's (the rest of this one lost) and not a duplicate. Only in a burst (frames queued by a
        stall, read together: this frame and the sample's own came at once after others) does time not
        tell; there the data does: not the same bits, and near the message's mean step between samples
        (:class:`~.arrival.MeanStep`: an IMU's next reading is near; a stray frame's random data is not).
        A loaded host's clump (a sample's frames after a long gap, the next sample's at once) looks like
        a frame sent again: its repeat is taken for one, the two samples join, and the clock finds the
        sample lost (imputed, never invented)."""
        quick = DUPLICATE_PERIODS * self.profile.period_s
        old = self._group[name]
        if gap >= quick or self._gap_in.get(name, math.inf) >= quick or new == old:
            return False
        return self._steps.near(name, _off(new, old))

    def _nearer_last(self, name: str, new: dict[str, Any], old: dict[str, Any]) -> bool:
        """True when the frame ``new`` of message ``name`` reads nearer the last sample's than ``old``
        (an IMU's readings change little from one sample to the next; without a last, the first stays)."""
        last = self._last_values.get(name)
        if last is None:
            return False

        return _off(new, last) < _off(old, last)

    @property
    def leader(self) -> str | None:
        """group = "arrival": the message a sample starts with, once learnt (:class:`~.arrival.LeaderLearner`)."""
        return self._leaders.leader

    def _assemble_counted(self, name: str, values: dict[str, Any], t: float) -> list[Reading]:
        """``group = "counter"``: a sample per counter value, :data:`PENDING_SAMPLES` of them open at
        once, so that a frame swapped with the next sample's still joins its own. A sample is given out
        when it is whole (the open ones before it first, as far as they came) or when too many are open;
        a frame that its sample has already is a repeat (``repeated_frame``), and a counter value last
        seen more than half a counter cycle ago starts a new sample (the counter wrapped) with a frame that
        sample has already; one it lacks is its own, late (a stall of the host between a sample's frames)."""
        p = self.profile
        assert p.counter_signal is not None
        key = int(values[p.counter_signal])
        out: list[Reading] = []
        g = self._open.get(key)
        if g is not None and t - g[1] > 0.5 * p.counter_modulo * p.period_s and name in g[0]:
            out += self._emit_open(key)  # an old sample of the same counter value: a cycle ago
            g = None  # (a frame it lacks, late by a host's stall, is its own: it joins it)
        if g is None:
            while len(self._open) >= PENDING_SAMPLES:
                out += self._emit_open(next(iter(self._open)))
            g = self._open[key] = ({}, t)
        group = g[0]
        if name in group:
            self.counts["frames"] -= 1  # counted again: it is a repeat, not a frame of the sample
            self.counts["repeated_frame"] += 1
            return out
        group[name] = values
        self._open[key] = (group, t)
        if self._needed <= group.keys():
            for older in list(self._open):
                out += self._emit_open(older)
                if older == key:
                    break
        return out

    def _emit_open(self, key: int) -> list[Reading]:
        """A counter's sample given out; one with frames missing only when it follows the last sample
        given out (a stray frame that passed the CRC, with a counter of its own, is no sample)."""
        group, t = self._open.pop(key)
        M = self.profile.counter_modulo
        if not self._needed <= group.keys() and self._counter_out is not None and (key - self._counter_out) % M != 1:
            self.counts["incomplete"] += 1
            return []
        self._counter_out = key
        return self._values.reading(group, t, key)

    def flush(self) -> list[Reading]:
        """The end of the stream: the samples being assembled, as far as they came."""
        out = self._release() if self._held else []
        while self._open:
            out += self._emit_open(next(iter(self._open)))
        return out + (self._emit() if self._group else [])

    def _emit(self) -> list[Reading]:
        group, self._group = self._group, {}
        if self.profile.group == "arrival":
            for name, values in group.items():  # each message's mean step between samples
                last = self._last_values.get(name)
                if last is not None:
                    self._steps.add(name, _off(values, last))
        self._last_values.update(group)
        return self._values.reading(group, self._last_arrival, None)
