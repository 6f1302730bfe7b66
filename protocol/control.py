"""``ERECT_Control``: the frame that commands the erection service (``sdins control {start,reset,stop}``,
:mod:`sdins.tools.commands.control`, sends it).

A controller sends one ``ERECT_Control`` frame (ID 0x080 by default, the service obeys only its
``--control-id``) with the E2E profile-1 CRC and alive counter, ``Command`` from the DBC's value table
(START releases a service started with ``--wait-start``; RESET returns the filter to its prior;
STOP holds it in WAITING). From any other tool send the same 8 bytes: byte 0 the CRC-8 of
:func:`protocol.e2e.e2e_crc`, byte 1 the counter (low nibble) and the command (high nibble). START with
counter 0 is ``cansend can0 080#3510000000000000``; ``sdins control start --dry-run`` prints any.

>>> bytes(command_frame("start", counter=0).data).hex()
'3510000000000000'
>>> bytes(command_frame("reset", counter=1).data).hex()[2:4]
'21'
"""

from __future__ import annotations

import can

from .codec import Codec
from .contract import ERECT_CONTROL_ID

CONTROL_ID = ERECT_CONTROL_ID  # the service's default control ID


def commands(codec: Codec | None = None) -> dict[str, int]:
    """The DBC's commands, lower-case name -> value (NONE left out)."""
    codec = codec if codec is not None else Codec.load()
    choices = codec["ERECT_Control"].spec.signal("Command").choices
    return {name.lower(): value for value, name in choices.items() if name != "NONE"}


def command_frame(
    name: str, *, counter: int = 0, control_id: int = CONTROL_ID, codec: Codec | None = None
) -> can.Message:
    """The ``ERECT_Control`` frame of a command, CRC and counter set."""
    codec = codec if codec is not None else Codec.load()
    table = commands(codec)
    if name not in table:
        raise ValueError(f"command {name!r}: expected one of {', '.join(table)}")
    data = codec["ERECT_Control"].encode({"Command": table[name]}, counter=counter)
    if control_id != codec["ERECT_Control"].frame_id:  # the CRC covers the ID: recompute it for another one
        from .e2e import e2e_crc

        b = bytearray(data)
        b[0] = e2e_crc(control_id, bytes(b))
        data = bytes(b)
    return can.Message(arbitration_id=control_id, data=data, is_extended_id=False)
