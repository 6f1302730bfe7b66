"""A serial profile's datagrams to readings and back: the scaling and the meaning of the fields (the
bytes are the :class:`~.layout.Layout`'s, the framing the :class:`~.framer.DatagramFramer`'s).

:class:`SerialDecoder` takes the bytes a port gives and returns :class:`~sdins.protocol.feeds.Reading`
objects in sensor axes and SI (rad or rad/s, m/s or m/s^2, as the instrument's quantity says), with
the sample counter. An instrument whose status byte has an invalid bit is left out of the reading
(counted ``invalid_status``; the reading keeps the other one), a reading beyond the profile's
``[limits]`` is refused (``beyond_limits``). :class:`~.encode.SerialEncoder` is the emulator's side: it rounds
to counts, carries an increment's remainder to the next sample (as an IMU that integrates inside does)
and saturates at the field's range (counted).

>>> import numpy as np
>>> from .encode import SerialEncoder
>>> from .profile import load_serial_profile
>>> p = load_serial_profile("stim300")
>>> enc, dec = SerialEncoder(p), SerialDecoder(p)
>>> raw = enc.datagram(np.array([1e-6, 0.0, -2e-6]), np.array([0.0, 0.0, 9.80665 * p.period_s]))
>>> len(raw), raw[0] == 0x93
(38, True)
>>> (r,) = dec.feed(raw, 0.5)
>>> np.round(r.gyro / p.gyro.to_si).astype(int).tolist(), r.counter
([120, 0, -240], 0)
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any, Literal, NamedTuple

import numpy as np

from ..feeds.profile import FloatArray, Instrument
from ..feeds.reading import Reading, quaternion_to_rotvec
from .framer import DatagramFramer
from .layout import FieldReader, Layout
from .profile import SerialProfile
from .xbus import UnreadableMessageError

QUATERNION_NORM_TOLERANCE = 1e-3  # a delta quaternion further from unit norm is no rotation (a corrupted value)
SAMPLE_TIME_FIELD = "sample_time_fine"  # an Xbus message's sample time, in SAMPLE_TIME_TICK_S
SAMPLE_TIME_TICK_S = 1e-4
BATCH_MIN = 16  # datagrams in one read from which numpy decodes them at once (fewer: one by one is cheaper)
STEPS_KEPT = 200  # the raw counter's steps between the first checked datagrams kept (a line's rate: raw_steps)


class UnitClock(NamedTuple):
    """A unit's own count of time in its datagrams: a STIM300's counter of its internal samples, an
    Xbus message's SampleTimeFine (a counter of datagrams says nothing of the rate)."""

    field: str
    unit_hz: float  # counts per second
    wrap: int  # the count's modulo


