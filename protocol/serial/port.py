"""A serial IMU's line: a real port read through pyserial, and the emulator's end of a pseudo-terminal.

- :class:`SerialReader`: the host's side (``--bus serial:PORT[@BAUD]``): whatever bytes the port has,
  with the time they were read; a port that vanishes (unplugged, its pty's emulator gone) is
  :class:`~sdins.protocol.slcan.LinkLostError`, as the SLCAN link's is.
- :class:`SerialPty`: the IMU's side on a new pseudo-terminal (``sdins emulate --bus serial-pty``).
  A real IMU talks whether anyone listens: bytes written while no process has the pty open are
  dropped and counted (:attr:`SerialPty.dropped_bytes`), and a reader that opens it later starts
  in the middle of the stream, as on a wire. A reader that stops reading blocks :meth:`SerialPty.write`
  up to its timeout (the tty's buffer is full), then the datagram is dropped and counted.

A pty has no baud rate: the emulator paces the datagrams at the line's byte time itself (a datagram's
bytes leave when its last byte would have left the wire at ``baud``).
"""

from __future__ import annotations

import errno
import logging
import os
import select
import sys
import termios
import time
from dataclasses import dataclass, field
from typing import NamedTuple

from ..errors import LinkError
from ..pty_link import open_raw_pty
from ..slcan import LinkLostError

log = logging.getLogger(__name__)

READ_CHUNK = 4096  # bytes a read takes at most
READ_TIMEOUT_S = 0.05  # a read returns after this long with nothing (the run loop's ticks go on)
STANDARD_BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600, 1000000, 1500000, 2000000, 3000000)


class Chunk(NamedTuple):
    """One read of a serial line: when it was read (s, the host's clock, or a recording's) and its bytes.
    What a serial link yields, one at a time live and many at once from a recording."""

    time_s: float
    data: bytes


@dataclass
class ReaderStats:
    """What the host side of a serial line saw (the JSON's ``link``)."""

    bytes: int = 0
    reads: int = 0
    read_errors: int = 0
    opened: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, int]:
        return {"bytes": self.bytes, "reads": self.reads, "read_errors": self.read_errors}


class SerialReader:
    """A serial port's bytes, as they come (pyserial; a path, or any of pyserial's URLs).

    Parameters
    ----------
    port : str
        ``/dev/ttyUSB0``, a pty path, or a pyserial URL (``loop://``, ``socket://host:port``).
    baud : int, bit/s
        The line's rate (a pty ignores it).

    Raises
    ------
    ValueError
        A baud rate that is not > 0.
    LinkError
        A port that cannot be opened, in one line (which port and why).
    """

    def __init__(self, port: str, baud: int) -> None:
        import serial

        if baud <= 0:
            raise ValueError(f"serial port {port}: the baud rate must be > 0 bit/s, got {baud}")
        self.port = port
        self.baud = baud
        self.stats = ReaderStats()
        try:
            self._ser = serial.serial_for_url(port, baudrate=baud, timeout=READ_TIMEOUT_S, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"cannot open serial port {port} at {baud} bit/s: {exc}") from None
        self.channel_info = port

    def read(self) -> tuple[bytes, float]:
        """The bytes the port has (waiting up to :data:`READ_TIMEOUT_S` for one), and ``time.time()``.

        Raises
        ------
        LinkLostError
            The port closed or vanished.
        """
        import serial

        try:
            data = self._ser.read(max(1, min(READ_CHUNK, self._ser.in_waiting)))
        except (serial.SerialException, OSError) as exc:
            raise LinkLostError(f"serial port {self.port}: {exc}") from None
        t = time.time()
        if data:
            self.stats.bytes += len(data)
            self.stats.reads += 1
        return data, t

    def close(self) -> None:
        try:
            self._ser.close()
        except OSError:
            pass


class SerialWriter:
    """The IMU's side on a real port (``sdins emulate --bus serial:/dev/ttyUSB0@921600``): pyserial.

    Raises
    ------
    LinkError
        A port that cannot be opened, in one line.
    """

    def __init__(self, port: str, baud: int, write_timeout: float = 1.0) -> None:
        import serial

        self.port, self.baud = port, baud
        try:
            self._ser = serial.serial_for_url(port, baudrate=baud, write_timeout=write_timeout, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"cannot open serial port {port} at {baud} bit/s: {exc}") from None
        self.channel_info = port
        self.blocked = 0
        self.peer_gone_s: float | None = None  # (a wire does not tell)

    def write(self, data: bytes) -> bool:
        """Put ``data`` on the line; False when the port would not take it in time (counted)."""
        import serial

        try:
            self._ser.write(data)
        except serial.SerialTimeoutException:
            self.blocked += 1
            return False
        return True

    def close(self, drain_timeout: float = 2.0) -> None:
        try:
            self._ser.flush()
            self._ser.close()
        except OSError:
            pass


