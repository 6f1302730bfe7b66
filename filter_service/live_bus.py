"""The service's CAN bus, opened for it: on SocketCAN, only the IDs it reads reach Python (receive
filters set in the kernel), into a receive buffer that holds a burst, with the kernel's drops counted.

On any other CAN bus the frames all come up (python-can would filter them in Python, which saves
nothing and hides what the service counts: another node's frames, a contract ID's noise).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Protocol, runtime_checkable

import can
from can.typechecking import CanFilter

from sdins.protocol.contract import ERECT_CONTROL_SECURED_ID
from sdins.protocol.transport import BusSpec, open_bus, receive_buffer, set_receive_buffer

from .service import ErectionService

STANDARD_MASK = 0x7FF  # an 11-bit ID, every bit compared


@runtime_checkable
class ListsItsFrames(Protocol):
    """A CAN front end that can say which frames it reads (:class:`~.front_feed.CanFeedFront`)."""

    def can_filters(self) -> list[CanFilter]: ...


def receive_filters(service: ErectionService) -> list[CanFilter] | None:
    """The frames ``service`` reads, as python-can receive filters: the contract's 11-bit IDs (its
    IMU's, truth, control, its own outputs, which a second service hears), the control ID it obeys,
    and its feed's frames. None (every frame) when its front end cannot list them."""
    ids = {service.codec[name].frame_id for name in service.codec.messages}
    ids |= {service.settings.control_id, ERECT_CONTROL_SECURED_ID}
    filters: list[CanFilter] = [{"can_id": i, "can_mask": STANDARD_MASK, "extended": False} for i in sorted(ids)]
    front = service.front
    if front is None:
        return filters
    if not isinstance(front, ListsItsFrames):
        return None
    return filters + front.can_filters()


def passes(filters: list[CanFilter], msg: can.Message) -> bool:
    """Whether the kernel gives ``msg`` to a socket with ``filters`` (``CAN_RAW_FILTER``: ``id & mask ==
    can_id & mask`` for one filter, the 29-bit flag compared where the filter has it); an error frame
    always (python-can asks for every error class apart, ``CAN_RAW_ERR_FILTER``)."""
    if msg.is_error_frame:
        return True
    for f in filters:
        if "extended" in f and bool(f["extended"]) != bool(msg.is_extended_id):
            continue
        if msg.arbitration_id & f["can_mask"] == f["can_id"] & f["can_mask"]:
            return True
    return False


def as_socketcan_gave(frames: Iterable[can.Message], service: ErectionService) -> Iterator[can.Message]:
    """A recording of a shared SocketCAN bus (``candump -L``) as ``service``'s socket there gave it:
    only the frames its :func:`receive_filters` pass (all, for a front end that lists none)."""
    filters = receive_filters(service)
    for msg in frames:
        if filters is None or passes(filters, msg):
            yield msg


def open_service_bus(spec: BusSpec, service: ErectionService) -> can.BusABC:
    """Open the CAN bus ``spec`` for ``service`` (:func:`~sdins.protocol.transport.open_bus`'s errors);
    on SocketCAN with :func:`receive_filters` on the socket and its receive buffer set
    (:func:`~sdins.protocol.transport.set_receive_buffer`)."""
    if spec.interface != "socketcan":
        return open_bus(spec)
    filters = receive_filters(service)
    bus = open_bus(spec) if filters is None else open_bus(spec, can_filters=filters)
    set_receive_buffer(bus)
    return bus


def kernel_text(bus: can.BusABC) -> str | None:
    """What the kernel does for the service on a SocketCAN bus, said once at the start: the filters
    and the buffer (None for another bus)."""
    nbytes = receive_buffer(bus)
    if nbytes is None:
        return None
    filters = getattr(bus, "filters", None)
    which = f"{len(filters)} receive filters in the kernel" if filters else "no receive filter (every frame)"
    return f"{which}, a receive buffer of {nbytes / 2**20:.1f} MiB (its drops counted)"
