"""The service's CAN bus as the kernel sees it (filter_service/live_bus.py, protocol/can_errors.py): the
receive filters it sets on a SocketCAN socket pass every frame it reads and no other; on any other bus
it sets none; error frames are counted by class and a bus-off is said once. The kernel's side (the
filters on the socket, the buffer, the drops) runs in tests/test_vcan.py, in the VM."""

from __future__ import annotations

import threading

import can
import numpy as np
import pytest
from can.typechecking import CanFilter
from timing import wait_until

from sdins.emulator.frames import FrameSource
from sdins.emulator.scenario import load_scenario
from sdins.filter_service.feed_setup import FeedSetup
from sdins.filter_service.live import End, run_live
from sdins.filter_service.live_bus import open_service_bus, receive_filters
from sdins.filter_service.outputs import Outputs
from sdins.filter_service.service import ErectionService
from sdins.protocol.can_errors import BusErrors
from sdins.protocol.codec import Codec
from sdins.protocol.control import CONTROL_ID
from sdins.protocol.feeds import FeedDecoder
from sdins.protocol.feeds.load import load_feed_profile
from sdins.protocol.transport import kernel_drops, parse_bus_spec, receive_buffer, set_receive_buffer
from sdins.tools.summary import load_jsonl

CODEC = Codec.load()
CAN_FEEDS = ("j1939", "bosch-mm7", "xsens-mti")


def _passes(filters: list[CanFilter], msg: can.Message) -> bool:
    """The kernel's rule (Documentation/networking/can.rst, CAN_RAW_FILTER): a frame is received when
    ``id & mask == can_id & mask`` for one filter, the extended flag compared where the filter has one."""
    for f in filters:
        if "extended" in f and bool(f["extended"]) != bool(msg.is_extended_id):
            continue
        if msg.arbitration_id & f["can_mask"] == f["can_id"] & f["can_mask"]:
            return True
    return False


def test_a_native_service_filters_to_the_contracts_ids_and_its_control_id() -> None:
    service = ErectionService()
    filters = receive_filters(service)
    assert filters is not None
    for name in CODEC.messages:  # every frame of the contract passes: the IMU's, truth, control, outputs
        assert _passes(filters, can.Message(arbitration_id=CODEC[name].frame_id, is_extended_id=False)), name
    assert _passes(filters, can.Message(arbitration_id=CONTROL_ID, is_extended_id=False))
    contract = {CODEC[n].frame_id for n in CODEC.messages}
    others = [i for i in range(0x800) if i not in contract and i != CONTROL_ID]
    assert not any(_passes(filters, can.Message(arbitration_id=i, is_extended_id=False)) for i in others)
    for ident in sorted(contract)[:3]:  # the same number as a 29-bit ID is another frame
        assert not _passes(filters, can.Message(arbitration_id=ident, is_extended_id=True))


@pytest.mark.parametrize("feed", CAN_FEEDS)
def test_a_feeds_filters_pass_every_frame_its_decoder_knows_and_no_other(feed: str) -> None:
    profile = load_feed_profile(feed)
    decoder = FeedDecoder(profile)  # type: ignore[arg-type]
    service = ErectionService(feed=FeedSetup(profile))
    filters = receive_filters(service)
    assert filters is not None
    rng = np.random.default_rng(11)  # IDs drawn at random: the ones the decoder knows, and others
    extended = profile.ids != "standard"
    known = 0
    for _ in range(20_000):
        ident = int(rng.integers(0, 1 << 29 if extended else 1 << 11))
        if rng.random() < 0.3 and profile.ids == "j1939":  # a known group at any priority and source
            m = profile.db.messages[int(rng.integers(0, len(profile.db.messages)))]
            ident = (m.frame_id & 0x3FFFF00) | (int(rng.integers(0, 8)) << 26) | int(rng.integers(0, 254))
        elif rng.random() < 0.3:
            ident = profile.db.messages[int(rng.integers(0, len(profile.db.messages)))].frame_id
        msg = can.Message(arbitration_id=ident, is_extended_id=extended)
        knows = decoder.message_for(msg) is not None
        known += knows
        if knows:
            assert _passes(filters, msg), f"{feed}: 0x{ident:X} is the profile's and the kernel would drop it"
        elif _passes(filters, msg):  # (passed: only as one of the contract's own 11-bit IDs)
            assert not extended and ident in {CODEC[n].frame_id for n in CODEC.messages} | {CONTROL_ID}
    assert known > 3_000  # (the draw reached the profile's frames: the check above ran)


