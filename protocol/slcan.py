"""SLCAN (Lawicel) on a serial line, the host's side: a python-can bus that survives what a real line
delivers.

A USB-SLCAN adapter is a serial port. At plug-in, at a baud mismatch or on a noisy cable it delivers
bytes that are not SLCAN; an adapter that is unplugged makes the port vanish. This bus:

- reads whatever the port has in one call (not a byte per call), splits it on ``\\r`` and parses each
  line strictly (:func:`parse_line`: the exact length for its DLC, hex digits only, the ID in range);
  a line that is not a frame, an acknowledgement or a reply is *noise*: counted by kind in
  :attr:`SlcanBus.stats`, never decoded as text, and it costs at most the frame it touched;
- answers a closed or vanished port with :class:`LinkLostError` (after delivering every frame already
  read), so a service can report it instead of spinning on a dead descriptor;
- asks the device its version (``V``) before anything else and refuses a port where no SLCAN device
  answers (a terminal, a wrong device) with a one-line error, and gives the port back with the
  terminal settings it had.

The line format (:mod:`protocol.slcan_lines`: :func:`frame_to_line`, :func:`parse_line`, the
:class:`LineSplitter`) is shared with the adapter side, :mod:`protocol.pty_slcan`.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any

import can
from can import BusABC, CanInitializationError, CanOperationError, Message

from .json_types import JsonObject
from .slcan_lines import BITRATE_CODES, MAX_LINE, LineSplitter, frame_to_line, parse_line

__all__ = [
    "BITRATE_CODES",
    "MAX_LINE",
    "LineSplitter",
    "LinkLostError",
    "LinkStats",
    "SlcanBus",
    "frame_to_line",
    "parse_line",
]

try:  # POSIX: terminal settings restored on close, reads straight from the descriptor
    import termios
except ImportError:  # pragma: no cover - Windows
    termios = None  # type: ignore[assignment]


class LinkLostError(CanOperationError):
    """The serial link closed or vanished (an unplugged adapter, a peer that exited)."""


@dataclass
class LinkStats:
    """What the host side of the link saw, by kind (the frames themselves go to the receiver)."""

    frames: int = 0
    acks: int = 0
    naks: int = 0
    replies: int = 0
    noise: Counter[str] = field(default_factory=Counter)
    noise_bytes: int = 0
    lost: bool = False

    @property
    def noise_lines(self) -> int:
        return sum(self.noise.values())

    def as_dict(self) -> JsonObject:
        return {
            "frames": self.frames,
            "acks": self.acks,
            "naks": self.naks,
            "noise_lines": self.noise_lines,
            "noise_bytes": self.noise_bytes,
            "noise": dict(self.noise),
            "lost": self.lost,
        }


class SlcanBus(BusABC):
    """The host side of an SLCAN adapter on a serial port (``--bus slcan:PORT[@bitrate]``).

    Parameters
    ----------
    channel : str
        The serial port (``/dev/ttyACM0``, ``/dev/pts/3``, ``COM4``).
    bitrate : int, optional, bit/s
        CAN bit rate, sent as ``S0``..``S8``; None leaves the adapter's.
    tty_baudrate : int
        Serial baud rate (ignored by USB CDC adapters and ptys).
    sleep_after_open : float, s
        Wait after opening the port (some adapters reset when it opens).
    probe_timeout : float, s
        How long to wait for the device to answer the version query ``V``.
    listen_only : bool
        Open with ``L`` (listen only) instead of ``O``.
    write_timeout : float, s
        How long ``send`` waits for a full transmit buffer by default.

    Raises
    ------
    can.CanInitializationError
        No such port, the port is busy, or no SLCAN device answers on it.
    """

    def __init__(
        self,
        channel: str,
        bitrate: int | None = None,
        tty_baudrate: int = 115_200,
        sleep_after_open: float = 0.0,
        probe_timeout: float = 1.0,
        listen_only: bool = False,
        write_timeout: float = 1.0,
        **kwargs: Any,
    ) -> None:
        import serial

        if not channel:
            raise CanInitializationError("slcan: no serial port given")
        if bitrate is not None and bitrate not in BITRATE_CODES:
            known = ", ".join(str(b) for b in BITRATE_CODES)
            raise CanInitializationError(f"slcan {channel}: bit rate {bitrate} bit/s is not an SLCAN rate ({known})")
        self.port = channel
        self.stats = LinkStats()
        self._splitter = LineSplitter()
        self._frames: deque[Message] = deque()
        self._write_lock = threading.Lock()
        self._write_timeout = float(write_timeout)
        self._saved_tty: list[Any] | None = None
        self._closed = False
        self._lost: str | None = None
        self.bitrate = bitrate
        self.version: str | None = None
        self.last_reply = ""
        if "://" not in channel and not os.path.exists(channel):
            raise CanInitializationError(f"slcan {channel}: no such serial port")
        self._save_tty(channel)
        try:
            self._serial = serial.serial_for_url(
                channel,
                baudrate=tty_baudrate,
                timeout=0,
                write_timeout=write_timeout,
                exclusive=True if os.name == "posix" and "://" not in channel else None,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise CanInitializationError(f"slcan {channel}: cannot open the port: {exc}") from None
        self._fd: int | None = self._serial.fileno() if hasattr(self._serial, "fileno") else None
        try:
            if sleep_after_open > 0:
                time.sleep(sleep_after_open)
            self._serial.reset_input_buffer()
            self._command(b"C", wait=0.2)  # close a channel left open (the device may answer BEL)
            self.version = self._probe(probe_timeout)
            if bitrate is not None and self._command(b"S" + BITRATE_CODES[bitrate].encode()) != "ack":
                raise CanInitializationError(f"slcan {channel}: the device refused bit rate {bitrate} bit/s")
            if self._command(b"L" if listen_only else b"O") != "ack":
                raise CanInitializationError(f"slcan {channel}: the device refused to open the CAN channel")
        except BaseException:
            self._close_port()
            raise
        self.channel_info = f"SLCAN {channel} ({self.version})"
        super().__init__(channel=channel, **kwargs)

    # -- the port -----------------------------------------------------------------------------------
    def _save_tty(self, path: str) -> None:
        if termios is None or "://" in path:
            return
        try:
            fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError:
            return
        try:
            self._saved_tty = termios.tcgetattr(fd)
        except termios.error:
            self._saved_tty = None  # not a terminal: nothing to restore
        finally:
            os.close(fd)

    def _close_port(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            if self._saved_tty is not None and self._fd is not None and termios is not None:
                termios.tcsetattr(self._fd, termios.TCSANOW, self._saved_tty)
        with contextlib.suppress(Exception):
            self._serial.close()

    def _read_chunk(self, timeout: float | None) -> bytes | None:
        """What the port has, waiting up to ``timeout``; None when nothing came. Raises
        :class:`LinkLostError` when the port closed or vanished."""
        if self._fd is None:  # pragma: no cover - a non-POSIX port
            try:
                self._serial.timeout = timeout
                data = self._serial.read(max(1, self._serial.in_waiting))
            except Exception as exc:
                raise LinkLostError(f"slcan {self.port}: link lost ({exc})") from None
            return data or None
        try:
            ready, _, _ = select.select([self._fd], [], [], timeout)
        except (OSError, ValueError) as exc:
            raise LinkLostError(f"slcan {self.port}: link lost ({exc})") from None
        if not ready:
            return None
        try:
            data = os.read(self._fd, 65536)
        except BlockingIOError:
            return None
        except OSError as exc:  # EIO: the pty's other side closed; ENXIO/ENODEV: unplugged
            raise LinkLostError(f"slcan {self.port}: link lost ({errno.errorcode.get(exc.errno or 0, exc)})") from None
        if not data:
            raise LinkLostError(f"slcan {self.port}: link lost (end of file)")
        return data

    def _take(self, chunk: bytes, timestamp: float) -> list[str]:
        """Split and parse a chunk: frames queued, the rest counted; the kinds of non-frames returned."""
        st = self.stats
        other: list[str] = []
        overlong = self._splitter.overlong
        for line in self._splitter.feed(chunk):
            r = parse_line(line, timestamp)
            if isinstance(r, Message):
                st.frames += 1
                self._frames.append(r)
                continue
            kind = r
            if kind == "ack":
                st.acks += 1
            elif kind == "nak":
                st.naks += 1
            elif kind == "reply":
                st.replies += 1
                self.last_reply = line.decode("ascii")
            else:
                st.noise[kind] += 1
                st.noise_bytes += len(line) + 1
            other.append(kind)
        if self._splitter.overlong > overlong:
            st.noise["overlong"] += self._splitter.overlong - overlong
            st.noise_bytes += MAX_LINE * (self._splitter.overlong - overlong)
        return other

    def _write_raw(self, data: bytes, timeout: float | None) -> None:
        if self._lost is not None:
            raise LinkLostError(self._lost)
        with self._write_lock:
            if self._fd is None:  # pragma: no cover - a non-POSIX port
                try:
                    self._serial.write(data)
                except Exception as exc:
                    raise LinkLostError(f"slcan {self.port}: link lost ({exc})") from None
                return
            view = memoryview(data)
            deadline = None if timeout is None else time.monotonic() + timeout
            while view:
                try:
                    view = view[os.write(self._fd, view) :]
                    continue
                except BlockingIOError:
                    pass
                except OSError as exc:
                    self._lost = f"slcan {self.port}: link lost ({errno.errorcode.get(exc.errno or 0, exc)})"
                    raise LinkLostError(self._lost) from None
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    if len(view) == len(data):
                        raise CanOperationError(f"slcan {self.port}: transmit buffer full for {timeout} s")
                    deadline = time.monotonic() + 1.0  # a half line would desync the device: finish it
                    left = 1.0
                select.select([], [self._fd], [], left)

    def _command(self, cmd: bytes, wait: float = 0.5) -> str | None:
        """Send a command line; the device's answer (``"ack"``, ``"nak"``, ``"reply"``) or None."""
        self._write_raw(cmd + b"\r", wait)
        deadline = time.monotonic() + wait
        while (left := deadline - time.monotonic()) > 0:
            chunk = self._read_chunk(left)
            if chunk is None:
                continue
            for kind in self._take(chunk, time.time()):
                if kind in ("ack", "nak", "reply"):
                    return kind
        return None

    def _probe(self, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self._command(b"V", wait=min(0.25, max(0.01, deadline - time.monotonic())))
            if self.last_reply[:1] in ("V", "v"):  # (the reply may share a read with an earlier ack)
                self._frames.clear()  # frames of an earlier session are not this one's
                return self.last_reply
        raise CanInitializationError(
            f"slcan {self.port}: no SLCAN device answers (no reply to the version query 'V' within "
            f"{timeout:g} s); is it the adapter's port?"
        )

    # -- python-can's bus interface ----------------------------------------------------------------
    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        if self._frames:
            return self._frames.popleft(), False
        if self._lost is not None:
            raise LinkLostError(self._lost)
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                chunk = self._read_chunk(left)
            except LinkLostError as exc:
                self._lost = str(exc)
                self.stats.lost = True
                if self._frames:  # what was read before the loss is delivered first
                    return self._frames.popleft(), False
                raise
            if chunk is not None:
                self._take(chunk, time.time())
                if self._frames:
                    return self._frames.popleft(), False
            if left == 0.0 or (deadline is not None and time.monotonic() >= deadline):
                return None, False

    def send(self, msg: Message, timeout: float | None = None) -> None:
        """Transmit one frame (the device acknowledges it with ``z``/``Z``, counted in :attr:`stats`)."""
        self._write_raw(frame_to_line(msg), self._write_timeout if timeout is None else timeout)

    @property
    def link_lost(self) -> str | None:
        """Why the link is gone, or None while it is up."""
        return self._lost

    def fileno(self) -> int:
        if self._fd is None:  # pragma: no cover - a port without one: python-can's answer for that
            return super().fileno()
        return self._fd

    def shutdown(self) -> None:
        """Close the CAN channel (``C``), give the port back with its terminal settings, close it."""
        if self._closed:
            return
        if self._lost is None:
            with contextlib.suppress(Exception):
                self._write_raw(b"C\r", 0.2)
        super().shutdown()
        self._close_port()

    @staticmethod
    def _detect_available_configs() -> list[can.typechecking.AutoDetectedConfig]:
        return []
