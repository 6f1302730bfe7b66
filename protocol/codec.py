"""Codecs compiled from the contract at load time: bit packing and scaling, one function per message.

The DBC is parsed once (:mod:`protocol.dbc`); for each message this module generates straight-line
Python for decode and encode (shift, mask, sign, scale, with the constants inlined), and numpy
versions for batches. Physical values are computed as cantools does, ``raw * scale + offset``, so a
decode here equals ``cantools``' ``decode_message``.

>>> codec = Codec.load()
>>> data = codec["IMU_DeltaVelocity"].encode({"SampleTag": 3, "DV_X": 0.04, "DV_Y": -0.02, "DV_Z": 0.1},
...                                          counter=5)
>>> values = codec["IMU_DeltaVelocity"].decode(data)
>>> values["Counter"], values["SampleTag"], values["DV_X"], values["DV_Z"]
(5, 3, 0.04, 0.1)
>>> codec.decode_frame(can.Message(arbitration_id=0x100, data=data[:5], is_extended_id=False))
Traceback (most recent call last):
...
sdins.protocol.errors.WrongDlcError: IMU_DeltaVelocity (0x100): expected DLC 8, got 5
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import can
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .crc import crc8_many
from .dbc import E2E_COUNTER_SIGNAL, E2E_CRC_SIGNAL, Contract, MessageSpec, SignalSpec, load_contract
from .e2e import CRC_POLY, CRC_XOROUT, e2e_crc, id_register
from .errors import DecodeError, EncodeError, UnknownIdError, WrongDlcError, WrongFrameTypeError

Value = float | int


def _physical_expr(s: SignalSpec, raw: str) -> str:
    if s.is_integer:
        return raw
    return f"({raw} * {s.scale!r} + {s.offset!r})"


def _compile_decoder(spec: MessageSpec) -> Callable[[bytes | bytearray], dict[str, Value]]:
    lines = ["def decode(data, _from_bytes=int.from_bytes):", "    v = _from_bytes(data, 'little')"]
    items = []
    for k, s in enumerate(spec.signals):
        mask = (1 << s.length) - 1
        shift = f"(v >> {s.start})" if s.start else "v"
        lines.append(f"    r{k} = {shift} & {mask:#x}")
        if s.signed:
            lines.append(f"    r{k} -= (r{k} & {1 << (s.length - 1):#x}) << 1")
        items.append(f"{s.name!r}: {_physical_expr(s, f'r{k}')}")
    lines.append("    return {" + ", ".join(items) + "}")
    namespace: dict[str, Any] = {}
    exec("\n".join(lines), namespace)  # generated from the DBC only; no outside text reaches it
    fn: Callable[[bytes | bytearray], dict[str, Value]] = namespace["decode"]
    return fn


def _compile_encoder(spec: MessageSpec, payload: tuple[SignalSpec, ...], bounds: dict[str, tuple[int, int]]) -> Any:
    """Straight-line packing of the payload signals into an int; None when anything is off (the
    careful path then raises the right error)."""
    lines = [
        "def encode(values, _round=round):",
        f"    if len(values) != {len(payload)}:",
        "        return None",
    ]
    lines.append("    try:")
    checks, packs = [], []
    for k, s in enumerate(payload):
        if s.is_integer:
            lines.append(f"        r{k} = _round(values[{s.name!r}])")
        else:
            lines.append(f"        r{k} = _round((values[{s.name!r}] - {s.offset!r}) / {s.scale!r})")
        lo, hi = bounds[s.name]
        checks.append(f"{lo} <= r{k} <= {hi}")
        shift = f" << {s.start}" if s.start else ""
        packs.append(f"((r{k} & {(1 << s.length) - 1:#x}){shift})")
    lines += [
        "    except (KeyError, TypeError, ValueError, OverflowError):",
        "        return None",
        f"    if not ({' and '.join(checks) or 'True'}):",
        "        return None",
        f"    return {' | '.join(packs) or '0'}",
    ]
    namespace: dict[str, Any] = {}
    exec("\n".join(lines), namespace)  # generated from the DBC only
    return namespace["encode"]


class MessageCodec:
    """Encode and decode one message of the contract.

    Parameters
    ----------
    spec : MessageSpec
    """

    def __init__(self, spec: MessageSpec) -> None:
        self.spec = spec
        self.name = spec.name
        self.frame_id = spec.frame_id
        self.length = spec.length
        self.e2e = spec.e2e
        self._decode = _compile_decoder(spec)
        self._payload_signals = tuple(
            s for s in spec.signals if not (self.e2e and s.name in (E2E_CRC_SIGNAL, E2E_COUNTER_SIGNAL))
        )
        self._names = frozenset(s.name for s in self._payload_signals)
        self._bounds = {s.name: self._raw_bounds(s) for s in spec.signals}
        self._fast_encode = _compile_encoder(spec, self._payload_signals, self._bounds)

    @staticmethod
    def _raw_bounds(s: SignalSpec) -> tuple[int, int]:
        """Raw range allowed on encode: the bit width, narrowed by the DBC's min/max."""
        lo, hi = s.raw_min, s.raw_max
        if s.minimum is not None and s.maximum is not None and s.scale > 0:
            lo = max(lo, math.ceil((s.minimum - s.offset) / s.scale - 1e-9))
            hi = min(hi, math.floor((s.maximum - s.offset) / s.scale + 1e-9))
        return lo, hi

    # -- decode -------------------------------------------------------------------------------------
    def decode(self, data: bytes | bytearray) -> dict[str, Value]:
        """Physical values of every signal (E2E fields included, unchecked)."""
        if len(data) != self.length:
            raise WrongDlcError(f"{self.name} ({self.frame_id:#05x}): expected {self.length} bytes, got {len(data)}")
        return self._decode(data)

    def crc_ok(self, data: bytes | bytearray) -> bool:
        """Whether byte 0 holds the E2E CRC of the frame (True for an unprotected message)."""
        return not self.e2e or data[0] == e2e_crc(self.frame_id, data)

    def decode_many(self, payloads: NDArray[np.uint8]) -> dict[str, NDArray[np.int64] | NDArray[np.float64]]:
        """Decode N frames at once.

        Parameters
        ----------
        payloads : ndarray, shape (N, length), uint8

        Returns
        -------
        dict of ndarray, shape (N,)
            int64 for integer signals, float64 for scaled ones.
        """
        p = np.ascontiguousarray(payloads, dtype=np.uint8)
        if p.ndim != 2 or p.shape[1] != self.length:
            raise DecodeError(f"{self.name}: expected payloads of shape (N, {self.length}), got {p.shape}")
        padded = np.zeros((p.shape[0], 8), dtype=np.uint8)
        padded[:, : self.length] = p
        v = padded.view("<u8")[:, 0]
        out: dict[str, NDArray[Any]] = {}
        for s in self.spec.signals:
            r = ((v >> np.uint64(s.start)) & np.uint64((1 << s.length) - 1)).astype(np.int64)
            if s.signed:
                r -= (r & (1 << (s.length - 1))) << 1
            out[s.name] = r if s.is_integer else r * s.scale + s.offset
        return out

    # -- encode -------------------------------------------------------------------------------------
    def _raw(self, s: SignalSpec, value: Value, saturate: bool) -> int:
        if isinstance(value, (int, np.integer)) and s.is_integer:
            raw = int(value)
        else:
            try:
                x = float(value)
            except (TypeError, ValueError):
                raise EncodeError(f"{self.name}.{s.name}: expected a number, got {value!r}") from None
            if not math.isfinite(x):
                raise EncodeError(f"{self.name}.{s.name}: expected a finite value in {s.unit or 'raw'}, got {x!r}")
            raw = round(x) if s.is_integer else round((x - s.offset) / s.scale)
        lo, hi = self._bounds[s.name]
        if raw < lo or raw > hi:
            if saturate:
                return lo if raw < lo else hi
            unit = f" {s.unit}" if s.unit else ""
            raise EncodeError(
                f"{self.name}.{s.name}: expected {lo * s.scale + s.offset:g}..{hi * s.scale + s.offset:g}"
                f"{unit}, got {value!r}"
            )
        return raw

    def encode(self, values: Mapping[str, Value], *, counter: int | None = None, saturate: bool = False) -> bytes:
        """Pack physical values into a payload; E2E counter and CRC are filled in.

        Parameters
        ----------
        values : mapping of signal name to physical value
            Every payload signal (not CRC / Counter of a protected message).
        counter : int, optional
            Alive counter 0..14 of a protected message (required for one).
        saturate : bool
            Clamp out-of-range values to the signal's range instead of raising.

        Raises
        ------
        EncodeError
            Missing or unknown signals, a non-finite or out-of-range value, a missing counter.
        """
        v = self._fast_encode(values)  # None when anything is off (out of range: saturate below)
        if v is None:
            v = self._careful_pack(values, saturate)
        if self.e2e:
            if counter is None or not 0 <= counter <= 14:
                raise EncodeError(f"{self.name}: expected an alive counter 0..14, got {counter!r}")
            data = bytearray((v | counter << 8).to_bytes(self.length, "little"))
            data[0] = e2e_crc(self.frame_id, data)
            return bytes(data)
        return v.to_bytes(self.length, "little")

    def _careful_pack(self, values: Mapping[str, Value], saturate: bool) -> int:
        missing = self._names - values.keys()
        unknown = values.keys() - self._names
        if missing or unknown:
            parts = []
            if missing:
                parts.append(f"missing {sorted(missing)}")
            if unknown:
                parts.append(f"unknown {sorted(unknown)}")
            raise EncodeError(f"{self.name}: expected signals {sorted(self._names)}; {', '.join(parts)}")
        v = 0
        for s in self._payload_signals:
            v |= (self._raw(s, values[s.name], saturate) & ((1 << s.length) - 1)) << s.start
        return v

    def encode_many(self, values: Mapping[str, ArrayLike], counters: ArrayLike | None = None) -> NDArray[np.uint8]:
        """Encode N frames at once (values already in range); returns shape (N, length) uint8."""
        arrays = {k: np.asarray(v) for k, v in values.items()}
        missing = self._names - arrays.keys()
        if missing:
            raise EncodeError(f"{self.name}: missing signals {sorted(missing)}")
        n = len(next(iter(arrays.values())))
        v = np.zeros(n, dtype=np.uint64)
        for s in self._payload_signals:
            x = arrays[s.name]
            raw = x.astype(np.int64) if s.is_integer else np.round((x - s.offset) / s.scale).astype(np.int64)
            lo, hi = self._bounds[s.name]
            if raw.size and (raw.min() < lo or raw.max() > hi):
                raise EncodeError(f"{self.name}.{s.name}: values outside {lo}..{hi} raw")
            v |= (raw.astype(np.uint64) & np.uint64((1 << s.length) - 1)) << np.uint64(s.start)
        if self.e2e:
            if counters is None:
                raise EncodeError(f"{self.name}: expected alive counters 0..14")
            v |= (np.asarray(counters, dtype=np.uint64) & np.uint64(0xF)) << np.uint64(8)
        out = v.astype("<u8").view(np.uint8).reshape(n, 8)[:, : self.length].copy()
        if self.e2e:
            out[:, 0] = crc8_many(out[:, 1:], CRC_POLY, id_register(self.frame_id), CRC_XOROUT)
        return out


