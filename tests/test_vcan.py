"""SocketCAN on a real kernel: vcan0, with can-utils as the peer (``make test-vcan`` runs these in a VM).

These need a ``vcan0`` interface (``tools/setup_vcan.sh``) and, for the peers, Debian's ``can-utils``;
where either is missing each test skips and says which. ``make test-vcan`` boots a small VM with a
Debian kernel (``tools/vm/run_in_vm.sh``) and runs them there for real. They check the kernel's path,
not timing: the VM is an emulated CPU 20-35x slower than its host, so the emulator runs at the pace the
VM holds and every wait is on something observable (a frame in a log, a state, a count), through the
one slack factor.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest
from timing import wait_until, wall_s

from sdins.emulator.emulate import Emulator
from sdins.emulator.scenario import load_scenario
from sdins.filter_service.config import ServiceConfig
from sdins.filter_service.live import End, run_live, run_replay
from sdins.filter_service.outputs import Outputs
from sdins.filter_service.service import ErectionService
from sdins.protocol.contract import State
from sdins.protocol.receive import FrameClass
from sdins.protocol.transport import open_bus

IFACE = "vcan0"
SO_RCVBUFFORCE = 33  # Linux's (asm-generic/socket.h; Python's socket module does not name it)
RCVBUF = 8 << 20  # bytes: a reader's socket buffer (the kernel's default, 208 KiB, overflows in the VM)


def _reader() -> can.BusABC:
    """vcan0 opened to read, with a socket buffer of :data:`RCVBUF` (SO_RCVBUFFORCE: root, past rmem_max)."""
    bus = open_bus(f"socketcan:{IFACE}")
    try:
        bus.socket.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, RCVBUF)  # type: ignore[attr-defined]
    except BaseException:
        bus.shutdown()
        raise
    return bus


def _no_vcan() -> str | None:
    if not sys.platform.startswith("linux"):
        return "SocketCAN needs Linux"
    if not os.path.exists(f"/sys/class/net/{IFACE}"):
        return f"no {IFACE} here (tools/setup_vcan.sh where the kernel has CAN; make test-vcan runs these in a VM)"
    return None


NO_VCAN = _no_vcan()
NO_CAN_UTILS = None if shutil.which("cansend") and shutil.which("candump") else "can-utils is not installed"
pytestmark = [pytest.mark.vcan, pytest.mark.skipif(NO_VCAN is not None, reason=f"vcan: {NO_VCAN}")]
needs_can_utils = pytest.mark.skipif(NO_CAN_UTILS is not None, reason=f"vcan: {NO_CAN_UTILS}")


def test_socketcan_vcan0_round_trip() -> None:
    a, b = open_bus(f"socketcan:{IFACE}"), open_bus(f"socketcan:{IFACE}")
    try:
        a.send(can.Message(arbitration_id=0x100, data=b"\x01", is_extended_id=False))
        got = b.recv(10.0)
        assert got is not None and got.arbitration_id == 0x100 and got.data == b"\x01"
    finally:
        a.shutdown()
        b.shutdown()


@needs_can_utils
def test_a_frame_from_cansend_arrives_with_the_kernels_timestamp() -> None:
    """The arrival time a socketcan frame carries is the kernel's (SO_TIMESTAMPNS, the wall clock at the
    kernel's receive), not Python's: it lies inside the send's wall-clock bracket, and the second of two
    frames sent by one ``cansend`` call each is not before the first."""
    bus = open_bus(f"socketcan:{IFACE}")
    try:
        stamps = []
        for n in range(2):
            before = time.time()
            subprocess.run(["cansend", IFACE, f"12{n}#DEADBEEF"], check=True, timeout=60)
            after = time.time()
            msg = bus.recv(30.0)
            assert msg is not None and msg.arbitration_id == 0x120 + n and msg.data == bytes.fromhex("DEADBEEF")
            assert before <= msg.timestamp <= after, (before, msg.timestamp, after)
            stamps.append(msg.timestamp)
        assert stamps[1] >= stamps[0]
    finally:
        bus.shutdown()


@needs_can_utils
def test_cansend_of_a_dry_run_start_frame_starts_a_waiting_service(capsys: pytest.CaptureFixture[str]) -> None:
    """``sdins control start --dry-run`` prints the frame; ``cansend`` puts it on vcan0; the service
    run with ``--wait-start`` (autostart off) leaves WAITING for it."""
    from sdins.tools.cli import main

    assert (
        main(["control", "start", "--dry-run", "--counter", "1"]) == 0
    )  # (in this process: a CLI's start is minutes here)
    frame = capsys.readouterr().out.strip()
    rx = open_bus(f"socketcan:{IFACE}")
    service = ErectionService(service=ServiceConfig(autostart=False))
    outputs = Outputs(service)
    stop = threading.Event()
    worker = threading.Thread(target=run_live, args=(service, rx, outputs), kwargs={"stop": stop})
    try:
        worker.start()
        assert service.state is State.WAITING
        subprocess.run(["cansend", IFACE, frame], check=True, timeout=60)
        wait_until(lambda: service.control.frames == 1, "the START frame to be read", timeout_s=60)
        assert service.control.rejected_total == 0
        assert service.state is not State.WAITING
    finally:
        stop.set()
        worker.join(60)
        rx.shutdown()


def _candump(log: Path) -> subprocess.Popen[bytes]:
    """``candump -L vcan0 > log`` (line-buffered, an 8 MiB receive buffer: the VM's CPU is slow), running
    once a probe frame it was sent is in the log."""
    out = log.open("wb")
    proc = subprocess.Popen(["stdbuf", "-oL", "candump", "-L", "-r", str(RCVBUF), IFACE], stdout=out)
    out.close()
    probe = open_bus(f"socketcan:{IFACE}")
    deadline = time.monotonic() + wall_s(20)
    try:  # (candump says nothing when it listens: a frame it logged does)
        while b"7FF#" not in log.read_bytes():
            if proc.poll() is not None or time.monotonic() > deadline:
                proc.kill()
                raise AssertionError(f"candump logged no probe frame in {wall_s(20):.0f} s (status {proc.poll()})")
            probe.send(can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False))
            time.sleep(0.2)  # (the probes' pace: one sent before candump listened is not logged)
    finally:
        probe.shutdown()
    return proc


KEPT = ("epoch", "t_s", "sample_index", "state", "est_arcsec", "sigma_arcsec", "nis")  # (not the link's stats)


def _epochs(path: Path) -> list[dict[str, object]]:
    """The epochs of a JSON-lines file, the filter's own fields."""
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    return [{k: e.get(k) for k in KEPT} for e in lines if "epoch" in e and "event" not in e]


@needs_can_utils
def test_candump_of_a_live_run_on_vcan0_replays_to_the_live_json(tmp_path: Path) -> None:
    """The emulator on vcan0 (real-time pace, as far as the VM holds it), the service beside it reading
    its socket, ``cangen`` noise beside both (counted, harmless); ``candump -L`` records the bus. That
    log replayed through the service gives the live run's epochs, field for field: the same frames with
    the kernel's timestamps (each socket of the interface is given the one stamp; candump writes it to
    the microsecond, and the contract's samples are timed by the IMU, not by their arrival)."""
    log = tmp_path / "vcan0.log"
    dump = _candump(log)
    stop = threading.Event()
    ended: list[End] = []
    try:
        rx, tx = _reader(), open_bus(f"socketcan:{IFACE}")
        try:
            service = ErectionService()
            outputs = Outputs(service, bus=rx, out=tmp_path / "live.jsonl")
            worker = threading.Thread(target=lambda: ended.append(run_live(service, rx, outputs, stop=stop).end))
            worker.start()
            # cangen's noise beside the run: random 29-bit IDs, lengths and data (the contract's IDs are
            # 11-bit: whatever cangen draws, and it draws without a seed, no frame of it is the contract's)
            noise = subprocess.Popen(["cangen", IFACE, "-e", "-g", "20"])
            try:
                Emulator(load_scenario("baseline"), tx, seed=5, speed=1.0).run(8.0)  # (ends with EMU_EndOfStream)
                worker.join(wall_s(60))
            finally:
                noise.kill()
                noise.wait(wall_s(10))
                stop.set()
                worker.join(wall_s(10))
                outputs.close()
        finally:
            rx.shutdown()
            tx.shutdown()
    finally:
        dump.terminate()
        dump.wait(wall_s(10))
    assert ended == [End.END_OF_STREAM]
    assert service.rx.counts[FrameClass.WRONG_FRAME_TYPE] > 0  # cangen's frames, each counted
    live = _epochs(tmp_path / "live.jsonl")
    assert len(live) == 8
    again = ErectionService()
    replayed = Outputs(again, out=tmp_path / "replay.jsonl")
    run_replay(again, log, replayed)
    replayed.close()
    assert _epochs(tmp_path / "replay.jsonl") == live
