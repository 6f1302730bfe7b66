"""The service's control frames: ``ERECT_Control`` on the configured ID, E2E-checked, to a command.

A control frame of the wrong length, kind or CRC, or with a command the contract does not have, is
refused and counted (:attr:`ControlReader.rejected`); it never changes the service's state.
"""

from __future__ import annotations

import can

from sdins.protocol.codec import Codec
from sdins.protocol.contract import Command
from sdins.protocol.e2e import e2e_crc


class ControlReader:
    """``ERECT_Control`` frames in, commands out.

    Parameters
    ----------
    codec : Codec
        The contract (the message's layout and length).
    """

    def __init__(self, codec: Codec) -> None:
        self._message = codec["ERECT_Control"]
        self.frames = 0  # frames on the control ID
        self.rejected = 0  # of them refused (and control frames from another ID, counted by the service)

    def command(self, msg: can.Message) -> Command | None:
        """The frame's command, or None when it is refused (counted)."""
        self.frames += 1
        data = bytes(msg.data) if msg.data is not None else b""
        if msg.is_remote_frame or msg.is_error_frame or msg.is_fd or len(data) != self._message.length:
            self.rejected += 1
            return None
        if data[0] != e2e_crc(msg.arbitration_id, data):
            self.rejected += 1
            return None
        value = int(self._message.decode(data)["Command"])
        if value not in (Command.START, Command.RESET, Command.STOP):
            self.rejected += 1
            return None
        return Command(value)
