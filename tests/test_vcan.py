"""SocketCAN on a real kernel: vcan0, with can-utils as the peer (``make test-vcan`` runs these in a VM).

These need a ``vcan0`` interface (``tools/setup_vcan.sh``) and, for the peers, Debian's ``can-utils``;
where either is missing each test skips and says which. ``make test-vcan`` boots a small VM with a
Debian kernel (``tools/vm/run_in_vm.sh``) and runs them there for real. They check the kernel's path,
not timing: the VM is an emulated CPU 20-35x slower than its host, so the emulator runs at the pace the
VM holds and every wait is on something observable (a frame in a log, a state, a count), through the
one slack factor.
"""

from __future__ import annotations

import functools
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
from sdins.filter_service.live import End, LiveResult, run_live, run_replay
from sdins.filter_service.outputs import Outputs
from sdins.filter_service.service import ErectionService
from sdins.protocol.contract import State
from sdins.protocol.receive import FrameClass
from sdins.protocol.secoc import FreshnessVerifier
from sdins.protocol.secoc_keys import write_key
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


def _cansend(frame: str) -> None:
    subprocess.run(["cansend", IFACE, frame], check=True, timeout=wall_s(15))


@needs_can_utils
def test_cansend_starts_a_keyed_service_with_a_signed_frame_and_not_an_unsigned_or_forged_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``sdins control start --dry-run`` prints a frame; ``cansend`` puts it on vcan0. A service with a
    control key, waiting for START (``--wait-start``): the unsigned START and a signed one with one bit of
    its MAC flipped are refused (``auth_failed``, still WAITING); the signed one is obeyed."""
    from sdins.tools.cli import main

    key = write_key(tmp_path / "control.key")
    fv = tmp_path / "tx.fv"

    def dry_run(*extra: str) -> str:  # (in-process: a CLI starts in minutes in the VM)
        assert main(["control", "start", "--dry-run", *extra]) == 0
        return capsys.readouterr().out.strip()

    unsigned = dry_run("--counter", "1")
    signed = dry_run("--key", str(tmp_path / "control.key"), "--freshness", str(fv))
    ident, data = signed.split("#")
    forged = f"{ident}#{data[:-1]}{int(data[-1], 16) ^ 1:X}"  # (the MAC's last bit)
    rx = _reader()
    service = ErectionService(service=ServiceConfig(autostart=False), control_verifier=FreshnessVerifier(key))
    outputs = Outputs(service)
    stop = threading.Event()
    worker = threading.Thread(target=run_live, args=(service, rx, outputs), kwargs={"stop": stop})
    try:
        worker.start()
        for n, frame in enumerate((unsigned, forged), 1):
            _cansend(frame)
            wait_until(lambda n=n: service.control.auth["auth_failed"] == n, f"refusal {n}", timeout_s=60)
            assert service.state is State.WAITING
        _cansend(signed)
        wait_until(lambda: service.control.auth["obeyed"] == 1, "the signed START to be obeyed", timeout_s=60)
        assert service.state is not State.WAITING and service.control.auth["auth_failed"] == 2
    finally:
        stop.set()
        worker.join(wall_s(10))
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
    """The emulator on vcan0 (real-time pace, as far as the VM holds it), two services beside it each
    reading its own socket (the first sends its outputs on the bus, the second hears them), ``cangen``
    noise beside all (counted, harmless); ``candump -L`` records the bus. The two services give the
    same epochs, and the log replayed through a third gives them too, field for field: the same frames
    with the kernel's timestamps (each socket of the interface is given the one stamp; candump writes it
    to the microsecond, and the contract's samples are timed by the IMU, not by their arrival)."""
    log = tmp_path / "vcan0.log"
    dump = _candump(log)
    stop = threading.Event()
    ended: list[End] = []
    services = [ErectionService(), ErectionService()]
    buses: list[can.BusABC] = []
    outputs: list[Outputs] = []
    workers: list[threading.Thread] = []
    try:
        buses += [_reader(), _reader(), open_bus(f"socketcan:{IFACE}")]
        for n, service in enumerate(services):
            rx = buses[n]
            outputs.append(Outputs(service, bus=rx if n == 0 else None, out=tmp_path / f"live{n}.jsonl"))
            run = functools.partial(run_live, service, rx, outputs[n], stop=stop)
            workers.append(threading.Thread(target=lambda run=run: ended.append(run().end)))
            workers[-1].start()
        # cangen's noise beside the run: random 29-bit IDs, lengths and data (the contract's IDs are
        # 11-bit: whatever cangen draws, and it draws without a seed, no frame of it is the contract's)
        noise = subprocess.Popen(["cangen", IFACE, "-e", "-g", "20"])
        try:
            Emulator(load_scenario("baseline"), buses[2], seed=5, speed=1.0).run(8.0)  # (ends with EMU_EndOfStream)
            for w in workers:
                w.join(wall_s(60))
        finally:
            noise.kill()
            noise.wait(wall_s(10))
    finally:
        stop.set()
        for w in workers:
            w.join(wall_s(10))
        for o in outputs:
            o.close()
        for bus in buses:
            bus.shutdown()
        dump.terminate()
        dump.wait(wall_s(10))
    assert ended == [End.END_OF_STREAM] * 2
    for service in services:
        assert service.rx.counts[FrameClass.WRONG_FRAME_TYPE] > 0  # cangen's frames, each counted
    live = _epochs(tmp_path / "live0.jsonl")
    assert len(live) == 8
    assert _epochs(tmp_path / "live1.jsonl") == live
    again = ErectionService()
    replayed = Outputs(again, out=tmp_path / "replay.jsonl")
    run_replay(again, log, replayed)
    replayed.close()
    assert _epochs(tmp_path / "replay.jsonl") == live


