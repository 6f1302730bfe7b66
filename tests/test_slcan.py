"""protocol.slcan: the strict line parser, the splitter under any byte sequence, and the host bus
against the pty device: noise of every kind costs at most the frame it touches, a vanished link is
reported, a port where no SLCAN device answers is refused and given back with its terminal settings."""

from __future__ import annotations

import os
import termios
import threading
import time

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from timing import wall_s

from sdins.protocol.pty_slcan import PtySlcanBus
from sdins.protocol.slcan import MAX_LINE, LineSplitter, LinkLostError, SlcanBus, frame_to_line, parse_line


@pytest.mark.parametrize(
    ("line", "kind"),
    [
        (b"", "ack"),
        (b"z", "ack"),
        (b"Z", "ack"),
        (b"\a", "nak"),
        (b"V1013", "reply"),
        (b"NSDIN", "reply"),
        (b"\x00\xff\xfe", "non_ascii"),
        (b"t100\xff", "non_ascii"),
        (b"A" * (MAX_LINE + 1), "overlong"),
        (b"t10G2AB01", "bad_hex"),
        (b"t1002AB0", "bad_length"),
        (b"t1002AB0102", "bad_length"),
        (b"t10", "bad_length"),
        (b"t8002AB01", "bad_id"),
        (b"T200000000", "bad_id"),
        (b"t1009" + b"00" * 9, "bad_dlc"),
        (b"q", "unknown"),
        (b"V10 13", "unknown"),
        (b"\a\a", "unknown"),
    ],
)
def test_every_kind_of_line(line: bytes, kind: str) -> None:
    assert parse_line(line) == kind


def test_frames_with_the_optional_timestamp_parse() -> None:
    msg = parse_line(b"t1002AB01" + b"1A2B")  # an adapter in timestamp mode (Z1) appends 16 bits of ms
    assert isinstance(msg, can.Message) and bytes(msg.data) == b"\xab\x01"


def _frames(rng: np.random.Generator, n: int) -> list[can.Message]:
    out = []
    for _ in range(n):
        ext = bool(rng.random() < 0.3)
        dlc = int(rng.integers(0, 9))
        out.append(
            can.Message(
                arbitration_id=int(rng.integers(0, 1 << 29 if ext else 1 << 11)),
                is_extended_id=ext,
                data=rng.integers(0, 256, dlc, dtype=np.uint8).tobytes(),
            )
        )
    return out


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    seed=st.integers(0, 2**32 - 1),
    noise=st.lists(st.binary(min_size=1, max_size=300), min_size=1, max_size=20),
    cuts=st.lists(st.integers(1, 64), min_size=1, max_size=30),
)
def test_any_bytes_between_frames_cost_at_most_the_frame_they_touch(
    seed: int, noise: list[bytes], cuts: list[int]
) -> None:
    rng = np.random.default_rng(seed)
    frames = _frames(rng, 40)
    at = sorted(rng.choice(len(frames), size=len(noise), replace=True).tolist())
    wire, touched = bytearray(), set()
    for i, msg in enumerate(frames):
        for j, k in enumerate(at):
            if k == i:
                wire += noise[j]
                if not noise[j].endswith(b"\r"):
                    touched.add(i)  # noise glued to this frame's line
        wire += frame_to_line(msg)
    splitter, got, pos, c = LineSplitter(), [], 0, 0
    while pos < len(wire):  # delivered in arbitrary chunks, as a serial port does
        step = cuts[c % len(cuts)]
        c += 1
        for line in splitter.feed(bytes(wire[pos : pos + step])):
            r = parse_line(line)
            if isinstance(r, can.Message):
                got.append(r)
        pos += step
    keys = [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in got]
    for i, msg in enumerate(frames):
        if i not in touched:
            assert (msg.arbitration_id, msg.is_extended_id, bytes(msg.data)) in keys, f"frame {i} lost to noise"
    assert len(splitter.buffer) <= MAX_LINE  # bounded memory, whatever came


# -- the bus against the pty device ---------------------------------------------------------------------
class _Device:
    """A PtySlcanBus served by a thread (it answers the host's commands while the test sends)."""

    def __init__(self, **kwargs: object) -> None:
        self.bus = PtySlcanBus(announce=False, **kwargs)  # type: ignore[arg-type]
        self.received: list[can.Message] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(0.02)
            except can.CanError:
                return
            if msg is not None:
                self.received.append(msg)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.bus.shutdown(drain_timeout=0.0)


NOISE = {
    "non_ascii": b"\x00\xff\xfe\r",
    "bad_hex": b"t10G2AB01\r",
    "bad_length": b"t1002AB\r",
    "bad_id": b"t9002AB01\r",
    "unknown": b"hello\r",
    "overlong": b"A" * 500,  # no \r: dropped as it comes, and the line it runs into is noise too
}


