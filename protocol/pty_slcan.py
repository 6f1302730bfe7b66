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
path carry on.
"""

from __future__ import annotations

import errno
import fcntl
import os
import select
import sys
import termios
import threading
import time
import tty
from typing import Any

import can
from can import BusABC, CanOperationError, Message

_BITRATE_CODES = {
    "0": 10_000, "1": 20_000, "2": 50_000, "3": 100_000, "4": 125_000,
    "5": 250_000, "6": 500_000, "7": 800_000, "8": 1_000_000,
}  # fmt: skip


def frame_to_slcan(msg: Message) -> bytes:
    """One frame as an SLCAN line (``\\r`` terminated).

    >>> frame_to_slcan(Message(arbitration_id=0x100, data=b"\\x01\\xab", is_extended_id=False))
    b't100201AB\\r'
    """
    if msg.is_remote_frame:
        head = (
            f"R{msg.arbitration_id:08X}{msg.dlc:d}" if msg.is_extended_id else f"r{msg.arbitration_id:03X}{msg.dlc:d}"
        )
        return head.encode() + b"\r"
    if msg.is_extended_id:
        head = f"T{msg.arbitration_id:08X}{msg.dlc:d}"
    else:
        head = f"t{msg.arbitration_id:03X}{msg.dlc:d}"
    return head.encode() + bytes(msg.data).hex().upper().encode() + b"\r"


def slcan_to_frame(line: bytes) -> Message | None:
    """Parse a ``t``/``T``/``r``/``R`` SLCAN line (without ``\\r``); None when it is not a frame.

    >>> slcan_to_frame(b"t100201AB").data
    bytearray(b'\\x01\\xab')
    """
    try:
        kind = line[:1]
        if kind in (b"t", b"r"):
            can_id, dlc, rest, ext = int(line[1:4], 16), int(line[4:5]), line[5:], False
        elif kind in (b"T", b"R"):
            can_id, dlc, rest, ext = int(line[1:9], 16), int(line[9:10]), line[10:], True
        else:
            return None
        if dlc > 8:
            return None
        if kind in (b"r", b"R"):
            return Message(arbitration_id=can_id, is_extended_id=ext, is_remote_frame=True, dlc=dlc,
                           timestamp=time.time())  # fmt: skip
        data = bytes.fromhex(rest[: 2 * dlc].decode("ascii"))
        if len(data) != dlc:
            return None
        return Message(arbitration_id=can_id, is_extended_id=ext, data=data, timestamp=time.time())
    except ValueError:
        return None


class PtySlcanBus(BusABC):
    """The adapter side of an SLCAN link on a new pseudo-terminal.

    Parameters
    ----------
    channel : str, optional
        Ignored (a new pty is always made); ``channel_info`` gives its path.
    write_timeout : float, s
        How long ``send`` waits for a peer that does not read before dropping the frame.
    """

    def __init__(self, channel: Any = None, write_timeout: float = 1.0, **kwargs: Any) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no CR/LF translation before the peer sets it
        self._path = os.ttyname(self._slave)
        os.set_blocking(self._master, False)
        self._write_timeout = float(write_timeout)
        self._buffer = bytearray()
        self._pending: list[Message] = []
        self._open = threading.Event()
        self._write_lock = threading.Lock()
        self.dropped = 0
        self.bitrate: int | None = None
        self.channel_info = self._path
        self._is_shutdown = False
        super().__init__(channel=self._path, **kwargs)

    @property
    def path(self) -> str:
        """The pty path a peer opens with ``interface="slcan"``."""
        return self._path

    @property
    def peer_open(self) -> bool:
        return self._open.is_set()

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
        if cmd in (b"t", b"T", b"r", b"R"):
            msg = slcan_to_frame(line)
            self._reply(b"z\r" if cmd in (b"t", b"r") else b"Z\r")
            if msg is not None:
                msg.channel = self._path
            return msg
        if cmd in (b"O", b"L"):
            termios.tcflush(self._slave, termios.TCIFLUSH)  # nothing stale reaches a new peer
            self._open.set()
        elif cmd == b"C":
            self._open.clear()
        elif cmd == b"S":
            self.bitrate = _BITRATE_CODES.get(line[1:2].decode("ascii", "replace"))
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
            return self._pending.pop(0), False
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            while b"\r" in self._buffer:
                line, _, rest = bytes(self._buffer).partition(b"\r")
                self._buffer = bytearray(rest)
                msg = self._handle_line(line.strip(b"\n\a"))
                if msg is not None:
                    return msg, False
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
                    return None, False
                raise CanOperationError(f"pty read failed: {exc}") from exc
            self._buffer.extend(chunk)
            if len(self._buffer) > 1 << 16:  # a peer talking garbage without \r: keep memory bounded
                del self._buffer[: -(1 << 12)]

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
        line = frame_to_slcan(msg)
        if not self._write(line, self._write_timeout if timeout is None else timeout):
            self.dropped += 1

    def fileno(self) -> int:
        return self._master

    def pending_output(self) -> int:
        """Bytes written that the peer has not read yet."""
        try:
            buf = fcntl.ioctl(self._slave, termios.FIONREAD, b"\0\0\0\0")
            return int.from_bytes(buf, sys.byteorder)
        except OSError:
            return 0

    def shutdown(self, drain_timeout: float = 2.0) -> None:
        """Close the pty, after the peer read what was sent (at most ``drain_timeout`` s)."""
        if self._is_shutdown:
            return
        deadline = time.monotonic() + drain_timeout
        while self._open.is_set() and self.pending_output() > 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        super().shutdown()
        self._is_shutdown = True
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    @staticmethod
    def _detect_available_configs() -> list[can.typechecking.AutoDetectedConfig]:
        return []
