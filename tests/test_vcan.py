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
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import can
import pytest
from timing import wait_until, wall_s

from sdins.emulator.emulate import Emulator
from sdins.emulator.scenario import load_scenario
from sdins.filter_service.config import ServiceConfig
from sdins.filter_service.live import End, LiveResult, run_live, run_replay
from sdins.filter_service.live_bus import as_socketcan_gave, open_service_bus, receive_filters
from sdins.filter_service.outputs import Outputs
from sdins.filter_service.service import ErectionService
from sdins.protocol.can_errors import BusErrors
from sdins.protocol.contract import State
from sdins.protocol.control import CONTROL_ID
from sdins.protocol.receive import FrameClass
from sdins.protocol.record import replay
from sdins.protocol.secoc import FreshnessVerifier
from sdins.protocol.secoc_keys import write_key
from sdins.protocol.transport import (
    RECEIVE_BUFFER_BYTES,
    kernel_drops,
    open_bus,
    parse_bus_spec,
    receive_buffer,
    set_receive_buffer,
)

IFACE = "vcan0"
SPEC = parse_bus_spec(f"socketcan:{IFACE}")


def _reader(service: ErectionService | None = None) -> can.BusABC:
    """vcan0 opened as the service opens it (:func:`open_service_bus`: its receive filters in the kernel,
    an 8 MiB receive buffer, past rmem_max as root): for ``service``, or a plain service's IDs."""
    return open_service_bus(SPEC, service if service is not None else ErectionService())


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
    service = ErectionService(service=ServiceConfig(autostart=False), control_verifier=FreshnessVerifier(key))
    rx = _reader(service)  # (its filters pass ERECT_ControlSecured: the keyed control's ID)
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
    proc = subprocess.Popen(["stdbuf", "-oL", "candump", "-L", "-r", str(RECEIVE_BUFFER_BYTES), IFACE], stdout=out)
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


NOISE_ID = 0x7F0  # an 11-bit ID the contract has not (receive_filters' test says which it has)


def _noise_in(log: Path) -> dict[str, int]:
    """cangen's frames in a candump log: 29-bit IDs, and :data:`NOISE_ID`'s."""
    ids = [line.split()[2].split("#")[0] for line in log.read_text().splitlines() if line.strip()]
    return {"29-bit": sum(len(i) == 8 for i in ids), "11-bit": sum(i == f"{NOISE_ID:03X}" for i in ids)}


KEPT = ("epoch", "t_s", "sample_index", "state", "est_arcsec", "sigma_arcsec", "nis")  # (not the link's stats)


def _rows(path: Path) -> list[dict[str, Any]]:
    """The epochs of a JSON-lines file (not its events), whole."""
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    return [e for e in lines if "epoch" in e and "event" not in e]


def _epochs(path: Path) -> list[dict[str, object]]:
    """The epochs of a JSON-lines file, the filter's own fields."""
    return [{k: e.get(k) for k in KEPT} for e in _rows(path)]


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
        buses += [_reader(services[0]), _reader(services[1]), open_bus(f"socketcan:{IFACE}")]
        for n, service in enumerate(services):
            rx = buses[n]
            outputs.append(Outputs(service, bus=rx if n == 0 else None, out=tmp_path / f"live{n}.jsonl"))
            run = functools.partial(run_live, service, rx, outputs[n], stop=stop)
            workers.append(threading.Thread(target=lambda run=run: ended.append(run().end)))
            workers[-1].start()
        # cangen's noise beside the run: random 29-bit IDs, and an 11-bit ID the contract has not, with
        # random lengths and data (cangen draws without a seed: no draw of these can be the contract's)
        noise = [subprocess.Popen(["cangen", IFACE, *how, "-g", "20"]) for how in (["-e"], ["-I", f"{NOISE_ID:X}"])]
        try:
            Emulator(load_scenario("baseline"), buses[2], seed=5, speed=1.0).run(8.0)  # (ends with EMU_EndOfStream)
            for w in workers:
                w.join(wall_s(60))
        finally:
            for proc in noise:
                proc.kill()
                proc.wait(wall_s(10))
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
    noise_frames = _noise_in(log)
    assert noise_frames["29-bit"] > 20 and noise_frames["11-bit"] > 20, noise_frames  # on the bus, counted there
    for service in services:  # and none reached Python: the kernel filtered them at each service's socket
        assert service.rx.counts[FrameClass.WRONG_FRAME_TYPE] == 0 and service.rx.counts[FrameClass.UNKNOWN_ID] == 0
    live = _epochs(tmp_path / "live0.jsonl")
    assert len(live) == 8
    assert _epochs(tmp_path / "live1.jsonl") == live
    again = ErectionService()
    replayed = Outputs(again, out=tmp_path / "replay.jsonl")
    run_replay(again, as_socketcan_gave(replay(log), again), replayed)  # (sdins filter --replay --as-socketcan)
    replayed.close()
    assert _epochs(tmp_path / "replay.jsonl") == live


