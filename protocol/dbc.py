"""The data model of the contract, read from ``protocol/sdins.dbc`` by cantools.

Only this module parses the DBC; :mod:`protocol.codec` compiles the packing from the model here.

>>> db = load_contract()
>>> m = db.by_name["IMU_DeltaVelocity"]
>>> hex(m.frame_id), m.length, m.e2e, [s.name for s in m.signals][-3:]
('0x100', 8, True, ['DV_X', 'DV_Y', 'DV_Z'])
>>> m.signal("DV_X").unit, m.signal("DV_X").scale
('m/s', 0.02)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import cantools

E2E_CRC_SIGNAL = "CRC"
E2E_COUNTER_SIGNAL = "Counter"


def dbc_path() -> Path:
    """Path of the packaged ``sdins.dbc``."""
    return Path(str(resources.files("sdins.protocol") / "sdins.dbc"))


@dataclass(frozen=True)
class SignalSpec:
    """One signal: bit position (little-endian, LSB first), raw type, scaling, unit and choices."""

    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float | None
    maximum: float | None
    unit: str
    choices: dict[int, str] = field(default_factory=dict)

    @property
    def raw_min(self) -> int:
        return -(1 << (self.length - 1)) if self.signed else 0

    @property
    def raw_max(self) -> int:
        return (1 << (self.length - 1)) - 1 if self.signed else (1 << self.length) - 1

    @property
    def is_integer(self) -> bool:
        """Raw value equals the physical value (scale 1, offset 0): decoded as int."""
        return self.scale == 1 and self.offset == 0


@dataclass(frozen=True)
class MessageSpec:
    """One message: ID, length, signals, and whether it carries E2E profile-1 protection."""

    name: str
    frame_id: int
    length: int
    signals: tuple[SignalSpec, ...]
    comment: str = ""

    @property
    def e2e(self) -> bool:
        names = {s.name for s in self.signals}
        return E2E_CRC_SIGNAL in names and E2E_COUNTER_SIGNAL in names

    def signal(self, name: str) -> SignalSpec:
        for s in self.signals:
            if s.name == name:
                return s
        raise KeyError(f"{self.name} has no signal {name!r}")


@dataclass(frozen=True)
class Contract:
    """All messages of the DBC, by ID and by name."""

    messages: tuple[MessageSpec, ...]
    path: Path

    @property
    def by_id(self) -> dict[int, MessageSpec]:
        return {m.frame_id: m for m in self.messages}

    @property
    def by_name(self) -> dict[str, MessageSpec]:
        return {m.name: m for m in self.messages}


def _check_layout(msg: MessageSpec) -> None:
    used = 0
    for s in msg.signals:
        if s.start + s.length > 8 * msg.length:
            raise ValueError(f"{msg.name}.{s.name} ends past the {msg.length}-byte payload")
        mask = ((1 << s.length) - 1) << s.start
        if used & mask:
            raise ValueError(f"{msg.name}.{s.name} overlaps another signal")
        used |= mask
    if msg.e2e:
        crc = msg.signal(E2E_CRC_SIGNAL)
        counter = msg.signal(E2E_COUNTER_SIGNAL)
        if (crc.start, crc.length) != (0, 8) or (counter.start, counter.length) != (8, 4):
            raise ValueError(f"{msg.name}: E2E profile 1 wants CRC in byte 0 and Counter in bits 8-11")


def load_contract(path: str | Path | None = None) -> Contract:
    """Parse the DBC (strictly) into the data model.

    Raises
    ------
    ValueError
        For a DBC that cantools refuses, or a layout this project cannot pack (big-endian or
        multiplexed signals, a signal past the payload, overlapping signals, misplaced E2E fields).
    """
    path = Path(path) if path is not None else dbc_path()
    try:
        db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except (OSError, cantools.database.UnsupportedDatabaseFormatError, cantools.database.Error) as exc:
        raise ValueError(f"{path}: cannot load the DBC: {exc}") from exc
    if not isinstance(db, cantools.database.can.Database):
        raise ValueError(f"{path}: not a CAN database")
    messages = []
    for m in db.messages:
        if m.is_extended_frame or m.is_fd or m.length > 8:
            raise ValueError(f"{m.name}: only classic CAN frames with 11-bit IDs are supported")
        signals = []
        for s in m.signals:
            if s.byte_order != "little_endian" or s.is_multiplexer or s.multiplexer_ids:
                raise ValueError(f"{m.name}.{s.name}: only little-endian, non-multiplexed signals")
            if s.is_float:
                raise ValueError(f"{m.name}.{s.name}: float signals are not supported")
            choices = {int(k): str(v) for k, v in (s.choices or {}).items()}
            signals.append(
                SignalSpec(
                    name=s.name,
                    start=s.start,
                    length=s.length,
                    signed=s.is_signed,
                    scale=float(s.scale),
                    offset=float(s.offset),
                    minimum=None if s.minimum is None else float(s.minimum),
                    maximum=None if s.maximum is None else float(s.maximum),
                    unit=s.unit or "",
                    choices=choices,
                )
            )
        spec = MessageSpec(m.name, m.frame_id, m.length, tuple(signals), m.comment or "")
        _check_layout(spec)
        messages.append(spec)
    return Contract(tuple(messages), path)
