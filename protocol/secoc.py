"""Authenticated frames, after AUTOSAR SecOC: a truncated AES-128-CMAC and a freshness value.

The E2E CRC and alive counter catch a bit error, not a node that sends a well-formed frame. A secured
frame carries, beside what it says (the *authentic* payload), the low bits of a **freshness value**
(a counter the sender increases with every frame it signs; both sides keep its full 64 bits) and an
**authenticator**: the first bits of the AES-128-CMAC (NIST SP 800-38B, RFC 4493; the ``cryptography``
package's) of the data SecOC authenticates,

    data ID (the frame's 11-bit ID, 2 bytes big-endian) || authentic payload || freshness (8 bytes big-endian)

The contract's two secured frames (``sdins.dbc``):

- ``ERECT_ControlSecured`` (0x081): byte 0 the command (low nibble, as ``ERECT_Control.Command``; the
  high nibble 0), bytes 1-2 the freshness value's low :data:`FRESHNESS_BITS` bits (little-endian), bytes
  3-7 the first :data:`CONTROL_MAC_BITS` bits of the CMAC. The authentic payload is byte 0.
- ``ERECT_Authenticator`` (0x206), sent by the service right after each frame it signs (the frame
  is left as it is, so a consumer without the key reads it as before): bytes 0-1 the signed frame's ID,
  bytes 2-3 the freshness value's low bits, bytes 4-7 the first :data:`OUTPUT_MAC_BITS` bits of the
  CMAC. The authentic payload is the signed frame's 8 data bytes.

A receiver rebuilds a frame's full freshness value from its low bits and the last one it accepted
(SecOC's freshness verification): the first value after the last with those low bits, or one of the
next :data:`RESYNC_WINDOWS` - 1 cycles of the low bits after it (a sender that signed frames the
receiver never heard). A frame is obeyed only when its authenticator is the CMAC at a freshness value
above the last accepted one; one whose authenticator is right at an older value is *replayed* (a
value accepted before) or *stale* (older than the last, never accepted: a frame held back).

>>> from sdins.protocol.secoc_keys import cmac
>>> key = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")  # RFC 4493's example key
>>> cmac(key, b"").hex()  # RFC 4493, Example 1
'bb1d6929e95937287fa37d129b756746'
>>> frame = control_frame(key, 2, 1)  # RESET, the first freshness value
>>> frame.hex()[:6]
'020100'
>>> v = FreshnessVerifier(key)
>>> v.check_control(0x081, frame), v.check_control(0x081, frame)
(<Verdict.OK: 'ok'>, <Verdict.REPLAYED: 'replayed'>)
"""

from __future__ import annotations

import enum
import hmac
import logging
import math
import os
import time
from collections import deque
from pathlib import Path

from .contract import (
    ERECT_AUTHENTICATOR_ID,
    ERECT_CONTROL_SECURED_ID,
    ERECT_ESTIMATE_ID,
    ERECT_STATUS_ID,
    FRESHNESS_MODULO,
)
from .secoc_keys import (
    FULL_FRESHNESS_BYTES,
    KEY_BYTES,
    authenticator,
    key_check_value,
)

log = logging.getLogger(__name__)

FRESHNESS_BITS = FRESHNESS_MODULO.bit_length() - 1  # the freshness value's low bits on the wire
CONTROL_MAC_BITS = 40  # ERECT_ControlSecured.Authenticator
OUTPUT_MAC_BITS = 32  # ERECT_Authenticator.Authenticator
RESYNC_WINDOWS = 4  # cycles of the low bits a receiver looks ahead (a sender's frames it never heard)
RECENT_ACCEPTED = 64  # accepted values a receiver keeps to tell a replayed frame from a stale one
AUTHENTICATED_OUTPUTS = (ERECT_ESTIMATE_ID, ERECT_STATUS_ID)  # the service's frames an output key signs
OUTPUT_RESERVE = 4096  # output freshness values reserved per write of the service's file
OUTPUT_PERSIST_S = 1.0  # a consumer writes its freshness file at most this often (and at its end)
COMMAND_MASK = 0x0F  # byte 0's low nibble: the command (the high one is 0)


class Verdict(enum.Enum):
    """What a receiver made of a secured frame."""

    OK = "ok"  # authenticated at a new freshness value: obey it
    AUTH_FAILED = "auth_failed"  # no authenticator matches (forged, corrupted, or not a secured frame)
    REPLAYED = "replayed"  # authentic, at a value accepted before
    STALE = "stale"  # authentic, at a value older than the last accepted, never accepted itself


