"""Feed profiles, the file format: a profile's TOML and the DBC it names, read and validated into a
:class:`~.profile.FeedProfile` (every error names the key and what it expected).

>>> p = load_profile("j1939")
>>> p.name, p.ids, p.period_s, p.gyro.quantity, p.gyro.unit
('j1939', 'j1939', 0.01, 'rate', 'deg/s')
>>> [s.message for s in p.gyro.signals]
['ARI', 'ARI', 'ARI']
>>> load_profile("nonesuch")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
ValueError: unknown feed 'nonesuch': expected native, one of bosch-mm7, j1939, ..., or a path to a .toml profile
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import cantools
import numpy as np
from numpy.typing import NDArray

from ..fields import read_toml
from ..units import DEG_TO_RAD
from .names import NATIVE, SERIAL_SHIPPED, SHIPPED, is_link_name
from .profile import DEFAULT_LIMITS, QUANTITIES, UNITS, Crc, FeedProfile, Instrument, SignalRef

FloatArray = NDArray[np.floating[Any]]

TOP_KEYS = {
    "description",
    "link",
    "dbc",
    "ids",
    "period_s",
    "time",
    "arrival_jitter_s",
    "group",
    "axes",
    "mount",
    "time_signal",
    "gyro",
    "accel",
    "counter",
    "crc",
    "j1939",
    "grade",
    "limits",
    "invalid",
}
ARRIVAL_JITTER_S = 0.05  # default: how late a frame may come before its sample counts as lost
MAX_ARRIVAL_JITTER_S = 1.0
GRADE_KEYS = {"sigma_drift_meru", "gyro_arw_deg_rt_h", "accel_vrw_mps_rt_h"}
LIMIT_KEYS = {"rate_deg_s", "accel_mps2"}


def _where(name: str, key: str) -> str:
    return f"feed profile {name!r}: {key}"


def _number(name: str, key: str, v: Any, *, gt: float | None = None, ge: float | None = None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{_where(name, key)} must be a finite number, got {v!r}")
    if gt is not None and not v > gt:
        raise ValueError(f"{_where(name, key)} must be > {gt:g}, got {v!r}")
    if ge is not None and not v >= ge:
        raise ValueError(f"{_where(name, key)} must be >= {ge:g}, got {v!r}")
    return float(v)


def _choice(name: str, key: str, v: Any, options: tuple[str, ...]) -> str:
    if v not in options:
        raise ValueError(f"{_where(name, key)} must be one of {', '.join(options)}, got {v!r}")
    return str(v)


def parse_mount(values: object, where: str = "mount") -> FloatArray:
    """Nine numbers, row-major, a rotation (orthonormal, determinant +1 within 1e-6): shape (3, 3).

    >>> parse_mount("0,0,1, 1,0,0, 0,1,0")[0].tolist()
    [0.0, 0.0, 1.0]
    >>> parse_mount([1, 0, 0, 0, 1, 0, 0, 0, -1])
    Traceback (most recent call last):
    ...
    ValueError: mount must be a rotation: determinant -1 (a reflection: flip one axis's sign)
    """
    if isinstance(values, str):
        try:
            values = [float(v) for v in values.replace(" ", "").split(",") if v != ""]
        except ValueError:
            raise ValueError(f"{where} must be 9 comma-separated numbers (R11,...,R33), got {values!r}") from None
    if not isinstance(values, (list, tuple)) or len(values) != 9:
        raise ValueError(f"{where} must be 9 numbers (row-major R11..R33), got {values!r}")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
        raise ValueError(f"{where} must be 9 finite numbers, got {values!r}")
    mat = np.array(values, dtype=float).reshape(3, 3)
    det = float(np.linalg.det(mat))
    off = float(np.abs(mat @ mat.T - np.eye(3)).max())
    if off > 1e-6:
        raise ValueError(
            f"{where} must be a rotation: it is not orthonormal (R R^T differs from I by {off:.3g}; "
            f"its rows must be unit vectors at right angles)"
        )
    if abs(det - 1.0) > 1e-6:
        raise ValueError(f"{where} must be a rotation: determinant {det:.6g} (a reflection: flip one axis's sign)")
    return mat


def _ref(name: str, key: str, text: Any, db: Any) -> SignalRef:
    if not isinstance(text, str) or text.count(".") != 1:
        raise ValueError(f"{_where(name, key)} must be 'MESSAGE.SIGNAL', got {text!r}")
    msg, sig = text.split(".")
    try:
        m = db.get_message_by_name(msg)
    except KeyError:
        raise ValueError(
            f"{_where(name, key)}: no message {msg!r} in the DBC (it has {', '.join(x.name for x in db.messages)})"
        ) from None
    if sig not in [s.name for s in m.signals]:
        raise ValueError(f"{_where(name, key)}: message {msg} has no signal {sig!r}")
    return SignalRef(msg, sig)


def _known_keys(name: str, table: str, data: Any, keys: set[str]) -> None:
    """A table's keys are known ones: a typo is named, with the keys it could have been."""
    if not isinstance(data, dict):
        raise ValueError(f"{_where(name, table)} must be a table of {', '.join(sorted(keys))}")
    unknown = sorted(set(data) - keys)
    if unknown:
        raise ValueError(
            f"{_where(name, table)}: unknown key(s) {', '.join(unknown)}; expected some of {', '.join(sorted(keys))}"
        )


def _instrument(name: str, kind: str, data: Any, db: Any) -> Instrument:
    if not isinstance(data, dict):
        raise ValueError(f"{_where(name, f'[{kind}]')} is missing (a table with quantity, signals, unit)")
    _known_keys(name, f"[{kind}]", data, {"quantity", "signals", "unit", "exponent", "resolution", "wrap"})
    quantity = _choice(name, f"[{kind}] quantity", data.get("quantity"), QUANTITIES[kind])
    n = 4 if quantity == "delta_quaternion" else 3
    signals = data.get("signals")
    if not isinstance(signals, list) or len(signals) != n:
        raise ValueError(f"{_where(name, f'[{kind}] signals')} must be {n} 'MESSAGE.SIGNAL' names, got {signals!r}")
    refs = tuple(_ref(name, f"[{kind}] signals", s, db) for s in signals)
    unit = data.get("unit", "")
    if quantity == "delta_quaternion":
        to_si = 1.0
    else:
        per = f"{quantity}_{kind}" if quantity in ("increment", "integrated") else None
        table = UNITS[per or ("rate" if kind == "gyro" else "rate_accel")]
        if unit not in table:
            raise ValueError(f"{_where(name, f'[{kind}] unit')} must be one of {', '.join(table)}, got {unit!r}")
        to_si = table[unit]
    exponent = _ref(name, f"[{kind}] exponent", data["exponent"], db) if "exponent" in data else None
    scales = {db.get_message_by_name(r.message).get_signal_by_name(r.signal).scale for r in refs}
    if "resolution" in data:
        resolution = _number(name, f"[{kind}] resolution", data["resolution"], gt=0.0) * to_si
    elif exponent is not None:
        raise ValueError(f"{_where(name, f'[{kind}] resolution')} is needed with a per-frame exponent")
    elif quantity == "delta_quaternion":
        resolution = 2.0 * max(scales)  # rad of rotation per count of the vector part
    else:
        resolution = max(scales) * to_si
    wrap = _wrap(name, kind, quantity, data)
    return Instrument(quantity, refs, str(unit), to_si, exponent, resolution, wrap * max(scales) * to_si)


def _wrap(name: str, kind: str, quantity: str, data: dict[str, Any]) -> float:
    """``[gyro|accel] wrap``: the counts after which an integrated reading wraps (needed with
    ``quantity = "integrated"``, refused without it)."""
    if quantity != "integrated":
        if "wrap" in data:
            raise ValueError(f"{_where(name, f'[{kind}] wrap')} goes with quantity = 'integrated' (a running sum)")
        return 0.0
    if "wrap" not in data:
        raise ValueError(
            f"{_where(name, f'[{kind}] wrap')} is needed with quantity = 'integrated': the counts after which "
            "the running sum wraps (2^24 for a 24-bit field)"
        )
    return _number(name, f"[{kind}] wrap", data["wrap"], gt=1.0)


def _load_dbc(name: str, base: Path, dbc: Any) -> Any:
    if not isinstance(dbc, str):
        raise ValueError(f"{_where(name, 'dbc')} must be a DBC file name (next to the profile), got {dbc!r}")
    path = (base / dbc) if not Path(dbc).is_absolute() else Path(dbc)
    try:
        return cantools.database.load_file(str(path), strict=True)
    except OSError as exc:
        raise ValueError(f"{_where(name, 'dbc')}: cannot read {path}: {exc.strerror or exc}") from exc
    except Exception as exc:  # cantools raises its own parse errors (not ValueError)
        raise ValueError(f"{_where(name, 'dbc')}: {path} is not a valid DBC: {exc}") from exc


def profile_from_mapping(data: Mapping[str, object], *, name: str, path: Path) -> FeedProfile:
    """Validate a profile's TOML content (``path``: where it came from; its DBC is next to it)."""
    return _profile_from_toml(dict(data), name, path)


def _profile_from_toml(data: dict[str, Any], name: str, path: Path) -> FeedProfile:
    unknown = sorted(set(data) - TOP_KEYS)
    if unknown:
        raise ValueError(
            f"feed profile {name!r}: unknown key(s) {', '.join(unknown)}; expected some of "
            f"{', '.join(sorted(TOP_KEYS))}"
        )
    link = data.get("link", "can")
    if not is_link_name(link):
        raise ValueError(f"{_where(name, 'link')} must be a lowercase name (letters, digits, '-'), got {link!r}")
    db = _load_dbc(name, path.parent, data.get("dbc"))
    ids = _choice(name, "ids", data.get("ids", "standard"), ("standard", "extended", "j1939"))
    for m in db.messages:
        if m.is_extended_frame != (ids != "standard"):
            raise ValueError(
                f"{_where(name, 'ids')} is {ids!r}, but the DBC's {m.name} has a "
                f"{'29' if m.is_extended_frame else '11'}-bit ID"
            )
    period = _number(name, "period_s", data.get("period_s"), gt=0.0)
    time = _choice(name, "time", data.get("time", "arrival"), ("arrival", "device"))
    jitter = _number(name, "arrival_jitter_s", data.get("arrival_jitter_s", ARRIVAL_JITTER_S), ge=0.0)
    if time == "arrival" and jitter > MAX_ARRIVAL_JITTER_S:
        raise ValueError(
            f"{_where(name, 'arrival_jitter_s')} must be <= {MAX_ARRIVAL_JITTER_S:g} s (the time base "
            f"is off by up to it), got {jitter!r}"
        )
    group = _choice(name, "group", data.get("group", "arrival"), ("arrival", "counter", "timestamp"))
    mount = parse_mount(data.get("mount", [1, 0, 0, 0, 1, 0, 0, 0, 1]), where=_where(name, "mount"))
    gyro = _instrument(name, "gyro", data.get("gyro"), db)
    accel = _instrument(name, "accel", data.get("accel"), db)
    kw: dict[str, Any] = {}
    tables = {
        "time_signal": {"signal", "tick_s", "modulo"},
        "counter": {"signal", "modulo"},
        "crc": {"signal", "poly", "init", "xorout"},
        "j1939": {"source_address", "priority"},
    }
    for table, keys in tables.items():
        if table in data:
            _known_keys(name, f"[{table}]", data[table], keys)
    kw.update(_time_and_counter(name, data, db, time, group))
    if "crc" in data:
        kw["crc"] = _crc(name, data["crc"])
    messages = {r.message for r in (*gyro.signals, *accel.signals)}
    for extra in ("counter_signal",):
        sig = kw.get(extra)
        if sig is not None:
            for msg in messages:
                if sig not in [s.name for s in db.get_message_by_name(msg).signals]:
                    raise ValueError(f"{_where(name, '[counter] signal')}: message {msg} has no signal {sig!r}")
    if ids == "j1939":
        j = data.get("j1939", {})
        kw["j1939_source"] = int(_number(name, "[j1939] source_address", j.get("source_address", 0x80), ge=0.0))
        kw["j1939_priority"] = {str(k): int(v) for k, v in dict(j.get("priority", {})).items()}
    kw.update(_grade_limits_invalid(name, data, db))
    return FeedProfile(
        name=name,
        path=path,
        description=str(data.get("description", "")),
        db=db,
        ids=ids,
        period_s=period,
        time=time,
        arrival_jitter_s=jitter,
        group=group,
        axes=str(data.get("axes", "")),
        mount=mount,
        gyro=gyro,
        accel=accel,
        link=link,
        **kw,
    )


def _time_and_counter(name: str, data: dict[str, Any], db: Any, time: str, group: str) -> dict[str, Any]:
    """``[time_signal]`` (a device time, or timestamps to group by) and ``[counter]``, as the keywords
    of :class:`FeedProfile`."""
    kw: dict[str, Any] = {}
    ts = data.get("time_signal")
    if time == "device" or group == "timestamp":
        if not isinstance(ts, dict) or "signal" not in ts:
            raise ValueError(
                f"{_where(name, '[time_signal]')} (signal, tick_s, modulo) is needed for "
                f"time = 'device' or group = 'timestamp'"
            )
        kw["time_signal"] = _ref(name, "[time_signal] signal", ts["signal"], db)
        kw["tick_s"] = _number(name, "[time_signal] tick_s", ts.get("tick_s"), gt=0.0)
        kw["time_modulo"] = int(_number(name, "[time_signal] modulo", ts.get("modulo", 2**32), gt=1.0))
    if group == "counter":
        c = data.get("counter")
        if not isinstance(c, dict) or not isinstance(c.get("signal"), str):
            raise ValueError(f"{_where(name, '[counter]')} (signal, modulo) is needed for group = 'counter'")
        kw["counter_signal"] = c["signal"]
        kw["counter_modulo"] = int(_number(name, "[counter] modulo", c.get("modulo", 16), gt=1.0))
    return kw


def _crc(name: str, c: Any) -> Crc:
    """``[crc]``: the signal and its CRC-8's polynomial, initial value and final XOR (bytes)."""
    if not isinstance(c, dict):
        raise ValueError(f"{_where(name, '[crc]')} must be a table (signal, poly, init, xorout)")
    byte = {
        k: _number(name, f"[crc] {k}", c.get(k, d), ge=0.0)
        for k, d in (("poly", 0x1D), ("init", 0xFF), ("xorout", 0xFF))
    }
    for k, v in byte.items():
        low = 1 if k == "poly" else 0
        if v != int(v) or not low <= v <= 0xFF:
            raise ValueError(f"{_where(name, f'[crc] {k}')} must be a byte ({low}..255), got {c.get(k)!r}")
    return Crc(str(c.get("signal", "CRC")), int(byte["poly"]), int(byte["init"]), int(byte["xorout"]))


def _grade_limits_invalid(name: str, data: dict[str, Any], db: Any) -> dict[str, Any]:
    """``[grade]``, ``[limits]`` and ``[invalid]``, as the keywords of :class:`FeedProfile`."""
    kw: dict[str, Any] = {}
    grade = data.get("grade", {})
    bad = sorted(set(grade) - GRADE_KEYS)
    if bad:
        raise ValueError(
            f"{_where(name, '[grade]')}: unknown key(s) {', '.join(bad)}; expected some of "
            f"{', '.join(sorted(GRADE_KEYS))}"
        )
    kw["grade"] = {k: _number(name, f"[grade] {k}", v, ge=0.0) for k, v in grade.items()}
    limits = data.get("limits", {})
    if not isinstance(limits, dict):
        raise ValueError(f"{_where(name, '[limits]')} must be a table ({', '.join(sorted(LIMIT_KEYS))})")
    if bad := sorted(set(limits) - LIMIT_KEYS):
        raise ValueError(
            f"{_where(name, '[limits]')}: unknown key(s) {', '.join(bad)}; expected some of "
            f"{', '.join(sorted(LIMIT_KEYS))}"
        )
    lim = {k: _number(name, f"[limits] {k}", limits.get(k, v), gt=0.0) for k, v in DEFAULT_LIMITS.items()}
    kw["max_rate_rad_s"] = lim["rate_deg_s"] * DEG_TO_RAD
    kw["max_accel_mps2"] = lim["accel_mps2"]
    invalid = data.get("invalid", {})
    if not isinstance(invalid, dict):
        raise ValueError(f"{_where(name, '[invalid]')} must be a table of 'MESSAGE.SIGNAL' = [raw values]")
    kw["invalid"] = {}
    for key, values in invalid.items():
        ref = _ref(name, "[invalid]", key, db)
        if not isinstance(values, list) or not all(isinstance(v, int) and not isinstance(v, bool) for v in values):
            raise ValueError(f"{_where(name, f'[invalid] {key}')} must be a list of raw integers, got {values!r}")
        kw["invalid"][ref] = frozenset(values)
    return kw


def load_profile(name_or_path: str | Path) -> FeedProfile:
    """A shipped profile by name, or a user's ``.toml`` by path.

    Raises
    ------
    ValueError
        Unknown name, unreadable or invalid file (the message names the key and what it expected).
    """
    expected = f"expected {NATIVE}, one of {', '.join(SHIPPED + SERIAL_SHIPPED)}, or a path to a .toml profile"
    path, name = profile_file(name_or_path, SHIPPED, f"unknown feed {{!r}}: {expected}")
    data = read_toml(path, "the feed profile")
    return profile_from_mapping(data, name=name, path=path)


def profile_file(name_or_path: str | Path, shipped: tuple[str, ...], unknown: str) -> tuple[Path, str]:
    """The file of a shipped profile (one of ``shipped``, by name) or of a user's ``.toml`` (by path),
    and the profile's name (a user's: the file's stem); ``ValueError(unknown.format(text))`` else."""
    text = str(name_or_path)
    if text in shipped:
        return Path(str(resources.files("sdins.protocol.feeds").joinpath(f"{text}.toml"))), text
    if text.endswith(".toml") or "/" in text:
        path = Path(text)
        return path, path.stem
    raise ValueError(unknown.format(text))