def _ip_link(state: str) -> None:
    subprocess.run(["ip", "link", "set", IFACE, state], check=True, timeout=wall_s(15))


def test_vcan0_taken_down_mid_run_is_link_lost_and_reconnect_carries_on(tmp_path: Path) -> None:
    """``ip link set vcan0 down`` mid-run: the service's socket gets ENETDOWN once and would then read
    nothing; it is FAULT ``link_lost`` at once (an event), the reopen is refused while the interface is
    down (``vcan0 is down``) and, once it is up, the service carries on with its state and closes
    epochs again, to the emulator's end of stream (``--reconnect``'s loop, in this process)."""
    rx, tx = _reader(), open_bus(f"socketcan:{IFACE}")
    service = ErectionService()
    outputs = Outputs(service, out=tmp_path / "f.jsonl")
    stop = threading.Event()
    result: list[LiveResult] = []
    opened = [rx]  # (each reopened bus is the caller's to shut down)
    live = functools.partial(run_live, service, rx, outputs, stop=stop, reopen=_reader, on_bus=opened.append)
    worker = threading.Thread(target=lambda: result.append(live()))
    emulator = Emulator(load_scenario("baseline"), tx, seed=7, speed=1.0)
    sender = threading.Thread(target=emulator.run, args=(30.0,))
    try:
        worker.start()
        sender.start()
        wait_until(lambda: outputs.epochs >= 3, "3 epochs before the interface goes down", timeout_s=120)
        _ip_link("down")
        wait_until(lambda: "link_lost" in service.faults, "link_lost", timeout_s=30)
        at_loss = outputs.epochs
        _ip_link("up")
        wait_until(lambda: outputs.epochs >= at_loss + 3, "3 epochs after the interface came back", timeout_s=120)
        sender.join(wall_s(120))
        worker.join(wall_s(60))
    finally:
        _ip_link("up")  # (the next test's interface)
        emulator.stop()
        sender.join(wall_s(10))
        stop.set()
        worker.join(wall_s(10))
        outputs.close()
        for bus in [*opened, tx]:
            bus.shutdown()
    assert result and result[0].end is End.END_OF_STREAM and result[0].reconnects == 1
    assert result[0].link_lost[0].startswith("the interface went down: "), result[0].link_lost
    events = [e["event"] for e in map(json.loads, (tmp_path / "f.jsonl").read_text().splitlines()) if "event" in e]
    assert events.count("link_lost") == 1 and events.count("link_restored") == 1, events