class Codec:
    """All messages of the contract, with strict frame-level decode.

    >>> Codec.load().by_id[0x203].name
    'ERECT_Status'
    """

    def __init__(self, contract: Contract) -> None:
        self.contract = contract
        self.messages = {m.name: MessageCodec(m) for m in contract.messages}
        self.by_id = {c.frame_id: c for c in self.messages.values()}

    @classmethod
    def load(cls, path: str | Path | None = None) -> Codec:
        return cls(load_contract(path))

    def __getitem__(self, name: str) -> MessageCodec:
        try:
            return self.messages[name]
        except KeyError:
            raise KeyError(f"no message {name!r} in {self.contract.path.name}") from None

    def check_frame(self, msg: can.Message) -> MessageCodec:
        """The codec for a received frame, or ``DecodeError`` saying what was expected and what came."""
        if msg.is_error_frame:
            raise WrongFrameTypeError("expected a data frame, got an error frame")
        if msg.is_remote_frame:
            raise WrongFrameTypeError(f"expected a data frame, got a remote frame (ID {msg.arbitration_id:#x})")
        if msg.is_fd:
            raise WrongFrameTypeError(f"expected a classic CAN frame, got a CAN FD frame (ID {msg.arbitration_id:#x})")
        if msg.is_extended_id:
            raise WrongFrameTypeError(f"expected an 11-bit ID, got the extended ID {msg.arbitration_id:#010x}")
        codec = self.by_id.get(msg.arbitration_id)
        if codec is None:
            known = ", ".join(f"{i:#05x}" for i in sorted(self.by_id))
            raise UnknownIdError(f"unknown ID {msg.arbitration_id:#05x}; expected one of {known}")
        data = msg.data
        if msg.dlc != codec.length or data is None or len(data) != codec.length:
            got = msg.dlc if data is None or len(data) == msg.dlc else f"{msg.dlc} with {len(data)} data bytes"
            raise WrongDlcError(f"{codec.name} ({codec.frame_id:#05x}): expected DLC {codec.length}, got {got}")
        return codec

    def decode_frame(self, msg: can.Message) -> tuple[MessageCodec, dict[str, Value]]:
        """Strictly decode a received frame (E2E is classified by :mod:`protocol.receive`)."""
        codec = self.check_frame(msg)
        return codec, codec._decode(msg.data)

    def encode_frame(
        self, name: str, values: Mapping[str, Value], *, counter: int | None = None, saturate: bool = False
    ) -> can.Message:
        """A ``can.Message`` of the named message."""
        c = self[name]
        data = c.encode(values, counter=counter, saturate=saturate)
        return can.Message(arbitration_id=c.frame_id, data=data, is_extended_id=False)
