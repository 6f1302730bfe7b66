"""protocol.transport and protocol.pty_slcan: bus specs, the virtual bus, the cross-process pty link."""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import can
import pytest

from sdins.protocol.errors import LinkError
from sdins.protocol.pty_slcan import PtySlcanBus
from sdins.protocol.slcan import frame_to_line, parse_line
from sdins.protocol.transport import PTY_INTERFACE, SLCAN_INTERFACE, open_bus, parse_bus_spec
from sdins.tools.cliutil import add_bus_arguments

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    ("text", "interface", "channel", "kwargs"),
    [
        ("virtual:bench", "virtual", "bench", {}),
        ("socketcan:vcan0", "socketcan", "vcan0", {}),
        ("slcan:/dev/ttyACM0", SLCAN_INTERFACE, "/dev/ttyACM0", {}),
        ("slcan:/dev/ttyACM0@500000", SLCAN_INTERFACE, "/dev/ttyACM0", {"bitrate": 500000}),
        ("slcan:/dev/pts/7", SLCAN_INTERFACE, "/dev/pts/7", {}),
        ("pty", PTY_INTERFACE, None, {}),
        ("pty@250000", PTY_INTERFACE, None, {"bitrate": 250000}),
        ("pty:/tmp/imu", PTY_INTERFACE, None, {"link": "/tmp/imu"}),
        ("pty:/tmp/imu@1000000", PTY_INTERFACE, None, {"link": "/tmp/imu", "bitrate": 1000000}),
        ("pcan:PCAN_USBBUS1", "pcan", "PCAN_USBBUS1", {}),
    ],
)
def test_parse_bus_spec(text: str, interface: str, channel: str | None, kwargs: dict) -> None:  # type: ignore[type-arg]
    spec = parse_bus_spec(text)
    assert (spec.interface, spec.channel, spec.kwargs) == (interface, channel, kwargs)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("vcan0", "expected a CAN bus \\(virtual:<channel>"),
        ("virtual:", "expected a CAN bus \\(virtual:<channel>"),
        ("nosuchbus:0", "unknown interface 'nosuchbus'"),
        ("slcan:/dev/ttyACM0@fast", "bitrate 'fast' is not a number"),
        ("slcan:/dev/ttyACM0@0", "bitrate 0 bit/s is not an SLCAN rate"),
        ("slcan:/dev/ttyACM0@300000", "bitrate 300000 bit/s is not an SLCAN rate"),
        ("pty:/no/such/folder/imu", "the link's folder /no/such/folder does not exist"),
        ("pty:/tmp", "the link /tmp is a directory"),
        ("ptyx", "expected a CAN bus \\(virtual:<channel>"),
    ],
)
def test_bad_bus_spec(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_bus_spec(text)


def test_shared_bus_argument_is_a_clean_cli_error(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser(prog="x")
    add_bus_arguments(parser, default="virtual:a")
    assert parser.parse_args([]).bus.channel == "a"
    with pytest.raises(SystemExit) as info:
        parser.parse_args(["--bus", "vcan0"])
    assert info.value.code == 2
    assert "expected a CAN bus (virtual:<channel>" in capsys.readouterr().err


def test_open_bus_failure_is_a_link_error_with_status_2() -> None:
    """A bus that cannot be opened is a LinkError (an OSError: what --reconnect retries), status 2."""
    with pytest.raises(LinkError, match=r"cannot open bus 'slcan:/nonexistent/tty'.*no such serial port") as info:
        open_bus("slcan:/nonexistent/tty")
    assert isinstance(info.value, OSError) and info.value.exit_status == 2


def test_virtual_bus_round_trip() -> None:
    a, b = open_bus("virtual:t_round_trip"), open_bus("virtual:t_round_trip")
    try:
        a.send(can.Message(arbitration_id=0x100, data=b"\x01\x02", is_extended_id=False))
        got = b.recv(1.0)
        assert got is not None and got.arbitration_id == 0x100 and bytes(got.data) == b"\x01\x02"
    finally:
        a.shutdown()
        b.shutdown()


@pytest.mark.parametrize(
    "msg",
    [
        can.Message(arbitration_id=0x7FF, data=bytes(range(8)), is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDEF0, data=b"\xff", is_extended_id=True),
        can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=4, is_extended_id=False),
        can.Message(arbitration_id=0x000, data=b"", is_extended_id=False),
        can.Message(arbitration_id=0x123, data=bytes(range(12)), is_fd=True, is_extended_id=False),
        can.Message(arbitration_id=0x123, data=bytes(64), is_fd=True, bitrate_switch=True, is_extended_id=True),
    ],
)
def test_slcan_line_round_trip(msg: can.Message) -> None:
    line = frame_to_line(msg)
    assert line.endswith(b"\r")
    back = parse_line(line[:-1])
    assert isinstance(back, can.Message) and back.equals(msg, timestamp_delta=None, check_channel=False)


PEER = textwrap.dedent(
    """
    import hashlib, sys, time, can
    path, n = sys.argv[1], int(sys.argv[2])
    bus = can.Bus(interface="slcan", channel=path, sleep_after_open=0)
    h, got, t0 = hashlib.sha256(), 0, time.monotonic()
    try:
        while got < n and time.monotonic() - t0 < 120:
            m = bus.recv(1.0)
            if m is None:
                continue
            h.update(m.arbitration_id.to_bytes(2, "little") + bytes(m.data))
            got += 1
        bus.send(can.Message(arbitration_id=0x7F0, data=got.to_bytes(4, "little"), is_extended_id=False))
        t1 = time.monotonic()  # until the device says it has our frame (closing first would lose it)
        while time.monotonic() - t1 < 60 and not ((m := bus.recv(1.0)) is not None and m.arbitration_id == 0x7F1):
            pass
    finally:
        bus.shutdown()
    print(got, h.hexdigest())
    """
)


def test_two_processes_exchange_10000_frames_over_the_pty_slcan_link(tmp_path: Path) -> None:
    # Runs without kernel CAN: this process is the SLCAN device on a pty; a second OS process opens
    # the pty with python-can's own slcan interface and receives every frame, in order, unaltered.
    n = 10_000
    peer = tmp_path / "peer.py"
    peer.write_text(PEER)
    bus = can.Bus(interface=PTY_INTERFACE, announce=False)
    assert isinstance(bus, PtySlcanBus)
    proc = subprocess.Popen([sys.executable, str(peer), bus.channel_info, str(n)], stdout=subprocess.PIPE, text=True)
    try:
        assert bus.wait_open(timeout=30), "the peer never opened the SLCAN channel"
        digest = hashlib.sha256()
        for i in range(n):
            data = i.to_bytes(4, "little") + bytes([i % 251, 0, 0, i % 7])
            arb = 0x100 + i % 5
            bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
            digest.update(arb.to_bytes(2, "little") + data)
        reply = bus.recv(timeout=60)
        bus.send(can.Message(arbitration_id=0x7F1, data=b"", is_extended_id=False))  # got it: the peer may close
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        bus.shutdown()
    got, peer_digest = out.split()
    assert bus.dropped == 0
    assert int(got) == n and peer_digest == digest.hexdigest()
    assert reply is not None and reply.arbitration_id == 0x7F0  # and the peer's frame came back
    assert int.from_bytes(reply.data, "little") == n


def test_pty_drops_and_counts_frames_while_no_peer_has_the_channel_open() -> None:
    bus = can.Bus(interface=PTY_INTERFACE, announce=False)
    try:
        assert not bus.wait_open(timeout=0.05)
        bus.send(can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False))
        assert bus.dropped == 1
        assert os.path.exists(bus.channel_info)
    finally:
        bus.shutdown()