class SerialPty:
    """The IMU's end of a new pseudo-terminal (module docstring).

    Parameters
    ----------
    link : str, optional
        Also a symlink to the pty at this path (a stable name, as udev's ``/dev/serial/by-id``).
    write_timeout : float, s
        How long :meth:`write` waits for a reader that does not read.
    """

    def __init__(self, link: str | None = None, write_timeout: float = 1.0) -> None:
        self._master, slave, self.path, self._name = open_raw_pty(link)  # (the line carries bytes)
        attrs = termios.tcgetattr(slave)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(slave, termios.TCSANOW, attrs)
        os.close(slave)  # (only a reader holds it: the master sees when none does)
        os.set_blocking(self._master, False)
        self._poll = select.poll()
        self._poll.register(self._master, select.POLLOUT | select.POLLHUP)
        self.write_timeout = float(write_timeout)
        self.dropped_bytes = 0  # written while no reader had the pty open
        self.blocked = 0  # datagrams dropped: the reader stopped reading for write_timeout
        self.written_bytes = 0
        self._ever_open = False
        self._gone_since: float | None = None
        self.link = link
        self.channel_info = self.path

    @property
    def peer_open(self) -> bool:
        """True while a process has the pty open (the master sees no hang-up)."""
        events = self._poll.poll(0)
        hup = any(ev & select.POLLHUP for _, ev in events)
        if not hup:
            self._ever_open = True
            self._gone_since = None
        elif self._ever_open and self._gone_since is None:
            self._gone_since = time.monotonic()
        return not hup

    @property
    def peer_gone_s(self) -> float | None:
        """How long ago the reader that had the pty open closed it, s (None: it is there, or none came)."""
        _ = self.peer_open
        return None if self._gone_since is None else time.monotonic() - self._gone_since

    def wait_open(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for a reader to open the pty; True when one has it."""
        deadline = time.monotonic() + timeout
        while not self.peer_open:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)  # (polling the hang-up: the kernel gives no event for an open)
        return True

    def write(self, data: bytes) -> bool:
        """Put ``data`` on the line; False when it was dropped (no reader, or one that stopped reading).
        Once its first byte is out the rest follows (within ten timeouts)."""
        if not self.peer_open:
            self.dropped_bytes += len(data)
            return False
        view = memoryview(data)
        start = time.monotonic()
        deadline = start + self.write_timeout
        while view:
            try:
                n = os.write(self._master, view)
            except BlockingIOError:
                n = 0
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EPIPE):  # the reader closed it meanwhile
                    self.dropped_bytes += len(view)
                    return False
                raise
            if n:
                self.written_bytes += n
                view = view[n:]
                deadline = start + 10 * self.write_timeout
                continue
            left = deadline - time.monotonic()
            if left <= 0:
                self.blocked += 1
                return False
            select.select([], [self._master], [], min(left, 0.05))
        return True

    def pending_output(self) -> int:
        """Bytes written that the reader has not read yet (0 when none can tell)."""
        import fcntl

        try:  # (the master's own queue says nothing: the bytes wait in the slave's input)
            fd = os.open(self.path, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError:
            return 0
        try:
            buf = fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0")
            return int.from_bytes(buf, sys.byteorder)
        except OSError:
            return 0
        finally:
            os.close(fd)

    def drain(self, timeout: float, settle_s: float = 0.1) -> bool:
        """Wait (at most ``timeout`` s) until the reader has read what was written (nothing waiting for
        ``settle_s``: bytes reach the reader's queue a little after the write), or has gone."""
        deadline = time.monotonic() + timeout
        empty_since: float | None = None
        while self.peer_open:
            now = time.monotonic()
            if self.pending_output() > 0:
                empty_since = None
            elif empty_since is None:
                empty_since = now
            elif now - empty_since >= settle_s:
                return True
            if now >= deadline:
                return False
            time.sleep(0.01)
        return True

    def close(self, drain_timeout: float = 2.0) -> None:
        """Close the pty after the reader read what was written (at most ``drain_timeout`` s)."""
        if self._master < 0:
            return
        self.drain(drain_timeout)
        if self._name is not None:
            self._name.close()  # (only our own link)
        os.close(self._master)
        self._master = -1