def test_noise_of_every_kind_between_valid_frames_is_counted_and_costs_no_frame() -> None:
    dev = _Device()
    host = SlcanBus(dev.bus.channel_info)
    rng = np.random.default_rng(7)
    frames = _frames(rng, 300)
    try:
        assert dev.bus.wait_open(2)
        for i, msg in enumerate(frames):
            kind = list(NOISE)[i % len(NOISE)]
            if i % 5 == 0:
                dev.bus.write_raw(NOISE[kind] + (b"\r" if kind == "overlong" else b""))
            dev.bus.send(msg)
        got = []
        deadline = time.monotonic() + 10
        while len(got) < len(frames) and time.monotonic() < deadline:
            m = host.recv(0.1)
            if m is not None:
                got.append(m)
    finally:
        host.shutdown()
        dev.close()
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(m.arbitration_id, bytes(m.data)) for m in frames]
    n_inserts = {k: len([i for i in range(0, 300, 5) if list(NOISE)[i % len(NOISE)] == k]) for k in NOISE}
    noise = host.stats.noise
    for kind in ("non_ascii", "bad_hex", "bad_length", "bad_id", "unknown"):
        assert noise[kind] == n_inserts[kind], f"{kind}: {dict(noise)}"
    assert noise["overlong"] == n_inserts["overlong"]
    assert host.stats.frames == len(frames)


def test_the_host_closes_with_the_terminal_settings_it_found() -> None:
    dev = _Device()
    path = dev.bus.channel_info
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    try:
        attrs = termios.tcgetattr(fd)
        attrs[3] |= termios.ECHO | termios.ICANON  # a terminal as a shell leaves it (echo, line mode)
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
        before = termios.tcgetattr(fd)
        host = SlcanBus(path)
        assert termios.tcgetattr(fd) != before  # raw while in use
        host.shutdown()
        assert termios.tcgetattr(fd) == before
    finally:
        os.close(fd)
        dev.close()


def test_a_port_with_no_slcan_device_is_refused_and_given_back() -> None:
    master, slave = os.openpty()  # a terminal nobody answers on (as a shell's pty would be)
    path = os.ttyname(slave)
    try:
        before = termios.tcgetattr(slave)
        t0 = time.monotonic()
        with pytest.raises(can.CanInitializationError, match=r"no SLCAN device answers .* version query 'V'"):
            SlcanBus(path, probe_timeout=0.3)
        assert time.monotonic() - t0 < wall_s(1.5)
        assert termios.tcgetattr(slave) == before
        os.set_blocking(master, False)
        written = os.read(master, 1024)
        assert written.startswith(b"C\r") and b"V\r" in written and b"O\r" not in written  # never opened
    finally:
        os.close(master)
        os.close(slave)


def test_a_vanished_device_is_link_lost_after_the_frames_already_sent() -> None:
    dev = _Device()
    host = SlcanBus(dev.bus.channel_info)
    try:
        assert dev.bus.wait_open(2)
        for i in range(50):
            dev.bus.send(can.Message(arbitration_id=0x100 + i, data=bytes([i]), is_extended_id=False))
        got: list[int] = []
        while len(got) < 50:
            m = host.recv(2.0)
            assert m is not None, f"frames stopped after {len(got)}"
            got.append(m.arbitration_id)
        dev.close()  # the adapter is unplugged (a pty flushes what was still in flight, as a real unplug does)
        t0 = time.monotonic()
        with pytest.raises(LinkLostError, match="link lost"):
            while host.recv(0.5) is None and time.monotonic() - t0 < wall_s(5.0):
                pass
        assert time.monotonic() - t0 < wall_s(1.0)
        assert got == [0x100 + i for i in range(50)]
        assert host.link_lost is not None and host.stats.lost
        with pytest.raises(LinkLostError):  # and stays lost (no spinning on a dead descriptor)
            host.send(can.Message(arbitration_id=0x1, data=b"", is_extended_id=False))
    finally:
        host.shutdown()


def test_a_bitrate_the_device_does_not_run_is_refused() -> None:
    dev = _Device(bitrate=500_000)
    try:
        with pytest.raises(can.CanInitializationError, match="refused bit rate 250000"):
            SlcanBus(dev.bus.channel_info, bitrate=250_000)
        host = SlcanBus(dev.bus.channel_info, bitrate=500_000)
        host.shutdown()
        assert dev.bus.bitrate == 500_000
    finally:
        dev.close()


def test_frames_the_host_sends_reach_the_device_and_are_acknowledged() -> None:
    dev = _Device()
    host = SlcanBus(dev.bus.channel_info)
    try:
        for i in range(20):
            host.send(can.Message(arbitration_id=0x200 + i, data=bytes(8), is_extended_id=False))
        deadline = time.monotonic() + 5
        while len(dev.received) < 20 and time.monotonic() < deadline:
            host.recv(0.05)  # reads the acks
        while host.stats.acks < 20 + 2 and time.monotonic() < deadline:  # + the C and O of the open
            host.recv(0.05)
    finally:
        host.shutdown()
        dev.close()
    assert [m.arbitration_id for m in dev.received] == [0x200 + i for i in range(20)]
    assert host.stats.acks >= 20
