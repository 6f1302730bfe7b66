"""protocol.record: recording to every format, replay, and cantools decode of a candump log."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest
from timing import wait_until, wall_s

from sdins.protocol.codec import Codec
from sdins.protocol.dbc import dbc_path
from sdins.protocol.e2e import E2ESender
from sdins.protocol.record import record, replay
from sdins.protocol.transport import open_bus

ROOT = Path(__file__).resolve().parents[1]

CODEC = Codec.load()


def _one_of_each() -> list[can.Message]:
    """One frame of every message of the contract, with ordinary values."""
    sender = E2ESender()
    frames = []
    for name, codec in sorted(CODEC.messages.items()):
        values = {s.name: (1 if s.is_integer else 2 * s.scale) for s in codec._payload_signals}
        frames.append(CODEC.encode_frame(name, values, counter=sender.next(codec.frame_id) if codec.e2e else None))
    return frames


def _record_frames(path: Path, frames: list[can.Message], channel: str) -> int:
    rx, tx = open_bus(f"virtual:{channel}"), open_bus(f"virtual:{channel}")
    try:
        for f in frames:  # the virtual bus queues them for rx until it is read
            tx.send(f)
        return record(rx, path, count=len(frames), duration_s=wall_s(20.0))
    finally:
        rx.shutdown()
        tx.shutdown()


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_record_and_replay_every_format(tmp_path: Path, suffix: str) -> None:
    frames = _one_of_each() * 5
    path = tmp_path / f"run{suffix}"
    assert _record_frames(path, frames, f"rec{suffix[1:]}") == len(frames)
    back = list(replay(path))
    assert len(back) == len(frames)
    for a, b in zip(frames, back, strict=True):
        assert a.arbitration_id == b.arbitration_id and bytes(a.data) == bytes(b.data)
    ts = [m.timestamp for m in back]
    assert ts == sorted(ts)


def test_realtime_replay_keeps_the_original_timing(tmp_path: Path) -> None:
    path = tmp_path / "t.log"
    with can.Logger(str(path)) as w:
        for i in range(5):
            w.on_message_received(can.Message(timestamp=100.0 + 0.1 * i, arbitration_id=0x100, data=bytes(8)))
    t0 = time.perf_counter()
    n = sum(1 for _ in replay(path, realtime=True))
    assert n == 5
    took = time.perf_counter() - t0
    assert 0.4 - 0.01 <= took <= wall_s(1.5), took  # 0.4 s of recorded time: never faster, and in time


def test_replay_refuses_bad_paths(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no such recording"):
        list(replay(tmp_path / "none.log"))
    with pytest.raises(ValueError, match=r"expected a \.log, \.asc, \.blf file"):
        list(replay(tmp_path / "x.csv"))


def test_cantools_decode_of_a_recorded_log_prints_every_signal_with_its_unit(tmp_path: Path) -> None:
    path = tmp_path / "candump.log"
    frames = _one_of_each()
    assert _record_frames(path, frames, "rec_cantools") == len(frames)
    proc = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", str(dbc_path())],
        stdin=path.open(),
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    out = proc.stdout
    for codec in CODEC.messages.values():
        block = re.search(rf"{codec.name}\(\n(.*?)\n\)", out, re.S)
        assert block, f"{codec.name} not decoded"
        for s in codec.spec.signals:
            if s.unit:
                assert re.search(rf"\b{s.name}: \S+ {re.escape(s.unit)}\b", block.group(1)), f"{codec.name}.{s.name}"
            else:
                assert re.search(rf"\b{s.name}: \S+", block.group(1)), f"{codec.name}.{s.name}"


def test_record_on_a_link_that_vanishes_keeps_what_came_and_exits_3(tmp_path: Path) -> None:
    from sdins.protocol.pty_slcan import PtySlcanBus

    dev = PtySlcanBus(announce=False)
    out = tmp_path / "r.log"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sdins.tools.cli",
            "record",
            "--bus",
            f"slcan:{dev.channel_info}",
            "--out",
            str(out),
            "--quiet",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert dev.wait_open(30)
        for i in range(100):
            dev.send(can.Message(arbitration_id=0x100, data=i.to_bytes(2, "little"), is_extended_id=False))
        # the recorder has them on disk (a pty drops what is in flight when it closes): its 100 lines
        wait_until(lambda: out.exists() and out.read_text().count("\n") >= 100, "the recorder's 100 frames", 30.0)
        t0 = time.monotonic()
        dev.shutdown(drain_timeout=0)
        _, err = proc.communicate(timeout=30)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 3, err
    assert took < wall_s(2.0), took
    assert "Traceback" not in err and err.count("\n") == 1 and "sdins record: link lost" in err, err
    assert [int.from_bytes(m.data, "little") for m in replay(out)] == list(range(100))


def test_the_pty_device_says_where_it_is(caplog: pytest.LogCaptureFixture) -> None:
    """A warning on its logger: what Python shows on stderr where nothing set logging up (python -m
    can.player -i sdins_pty)."""
    with caplog.at_level("WARNING", logger="sdins.protocol.pty_slcan"):
        bus = can.Bus(interface="sdins_pty")  # as python -m can.player -i sdins_pty opens it
    try:
        assert [r.getMessage() for r in caplog.records] == [f"sdins_pty: SLCAN device on {bus.channel_info}"]
    finally:
        bus.shutdown(drain_timeout=0)
