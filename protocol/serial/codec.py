"""A serial profile's datagrams to readings and back: the scaling and the meaning of the fields (the
bytes are the :class:`~.layout.Layout`'s, the framing the :class:`~.framer.DatagramFramer`'s).

:class:`SerialDecoder` takes the bytes a port gives and returns :class:`~sdins.protocol.feeds.Reading`
objects in sensor axes and SI (rad or rad/s, m/s or m/s^2, as the instrument's quantity says), with
the sample counter. An instrument whose status byte has an invalid bit is left out of the reading
(counted ``invalid_status``; the reading keeps the other one), a reading beyond the profile's
``[limits]`` is refused (``beyond_limits``). :class:`SerialEncoder` is the emulator's side: it rounds
to counts, carries an increment's remainder to the next sample (as an IMU that integrates inside does)
and saturates at the field's range (counted).

>>> import numpy as np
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
from numpy.typing import ArrayLike

from ..feeds.encode import rotvec_to_quaternion
from ..feeds.profile import FloatArray, Instrument
from ..feeds.reading import Reading, quaternion_to_rotvec
from .framer import DatagramFramer
from .layout import FIELD_TYPES, FieldReader, Layout
from .profile import FLOAT_TYPES, SerialProfile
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


class SerialEncoder:
    """Samples in sensor axes and SI in, a serial profile's datagrams out (module docstring).

    Attributes
    ----------
    saturated : int
        Values clipped to their field's range.
    """

    def __init__(self, profile: SerialProfile) -> None:
        self.profile = profile
        self.saturated = 0
        self._carry = {"gyro": np.zeros(3), "accel": np.zeros(3)}
        self._total: dict[str, Any] = {}  # an integrated instrument's running sum, whole counts (wrapped)
        self._raw_counter = 0
        self._n = 0  # datagrams made
        self._fields = {f.name: f for f in profile.layout.fields}

    def _counts(self, kind: str, inst: Instrument, value: FloatArray) -> list[Any]:
        v = np.asarray(value, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise ValueError(f"{kind} must be three finite numbers (sensor axes, SI), got {value!r}")
        if inst.quantity == "delta_quaternion":
            q = rotvec_to_quaternion(v) / inst.to_si
            if self._fields[inst.signals[0].signal].type in FLOAT_TYPES:
                return [float(x) for x in q]
            want = q.copy()
            want[1:] += self._carry[kind]  # (the vector part carries its remainder; w is what it leaves)
            counts = np.round(want)
            self._carry[kind] = np.asarray(want - counts, dtype=float)[1:]
            return [int(c) for c in counts]
        if inst.quantity == "integrated":
            return [int(c) for c in self._integrated(kind, inst, v[None, :])[0]]
        want = v / inst.to_si
        if self._fields[inst.signals[0].signal].type in FLOAT_TYPES:
            return [float(x) for x in want]  # (a float field carries the value; its rounding is the float's)
        if inst.quantity == "increment":
            want = want + self._carry[kind]
        counts = np.round(want)
        out: list[Any] = []
        for ref, c in zip(inst.signals, counts, strict=True):
            size, _, signed = FIELD_TYPES[self._fields[ref.signal].type]
            lo, hi = (-(1 << (8 * size - 1)), (1 << (8 * size - 1)) - 1) if signed else (0, (1 << (8 * size)) - 1)
            if not lo <= c <= hi:
                self.saturated += 1
            out.append(int(min(max(c, lo), hi)))
        if inst.quantity == "increment":
            self._carry[kind] = want - np.array(out, dtype=float)
        return out

    def _counts_many(self, kind: str, inst: Instrument, v: FloatArray) -> Any:
        """:meth:`_counts` of ``m`` samples at once, (m, 3) (or (m, 4) quaternions): the same counts, the
        remainder carried through them; sample by sample where a count saturates or a quaternion is
        carried in integers."""
        is_float = self._fields[inst.signals[0].signal].type in FLOAT_TYPES
        if inst.quantity == "integrated":
            return self._integrated(kind, inst, v)
        if v.shape[0] == 1:  # (one datagram: the scalar arithmetic, the same counts, no numpy overhead)
            return np.array([self._counts(kind, inst, v[0])])
        if inst.quantity == "delta_quaternion":
            if not is_float:
                return np.array([self._counts(kind, inst, row) for row in v])
            angle = np.linalg.norm(v, axis=1)
            small = angle < 1e-12
            half = np.where(small, 0.5, np.sin(angle / 2) / np.where(small, 1.0, angle))
            return np.column_stack([np.where(small, 1.0, np.cos(angle / 2)), half[:, None] * v]) / inst.to_si
        want = v / inst.to_si
        if is_float:
            return want  # (a float field carries the value; its rounding is the float's)
        size, _, signed = FIELD_TYPES[self._fields[inst.signals[0].signal].type]
        lo, hi = (-(1 << (8 * size - 1)), (1 << (8 * size - 1)) - 1) if signed else (0, (1 << (8 * size)) - 1)
        if inst.quantity == "increment":  # c_k = round(S_k) - round(S_k-1), S the carried running sum
            run = self._carry[kind] + np.cumsum(want, axis=0)
            whole = np.round(run)
            counts = np.diff(np.vstack([np.zeros(3), whole]), axis=0)
            if counts.min() < lo or counts.max() > hi:
                return np.array([self._counts(kind, inst, row) for row in v])
            self._carry[kind] = run[-1] - whole[-1]
            return counts.astype(np.int64)
        counts = np.round(want)
        self.saturated += int(np.count_nonzero((counts < lo) | (counts > hi)))
        return np.clip(counts, lo, hi).astype(np.int64)

    def _integrated(self, kind: str, inst: Instrument, v: FloatArray) -> Any:
        """``m`` samples' increments (m, 3) as the running sum's counts after each, wrapped into the
        field's range (``wrap``): ``round(S_k)`` of the sum ``S`` since the start, kept exactly in whole
        counts and a carried remainder."""
        signed = FIELD_TYPES[self._fields[inst.signals[0].signal].type][2]
        wrap = round(inst.wrap_si / inst.to_si)
        run = self._carry[kind] + np.cumsum(v / inst.to_si, axis=0)
        whole = np.round(run)
        total = self._total.get(kind, np.zeros(3, dtype=np.int64))
        counts = (total + whole.astype(np.int64)) % wrap
        if signed:
            counts = np.where(counts >= wrap // 2, counts - wrap, counts)
        self._total[kind] = (total + whole[-1].astype(np.int64)) % wrap
        self._carry[kind] = run[-1] - whole[-1]
        return counts

    def datagram(
        self,
        gyro: FloatArray,
        accel: FloatArray,
        *,
        status: int = 0,
        latency_us: int = 0,
        invalid: bool = False,
        **extra: int,
    ) -> bytes:
        """The next datagram: ``gyro`` and ``accel`` (sensor axes, SI in the instruments' quantities),
        every status field set to ``status``, the counter advanced by its step; ``extra``: any other
        field's raw value (0 by default). ``invalid``: the status says both groups are invalid (the
        lowest of the profile's invalid bits set, the valid bits cleared)."""
        g, a = (np.asarray(x, dtype=float).reshape(1, -1) for x in (gyro, accel))
        inv = np.array([invalid])
        return self.datagrams(g, a, status=status, latency_us=latency_us, invalid=inv, **extra)[0]

    def datagrams(
        self,
        gyro: FloatArray,
        accel: FloatArray,
        *,
        status: int = 0,
        latency_us: int = 0,
        invalid: ArrayLike | None = None,
        **extra: int,
    ) -> list[bytes]:
        """The next ``m`` datagrams: :meth:`datagram` of each row of ``gyro`` and ``accel`` (m, 3), at
        once; ``invalid`` (m,) bool, or None for none."""
        p = self.profile
        g, a = np.asarray(gyro, dtype=float), np.asarray(accel, dtype=float)
        m = g.shape[0] if g.ndim == 2 else -1
        for kind, v in (("gyro", g), ("accel", a)):
            if v.shape != (m, 3) or not np.all(np.isfinite(v)):
                raise ValueError(f"{kind} must be three finite numbers a sample (sensor axes, SI), got {v!r}")
        bad = np.zeros(m, dtype=bool) if invalid is None else np.asarray(invalid, dtype=bool).reshape(m)
        values: dict[str, Any] = {f.name: 0 for f in p.layout.fields}
        for inst, kind, v in ((p.gyro, "gyro", g), (p.accel, "accel", a)):
            counts = self._counts_many(kind, inst, v)
            for i, ref in enumerate(inst.signals):
                values[ref.signal] = counts[:, i]
        valid_all = p.gyro_valid_bits | p.accel_valid_bits
        flagged = (status & ~valid_all) | (p.invalid_bits & -p.invalid_bits)  # (the lowest invalid bit)
        for s in (p.gyro_status, p.accel_status):
            if s is not None:
                values[s] = np.full(m, status, dtype=np.int64)
        for s, valid in ((p.gyro_status, p.gyro_valid_bits), (p.accel_status, p.accel_valid_bits)):
            if s is not None:  # (a group's valid bits set: its reading is good; one field may hold both groups')
                values[s] = np.where(bad, flagged, values[s] | valid)
        for f in p.layout.fields:
            if f.name.endswith("_status") and f.name not in (p.gyro_status, p.accel_status):
                values[f.name] = status
        if "latency_us" in values:
            values["latency_us"] = latency_us
        n = self._n + np.arange(m)
        if SAMPLE_TIME_FIELD in values:  # (the sample's time in the device's ticks, from 0)
            values[SAMPLE_TIME_FIELD] = np.round(n * (p.period_s / SAMPLE_TIME_TICK_S)).astype(np.int64) % (1 << 32)
        self._n += m
        if p.counter_field is not None:
            wrap = p.counter_modulo * p.counter_step
            raw = (self._raw_counter + p.counter_step * np.arange(m)) % wrap
            values[p.counter_field] = raw
            self._raw_counter = (self._raw_counter + p.counter_step * m) % wrap
        values.update(extra)
        if m == 1:
            return [p.layout.pack({k: (v[0] if isinstance(v, np.ndarray) else v) for k, v in values.items()})]
        return p.layout.pack_many(values, m)
