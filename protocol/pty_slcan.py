"""An SLCAN (Lawicel) device on a pseudo-terminal: the cross-process link where there is no kernel CAN.

This is the adapter's side of an SLCAN link, registered with python-can as the interface
``sdins_pty`` (an entry point of this package), so it is opened like any bus::

    bus = can.Bus(interface="sdins_pty")       # prints nothing; bus.channel_info is the pty path
    # in another process:
    peer = can.Bus(interface="slcan", channel=bus.channel_info, sleep_after_open=0)

Frames sent on this bus reach the peer as SLCAN ``t``/``T``/``r``/``R`` lines; frames the peer sends
arrive here from ``recv``. Commands from the peer are answered as an adapter does: ``O``/``L``
(open), ``C`` (close), ``S<n>``/``s..`` (bitrate), ``V``, ``N``, ``F``, ``Z`` (ack ``\\r``).

Like a real adapter, nothing is delivered while the peer has not opened the channel: frames sent then
are dropped and counted (:attr:`PtySlcanBus.dropped`); :meth:`PtySlcanBus.wait_open` waits for the
peer. A peer that stops reading blocks ``send`` up to its timeout (back-pressure), then the frame is
dropped and counted. The pty outlives its peers: a peer that exits and a new one that opens the same
path carry on. Lines from the peer that are not SLCAN are counted (:attr:`PtySlcanBus.noise`).

A pty has no CAN bit rate. Without ``bitrate`` the device takes any ``S<n>`` and records it
(:attr:`PtySlcanBus.bitrate`); with ``bitrate`` it refuses another (``BEL``), as a bus at another rate
would not work. ``link=PATH`` puts a symlink to the pty at ``PATH`` (``--bus pty:PATH``), a stable
name for the peer like udev's ``/dev/serial/by-id/...``; a new device may take the same ``PATH`` over,
which is how a test plugs an adapter out and in again. The path is printed on stderr unless
``announce=False`` (``python -m can.player -i sdins_pty`` shows where to connect).
"""

from __future__ import annotations

import errno
import fcntl
import logging
import os
import select
import sys
import termios
import threading
import time
from collections import deque
from typing import Any

import can
from can import BusABC, CanOperationError, Message

from .pty_link import open_raw_pty
from .slcan_lines import BITRATE_CODES, LineSplitter, frame_to_line, parse_line

log = logging.getLogger(__name__)

_BITRATE_BY_CODE = {code: rate for rate, code in BITRATE_CODES.items()}