def test_a_front_end_that_cannot_list_its_frames_gets_every_frame() -> None:
    service = ErectionService(feed=FeedSetup(load_feed_profile("j1939")))
    assert receive_filters(service) is not None
    service.front = object()  # type: ignore[assignment]  # (a front end of a user's own, without can_filters)
    assert receive_filters(service) is None


def test_on_a_bus_that_is_no_socketcan_nothing_is_filtered_and_no_kernel_counts() -> None:
    service = ErectionService()
    bus = open_service_bus(parse_bus_spec("virtual:live_bus_plain"), service)
    try:
        assert not bus.filters  # (python-can would filter in Python: the service's counts see everything)
        assert set_receive_buffer(bus) is None and receive_buffer(bus) is None and kernel_drops(bus) is None
        with pytest.raises(ValueError, match="positive number of bytes"):
            set_receive_buffer(bus, 0)
    finally:
        bus.shutdown()


def test_error_frames_are_counted_by_class_and_a_bus_off_said_once(tmp_path) -> None:  # type: ignore[no-untyped-def]
    rx, tx = can.Bus(interface="virtual", channel="live_bus_err"), can.Bus(interface="virtual", channel="live_bus_err")
    service = ErectionService()
    outputs = Outputs(service, out=str(tmp_path / "e.jsonl"))
    stop = threading.Event()
    result: list[object] = []
    worker = threading.Thread(target=lambda: result.append(run_live(service, rx, outputs, stop=stop)))
    source = FrameSource(load_scenario("baseline"), CODEC, seed=4)
    frames = source.next(300)
    errors = {len(frames) // 4: (0x004, b"\x00\x10" + bytes(6)), len(frames) // 2: (0x040, bytes(8))}
    errors[3 * len(frames) // 4] = (0x080 | 0x008, bytes(8))  # (a bus error: a protocol violation)
    try:
        worker.start()
        for k, f in enumerate(frames):
            tx.send(can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False))
            if k in errors:  # an error frame between data frames: the controller's word, no data
                ident, data = errors[k]
                tx.send(can.Message(arbitration_id=ident, data=data, is_error_frame=True, is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x040, data=bytes(8), is_error_frame=True, is_extended_id=False))
        tx.send(CODEC.encode_frame("EMU_EndOfStream", {"Reason": 0, "Samples": 300}, counter=0))
        wait_until(lambda: bool(result), "the run to end on its end of stream", 30)
    finally:
        stop.set()
        worker.join(10)
        outputs.close()
        rx.shutdown()
        tx.shutdown()
    run = result[0]
    assert run.end is End.END_OF_STREAM  # type: ignore[attr-defined]
    errs: BusErrors = run.bus_errors  # type: ignore[attr-defined]
    assert errs.frames == 4 and errs.bus_off == 2, errs.text()
    assert dict(errs.by_class) == {"controller": 1, "bus_off": 2, "bus_error": 1, "protocol": 1}
    events = [e for e in load_jsonl(tmp_path / "e.jsonl", events=True) if e["event"] == "bus_off"]
    assert [e["detail"][-3:] for e in events] == ["(1)", "(2)"] and "bus-off" in events[0]["detail"]
    epochs = load_jsonl(tmp_path / "e.jsonl")
    assert epochs[-1]["link"]["error_frames"] == 3  # (the fourth came after the last epoch closed ...)
    assert events[-1]["link"] == {
        "error_frames": 4,
        "error_bus_error": 1,
        "error_bus_off": 2,
        "error_controller": 1,
        "error_protocol": 1,
    }  # (... and its event says it)
    clean = ErectionService()  # the same frames without the error frames: the same estimates
    clean_out = [
        r
        for f in FrameSource(load_scenario("baseline"), CODEC, seed=4).next(300)
        for r in clean.handle(can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False))
    ]
    assert [e["est_arcsec"] for e in epochs] == [r.to_json()["est_arcsec"] for r in clean_out]