# -- freshness --------------------------------------------------------------------------------------
def state_dir() -> Path:
    """Where the freshness values are kept: ``$SDINS_STATE_DIR``, else ``$XDG_STATE_HOME/sdins``, else
    ``~/.local/state/sdins``."""
    if os.environ.get("SDINS_STATE_DIR"):
        return Path(os.environ["SDINS_STATE_DIR"])
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "sdins"


def freshness_path(key: bytes, role: str) -> Path:
    """The default file of one side's freshness value under a key: ``role`` is ``control-tx``,
    ``control-rx``, ``output-tx`` or ``output-rx``."""
    if role not in ("control-tx", "control-rx", "output-tx", "output-rx"):
        raise ValueError(f"a freshness role is control-tx, control-rx, output-tx or output-rx, got {role!r}")
    return state_dir() / f"{key_check_value(key)}-{role}.fv"


def _read_value(path: Path) -> int:
    try:
        text = path.read_text(encoding="ascii").strip()
    except FileNotFoundError:
        return 0
    except OSError as exc:
        raise ValueError(f"freshness file {path}: {exc.strerror or exc}") from None
    if not text.isdigit() or int(text) >= 1 << (8 * FULL_FRESHNESS_BYTES):
        raise ValueError(f"freshness file {path}: expected a whole number 0..2**64 - 1, got {text[:40]!r}")
    return int(text)


def check_writable(path: Path) -> None:
    """Refuse a freshness file that cannot be written, before anything starts (its value written back).

    Raises
    ------
    ValueError
        One line: the file and why.
    """
    try:
        _write_value(path, _read_value(path))
    except OSError as exc:
        raise ValueError(f"freshness file {path}: cannot write it ({exc.strerror or exc})") from None