class PtySlcanBus(BusABC):
    """The adapter side of an SLCAN link on a new pseudo-terminal.

    Parameters
    ----------
    channel : str, optional
        Ignored (a new pty is always made); ``channel_info`` gives its path.
    write_timeout : float, s
        How long ``send`` waits for a peer that does not read before dropping the frame.
    bitrate : int, optional, bit/s
        The bus's rate: a peer that sets another is refused. None takes any.
    link : str, optional
        Also make a symlink to the pty at this path (replacing an older link there).
    announce : bool
        Print the path on stderr.
    """

    def __init__(
        self,
        channel: Any = None,
        write_timeout: float = 1.0,
        bitrate: int | None = None,
        link: str | None = None,
        announce: bool = True,
        **kwargs: Any,
    ) -> None:
        if bitrate is not None and bitrate not in BITRATE_CODES:
            known = ", ".join(map(str, BITRATE_CODES))
            raise ValueError(f"pty: bit rate {bitrate} bit/s is not an SLCAN rate ({known})")
        self._master, self._slave, self._path, self._name = open_raw_pty(link)
        os.set_blocking(self._master, False)
        self._write_timeout = float(write_timeout)
        self._splitter = LineSplitter()
        self._pending: deque[Message] = deque()
        self._open = threading.Event()
        self._ever_open = False
        self._gone_since: float | None = None  # monotonic time the peer that had opened went away
        self._write_lock = threading.Lock()
        self.dropped = 0
        self.noise = 0
        self.required_bitrate = bitrate
        self.bitrate: int | None = None
        self.link = link
        self.channel_info = self._path
        self._is_shutdown = False
        super().__init__(channel=self._path, **kwargs)
        if announce:  # (a warning: shown without any logging set up, as python -m can.player runs it)
            log.warning("sdins_pty: SLCAN device on %s%s", self._path, f" (link {link})" if link else "")

    @property
    def path(self) -> str:
        """The pty path a peer opens with ``interface="slcan"``."""
        return self._path

    @property
    def peer_open(self) -> bool:
        return self._open.is_set()

    @property
    def has_pending(self) -> bool:
        """True when frames already read wait in this bus (a ``recv(0)`` returns one at once)."""
        return bool(self._pending)

    @property
    def peer_gone_s(self) -> float | None:
        """How long ago the peer that had opened the channel closed it or the pty, s (None: it is there,
        or none ever came). A new peer opening the same path clears it."""
        return None if self._gone_since is None else time.monotonic() - self._gone_since

    def wait_open(self, timeout: float | None = None) -> bool:
        """Wait (reading the peer's commands) until the peer opens the channel; True when it did."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._open.is_set():
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            if remaining == 0.0:
                return False
            msg, _ = self._recv_internal(min(0.05, remaining) if remaining is not None else 0.05)
            if msg is not None:
                self._pending.append(msg)
        return True

    # -- peer commands and frames -------------------------------------------------------------------
    def _reply(self, data: bytes) -> None:
        self._write(data, self._write_timeout)

    def _handle_line(self, line: bytes) -> Message | None:
        if not line:
            return None
        cmd = line[:1]
        if cmd in (b"t", b"T", b"r", b"R", b"d", b"D", b"b", b"B"):
            msg = parse_line(line, time.time())
            if not isinstance(msg, Message):
                self.noise += 1
                self._reply(b"\a")
                return None
            self._reply(b"z\r" if cmd in (b"t", b"r", b"d", b"b") else b"Z\r")
            msg.channel = self._path
            return msg
        if not line.isascii() or len(line) > 32:
            self.noise += 1
            return None
        if cmd in (b"O", b"L"):
            termios.tcflush(self._slave, termios.TCIFLUSH)  # nothing stale reaches a new peer
            self._open.set()
            self._ever_open = True
            self._gone_since = None
        elif cmd == b"C":
            self._open.clear()
            if self._gone_since is None:
                self._gone_since = time.monotonic()
        elif cmd == b"S":
            rate = _BITRATE_BY_CODE.get(line[1:2].decode("ascii"))
            if rate is None or (self.required_bitrate is not None and rate != self.required_bitrate):
                self._reply(b"\a")  # an unknown rate, or not the bus's: refused
                return None
            self.bitrate = rate
        elif cmd == b"V":
            self._reply(b"V1013\r")
            return None
        elif cmd == b"N":
            self._reply(b"NSDIN\r")
            return None
        elif cmd == b"F":
            self._reply(b"F00\r")
            return None
        self._reply(b"\r")
        return None

    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        if self._pending:
            return self._pending.popleft(), False
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            if self._pending:
                return self._pending.popleft(), False
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            ready, _, _ = select.select([self._master], [], [], remaining)
            if not ready:
                return None, False
            try:
                chunk = os.read(self._master, 4096)
            except BlockingIOError:
                continue
            except OSError as exc:
                if exc.errno == errno.EIO:  # no peer has the slave open
                    if self._ever_open and self._gone_since is None:  # the one that had it closed it
                        self._open.clear()
                        self._gone_since = time.monotonic()
                    return None, False
                raise CanOperationError(f"pty read failed: {exc}") from exc
            for line in self._splitter.feed(chunk):  # (a run without \r is dropped: memory stays bounded)
                msg = self._handle_line(line)
                if msg is not None:
                    self._pending.append(msg)

    # -- sending ------------------------------------------------------------------------------------
    def _write(self, data: bytes, timeout: float | None) -> bool:
        """Write a whole line. Once its first byte is out the rest follows (a half line would desync
        the peer's parser), within ten timeouts at most."""
        view = memoryview(data)
        start = time.monotonic()
        deadline = None if timeout is None else start + timeout
        with self._write_lock:
            while view:
                try:
                    n = os.write(self._master, view)
                except BlockingIOError:
                    n = 0
                if n:
                    view = view[n:]
                    if view and deadline is not None:
                        deadline = start + 10 * (timeout or 0.0)
                    continue
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    if len(view) != len(data):  # a peer that stopped mid-line: treat as gone
                        self._open.clear()
                    return False
                select.select([], [self._master], [], remaining)
        return True

    def send(self, msg: Message, timeout: float | None = None) -> None:
        """Send one frame to the peer (dropped and counted when the peer has not opened the channel)."""
        if self._is_shutdown:
            raise CanOperationError("bus is shut down")
        if not self._open.is_set():
            self.dropped += 1
            return
        line = frame_to_line(msg)
        if not self._write(line, self._write_timeout if timeout is None else timeout):
            self.dropped += 1

    def write_raw(self, data: bytes, timeout: float | None = 1.0) -> bool:
        """Put bytes on the line as they are (line noise, a half frame: fault injection); True when
        they were all written."""
        return self._write(data, timeout)

    def fileno(self) -> int:
        return self._master

    def pending_output(self) -> int:
        """Bytes written that the peer has not read yet."""
        try:
            buf = fcntl.ioctl(self._slave, termios.FIONREAD, b"\0\0\0\0")
            return int.from_bytes(buf, sys.byteorder)
        except OSError:
            return 0

    def drain(self, timeout: float = 2.0, settle_s: float = 0.5) -> bool:
        """Wait until the peer has everything sent: it closed the channel (``C``, as a host does when
        its stream ended), or nothing has been waiting for it for ``settle_s`` (bytes in the tty
        layer's buffers do not show in the count at once); at most ``timeout`` s. The peer's lines are
        read meanwhile. True when the peer closed or settled."""
        deadline = time.monotonic() + timeout
        empty_since: float | None = None
        while self._open.is_set():
            now = time.monotonic()
            if now >= deadline:
                return False
            if self.pending_output() > 0:
                empty_since = None
            elif empty_since is None:
                empty_since = now
            elif now - empty_since >= settle_s:
                return True
            msg, _ = self._recv_internal(0.01)
            if msg is not None:
                self._pending.append(msg)
        return True

    def shutdown(self, drain_timeout: float = 2.0) -> None:
        """Close the pty, after the peer read what was sent (at most ``drain_timeout`` s)."""
        if self._is_shutdown:
            return
        self.drain(drain_timeout)
        super().shutdown()
        self._is_shutdown = True
        if self._name is not None:
            self._name.close()  # (only our own link: a new device may own the name now)
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    @staticmethod
    def _detect_available_configs() -> list[can.typechecking.AutoDetectedConfig]:
        return []
