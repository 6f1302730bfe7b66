"""The cryptography of :mod:`sdins.protocol.secoc` and its key files: AES-128-CMAC (the
``cryptography`` package's), the truncated authenticator over SecOC's authenticated data, a key's check
value, and the key files (created readable by their owner alone, refused when open to others).

>>> key = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")  # RFC 4493's example key
>>> key_check_value(key)
'bb1d69'
"""

from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path

from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

KEY_BYTES = 16  # AES-128
FULL_FRESHNESS_BYTES = 8  # the full freshness value in the authenticated data (64 bits: never wraps)


class KeyFileError(ValueError):
    """A key file that cannot be used: missing, readable by others, or not a key (one line, why)."""


def cmac(key: bytes, data: bytes) -> bytes:
    """AES-128-CMAC of ``data`` under ``key`` (16 bytes)."""
    c = CMAC(algorithms.AES(key))
    c.update(data)
    return c.finalize()


def authenticator(key: bytes, data_id: int, payload: bytes, freshness: int, bits: int) -> bytes:
    """The first ``bits`` bits (a whole number of bytes) of the CMAC of SecOC's authenticated data:
    ``data_id`` (2 bytes big-endian), ``payload``, ``freshness`` (8 bytes big-endian)."""
    if not 0 <= data_id <= 0x7FF:
        raise ValueError(f"a data ID is an 11-bit CAN ID 0..0x7FF, got {data_id!r}")
    if not 0 <= freshness < 1 << (8 * FULL_FRESHNESS_BYTES):
        raise ValueError(f"a freshness value is 0..2**64 - 1, got {freshness!r}")
    if bits % 8 or not 8 <= bits <= 128:
        raise ValueError(f"an authenticator is 8..128 bits in whole bytes, got {bits!r}")
    data = data_id.to_bytes(2, "big") + bytes(payload) + freshness.to_bytes(FULL_FRESHNESS_BYTES, "big")
    return cmac(key, data)[: bits // 8]


def key_check_value(key: bytes) -> str:
    """Six hex digits that name a key without telling it (the CMAC of nothing, its first 3 bytes): the
    freshness files' name, and what two hosts compare to know they hold the same key."""
    return cmac(key, b"")[:3].hex()


# -- key files --------------------------------------------------------------------------------------
def load_key(path: str | Path) -> bytes:
    """The AES-128 key in ``path``: 32 hex digits (spaces and ``#`` comment lines allowed).

    Raises
    ------
    KeyFileError
        The file is missing, not a regular file, readable or writable by group or others, or holds
        no 128-bit key in hex.
    """
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise KeyFileError(f"key file {p}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise KeyFileError(f"key file {p}: not a regular file")
    if st.st_mode & 0o077:
        raise KeyFileError(
            f"key file {p} is open to group or others (mode {stat.S_IMODE(st.st_mode):04o}): "
            f"make it readable by its owner alone (chmod 600 {p})"
        )
    try:
        text = p.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise KeyFileError(f"key file {p}: cannot read it ({exc})") from None
    digits = "".join(line.split("#", 1)[0].strip().replace(" ", "") for line in text.splitlines())
    try:
        key = bytes.fromhex(digits)
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise KeyFileError(
            f"key file {p}: expected {2 * KEY_BYTES} hex digits (an AES-128 key), got {len(digits)} characters"
        )
    return key


def write_key(path: str | Path, key: bytes | None = None) -> bytes:
    """Write a new key (``secrets``' random 16 bytes, or ``key``) to ``path``, created readable by its
    owner alone; an existing file is never overwritten.

    Raises
    ------
    KeyFileError
        ``path`` exists or cannot be created.
    """
    key = secrets.token_bytes(KEY_BYTES) if key is None else key
    if len(key) != KEY_BYTES:
        raise ValueError(f"an AES-128 key is {KEY_BYTES} bytes, got {len(key)}")
    p = Path(path)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise KeyFileError(f"key file {p} exists: a key is never overwritten (remove it first)") from None
    except OSError as exc:
        raise KeyFileError(f"key file {p}: {exc.strerror or exc}") from None
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(f"# sdins AES-128 key, check value {key_check_value(key)}\n{key.hex()}\n")
    return key