def _ip_link(state: str) -> None:
    subprocess.run(["ip", "link", "set", IFACE, state], check=True, timeout=wall_s(15))


def test_vcan0_taken_down_mid_run_is_link_lost_and_reconnect_carries_on(tmp_path: Path) -> None:
    """``ip link set vcan0 down`` mid-run: the service's socket gets ENETDOWN once and would then read
    nothing; it is FAULT ``link_lost`` at once (an event), the emulator's sends are refused (counted
    once each has been retried for a second), the reopen is refused while the interface is
    down (``vcan0 is down``) and, once it is up, the service carries on with its state and closes
    epochs again, to the emulator's end of stream (``--reconnect``'s loop, in this process)."""
    service = ErectionService()
    rx, tx = _reader(service), open_bus(f"socketcan:{IFACE}")
    outputs = Outputs(service, out=tmp_path / "f.jsonl")
    stop = threading.Event()
    result: list[LiveResult] = []
    opened = [rx]  # (each reopened bus is the caller's to shut down)
    reopen = functools.partial(_reader, service)  # (as sdins filter --reconnect reopens it)
    live = functools.partial(run_live, service, rx, outputs, stop=stop, reopen=reopen, on_bus=opened.append)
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
        # the kernel refuses a send on a down interface (ENETDOWN); the emulator retries each refused
        # frame for SEND_RETRY_S (1 s) before it counts it failed, so the interface stays down past that
        wait_until(lambda: emulator.stats.send_failed > 0, "a send refused while vcan0 is down", timeout_s=30)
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


@needs_can_utils
def test_only_the_services_ids_reach_python_into_a_buffer_whose_drops_are_counted() -> None:
    """The service's socket (:func:`open_service_bus`): ``cangen`` noise on IDs it does not read never
    reaches Python (the kernel's receive filters), its own IDs and error frames do; its receive buffer
    is the 8 MiB asked for (16 MiB as the kernel counts it); a socket left with the smallest buffer
    while 2000 frames come drops some, and the kernel's count of them plus those read is 2000."""
    service = ErectionService()
    bus = _reader(service)
    small = _reader(service)
    try:
        assert (receive_buffer(bus) or 0) >= RECEIVE_BUFFER_BYTES, receive_buffer(bus)
        assert bus.filters == receive_filters(service)
        granted = set_receive_buffer(small, 1)  # (the kernel's floor: a few frames)
        assert granted is not None and granted < 16 * 1024, granted
        for how in (["-e"], ["-I", f"{NOISE_ID:X}"]):  # noise the filters stop, 200 frames each
            subprocess.run(["cangen", IFACE, *how, "-n", "200", "-g", "0"], check=True, timeout=wall_s(30))
        control = f"{CONTROL_ID:03X}"
        subprocess.run(  # 2000 frames on an ID the service reads (the control ID: nobody obeys them here)
            ["cangen", IFACE, "-I", control, "-L", "8", "-D", "i", "-n", "2000", "-g", "0"],
            check=True,
            timeout=wall_s(60),
        )
        _cansend("20000040#0000000000000000")  # an error frame: bus-off
        _cansend(f"{control}#FF")  # the end, in order
        got: list[can.Message] = []
        while not (got and got[-1].data == b"\xff"):
            msg = bus.recv(wall_s(30))
            assert msg is not None, f"the end frame did not come ({len(got)} frames)"
            got.append(msg)
        assert {(m.arbitration_id, m.is_extended_id, m.is_error_frame) for m in got} == {
            (CONTROL_ID, False, False),
            (0x040, False, True),
        }  # (the noise: none of it)
        assert len(got) == 2002 and kernel_drops(bus) == 0
        errors = BusErrors()
        assert [errors.count(m) for m in got if m.is_error_frame] == [("bus_off",)]
        read = 0
        while small.recv(0.0) is not None:
            read += 1
        drops = kernel_drops(small)
        assert drops is not None and drops > 0 and read + drops == 2002, (read, drops)
    finally:
        bus.shutdown()
        small.shutdown()