def _write_value(path: Path, value: int) -> None:
    """``value`` into ``path`` at once (a new file renamed over the old, synced: a crash leaves one or
    the other)."""
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    tmp = path.with_name(path.name + ".new")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(f"{value}\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class FreshnessCounter:
    """A sender's freshness value, kept in a file so that no value is used twice across runs.

    The file holds the value the next run starts from; it is moved ``reserve`` values ahead before any
    of them is used (one write per ``reserve`` frames; a crash skips what was reserved, which the
    receiver's look-ahead allows).

    Parameters
    ----------
    path : Path or None
        The file (None: kept in memory only, for a test).
    reserve : int
        Values taken per write (1 for a command line that signs one frame).
    start : int
        The first value when the file does not exist yet (> 0: 0 is "nothing accepted").
    """

    def __init__(self, path: Path | None, reserve: int = 1, start: int = 1) -> None:
        if reserve < 1 or start < 1:
            raise ValueError(f"reserve and start must be >= 1, got {reserve} and {start}")
        self.path, self.reserve = path, reserve
        self._next = max(start, _read_value(path)) if path is not None else start
        self._reserved = self._next  # values below this are reserved in the file
        self.write_failed = 0  # writes of the file that failed (logged)

    def take(self) -> int:
        """The next freshness value (the file moved ahead first when the reserve is used up; a write that
        fails is logged and the count goes on in memory: a value is never taken twice in this run)."""
        v = self._next
        if v >= self._reserved:
            self._reserved = v + self.reserve
            if self.path is not None:
                try:
                    _write_value(self.path, self._reserved)
                except OSError as exc:
                    self.write_failed += 1
                    log.error("freshness file %s: %s (a restart may sign these values again)", self.path, exc)
        self._next = v + 1
        return v


class FreshnessVerifier:
    """A receiver's side: secured frames in, :class:`Verdict` out; the last accepted freshness value
    kept (in ``path`` when given, written at each accepted frame, read at the start: a restart refuses
    what was accepted before it).

    Parameters
    ----------
    key : bytes
    path : Path or None
        The receiver's freshness file (None: in memory only).
    persist_s : float, s
        At most one write of the file per this long (0: at every accepted frame, as commands are; a
        consumer of the outputs writes once a second, and at :meth:`flush`).
    """

    def __init__(self, key: bytes, path: Path | None = None, persist_s: float = 0.0) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"an AES-128 key is {KEY_BYTES} bytes, got {len(key)}")
        self._key = key
        self.key_check = key_check_value(key)
        self.path = path
        self.last: dict[int, int] = {}  # data ID -> the last accepted full freshness value
        self._persisted = _read_value(path) if path is not None else 0  # (one value for all IDs)
        self.persist_s = persist_s
        self._written_at = -math.inf  # (time.monotonic() of the last write)
        self._newest = self._persisted  # the newest value accepted, written or not
        self.write_failed = 0  # writes of the file that failed (logged)
        self._recent: dict[int, deque[int]] = {}

    def _last(self, data_id: int) -> int:
        return self.last.get(data_id, self._persisted)

    def check(self, data_id: int, payload: bytes, low: int, tag: bytes, bits: int) -> Verdict:
        """The verdict on a frame of ``data_id`` with ``payload``, freshness low bits ``low`` and
        authenticator ``tag`` (``bits`` long); an accepted one's value becomes the last."""
        if len(tag) * 8 != bits or not 0 <= low < FRESHNESS_MODULO:
            return Verdict.AUTH_FAILED
        last = self._last(data_id)
        cand = (last - last % FRESHNESS_MODULO) + low
        if cand <= last:
            cand += FRESHNESS_MODULO  # the first value after the last with these low bits
        for k in range(RESYNC_WINDOWS):
            fv = cand + k * FRESHNESS_MODULO
            if hmac.compare_digest(authenticator(self._key, data_id, payload, fv, bits), tag):
                self._accept(data_id, fv)
                return Verdict.OK
        older = cand - FRESHNESS_MODULO  # (at most the last: an authentic frame there is not fresh)
        if older > 0 and hmac.compare_digest(authenticator(self._key, data_id, payload, older, bits), tag):
            seen = older == last or older in self._recent.get(data_id, ())
            return Verdict.REPLAYED if seen else Verdict.STALE
        return Verdict.AUTH_FAILED

    def _accept(self, data_id: int, fv: int) -> None:
        self.last[data_id] = fv
        self._recent.setdefault(data_id, deque(maxlen=RECENT_ACCEPTED)).append(fv)
        self._newest = max(self._newest, fv)
        if self.persist_s <= 0.0 or time.monotonic() - self._written_at >= self.persist_s:
            self.flush()

    def flush(self) -> None:
        """Write the newest accepted value to the file now (when it is newer than the file's)."""
        if self.path is not None and self._newest > self._persisted:
            self._written_at = time.monotonic()
            try:
                _write_value(self.path, self._newest)
            except OSError as exc:  # (the frame was checked: it stands; only a restart's memory of it is lost)
                self.write_failed += 1
                log.error("freshness file %s: %s (a restart would take these frames again)", self.path, exc)
                return
            self._persisted = self._newest

    def check_control(self, frame_id: int, data: bytes) -> Verdict:
        """The verdict on an ``ERECT_ControlSecured`` frame's 8 ``data`` bytes received on ``frame_id``."""
        if len(data) != 8 or data[0] & ~COMMAND_MASK:
            return Verdict.AUTH_FAILED
        low = int.from_bytes(data[1:3], "little")
        return self.check(frame_id, data[:1], low, bytes(data[3:8]), CONTROL_MAC_BITS)


def control_frame(key: bytes, command: int, freshness: int, frame_id: int = ERECT_CONTROL_SECURED_ID) -> bytes:
    """The 8 data bytes of an ``ERECT_ControlSecured`` frame: ``command`` (0..15) signed at ``freshness``."""
    if not 0 <= command <= COMMAND_MASK:
        raise ValueError(f"a command is 0..15, got {command!r}")
    if freshness < 1:
        raise ValueError(f"a freshness value is >= 1 (0 is 'nothing accepted'), got {freshness!r}")
    payload = bytes([command])
    tag = authenticator(key, frame_id, payload, freshness, CONTROL_MAC_BITS)
    return payload + (freshness % FRESHNESS_MODULO).to_bytes(2, "little") + tag


# -- the service's outputs ----------------------------------------------------------------------------
def authenticator_frame(key: bytes, frame_id: int, data: bytes, freshness: int) -> bytes:
    """The 8 data bytes of the ``ERECT_Authenticator`` of a frame ``frame_id`` whose data are ``data``
    (8 bytes), signed at ``freshness``."""
    if len(data) != 8:
        raise ValueError(f"an authenticated frame has 8 data bytes, got {len(data)}")
    if freshness < 1:
        raise ValueError(f"a freshness value is >= 1 (0 is 'nothing accepted'), got {freshness!r}")
    tag = authenticator(key, frame_id, bytes(data), freshness, OUTPUT_MAC_BITS)
    return frame_id.to_bytes(2, "little") + (freshness % FRESHNESS_MODULO).to_bytes(2, "little") + tag


