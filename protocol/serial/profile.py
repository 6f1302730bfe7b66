"""Serial feed profiles: a datagram's layout and what its fields mean (TOML next to the CAN profiles in
``protocol/feeds/``, ``link = "serial"``).

A serial profile gives the :class:`~.layout.Layout` (``[datagram]``: header bytes, fields in order,
checksum, terminator), the instruments (``[gyro]``, ``[accel]``: the three fields, the quantity, the
unit and one count of it), the ``[status]`` bits that make a group's reading invalid, the sample
``[counter]``, the line (``baud``) and the rates the unit may run at, and ``[limits]``, ``[grade]``,
``mount`` as a CAN profile has them. It carries the attributes the feed sampler reads
(``period_s``, ``time``, ``counter_modulo``, ``gyro``, ``accel``, ...), so a serial IMU's readings take
the same path as a CAN one's.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from ..feeds.names import SERIAL_SHIPPED
from ..feeds.profile import DEFAULT_LIMITS, QUANTITIES, UNITS, FloatArray, Instrument, SignalRef
from ..feeds.profile_toml import GRADE_KEYS, LIMIT_KEYS, _choice, _number, _where, _wrap, parse_mount, profile_file
from ..fields import read_toml
from ..units import DEG_TO_RAD
from .layout import FIELD_TYPES, ByteOrder, Checksum, Field, Layout
from .xbus import COMPONENTS, PRECISIONS, Item, MtData2Layout

TOP_KEYS = {"description", "link", "baud", "rate_hz", "rates_hz", "internal_rate_hz", "time", "arrival_jitter_s"}
TOP_KEYS |= {"axes", "mount", "datagram", "gyro", "accel", "status", "counter", "limits", "grade"}
DATAGRAM_KEYS = {"header", "terminator", "fields", "checksum"}
XBUS_KEYS = {"format", "items", "frame"}  # an Xbus MTData2 message: items, not fixed fields
CHECKSUM_KEYS = {"kind", "poly", "init", "xorout", "reflect", "start", "pad_to", "order"}
INSTRUMENT_KEYS = {"quantity", "fields", "unit", "per_count", "status", "valid_bits", "resolution", "wrap"}
FLOAT_TYPES = ("float32", "float64")
BITS_PER_BYTE_ON_THE_LINE = 10  # 8N1: a start bit, 8 data bits, a stop bit


@dataclass(frozen=True)
class SerialProfile:
    """A validated serial feed profile (module docstring)."""

    name: str
    path: Path
    description: str
    layout: Layout | MtData2Layout
    baud: int
    rate_hz: float
    rates_hz: tuple[float, ...]
    counter_step: int  # the raw counter's step per datagram (a STIM300 counts its 2000 Hz internal samples)
    gyro: Instrument
    accel: Instrument
    gyro_status: str | None
    accel_status: str | None
    gyro_valid_bits: int  # bits of the group's status field that must all be set (KVH: 1 = valid)
    accel_valid_bits: int
    invalid_bits: int
    warning_bits: int
    counter_field: str | None
    counter_modulo: int  # the sample counter's (the raw one's over counter_step): 0 without one
    arrival_jitter_s: float
    axes: str
    mount: FloatArray
    grade: dict[str, float] = field(default_factory=dict)
    counts_internal: bool = False  # the counter counts internal samples (internal_rate_hz), not datagrams
    max_rate_rad_s: float = DEFAULT_LIMITS["rate_deg_s"] * DEG_TO_RAD
    max_accel_mps2: float = DEFAULT_LIMITS["accel_mps2"]
    link: str = "serial"
    time: str = "arrival"

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def sample_counter(self, raw: int) -> int:
        """The sample counter of a datagram's raw counter value (``raw // counter_step``, wrapped)."""
        return (raw // self.counter_step) % self.counter_modulo


def load_serial_profile(name_or_path: str | Path) -> SerialProfile:
    """A shipped serial profile by name (:data:`SERIAL_SHIPPED`), or a user's ``.toml`` by path.

    Raises
    ------
    ValueError
        Unknown name, unreadable or invalid file (the message names the key and what it expected).
    """
    unknown = f"unknown serial feed {{!r}}: expected one of {', '.join(SERIAL_SHIPPED)} or a .toml path"
    path, name = profile_file(name_or_path, SERIAL_SHIPPED, unknown)
    return serial_profile_from_mapping(read_toml(path, "the serial feed profile"), name=name, path=path)


def _keys(name: str, where: str, table: Any, allowed: set[str]) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise ValueError(f"{_where(name, where)} must be a table ({', '.join(sorted(allowed))})")
    if bad := sorted(set(table) - allowed):
        raise ValueError(
            f"{_where(name, where)}: unknown key(s) {', '.join(bad)}; expected some of {', '.join(sorted(allowed))}"
        )
    return table


def _bytes(name: str, key: str, v: Any) -> bytes:
    if not isinstance(v, list) or not all(isinstance(b, int) and not isinstance(b, bool) and 0 <= b <= 255 for b in v):
        raise ValueError(f"{_where(name, key)} must be a list of byte values 0..255, got {v!r}")
    return bytes(v)


def _int(name: str, key: str, v: Any, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ValueError(f"{_where(name, key)} must be an integer {lo}..{hi:#x}, got {v!r}")
    return v


def _xbus_layout(name: str, d: dict[str, Any]) -> MtData2Layout:
    """``[datagram] format = "xbus"``: ``items`` (``[name]`` or ``[name, precision]``) in one ``frame``."""
    d = _keys(name, "[datagram]", d, XBUS_KEYS)
    raw = d.get("items")
    if not isinstance(raw, list) or not raw:
        raise ValueError(
            f"{_where(name, '[datagram] items')} must be a list of [item] or [item, precision] of "
            f"{', '.join(COMPONENTS)} (precision {', '.join(PRECISIONS)})"
        )
    frame = _choice(name, "[datagram] frame", d.get("frame", "ENU"), ("ENU", "NED", "NWU"))
    out = []
    for i, it in enumerate(raw):
        if not (isinstance(it, list) and len(it) in (1, 2) and all(isinstance(x, str) for x in it)):
            raise ValueError(
                f"{_where(name, f'[datagram] items[{i}]')} must be [item] or [item, precision], got {it!r}"
            )
        try:
            out.append(Item(it[0], it[1] if len(it) == 2 else "float32", frame))
        except ValueError as e:
            raise ValueError(f"{_where(name, f'[datagram] items[{i}]')}: {e}") from None
    try:
        return MtData2Layout(tuple(out))
    except ValueError as e:
        raise ValueError(f"{_where(name, '[datagram]')}: {e}") from None


def _layout(name: str, d: dict[str, Any]) -> Layout | MtData2Layout:
    if isinstance(d, dict) and "format" in d:
        _choice(name, "[datagram] format", d["format"], ("xbus",))
        return _xbus_layout(name, d)
    d = _keys(name, "[datagram]", d, DATAGRAM_KEYS)
    raw_fields = d.get("fields")
    if not isinstance(raw_fields, list) or not raw_fields:
        raise ValueError(f"{_where(name, '[datagram] fields')} must be a list of [name, type] (or [name, type, order])")
    fields = []
    for i, f in enumerate(raw_fields):
        ok = isinstance(f, list) and len(f) in (2, 3) and all(isinstance(x, str) for x in f)
        if not ok or f[1] not in FIELD_TYPES:
            raise ValueError(
                f"{_where(name, f'[datagram] fields[{i}]')} must be [name, type(, order)] with a type of "
                f"{', '.join(FIELD_TYPES)}, got {f!r}"
            )
        try:
            fields.append(Field(f[0], f[1], cast(ByteOrder, f[2] if len(f) == 3 else "big")))
        except ValueError as e:
            raise ValueError(f"{_where(name, f'[datagram] fields[{i}]')}: {e}") from None
    checksum = None
    try:
        if "checksum" in d:
            c = _keys(name, "[datagram.checksum]", d["checksum"], CHECKSUM_KEYS)
            checksum = Checksum(
                kind=str(c.get("kind", "")),
                poly=_int(name, "[datagram.checksum] poly", c.get("poly", 0), 0, 0xFFFFFFFF),
                init=_int(name, "[datagram.checksum] init", c.get("init", 0), 0, 0xFFFFFFFF),
                xorout=_int(name, "[datagram.checksum] xorout", c.get("xorout", 0), 0, 0xFFFFFFFF),
                reflect=bool(c.get("reflect", False)),
                start=_int(name, "[datagram.checksum] start", c.get("start", 0), 0, 0xFFFF),
                pad_to=_int(name, "[datagram.checksum] pad_to", c.get("pad_to", 1), 1, 64),
                order=cast(ByteOrder, str(c.get("order", "big"))),
            )
        header = _bytes(name, "[datagram] header", d.get("header"))
        terminator = _bytes(name, "[datagram] terminator", d.get("terminator", []))
        return Layout(header, tuple(fields), checksum, terminator)  # (a CRC's parameters checked here)
    except ValueError as e:
        if str(e).startswith("feed profile"):
            raise
        raise ValueError(f"{_where(name, '[datagram]')}: {e}") from None


def _instrument(name: str, kind: str, d: Any, layout: Layout | MtData2Layout) -> tuple[Instrument, str | None, int]:
    d = _keys(name, f"[{kind}]", d, INSTRUMENT_KEYS)
    quantity = _choice(name, f"[{kind}] quantity", d.get("quantity"), QUANTITIES[kind])
    names = d.get("fields")
    known = {f.name for f in layout.fields}
    n = 4 if quantity == "delta_quaternion" else 3
    if not isinstance(names, list) or len(names) != n or not all(x in known for x in names):
        what = "four (w, x, y, z)" if n == 4 else "three"
        raise ValueError(f"{_where(name, f'[{kind}] fields')} must name {what} of the datagram's fields, got {names!r}")
    if quantity == "delta_quaternion":  # (a unit quaternion: its scale cancels, its rotation vector is in rad)
        table, unit = {"": 1.0}, _choice(name, f"[{kind}] unit", d.get("unit", ""), ("",))
        per_count = _number(name, f"[{kind}] per_count", d.get("per_count", 1.0), gt=0.0)
    else:
        table = UNITS["rate" if quantity == "rate" and kind == "gyro" else f"{quantity}_{kind}"]
        unit = _choice(name, f"[{kind}] unit", d.get("unit"), tuple(table))
        per_count = _number(name, f"[{kind}] per_count", d.get("per_count"), gt=0.0)
    status = d.get("status")
    if status is not None and status not in known:
        raise ValueError(f"{_where(name, f'[{kind}] status')} must name one of the datagram's fields, got {status!r}")
    valid = _int(name, f"[{kind}] valid_bits", d.get("valid_bits", 0), 0, 0xFFFFFFFF)
    if valid and status is None:
        raise ValueError(f"{_where(name, f'[{kind}] valid_bits')} needs [{kind}] status (the field they are bits of)")
    to_si = table[unit] * per_count
    types = {f.name: f.type for f in layout.fields}
    floats = [n for n in names if types[n] in FLOAT_TYPES]
    if floats and len(floats) != n:
        raise ValueError(f"{_where(name, f'[{kind}] fields')} must be all integers or all floats, got {names!r}")
    if "resolution" in d:  # the smallest step the readings carry, in the instrument's unit
        resolution = _number(name, f"[{kind}] resolution", d["resolution"], gt=0.0) * table[unit]
    elif floats:
        raise ValueError(
            f"{_where(name, f'[{kind}] resolution')} is needed for float fields: the smallest step the readings "
            "carry (the float's step at the largest reading, or the sensor's own), in the unit"
        )
    elif quantity == "delta_quaternion":
        resolution = 2.0 * per_count  # rad of rotation per count of the vector part
    else:
        resolution = to_si  # one count
    refs = tuple(SignalRef("datagram", n) for n in names)
    wrap = _wrap(name, kind, quantity, d) * to_si
    return Instrument(quantity, refs, unit, to_si, None, resolution, wrap), status, valid


def serial_profile_from_mapping(data: Mapping[str, object], *, name: str, path: Path) -> SerialProfile:
    """Validate a serial profile's TOML content (``path``: where it came from)."""
    return _serial_profile_from_toml(dict(data), name, path)


def _serial_profile_from_toml(data: dict[str, Any], name: str, path: Path) -> SerialProfile:
    _keys(name, "the profile", data, TOP_KEYS)
    if data.get("link", "serial") != "serial":
        raise ValueError(f"{_where(name, 'link')} must be 'serial' for a datagram profile, got {data.get('link')!r}")
    layout = _layout(name, data.get("datagram", {}))
    baud = int(_number(name, "baud", data.get("baud"), gt=0.0))
    rates = data.get("rates_hz")
    if not isinstance(rates, list) or not rates:
        raise ValueError(f"{_where(name, 'rates_hz')} must be a list of the sample rates the unit may run at (Hz)")
    rates_hz = tuple(_number(name, "rates_hz", r, gt=0.0) for r in rates)
    rate = _number(name, "rate_hz", data.get("rate_hz", rates_hz[-1]), gt=0.0)
    if rate not in rates_hz:
        raise ValueError(f"{_where(name, 'rate_hz')} must be one of rates_hz {list(rates_hz)}, got {rate:g}")
    need = layout.length * rate
    if need > baud / BITS_PER_BYTE_ON_THE_LINE:
        raise ValueError(
            f"{_where(name, 'baud')}: {baud} bit/s carries {baud / BITS_PER_BYTE_ON_THE_LINE:.0f} bytes/s, but "
            f"{layout.length}-byte datagrams at {rate:g} Hz need {need:.0f}"
        )
    internal = _number(name, "internal_rate_hz", data.get("internal_rate_hz", rate), gt=0.0)
    step_f = internal / rate
    if abs(step_f - round(step_f)) > 1e-9:
        raise ValueError(f"{_where(name, 'internal_rate_hz')} must be a whole multiple of rate_hz, got {internal:g}")
    step = round(step_f)
    gyro, gyro_status, gyro_valid = _instrument(name, "gyro", data.get("gyro", {}), layout)
    accel, accel_status, accel_valid = _instrument(name, "accel", data.get("accel", {}), layout)
    st = _keys(name, "[status]", data.get("status", {}), {"invalid_bits", "warning_bits"})
    counter = _keys(name, "[counter]", data.get("counter", {}), {"field", "modulo"})
    counter_field, modulo = counter.get("field"), 0
    if counter_field is not None:
        if counter_field not in {f.name for f in layout.fields}:
            raise ValueError(f"{_where(name, '[counter] field')} must name one of the datagram's fields")
        raw_mod = _int(name, "[counter] modulo", counter.get("modulo"), 2, 1 << 32)
        if raw_mod % step:
            raise ValueError(f"{_where(name, '[counter] modulo')} {raw_mod} is not a multiple of its step {step}")
        modulo = raw_mod // step
    grade = _keys(name, "[grade]", data.get("grade", {}), GRADE_KEYS)
    limits = _keys(name, "[limits]", data.get("limits", {}), LIMIT_KEYS)
    lim = {k: _number(name, f"[limits] {k}", limits.get(k, v), gt=0.0) for k, v in DEFAULT_LIMITS.items()}
    jitter = _number(name, "arrival_jitter_s", data.get("arrival_jitter_s", 0.05), gt=0.0)
    _choice(name, "time", data.get("time", "arrival"), ("arrival",))
    return SerialProfile(
        name=name,
        path=path,
        description=str(data.get("description", "")),
        layout=layout,
        baud=baud,
        rate_hz=rate,
        rates_hz=rates_hz,
        counter_step=step,
        gyro=gyro,
        accel=accel,
        gyro_status=gyro_status,
        accel_status=accel_status,
        gyro_valid_bits=gyro_valid,
        accel_valid_bits=accel_valid,
        invalid_bits=_int(name, "[status] invalid_bits", st.get("invalid_bits", 0), 0, 0xFFFFFFFF),
        warning_bits=_int(name, "[status] warning_bits", st.get("warning_bits", 0), 0, 0xFFFFFFFF),
        counter_field=counter_field,
        counter_modulo=modulo,
        arrival_jitter_s=jitter,
        axes=str(data.get("axes", "")),
        mount=parse_mount(data.get("mount", [1, 0, 0, 0, 1, 0, 0, 0, 1]), where=_where(name, "mount")),
        grade={k: _number(name, f"[grade] {k}", v, ge=0.0) for k, v in grade.items()},
        counts_internal="internal_rate_hz" in data,
        max_rate_rad_s=lim["rate_deg_s"] * DEG_TO_RAD,
        max_accel_mps2=lim["accel_mps2"],
    )


def with_rate(profile: SerialProfile, rate_hz: float) -> SerialProfile:
    """The profile at another of its rates (``--rate``): the counter's step follows where it counts
    internal samples (``internal_rate_hz``); a counter of datagrams steps by one at any rate."""
    if rate_hz not in profile.rates_hz:
        raise ValueError(f"{profile.name} runs at {', '.join(f'{r:g}' for r in profile.rates_hz)} Hz, not {rate_hz:g}")
    if not profile.counts_internal:
        return dataclasses.replace(profile, rate_hz=rate_hz)
    internal = profile.rate_hz * profile.counter_step
    step = round(internal / rate_hz)
    raw_mod = profile.counter_modulo * profile.counter_step
    if not math.isclose(step * rate_hz, internal) or (raw_mod and raw_mod % step):
        raise ValueError(f"{profile.name}: {rate_hz:g} Hz is not a whole fraction of the internal {internal:g} Hz")
    return dataclasses.replace(
        profile, rate_hz=rate_hz, counter_step=step, counter_modulo=raw_mod // step if raw_mod else 0
    )
