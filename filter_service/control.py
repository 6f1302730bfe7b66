"""The service's control frames: ``ERECT_Control`` on the configured ID, E2E-checked, to a command;
with a control key, ``ERECT_ControlSecured`` only, authenticated (:mod:`sdins.protocol.secoc`).

A control frame of the wrong length, kind or CRC, or with a command the contract does not have, is
refused and counted (:attr:`ControlReader.rejected`); it never changes the service's state. With a
key, an ``ERECT_Control`` frame (no authenticator) and a secured frame that is forged, replayed or
stale are refused too, counted by verdict (:attr:`ControlReader.auth`).
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import can

from sdins.protocol.codec import Codec
from sdins.protocol.contract import Command
from sdins.protocol.e2e import e2e_crc
from sdins.protocol.json_types import JsonObject
from sdins.protocol.secoc import COMMAND_MASK, FreshnessVerifier, Verdict

COMMANDS = (Command.START, Command.RESET, Command.STOP)


class ControlReader:
    """``ERECT_Control`` (or, with a verifier, ``ERECT_ControlSecured``) frames in, commands out.

    Parameters
    ----------
    codec : Codec
        The contract (the message's layout and length).
    verifier : FreshnessVerifier, optional
        The control key's verifier: only authenticated frames are obeyed.
    """

    def __init__(self, codec: Codec, verifier: FreshnessVerifier | None = None) -> None:
        self._message = codec["ERECT_Control"]
        self.verifier = verifier
        self.frames = 0  # frames on the control ID (and, with a key, the secured one)
        self.rejected = 0  # of them refused
        self.elsewhere = 0  # E2E-valid control frames from another ID than the configured one (refused)
        self.auth: Counter[str] = Counter()  # with a key: obeyed, auth_failed, replayed, stale
        self.last_verdict: Verdict | None = None  # the last frame's, with a key

    @property
    def authenticated(self) -> bool:
        """True when only authenticated control frames are obeyed."""
        return self.verifier is not None

    def command(self, msg: can.Message) -> Command | None:
        """An ``ERECT_Control`` frame's command, or None when it is refused (counted). With a key it
        always is: it carries no authenticator (``auth_failed``)."""
        self.frames += 1
        if self.verifier is not None:
            self._refuse(Verdict.AUTH_FAILED)
            return None
        data = bytes(msg.data) if msg.data is not None else b""
        if msg.is_remote_frame or msg.is_error_frame or msg.is_fd or len(data) != self._message.length:
            self.rejected += 1
            return None
        if data[0] != e2e_crc(msg.arbitration_id, data):
            self.rejected += 1
            return None
        value = int(self._message.decode(data)["Command"])
        if value not in COMMANDS:
            self.rejected += 1
            return None
        return Command(value)

    def secured(self, msg: can.Message) -> Command | None:
        """An ``ERECT_ControlSecured`` frame's command when it is authentic and fresh, else None (refused,
        counted by verdict). Only with a key (:attr:`authenticated`)."""
        if self.verifier is None:
            raise ValueError("a secured control frame needs the control key's verifier")
        self.frames += 1
        data = bytes(msg.data) if msg.data is not None else b""
        if msg.is_remote_frame or msg.is_error_frame or msg.is_fd or msg.is_extended_id or len(data) != 8:
            self._refuse(Verdict.AUTH_FAILED)
            return None
        verdict = self.verifier.check_control(msg.arbitration_id, data)
        if verdict is not Verdict.OK:
            self._refuse(verdict)
            return None
        self.last_verdict = verdict
        value = data[0] & COMMAND_MASK
        if value not in COMMANDS:  # (authentic, but no command: NONE or a value the contract lacks)
            self.rejected += 1
            return None
        self.auth["obeyed"] += 1
        return Command(value)

    def _refuse(self, verdict: Verdict) -> None:
        self.rejected += 1
        self.auth[verdict.value] += 1
        self.last_verdict = verdict

    @property
    def rejected_total(self) -> int:
        """Control frames refused: on the control ID, and E2E-valid ones from another ID."""
        return self.rejected + self.elsewhere

    def summary(self) -> JsonObject:
        """The JSON's ``control``: whether control is authenticated, the frames on the control IDs, and
        with a key what was obeyed and what refused, by verdict."""
        out: dict[str, Any] = {
            "authenticated": self.authenticated,
            "frames": self.frames,
            "rejected": self.rejected_total,
        }
        if self.authenticated:
            out |= {k: self.auth[k] for k in ("obeyed", "auth_failed", "replayed", "stale")}
        return out

    def refusal_to_tell(self, msg: can.Message) -> str | None:
        """With a key, the text of the refusal of ``msg`` when it is the 1st, 10th, 100th, ... of its
        verdict (a flood is told, not copied out); None otherwise."""
        verdict = self.last_verdict
        if not self.authenticated or verdict is None or verdict.value not in self.auth:
            return None
        n = self.auth[verdict.value]
        if n != 10 ** (len(str(n)) - 1):
            return None
        data = bytes(msg.data or b"").hex().upper()
        return f"{verdict.value}: {msg.arbitration_id:03X}#{data} not obeyed ({n} {verdict.value} so far)"