DEMO_ARGS = ("--seed", "3", "--duration", "50", "--speed", "0.5")  # a pace the VM holds: 50 s of pad in 100 s
PTY_DEMO = "SDINS_VCAN_PTY_DEMO"  # a folder with the same demo's run over the pty (make test-vcan: on the host)
DEMO_KEPT = ("epoch", "t_s", "sample_index", "state")  # equal; the estimates and sigmas within ...
DEMO_FLOATS = ("est_arcsec", "sigma_arcsec")
DEMO_TOL_ARCSEC = 1e-6  # ... this: the VM's CPU is qemu's (-cpu max), the host's another; numpy's and
# numba's kernels may round in another order there (1e-16 relative a step), and that is all that may differ


def _demo(bus: str, out: Path) -> list[dict[str, Any]]:
    """``.venv/bin/sdins demo --bus BUS`` and :data:`DEMO_ARGS`, as the README gives it; its epochs."""
    proc = subprocess.run(
        [str(Path(sys.executable).with_name("sdins")), "demo", "--bus", bus, *DEMO_ARGS, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=wall_s(40),  # (100 s of pad time, two Python starts: 5-8 min in the VM at slack 30)
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return _rows(out / "demo.jsonl")


def test_the_readmes_demo_on_vcan0_converges_with_the_errors_it_has_over_the_pty(tmp_path: Path) -> None:
    """``tools/setup_vcan.sh`` then ``sdins demo --bus socketcan:vcan0``: the service and the emulator in
    their own processes on the kernel's bus (started at once, the emulator held until the service
    listens), at a speed the VM holds. It reaches CONVERGED, the kernel dropped nothing, and its epochs
    are the pty run's of the same seed and speed (``make test-vcan`` runs that one on the host beside the
    VM; here without it): the same frames give the same filter, bit for bit in the JSON's digits."""
    reference = os.environ.get(PTY_DEMO)
    pty = _demo("pty", tmp_path / "pty") if reference is None else _epochs_of(Path(reference) / "demo.jsonl")
    vcan = _demo(f"socketcan:{IFACE}", tmp_path / "vcan")
    assert len(vcan) == 50 and vcan[-1]["state"] == "CONVERGED", vcan[-1]
    assert {e["link"]["kernel_drops"] for e in vcan} == {0}
    assert [{k: e[k] for k in DEMO_KEPT} for e in vcan] == [{k: e[k] for k in DEMO_KEPT} for e in pty]
    worst = max(
        abs(float(a[k][axis]) - float(b[k][axis]))
        for a, b in zip(vcan, pty, strict=True)
        for k in DEMO_FLOATS
        for axis in ("alpha", "beta", "gamma")
    )
    assert worst <= DEMO_TOL_ARCSEC, worst


def _epochs_of(path: Path) -> list[dict[str, Any]]:
    """The epochs of the host's pty run, once its status file says it ended (0: it passed)."""
    status = path.with_name("status")
    wait_until(status.exists, f"the host's pty demo ({status}: tools/vm/test_vcan.sh runs it)", timeout_s=20)
    assert status.read_text().strip() == "0", (path.with_name("run.log").read_text()[-2000:], status.read_text())
    return _rows(path)


if __name__ == "__main__":  # tools/vm/test_vcan.sh: the pty run of the demo test, on the host (python test_vcan.py DIR)
    _demo("pty", Path(sys.argv[1]))


def _lines(stream: object, into: list[str]) -> threading.Thread:
    """A thread that keeps a process's text stream's lines in ``into``, as they come."""

    def read() -> None:
        for line in stream:  # type: ignore[attr-defined]
            into.append(line)

    thread = threading.Thread(target=read, daemon=True)
    thread.start()
    return thread


@needs_can_utils
def test_docs_three_terminals_on_vcan0_as_written_and_reconnect_rides_the_interface_down(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """docs/vcan.md's three terminals, as written: ``sdins filter --bus socketcan:vcan0 --wait-start
    --reconnect --out run.jsonl`` and ``sdins emulate --bus socketcan:vcan0 --duration 60`` in their own
    processes, started at once (the bus is shared: no taps), then ``sdins control start --bus
    socketcan:vcan0`` once the service says it listens (through the CLI's ``main`` here: a third Python
    start is minutes in the VM). The service obeys it and runs; ``ip link set vcan0 down`` after 5
    epochs is FAULT ``link_lost``, and ``--reconnect`` carries on once it is up, to the emulator's end of
    stream (status 0, one reopen)."""
    from sdins.tools.cli import main

    sdins = str(Path(sys.executable).with_name("sdins"))
    terminals = {
        "filter": [sdins, "filter", "--bus", f"socketcan:{IFACE}", "--wait-start", "--reconnect", "--out", "run.jsonl"],
        "emulate": [sdins, "emulate", "--bus", f"socketcan:{IFACE}", "--duration", "60"],
    }
    procs = {
        name: subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for name, cmd in terminals.items()
    }
    err: list[str] = []
    out: list[str] = []
    readers = [_lines(procs["filter"].stderr, err), _lines(procs["filter"].stdout, out)]
    run = tmp_path / "run.jsonl"

    def epochs() -> int:
        return len(_epochs(run)) if run.exists() else 0

    try:
        wait_until(lambda: any(x.startswith("[filter] listening on") for x in err), "the service's LISTENING", 20)
        assert main(["control", "start", "--bus", f"socketcan:{IFACE}"]) == 0  # terminal 3
        wait_until(lambda: epochs() >= 5, "5 epochs after START", timeout_s=20)
        _ip_link("down")
        wait_until(lambda: any("link_lost" in x for x in err), "the service's link_lost line", timeout_s=10)
        _ip_link("up")
        status = procs["filter"].wait(wall_s(20))
        emulated = procs["emulate"].wait(wall_s(10))
    finally:
        _ip_link("up")
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
            proc.wait(wall_s(5))
        for r in readers:
            r.join(wall_s(5))
    capsys.readouterr()
    text = "".join(err) + "".join(out)
    assert status == 0 and emulated == 0, text[-3000:]
    summary = "".join(out).strip().splitlines()[-1]
    assert "ended: end_of_stream" in summary and "link lost 1x (the interface went down" in summary, summary
    assert "reopened 1x" in summary and "kernel drops 0" in summary, summary
    events = [e["event"] for e in map(json.loads, run.read_text().splitlines()) if "event" in e]
    assert events.count("link_lost") == 1 and events.count("link_restored") == 1, events
    assert epochs() > 10  # epochs before the interface went down and after it came back