class OutputSigner:
    """The service's side of its authenticated outputs: an ``ERECT_Authenticator`` for each frame of
    :attr:`ids` it sends.

    Parameters
    ----------
    key : bytes
    counter : FreshnessCounter
        The output freshness (kept in a file, reserved ahead: one write per ``reserve`` frames).
    ids : tuple of int
        The frames signed (``ERECT_Estimate`` and ``ERECT_Status`` by default).
    """

    def __init__(self, key: bytes, counter: FreshnessCounter, ids: tuple[int, ...] = ()) -> None:
        self._key = key
        self.key_check = key_check_value(key)
        self.counter = counter
        self.ids = ids or AUTHENTICATED_OUTPUTS
        self.signed = 0

    def companion(self, frame_id: int, data: bytes) -> bytes | None:
        """The authenticator frame's data for a frame just sent, or None for a frame not signed."""
        if frame_id not in self.ids:
            return None
        self.signed += 1
        return authenticator_frame(self._key, frame_id, data, self.counter.take())


class OutputVerifier:
    """A consumer's side: the bus's frames in, what passes and fails counted (:attr:`counts`).

    A frame of :attr:`ids` is held until its ``ERECT_Authenticator`` comes; the authenticator is checked
    against the held frame's bytes (a frame replaced by another node's, or an authenticator for a frame
    that did not come, fails). Counts: ``passed``; ``auth_failed``, ``replayed``, ``stale`` (as for
    control); ``unauthenticated``: a frame of :attr:`ids` whose authenticator never came (the next
    frame of its ID came first); ``unfinished``: one still waiting for it when the stream ended
    (:meth:`finish`; not a failure: the link closed between the two).

    Parameters
    ----------
    key : bytes
    path : Path or None
        The consumer's freshness file (None: in memory only; a restart then accepts what it has seen).
        Written at most once per ``persist_s`` (a second) and at :meth:`finish`: a consumer that
        crashed may take the last second's frames once more after its restart.
    ids : tuple of int
    persist_s : float, s
        At most one write of ``path`` per this long.
    """

    def __init__(
        self, key: bytes, path: Path | None = None, ids: tuple[int, ...] = (), persist_s: float = OUTPUT_PERSIST_S
    ) -> None:
        self._fresh = FreshnessVerifier(key, path, persist_s=persist_s)
        self.ids = ids or AUTHENTICATED_OUTPUTS
        self.counts: dict[str, int] = dict.fromkeys(
            ("passed", "auth_failed", "replayed", "stale", "unauthenticated", "unfinished"), 0
        )
        self._held: dict[int, bytes] = {}

    def feed(self, frame_id: int, data: bytes) -> Verdict | None:
        """One received frame (11-bit ID, data); the verdict when it was an authenticator, else None."""
        if frame_id in self.ids:
            if frame_id in self._held:
                self.counts["unauthenticated"] += 1
            self._held[frame_id] = bytes(data)
            return None
        if frame_id != ERECT_AUTHENTICATOR_ID:
            return None
        if len(data) != 8:
            self.counts["auth_failed"] += 1
            return Verdict.AUTH_FAILED
        auth_id = int.from_bytes(data[0:2], "little") & 0x7FF
        held = self._held.pop(auth_id, None)
        if held is None or len(held) != 8:
            self.counts["auth_failed"] += 1
            return Verdict.AUTH_FAILED
        low = int.from_bytes(data[2:4], "little")
        verdict = self._fresh.check(auth_id, held, low, bytes(data[4:8]), OUTPUT_MAC_BITS)
        self.counts["passed" if verdict is Verdict.OK else verdict.value] += 1
        return verdict

    def finish(self) -> None:
        """The end of the stream: frames still waiting for their authenticator are ``unfinished``; the
        newest accepted value goes to the file."""
        self.counts["unfinished"] += len(self._held)
        self._held.clear()
        self._fresh.flush()

    @property
    def failed(self) -> int:
        """Frames that did not pass (any verdict but OK, and those never authenticated; not those the
        stream's end cut from their authenticator)."""
        return sum(v for k, v in self.counts.items() if k not in ("passed", "unfinished"))
