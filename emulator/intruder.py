"""The intruder: control frames sent by a node that holds no key (``sdins emulate --inject-control``,
``--replay-control``), to show what a service obeys.

``--inject-control reset@5:1`` sends an unauthenticated ``ERECT_Control`` RESET (E2E-valid, its alive
counter stepping) at 5 s of scenario time and every second after; ``--replay-control
081#020100CC871716F3@5:1`` sends those 8 bytes again and again (a valid signed frame, recorded). The
times are the scenario's: a sample's frames and the injections due by its end go out together.

>>> i = parse_injection("reset@2.5:1")
>>> i.at_s, i.every_s, i.what
(2.5, 1.0, 'RESET')
>>> Intruder([i], period_s=0.5).due(4)  # the sample ending at 2.5 s
[('RESET', 128)]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import can

from sdins.protocol.codec import Codec
from sdins.protocol.contract import COUNTER_MODULO
from sdins.protocol.control import CONTROL_ID, command_frame, commands


@dataclass(frozen=True)
class Injection:
    """A frame the intruder sends: its ID and bytes (None: an ``ERECT_Control`` of ``command``, made
    at each send with the next alive counter), from ``at_s`` (scenario s), then every ``every_s``."""

    what: str
    at_s: float
    every_s: float | None
    command: str | None = None
    frame_id: int = CONTROL_ID
    data: bytes = b""


def _when(text: str, where: str) -> tuple[float, float | None]:
    at, _, every = text.partition(":")
    try:
        t = float(at)
        e = float(every) if every else None
    except ValueError:
        raise ValueError(f"{where}: expected a time AT[:EVERY] in s after '@', got {text!r}") from None
    if not (math.isfinite(t) and t >= 0.0) or (e is not None and not (math.isfinite(e) and e > 0.0)):
        raise ValueError(f"{where}: the time must be >= 0 s and the period > 0 s, got {text!r}")
    return t, e


def parse_injection(text: str) -> Injection:
    """``COMMAND@AT[:EVERY]`` (``reset@5``, ``stop@10:2``): an unauthenticated ``ERECT_Control``."""
    name, sep, when = text.partition("@")
    table = commands()
    if not sep or name.lower() not in table:
        raise ValueError(f"--inject-control {text!r}: expected COMMAND@AT[:EVERY], COMMAND one of {', '.join(table)}")
    at, every = _when(when, f"--inject-control {text!r}")
    return Injection(name.upper(), at, every, command=name.lower())


def parse_replay(text: str) -> Injection:
    """``ID#HEX@AT[:EVERY]`` (``081#020100CC871716F3@5:1``, as ``sdins control --dry-run`` prints a
    frame): those bytes sent again."""
    frame, sep, when = text.partition("@")
    ident, hash_, hexdata = frame.partition("#")
    try:
        frame_id = int(ident, 16)
        data = bytes.fromhex(hexdata)
    except ValueError:
        frame_id, data = -1, b""
    if not sep or not hash_ or not 0 <= frame_id <= 0x7FF or not 0 < len(data) <= 8:
        raise ValueError(f"--replay-control {text!r}: expected ID#HEX@AT[:EVERY] (an 11-bit ID in hex, 1-8 bytes)")
    at, every = _when(when, f"--replay-control {text!r}")
    return Injection(f"{frame_id:03X}#{data.hex().upper()}", at, every, frame_id=frame_id, data=data)


class Intruder:
    """Which injections are due by the end of a sample, as CAN frames.

    Parameters
    ----------
    injections : list of Injection
    period_s : float, s
        The scenario's sample period (sample ``k`` ends at ``(k + 1) period_s``).
    """

    def __init__(self, injections: list[Injection], period_s: float) -> None:
        if not period_s > 0.0:
            raise ValueError(f"the period must be > 0 s, got {period_s!r}")
        self.period_s = period_s
        self._next: list[tuple[Injection, float | None]] = [(inj, inj.at_s) for inj in injections]
        self._counter = 0
        self._codec = Codec.load() if any(i.command is not None for i in injections) else None
        self.sent = 0

    def due(self, k: int) -> list[tuple[str, int]]:
        """What is due by sample ``k``'s end, as (what, frame ID); :meth:`frames` gives the frames."""
        return [(m[0], m[1].arbitration_id) for m in self.frames(k)]

    def frames(self, k: int) -> list[tuple[str, can.Message]]:
        """The frames due by sample ``k``'s end (each injection's sends moved on past it)."""
        t = (k + 1) * self.period_s + 1e-9 * self.period_s
        out = []
        for i, (inj, when) in enumerate(self._next):
            while when is not None and when <= t:
                out.append((inj.what, self._message(inj)))
                when = None if inj.every_s is None else when + inj.every_s
            self._next[i] = (inj, when)
        self.sent += len(out)
        return out

    def _message(self, inj: Injection) -> can.Message:
        if inj.command is not None:
            msg = command_frame(inj.command, counter=self._counter, codec=self._codec)
            self._counter = (self._counter + 1) % COUNTER_MODULO
            return msg
        return can.Message(arbitration_id=inj.frame_id, data=inj.data, is_extended_id=False)
