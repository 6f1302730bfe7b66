"""A CAN bus on one machine for several processes: the emulator's pty link and taps beside it.

An SLCAN link over a pseudo-terminal is point to point: the service holds its port, and ``sdins control``
or ``sdins record`` cannot open it too. :class:`PtyHub` is the bus behind several pty SLCAN links: the
main one (the service's) and ``taps`` more (a control tool's, a recorder's), each a
:class:`~sdins.protocol.pty_slcan.PtySlcanBus`. What the owner sends goes to every peer; what a peer
sends goes to every other peer and to the owner, as on a real bus (a frame is not echoed to its sender).

>>> hub = PtyHub(taps=1, announce=False)
>>> len(hub.tap_paths), hub.channel_info.startswith("/dev/")
(1, True)
>>> hub.shutdown()
"""

from __future__ import annotations

import select
import time
from typing import Any

from can import BusABC, Message

from .pty_slcan import PtySlcanBus


class PtyHub(BusABC):
    """The owner's side of a main pty SLCAN link and ``taps`` more, as one bus.

    Parameters
    ----------
    taps : int
        Links besides the main one, >= 0.
    **kwargs
        For each :class:`PtySlcanBus` (``write_timeout``, ``bitrate``; ``link``: the main one's, and
        ``LINK.tap1``, ``LINK.tap2``... the taps').
    """

    def __init__(self, channel: Any = None, taps: int = 1, **kwargs: Any) -> None:
        if isinstance(taps, bool) or not isinstance(taps, int) or taps < 0:
            raise ValueError(f"taps must be a whole number >= 0, got {taps!r}")
        link = kwargs.pop("link", None)
        self.main = PtySlcanBus(link=link, **kwargs)
        self.taps = [PtySlcanBus(link=None if link is None else f"{link}.tap{i + 1}", **kwargs) for i in range(taps)]
        self.links = [self.main, *self.taps]
        self.channel_info = self.main.channel_info
        self.forwarded = 0  # frames a peer sent that went on to the other peers
        super().__init__(channel=self.channel_info)

    @property
    def tap_paths(self) -> list[str]:
        return [t.link or t.channel_info for t in self.taps]

    # the main link's state (the emulator waits for, and watches, its service on it)
    def wait_open(self, timeout: float | None = None) -> bool:
        """Wait until the main link's peer opens it, answering the taps' peers meanwhile (a recorder or
        a control tool opened first is answered, and its frames go on)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self.main.peer_open:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return False
            self._recv_internal(0.05 if left is None else min(0.05, left))
        return True

    @property
    def peer_gone_s(self) -> float | None:
        return self.main.peer_gone_s

    @property
    def bitrate(self) -> int | None:
        return self.main.bitrate

    @property
    def dropped(self) -> int:
        return sum(b.dropped for b in self.links)

    def send(self, msg: Message, timeout: float | None = None) -> None:
        for b in self.links:
            b.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        ready = [b for b in self.links if b.has_pending]
        if not ready:
            fds = {b.fileno(): b for b in self.links}
            r, _, _ = select.select(list(fds), [], [], timeout)
            ready = [fds[fd] for fd in r]
        for b in ready:
            msg = b.recv(0)
            if msg is not None:
                for other in self.links:
                    if other is not b:
                        other.send(msg)
                self.forwarded += 1
                return msg, False
        return None, False

    def fileno(self) -> int:
        return self.main.fileno()

    def shutdown(self, drain_timeout: float = 2.0) -> None:
        for b in self.links:
            b.shutdown(drain_timeout=drain_timeout)
        super().shutdown()
