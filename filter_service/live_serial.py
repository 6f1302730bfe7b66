"""A serial line's recordings read back for the replay (live, a serial line is a
:class:`~.links.SerialLink`)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from sdins.protocol.serial.port import Chunk

if TYPE_CHECKING:
    from .service import ErectionService


def is_serial_capture(path: str | Path) -> bool:
    """True for a serial line's recording (``.sdser``, ``.bin``, ``.raw``: :mod:`sdins.protocol.serial.capture`)."""
    from sdins.protocol.serial.capture import SUFFIXES as SERIAL_SUFFIXES

    return Path(path).suffix.lower() in SERIAL_SUFFIXES


def serial_capture(service: ErectionService, path: str | Path) -> Iterable[Chunk]:
    """A serial recording's reads, for ``service``'s serial feed (a raw one timed as the profile's
    datagrams at its rate come).

    Raises
    ------
    ValueError
        When the service's feed is not a serial profile, or the file is not a recording.
    """
    from sdins.protocol.serial.capture import CaptureReader
    from sdins.protocol.serial.profile import SerialProfile

    p = service.feed.profile if service.feed is not None else None
    if not isinstance(p, SerialProfile):
        raise ValueError(f"--replay {path}: a serial line's recording needs a serial --feed (stim300, ...)")
    return CaptureReader(path, p.baud, bytes_per_s=p.layout.length * p.rate_hz)
