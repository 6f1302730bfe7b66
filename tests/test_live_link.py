"""The live link across processes: ``sdins filter --bus slcan:PTY`` in its own process, this process the
IMU's adapter (a pty SLCAN device). Line noise of every kind, a link that closes mid-run (reported,
the process ends with status 3, or reconnects with ``--reconnect``), every epoch at the end of a run,
a port with no SLCAN device, no input, Ctrl-C within a second with complete files, ``sdins control``
releasing ``--wait-start``."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

import can
import pytest
from timing import wait_until, wall_s

from sdins.emulator.emulate import Emulator
from sdins.emulator.frames import FrameSource
from sdins.emulator.scenario import load_scenario
from sdins.filter_service.config import ServiceConfig
from sdins.filter_service.live import End, run_live
from sdins.filter_service.outputs import Outputs
from sdins.filter_service.service import ErectionService
from sdins.protocol.codec import Codec
from sdins.protocol.contract import State
from sdins.protocol.pty_slcan import PtySlcanBus
from sdins.protocol.transport import open_bus
from sdins.tools.summary import load_jsonl

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "sdins.tools.cli"]
CODEC = Codec.load()
NOISE = [
    b"\x00\xff\xfe\r",
    b"\x00",
    b"t10G2AB01\r",
    b"t1002AB\r",
    b"t9002AB01\r",
    b"hello world\r",
    b"A" * 400,
    b"\r\r",
    b"\n",
    bytes(range(256)),
]


def _filter(bus: str, tmp: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*CLI, "filter", "--bus", bus, "--out", str(tmp / "f.jsonl"), "--quiet", *extra],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONFAULTHANDLER": "1"},
    )


def _communicate(proc: subprocess.Popen[str], timeout: float) -> tuple[str, str]:
    """``proc.communicate``; a process that hangs is made to print every thread's stack (faulthandler,
    on SIGABRT), and the test fails with it."""
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        _, err = proc.communicate(timeout=10)
        raise AssertionError(f"{proc.args[3:5]} did not end within {timeout} s; its threads:\n{err[-6000:]}") from None


def _messages(source: FrameSource, n_samples: int) -> list[can.Message]:
    return [
        can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False) for f in source.next(n_samples)
    ]


def _end_of_stream(samples: int) -> can.Message:
    return CODEC.encode_frame("EMU_EndOfStream", {"Reason": 0, "Samples": samples}, counter=0)


def test_line_noise_of_every_kind_costs_no_epoch_and_is_counted(tmp_path: Path) -> None:
    dev = PtySlcanBus(announce=False)
    proc = _filter(f"slcan:{dev.channel_info}", tmp_path)
    injected = 0
    try:
        assert dev.wait_open(30), "the filter never opened the channel"
        emu = Emulator(load_scenario("baseline"), dev, seed=3, speed=None)

        def noise(k: int) -> None:  # before every 25th sample's frames: a burst of one kind
            nonlocal injected
            if k % 25 == 0:
                chunk = NOISE[(k // 25) % len(NOISE)]
                dev.write_raw(chunk if chunk.endswith(b"\r") else chunk + b"\r")
                injected += 1

        emu.on_sample = noise
        stats = emu.run(20.0)
        dev.drain(10.0)
        out, err = _communicate(proc, timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        dev.shutdown(drain_timeout=0)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    epochs = load_jsonl(tmp_path / "f.jsonl")
    assert [e["epoch"] for e in epochs] == list(range(1, 21))  # every epoch, the last one too
    assert all(e["imputed"]["lost_samples"] == 0 for e in epochs), "noise cost a sample"
    assert all(e["frames"]["WRONG_CRC"] == 0 for e in epochs)
    link = epochs[-1]["link"]
    assert stats.samples == 2000 and injected == 80
    # each burst is at least one noise line (the \r\r and \n bursts are acknowledgements or nothing)
    assert link["noise_lines"] >= injected - 2 * (80 // len(NOISE) + 1)
    assert "end_of_stream" in out and "2000 samples sent, 2000 processed" in out


def test_a_link_closed_mid_run_is_fault_link_lost_and_the_process_ends_with_status_3(tmp_path: Path) -> None:
    dev = PtySlcanBus(announce=False)
    proc = _filter(f"slcan:{dev.channel_info}", tmp_path)
    try:
        assert dev.wait_open(30)
        source = FrameSource(load_scenario("baseline"), CODEC, seed=5)
        for msg in _messages(source, 500):  # 5 s, then the adapter is unplugged
            dev.send(msg)
        dev.drain(5.0, settle_s=0.3)
        t0 = time.monotonic()
        dev.shutdown(drain_timeout=0)
        out, err = _communicate(proc, timeout=30)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 3, err
    assert took < wall_s(3.0), f"took {took:.1f} s to notice and end"
    lines = [ln for ln in err.splitlines() if "link_lost" in ln]
    assert len(lines) == 1 and lines[0].startswith("[filter] FAULT link_lost: slcan"), err
    events = load_jsonl(tmp_path / "f.jsonl", events=True)
    assert [e["event"] for e in events] == ["link_lost"] and events[0]["faults"] == ["link_lost"]
    epochs = load_jsonl(tmp_path / "f.jsonl")
    assert len(epochs) >= 4 and epochs[-1]["state"] in ("FAULT", "ALIGNING")
    assert "ended: link_lost" in out and "Traceback" not in err


def test_reconnect_keeps_the_state_and_carries_on_when_the_adapter_is_back(tmp_path: Path) -> None:
    link = tmp_path / "ttyIMU"  # a stable name, as udev's /dev/serial/by-id/... is for a real adapter
    dev = PtySlcanBus(announce=False, link=str(link))
    proc = _filter(f"slcan:{link}", tmp_path, "--reconnect")
    source = FrameSource(load_scenario("baseline"), CODEC, seed=6)
    try:
        assert dev.wait_open(30)
        for msg in _messages(source, 1000):  # 10 s
            dev.send(msg)
        dev.drain(5.0, settle_s=0.3)
        dev.shutdown(drain_timeout=0)  # unplugged ...
        source.next(100)  # ... for 1 s of the IMU's, while the filter notices and waits for it
        f = tmp_path / "f.jsonl"
        wait_until(lambda: f.exists() and "link_lost" in f.read_text(), "the filter to see the link lost", 30.0)
        dev = PtySlcanBus(announce=False, link=str(link))  # plugged in again: a new pty behind the same name
        assert dev.wait_open(30), "the filter did not reopen the port"
        for msg in _messages(source, 900):
            dev.send(msg)
        dev.send(_end_of_stream(2000))
        dev.drain(10.0)
        out, err = _communicate(proc, timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        dev.shutdown(drain_timeout=0)
    assert proc.returncode == 0, err
    events = [e["event"] for e in load_jsonl(tmp_path / "f.jsonl", events=True)]
    assert events == ["link_lost", "link_restored"]
    epochs = load_jsonl(tmp_path / "f.jsonl")
    assert [e["epoch"] for e in epochs] == list(range(1, 21))  # the epoch count goes on through the outage
    assert epochs[-1]["state"] in ("ALIGNING", "CONVERGED") and "link_lost" not in epochs[-1]["faults"]
    assert sum(e["imputed"]["lost_samples"] for e in epochs) >= 100  # the second of the outage, imputed
    # the state was kept: sigma of beta is about 31 arcsec after 20 s of erection and about 100 after 10 s
    # (a filter that started again when the link came back)
    assert epochs[-1]["sigma_arcsec"]["beta"] < 50.0
    assert "reopened 1x" in out


def test_every_epoch_arrives_at_the_end_of_a_pty_run(tmp_path: Path) -> None:
    emu = subprocess.Popen(
        [*CLI, "emulate", "--bus", "pty", "--duration", "15", "--speed", "5", "--quiet"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = emu.stdout.readline() if emu.stdout else ""
        assert line.startswith("pty: "), line
        filt = _filter(f"slcan:{line.split()[1]}", tmp_path)
        out, err = _communicate(filt, timeout=60)
        emu.communicate(timeout=30)
    finally:
        if emu.poll() is None:
            emu.kill()
    assert filt.returncode == 0 and emu.returncode == 0, err
    epochs = load_jsonl(tmp_path / "f.jsonl")
    assert [e["epoch"] for e in epochs] == list(range(1, 16))
    assert epochs[-1]["frames"]["OK"] == 1500 * 3 + 150 * 2  # every IMU frame of the run
    assert "1500 samples sent, 1500 processed" in out


def test_a_port_with_no_slcan_device_is_one_line_and_the_terminal_is_given_back(tmp_path: Path) -> None:
    master, slave = os.openpty()  # a shell's terminal, say: pty numbers are reused at once
    path = os.ttyname(slave)
    try:
        attrs = termios.tcgetattr(slave)
        attrs[3] |= termios.ECHO | termios.ICANON
        termios.tcsetattr(slave, termios.TCSANOW, attrs)
        before = termios.tcgetattr(slave)
        proc = subprocess.run(
            [*CLI, "filter", "--bus", f"slcan:{path}"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=30,
            check=False,
        )
        after = termios.tcgetattr(slave)
    finally:
        os.close(master)
        os.close(slave)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "no SLCAN device answers" in proc.stderr, proc.stderr
    assert after == before


def test_no_input_is_reported_before_the_first_epoch(tmp_path: Path) -> None:
    dev = PtySlcanBus(announce=False)
    proc = _filter(f"slcan:{dev.channel_info}", tmp_path)
    try:
        assert dev.wait_open(30)
        f = tmp_path / "f.jsonl"
        wait_until(lambda: f.exists() and bool(load_jsonl(f, events=True)), "the first event line", 10.0)
        events = load_jsonl(f, events=True)
        proc.send_signal(signal.SIGINT)
        _, err = _communicate(proc, timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        dev.shutdown(drain_timeout=0)
    assert events and events[0]["event"] == "stale_input" and events[0]["state"] == "FAULT"
    assert "FAULT stale_input: no IMU sample for 0.5 s since the start" in err
    assert proc.returncode == 130


@pytest.mark.parametrize("command", ["emulate", "filter"])
def test_ctrl_c_ends_within_a_second_with_complete_files(tmp_path: Path, command: str) -> None:
    if command == "emulate":  # a paced run whose producer has filled its queue (it blocked for 5 s)
        args = ["emulate", "--bus", "virtual:cc", "--duration", "600", "--record", str(tmp_path / "r.log"), "--quiet"]
    else:
        args = [
            "filter",
            "--bus",
            "virtual:cc",
            "--out",
            str(tmp_path / "f.jsonl"),
            "--rerun",
            str(tmp_path / "f.rrd"),
            "--quiet",
        ]
    proc = subprocess.Popen(
        [*CLI, *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONFAULTHANDLER": "1"},
    )  # a hang shows its threads
    try:
        if command == "emulate":  # 2 s of frames out (350 a second): its producer's queue (0.8 s) is full
            rec = tmp_path / "r.log"
            wait_until(lambda: rec.exists() and rec.read_text().count("\n") > 700, "2 s of frames", 30.0)
        else:  # running: its first event (no input for 0.5 s) is out
            f = tmp_path / "f.jsonl"
            wait_until(lambda: f.exists() and "stale_input" in f.read_text(), "the stale_input event", 30.0)
        assert proc.poll() is None
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _communicate(proc, timeout=30)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    assert took < wall_s(1.0), f"sdins {command} took {took:.2f} s after Ctrl-C"
    if command == "emulate":
        frames = (tmp_path / "r.log").read_text().splitlines()
        assert len(frames) > 300 and all(ln.count("#") == 1 for ln in frames)  # whole lines only
    else:
        verify = _rrd_verify(tmp_path / "f.rrd")
        assert verify.returncode == 0, verify.stderr


@pytest.mark.slow  # over 8 s: make test-slow (make test stays under its 5 min)
def test_ctrl_c_on_the_demo_leaves_complete_files_for_what_ran(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    # 600 s of pad time (100 s at the demo's 6x): still running when a loaded host's test gets to the
    # signal. Started with SIGINT ignored, as a non-interactive shell starts a background job (a CI
    # runner's `... &`): Python keeps it ignored unless told, and the demo then ran on to its end (status 0)
    proc = subprocess.Popen(
        [*CLI, "demo", "--out", str(out), "--duration", "600"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONFAULTHANDLER": "1"},  # a hang shows its threads
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    try:
        wait_until(lambda: len(_lines(out / "demo.jsonl")) >= 12, "12 epochs of the demo", 60.0)
        assert proc.poll() is None, "the demo ended before it was interrupted"
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        # three processes end and the PNG is drawn: on a host loaded past its cores that took over 30 s
        _, stderr = _communicate(proc, timeout=wall_s(30.0))
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    # both processes stop within a second; the summary and the PNG of what ran take a moment more
    assert took < wall_s(2.5), f"{took:.2f} s"
    rows = load_jsonl(out / "demo.jsonl")
    assert 12 <= len(rows) < 600
    verify = _rrd_verify(out / "demo.rrd")
    assert verify.returncode == 0, verify.stderr
    summary = (out / "summary.md").read_text()
    assert f"interrupted at t = {rows[-1]['t_s']:g} s" in summary
    assert (out / "demo_timelines.png").stat().st_size > 10_000


def _rrd_verify(path: Path) -> subprocess.CompletedProcess[str]:
    """``rerun rrd verify`` (the rerun CLI, no viewer): the file loads and has its footer."""
    rerun = Path(sys.executable).parent / "rerun"
    return subprocess.run(
        [str(rerun), "rrd", "verify", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
        env={**os.environ, "RERUN_ANALYTICS": "0"},
    )


def _lines(path: Path) -> list[str]:
    try:
        return [ln for ln in path.read_text().splitlines() if ln.strip()]
    except OSError:
        return []


def test_sdins_control_start_releases_wait_start() -> None:
    from sdins.tools.cli import main

    rx, tx = open_bus("virtual:ctl"), open_bus("virtual:ctl")
    service = ErectionService(service=ServiceConfig(autostart=False))
    outputs = Outputs(service)
    stop = threading.Event()
    result: list = []  # type: ignore[type-arg]
    worker = threading.Thread(target=lambda: result.append(run_live(service, rx, outputs, stop=stop)))
    source = FrameSource(load_scenario("baseline"), CODEC, seed=2)
    try:
        worker.start()
        held = _messages(source, 300)
        for msg in held:
            tx.send(msg)
        wait_until(lambda: service.rx.total >= len(held), "the service to have read the 3 s held")
        assert outputs.epochs == 0 and service.state is State.WAITING  # read, and held
        assert main(["control", "start", "--bus", "virtual:ctl"]) == 0
        wait_until(lambda: service.state is not State.WAITING, "START to be obeyed")
        for msg in _messages(source, 300):
            tx.send(msg)
        tx.send(_end_of_stream(600))
        worker.join(10)
    finally:
        stop.set()
        worker.join(5)
        rx.shutdown()
        tx.shutdown()
    assert result and result[0].end is End.END_OF_STREAM
    assert outputs.epochs == 3 and service.state is State.ALIGNING  # the 3 s after START
    assert service.control.rejected_total == 0


def test_frames_are_handled_on_the_notifiers_thread_and_a_service_error_is_raised_not_counted() -> None:
    # the service works on the thread that read the frame (no hop to wake another thread), under the
    # listener's lock; an exception of the service's own ends the run with it (not a reader error)
    rx, tx = open_bus("virtual:inline"), open_bus("virtual:inline")
    service = ErectionService()
    outputs = Outputs(service)
    threads: set[str] = set()
    original = service.handle

    def handle(msg: can.Message) -> list:  # type: ignore[type-arg]
        threads.add(threading.current_thread().name)
        if service.rx.total == 250:
            raise RuntimeError("the service's own bug")
        return original(msg)

    service.handle = handle  # type: ignore[method-assign]
    stop = threading.Event()
    raised: list[BaseException] = []

    def run() -> None:
        try:
            run_live(service, rx, outputs, stop=stop)
        except RuntimeError as exc:
            raised.append(exc)

    worker = threading.Thread(target=run, name="caller")
    source = FrameSource(load_scenario("baseline"), CODEC, seed=2)
    try:
        worker.start()
        for msg in _messages(source, 100):
            tx.send(msg)
        worker.join(10)
    finally:
        stop.set()
        worker.join(5)
        rx.shutdown()
        tx.shutdown()
    assert [str(e) for e in raised] == ["the service's own bug"]
    assert threads and "caller" not in threads, threads  # python-can's Notifier thread, not the caller
    assert service.rx.total == 250  # nothing handled after it


def test_control_dry_run_prints_the_frame_for_cansend() -> None:
    proc = subprocess.run(
        [*CLI, "control", "reset", "--dry-run", "--counter", "1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
        check=True,
    )
    ident, data = proc.stdout.strip().split("#")
    msg = can.Message(arbitration_id=int(ident, 16), data=bytes.fromhex(data), is_extended_id=False)
    service = ErectionService()  # running, WAITING for its first sample
    service.handle(msg)
    assert service.control.frames == 1 and service.control.rejected_total == 0
    assert service.state is State.ALIGNING  # RESET obeyed: the filter back to its prior, aligning


def test_a_socketcan_interface_going_down_is_a_lost_link_at_once_not_a_reader_error() -> None:
    """``ip link set vcan0 down``: the kernel reports ENETDOWN once on each socket bound to it (python-can
    raises it as ``CanOperationError`` with the errno), and the socket then reads nothing, so the reader
    never fails for a second: the listener takes that errno as the link's end at once. Any other error
    is counted and read past (tests/test_vcan.py does it on a real kernel)."""
    import errno

    from sdins.filter_service.live_listeners import ServiceListener

    listener = ServiceListener()
    listener.on_error(can.CanOperationError("Failed to receive: Input/output error", errno.EIO))
    assert listener.errors == 1 and listener.link_lost is None
    listener.on_error(can.CanOperationError("Error receiving: Network is down", errno.ENETDOWN))
    assert listener.errors == 1  # (not a reader error)
    assert listener.link_lost == "the interface went down: Error receiving: Network is down [Error Code 100]"
