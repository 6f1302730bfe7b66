"""A CAN controller's error frames, as SocketCAN reports them (``linux/can/error.h``), counted by class.

An error frame is no data: the kernel (or a driver) tells each socket that asked for them (python-can's
SocketCAN bus asks, unless ``ignore_rx_error_frames``) what the controller saw. The class bits ride in
the frame's ID; :class:`BusErrors` counts each class, and bus-off apart (a controller off the bus sends
and hears nothing until it restarts).

>>> import can
>>> errors = BusErrors()
>>> errors.count(can.Message(arbitration_id=0x40, is_error_frame=True, data=bytes(8)))
('bus_off',)
>>> errors.frames, errors.bus_off, errors.text()
(1, 1, '1 (bus_off 1)')
"""

from __future__ import annotations

from collections import Counter

import can

#: the error classes of an error frame's ID (``CAN_ERR_*`` in linux/can/error.h), by bit
ERROR_CLASSES = {
    0x001: "tx_timeout",
    0x002: "lost_arbitration",
    0x004: "controller",  # error warning or passive, an overflow (data[1] says which)
    0x008: "protocol",  # a bit, form or stuff error (data[2], data[3] say where)
    0x010: "transceiver",
    0x020: "no_ack",
    0x040: "bus_off",
    0x080: "bus_error",
    0x100: "restarted",
}
BUS_OFF = "bus_off"


class BusErrors:
    """Error frames counted: :attr:`frames` in all, :attr:`by_class` by class, :attr:`bus_off` apart."""

    def __init__(self) -> None:
        self.frames = 0
        self.by_class: Counter[str] = Counter()

    @property
    def bus_off(self) -> int:
        return self.by_class[BUS_OFF]

    def count(self, msg: can.Message) -> tuple[str, ...]:
        """One error frame into the counts; returns its classes (``()`` for a frame that is no error
        frame, which is not counted)."""
        if not msg.is_error_frame:
            return ()
        self.frames += 1
        classes = tuple(name for bit, name in ERROR_CLASSES.items() if msg.arbitration_id & bit)
        self.by_class.update(classes or ("unclassed",))
        return classes

    def as_dict(self) -> dict[str, int]:
        """The counts for a JSON line: ``error_frames``, then each class seen."""
        return {"error_frames": self.frames, **{f"error_{k}": v for k, v in sorted(self.by_class.items())}}

    def text(self) -> str:
        """``3 (bus_off 1, controller 2)``, or ``0``."""
        if not self.frames:
            return "0"
        return f"{self.frames} ({', '.join(f'{k} {v}' for k, v in sorted(self.by_class.items()))})"
