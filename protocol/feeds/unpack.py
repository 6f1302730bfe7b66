"""A feed profile's message unpacked by a function compiled from its layout: its raw integers and its
values, as cantools decodes them, in a few integer operations.

cantools decodes a frame through bitstruct in about 15 us; a feed's decoder runs on every frame, so
:func:`compile_unpacker` writes one Python function per message from the signals' layout (start bit,
length, byte order, sign) and scaling, the way :mod:`sdins.protocol.codec` does for the contract's
messages. The layout is the DBC's; only the arithmetic moves. Before a function is used it is checked
against cantools itself on seeded random payloads (raw and scaled, to the bit); a message it cannot
unpack exactly (a float or multiplexed signal, a conversion of another kind) gets None, and the
decoder keeps cantools for it.

>>> import cantools
>>> db = cantools.database.load_string('''
... BO_ 1 M: 4 Vector__XXX
...  SG_ A : 7|16@0- (0.5,1) [-1000|1000] "" Vector__XXX
...  SG_ B : 16|8@1+ (1,0) [0|255] "" Vector__XXX
... ''', database_format="dbc")
>>> unpack = compile_unpacker(db.get_message_by_name("M"))
>>> unpack(bytes([0xFF, 0xFE, 0x07, 0x00]))
({'A': -2, 'B': 7}, {'A': 0.0, 'B': 7})
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, cast

import numpy as np
from cantools.database.can import Message
from cantools.database.conversion import IdentityConversion, LinearConversion

log = logging.getLogger(__name__)

#: ``unpack(data) -> (raw, values)``: a frame's raw integers and its values (physical units, choices
#: not decoded), each by signal in the message's order
Unpacker = Callable[[bytes], tuple[dict[str, float], dict[str, Any]]]
CHECK_PAYLOADS = 64  # random payloads each compiled function is checked on against cantools
CHECK_SEED = 0x5D1A5  # their generator's seed (a check that runs the same on every start)


def _shift(m: Message, start: int, length: int, big_endian: bool) -> int:
    """Where a signal's least significant bit sits in the payload read as one integer (little-endian
    for an Intel signal, big-endian for a Motorola one: cantools' start is then its MSB, numbered
    byte * 8 + bit)."""
    if not big_endian:
        return start
    msb = (m.length - 1 - start // 8) * 8 + start % 8
    return msb - length + 1


def _source(m: Message) -> tuple[str, dict[str, Any]] | None:
    """The unpacker's source and its constants, or None for a message it does not unpack."""
    if m.is_multiplexed() or any(s.is_float for s in m.signals):
        return None
    consts: dict[str, Any] = {"_from_bytes": int.from_bytes}
    lines = ["def unpack(data):"]
    orders = {s.byte_order for s in m.signals}
    if "little_endian" in orders:
        lines.append("    vl = _from_bytes(data, 'little')")
    if "big_endian" in orders:
        lines.append("    vb = _from_bytes(data, 'big')")
    raw_items, value_items = [], []
    for k, s in enumerate(m.signals):
        big = s.byte_order == "big_endian"
        shift = _shift(m, s.start, s.length, big)
        if shift < 0:
            return None
        word = "vb" if big else "vl"
        lines.append(f"    r{k} = ({word} >> {shift}) & {(1 << s.length) - 1:#x}")
        if s.is_signed:
            lines.append(f"    r{k} -= (r{k} & {1 << (s.length - 1):#x}) << 1")
        conv = s.conversion
        if type(conv) is IdentityConversion:
            value = f"r{k}"
        elif type(conv) is LinearConversion:
            consts[f"S{k}"], consts[f"O{k}"] = conv.scale, conv.offset
            value = f"r{k} * S{k} + O{k}"  # (cantools' raw_to_scaled, on the same numbers)
        else:
            return None
        raw_items.append(f"{s.name!r}: r{k}")
        value_items.append(f"{s.name!r}: {value}")
    lines.append("    return {" + ", ".join(raw_items) + "}, {" + ", ".join(value_items) + "}")
    return "\n".join(lines), consts


def _agrees(m: Message, unpack: Unpacker) -> bool:
    """True when ``unpack`` gives what cantools gives, raw and scaled, on the check's payloads."""
    rng = np.random.default_rng(CHECK_SEED)
    payloads = rng.integers(0, 256, size=(CHECK_PAYLOADS, m.length), dtype=np.uint8)
    ends = (bytes(m.length), b"\xff" * m.length)  # (every bit clear, every bit set: the signs' edges)
    for data in (*ends, *(bytes(p) for p in payloads)):
        want_raw = cast("dict[str, float]", m.decode(data, decode_choices=False, scaling=False))
        want = {s.name: s.conversion.raw_to_scaled(want_raw[s.name], False) for s in m.signals}
        raw, values = unpack(data)
        if raw != want_raw or values != want or any(type(values[k]) is not type(want[k]) for k in want):
            return False
    return True


def compile_unpacker(m: Message) -> Unpacker | None:
    """Message ``m``'s unpacker (the module docstring), or None: a layout it does not unpack, or one
    whose function does not give cantools' own results on the check's payloads (then logged)."""
    made = _source(m)
    if made is None:
        return None
    source, namespace = made
    exec(source, namespace)  # generated from the profile's DBC layout only; no outside text reaches it
    unpack: Unpacker = namespace["unpack"]
    if not _agrees(m, unpack):
        log.warning("message %s: the compiled unpacker disagrees with cantools; cantools decodes it", m.name)
        return None
    return unpack