def test_passes_is_the_kernels_rule() -> None:
    from sdins.filter_service.live_bus import passes

    filters = receive_filters(ErectionService(feed=FeedSetup(load_feed_profile("j1939"))))
    assert filters is not None
    rng = np.random.default_rng(5)
    for _ in range(5_000):
        ext = bool(rng.random() < 0.5)
        msg = can.Message(arbitration_id=int(rng.integers(0, 1 << 29 if ext else 1 << 11)), is_extended_id=ext)
        assert passes(filters, msg) == _passes(filters, msg), msg
    error = can.Message(arbitration_id=0x040, is_error_frame=True, is_extended_id=False)
    assert passes(filters, error)  # (error frames come apart from the filters: CAN_RAW_ERR_FILTER)


def test_replay_as_socketcan_gives_the_frames_the_services_socket_was_given(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    """A candump-style log of a shared bus: the native stream with other nodes' frames among it (an 11-bit
    ID the contract has not, 29-bit IDs). ``--replay --as-socketcan`` gives the JSON of the stream alone,
    as the live service's socket on SocketCAN was given it; without it, the noise is counted."""
    from sdins.tools.cli import main

    source = FrameSource(load_scenario("baseline"), CODEC, seed=8)
    clean = [
        can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False, timestamp=f.k * 0.01)
        for f in source.next(500)
    ]
    clean.append(CODEC.encode_frame("EMU_EndOfStream", {"Reason": 0, "Samples": 500}, counter=0))
    clean[-1].timestamp = 5.0
    noisy: list[can.Message] = []
    for k, msg in enumerate(clean):
        if k % 3 == 0:  # other nodes' frames: about a third of the bus
            noisy.append(
                can.Message(arbitration_id=0x7F0, data=bytes([k % 256]), is_extended_id=False, timestamp=msg.timestamp)
            )
            noisy.append(
                can.Message(
                    arbitration_id=0x1ABCDE00 + k % 256, data=b"\x01", is_extended_id=True, timestamp=msg.timestamp
                )
            )
        noisy.append(msg)
    paths = {}
    for name, frames in (("clean", clean), ("noisy", noisy)):
        paths[name] = tmp_path / f"{name}.log"
        with can.Logger(paths[name]) as writer:  # (.log: can-utils' candump -L format)
            for msg in frames:
                writer.on_message_received(msg)
    for name, extra in (("clean", []), ("noisy", []), ("filtered", ["--as-socketcan"])):
        log = paths["clean" if name == "clean" else "noisy"]
        assert main(["filter", "--replay", str(log), "--out", str(tmp_path / f"{name}.jsonl"), "--quiet", *extra]) == 0
    capsys.readouterr()
    rows = {n: load_jsonl(tmp_path / f"{n}.jsonl") for n in ("clean", "noisy", "filtered")}
    assert rows["filtered"] == rows["clean"] and len(rows["clean"]) == 5
    assert sum(r["frames"]["UNKNOWN_ID"] + r["frames"]["WRONG_FRAME_TYPE"] for r in rows["noisy"]) > 300
    assert main(["filter", "--bus", "virtual:x", "--as-socketcan"]) == 2
    assert "--as-socketcan is for --replay" in capsys.readouterr().err