class SerialDecoder:
    """Bytes of a serial IMU in, readings out (module docstring).

    Attributes
    ----------
    counts : Counter
        The framer's (``datagrams``, ``bad_checksum``, ``false_sync``, ``noise_bytes``, ``cut_short``)
        and the decoder's (``invalid_status``, ``status_warning``, ``beyond_limits``, ``samples``).
    clock_steps : Counter
        The unit's clock's step (modulo its wrap) from one checked datagram to the next, over the first
        ``STEPS_KEPT``, whatever their values: it steps by one rate's worth, so another step every time
        is another rate (:meth:`rate_found`).
    """

    def __init__(self, profile: SerialProfile) -> None:
        self.profile = profile
        self.framer = DatagramFramer(profile.layout)
        self.counts: Counter[str] = self.framer.counts
        p = profile
        self._reader: FieldReader | None = None  # a fixed layout's: only the fields a reading uses
        if isinstance(p.layout, Layout):
            used = [ref.signal for ref in (*p.gyro.signals, *p.accel.signals)]
            used += [f for f in (p.gyro_status, p.accel_status, p.counter_field) if f is not None]
            self._reader = p.layout.reader(used)
        self._batch = self._reader is not None and p.gyro.quantity != "delta_quaternion"
        self._limit_g = _limit(p.gyro, p.max_rate_rad_s, p.period_s)
        self._limit_a = _limit(p.accel, p.max_accel_mps2, p.period_s)
        self.clock_steps: Counter[int] = Counter()
        self._last_clock: int | None = None
        self.clock: UnitClock | None = None  # the unit's own count of time in its datagrams, if any
        if p.counts_internal and p.counter_field:
            self.clock = UnitClock(p.counter_field, p.rate_hz * p.counter_step, p.counter_modulo * p.counter_step)
        elif not isinstance(p.layout, Layout):  # an Xbus message's SampleTimeFine, where the unit sends it
            self.clock = UnitClock(SAMPLE_TIME_FIELD, 1.0 / SAMPLE_TIME_TICK_S, 1 << 32)

    def _note_clock(self, v: dict[str, Any]) -> None:
        """The unit's clock in checked datagrams, in order (the first ``STEPS_KEPT`` steps kept)."""
        c = self.clock
        if c is None or c.field not in v or self.clock_steps.total() >= STEPS_KEPT:
            return
        for x in np.atleast_1d(v[c.field]).tolist():
            if self._last_clock is not None:
                self.clock_steps[(int(x) - self._last_clock) % c.wrap] += 1
            self._last_clock = int(x)

    def rate_found(self) -> tuple[float, int, int] | None:
        """The datagram rate (Hz) the unit's own clock says the line carries (:class:`UnitClock`), with
        the step seen and the step the profile's rate makes, where nearly every step so far (95 % of at
        least 50) says another rate than the profile's (``--rate``): the unit runs at that rate. None
        otherwise (too few steps, the profile's step, steps that vary as losses make them, no clock)."""
        c, n = self.clock, self.clock_steps.total()
        if c is None or n < 50:
            return None
        step, count = self.clock_steps.most_common(1)[0]
        if step == 0 or count < 0.95 * n:
            return None
        found = c.unit_hz / step
        if math.isclose(found, self.profile.rate_hz, rel_tol=0.01):
            return None
        return found, step, round(c.unit_hz / self.profile.rate_hz)

    def feed(self, data: bytes | bytearray | memoryview, t: float) -> list[Reading]:
        """Bytes read at ``t`` (s); returns the readings of the datagrams they completed."""
        found = self.framer.feed(data, t)
        if self._batch and len(found) >= BATCH_MIN:
            return self.readings(found)
        out = []
        for dg, at in found:
            r = self.reading(dg, at)
            if r is not None:
                out.append(r)
        return out

    def readings(self, found: list[tuple[bytes, float]]) -> list[Reading]:
        """:meth:`reading` of checked datagrams of a fixed layout at once (the same readings and counts)."""
        p = self.profile
        lay = p.layout
        if not isinstance(lay, Layout) or self._reader is None:
            raise ValueError(f"readings() decodes a fixed layout's datagrams; {p.name}'s are {type(lay).__name__}")
        m = len(found)
        rows = np.frombuffer(b"".join(d for d, _ in found), dtype=np.uint8).reshape(m, lay.length)
        v = self._reader.many(rows)
        self._note_clock(v)
        gyro, g_ok = self._vectors(p.gyro, p.gyro_status, p.gyro_valid_bits, v, m)
        accel, a_ok = self._vectors(p.accel, p.accel_status, p.accel_valid_bits, v, m)
        with np.errstate(invalid="ignore"):  # (a NaN is beyond every limit)
            beyond = (g_ok & ~np.all(np.abs(gyro) <= self._limit_g, axis=1)) | (
                a_ok & ~np.all(np.abs(accel) <= self._limit_a, axis=1)
            )
        some = g_ok | a_ok
        self.counts["beyond_limits"] += int(np.count_nonzero(some & beyond))
        keep = some & ~beyond
        self.counts["samples"] += int(np.count_nonzero(keep))
        counter = (v[p.counter_field] // p.counter_step) % p.counter_modulo if p.counter_field else None
        out = []
        for i in np.flatnonzero(keep).tolist():
            c = int(counter[i]) if counter is not None else None
            out.append(Reading(found[i][1], None, gyro[i] if g_ok[i] else None, accel[i] if a_ok[i] else None, c))
        return out

    def _vectors(
        self, inst: Instrument, status: str | None, valid: int, v: dict[str, np.ndarray], m: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_vector` of ``m`` datagrams: the values (m, 3) in SI and which are valid (m,)."""
        p = self.profile
        ok = np.ones(m, dtype=bool)
        if status is not None:
            st = v[status]
            self.counts["status_warning"] += int(np.count_nonzero(st & p.warning_bits))
            ok = ((st & p.invalid_bits) == 0) & ((st & valid) == valid)
            self.counts["invalid_status"] += int(np.count_nonzero(~ok))
        raw = np.column_stack([v[ref.signal] for ref in inst.signals]).astype(float)
        return raw * inst.to_si, ok

    def flush(self, t: float | None = None) -> list[Reading]:
        """The end of the stream: the readings of datagrams held undecided (at ``t``, the last read's time
        by default); what is left is a datagram cut short (counted, no reading)."""
        out = []
        for dg, at in self.framer.flush(t):
            r = self.reading(dg, at)
            if r is not None:
                out.append(r)
        return out

    def reading(self, datagram: bytes, t: float) -> Reading | None:
        """One checked datagram's reading (None when neither instrument is valid or it is beyond limits)."""
        p = self.profile
        try:
            v = p.layout.unpack_unchecked(datagram) if self._reader is None else self._reader.one(datagram)
        except UnreadableMessageError as e:  # (an Xbus message of another kind, or not configured as the profile says)
            self.counts[e.kind] += 1
            return None
        self._note_clock(v)
        gyro = self._vector(p.gyro, p.gyro_status, p.gyro_valid_bits, v, self._limit_g)
        accel = self._vector(p.accel, p.accel_status, p.accel_valid_bits, v, self._limit_a)
        if gyro is None and accel is None:
            return None
        if gyro is False or accel is False:
            self.counts["beyond_limits"] += 1
            return None
        counter = p.sample_counter(int(v[p.counter_field])) if p.counter_field else None
        self.counts["samples"] += 1
        return Reading(t, None, gyro, accel, counter)

    def _vector(
        self, inst: Instrument, status: str | None, valid: int, v: dict[str, Any], limit: float
    ) -> FloatArray | Literal[False] | None:
        """One instrument's value in SI (sensor axes); None when its status says invalid, False when it is
        beyond ``limit`` (SI; a NaN is beyond every limit)."""
        p = self.profile
        if status is not None:
            s = int(v[status])
            if s & p.warning_bits:
                self.counts["status_warning"] += 1
            if s & p.invalid_bits or s & valid != valid:
                self.counts["invalid_status"] += 1
                return None
        if inst.quantity == "delta_quaternion":
            raw = np.array([v[ref.signal] for ref in inst.signals], dtype=float)
            norm = float(np.linalg.norm(raw * inst.to_si))
            if not abs(norm - 1.0) < QUATERNION_NORM_TOLERANCE:  # (a NaN is not a unit quaternion either)
                self.counts["bad_value"] += 1
                return None
            out = quaternion_to_rotvec(raw)
            return out if bool(np.all(np.abs(out) <= limit)) else False
        k = inst.to_si  # (products and the limit in floats: numpy's per value would cost more than the rest)
        values = [float(v[ref.signal]) * k for ref in inst.signals]
        return np.array(values) if all(abs(x) <= limit for x in values) else False


def _limit(inst: Instrument, per_s: float, period_s: float) -> float:
    """What one reading of ``inst`` may be, SI: the limit over a sample (a running sum: anything; the
    sampler judges its steps)."""
    if inst.quantity == "integrated":
        return math.inf
    return per_s * (period_s if inst.quantity == "increment" else 1.0)