def test_a_pty_link_that_cannot_be_made_leaves_nothing_behind(tmp_path: Path) -> None:
    target = tmp_path / "dir"
    target.mkdir()
    before = set(os.listdir(tmp_path))
    fds = set(os.listdir("/proc/self/fd"))
    with pytest.raises(OSError, match="is a directory"):
        PtySlcanBus(announce=False, link=str(target))
    assert set(os.listdir(tmp_path)) == before  # no temporary link left
    assert set(os.listdir("/proc/self/fd")) == fds  # the pty's descriptors closed


def test_a_pty_hub_is_one_bus_for_its_links_peers() -> None:
    """The emulator's bus with a tap (sdins emulate --bus pty --taps 1): the owner's frames reach both
    peers; a frame one peer sends reaches the other peer and the owner, not its sender."""
    from sdins.protocol.pty_hub import PtyHub
    from sdins.protocol.slcan import SlcanBus

    hub = PtyHub(taps=1, announce=False)
    peers: list[SlcanBus] = []
    try:
        for path in (hub.channel_info, hub.tap_paths[0]):
            opened: list[SlcanBus] = []
            t = threading.Thread(target=lambda p=path, o=opened: o.append(SlcanBus(p)))
            t.start()
            while t.is_alive():  # the hub answers the peer's open (V, O) as it reads
                hub.recv(0.01)
            peers.append(opened[0])
        service, tool = peers
        hub.send(can.Message(arbitration_id=0x100, data=b"\x01", is_extended_id=False))
        assert [p.recv(2.0).arbitration_id for p in peers] == [0x100, 0x100]  # type: ignore[union-attr]
        tool.send(can.Message(arbitration_id=0x080, data=b"\x35\x10", is_extended_id=False))  # a START
        got = hub.recv(2.0)
        assert got is not None and got.arbitration_id == 0x080  # the owner hears it ...
        m = service.recv(2.0)
        assert m is not None and m.arbitration_id == 0x080 and bytes(m.data) == b"\x35\x10"  # ... and the service
        assert tool.recv(0.2) is None  # not echoed to its sender
    finally:
        for p in peers:
            p.shutdown()
        hub.shutdown(drain_timeout=0)


def test_a_socketcan_interface_that_is_down_is_refused_in_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A SocketCAN socket binds to an interface that is down and reads nothing, without a word: the
    open says so instead (and ``--reconnect`` keeps trying until it is up). The flags are the kernel's
    (``/sys/class/net/NAME/flags``, IFF_UP the lowest bit), here a folder of this test's."""
    from sdins.protocol import transport
    from sdins.protocol.errors import LinkError

    for name, flags in (("vcan8", "0x40c1"), ("vcan9", "0x40c0")):  # (up; down: what ip link set shows)
        (tmp_path / name).mkdir()
        (tmp_path / name / "flags").write_text(f"{flags}\n")
    assert not transport.interface_down("vcan8", tmp_path)
    assert transport.interface_down("vcan9", tmp_path)
    assert not transport.interface_down("vcan7", tmp_path)  # (not there: the open says why)
    monkeypatch.setattr(transport, "SYS_CLASS_NET", tmp_path)
    with pytest.raises(LinkError, match=r"^cannot open bus 'socketcan:vcan9': vcan9 is down \(ip link set vcan9 up\)$"):
        open_bus("socketcan:vcan9")
