"""emulator.emulate: faults on the wire exactly as configured (counted from a recording), pacing,
clean shutdown, and the CLI's handling of bad input."""

from __future__ import annotations

import itertools
import signal
import subprocess
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from timing import wait_until, wall_s

from sdins.emulator.emulate import Emulator
from sdins.emulator.scenario import Faults, Stuck, Window, load_scenario
from sdins.protocol.codec import Codec
from sdins.protocol.receive import FrameClass, ReceiveClassifier
from sdins.protocol.record import record, replay
from sdins.protocol.transport import open_bus

ROOT = Path(__file__).resolve().parents[1]
CODEC = Codec.load()
IDS = {
    n: CODEC[n].frame_id
    for n in ("IMU_Status", "IMU_DeltaVelocity", "IMU_DeltaAngle", "IMU_VelocityAccum", "IMU_AngleAccum")
}
N_SAMPLES = 2000  # 20 s at 100 Hz
IMU_FRAMES = 3 * N_SAMPLES + 2 * N_SAMPLES // 10  # three per sample, and the two sums every 10 samples


def _run_recorded(tmp_path: Path, faults: Faults, channel: str) -> tuple[list, Emulator]:  # type: ignore[type-arg]
    """Emulate 20 s of the baseline, fast, with the given faults; return the frames a second bus recorded."""
    sc = load_scenario("baseline").replace(faults=faults)
    tx, rx = open_bus(f"virtual:{channel}"), open_bus(f"virtual:{channel}")
    path = tmp_path / "wire.log"
    try:
        emu = Emulator(sc, tx, seed=9, speed=None)
        emu.run(N_SAMPLES * sc.period_s)  # the virtual bus queues every frame for rx, unread until now
        n = record(rx, path, count=emu.stats.frames_sent, duration_s=wall_s(10.0))  # then all of them
    finally:
        tx.shutdown()
        rx.shutdown()
    assert n == emu.stats.frames_sent, (n, emu.stats.frames_sent)
    return list(replay(path)), emu


def _imu(frames: list) -> list:  # type: ignore[type-arg]
    return [f for f in frames if f.arbitration_id in IDS.values()]


TRUTH_IDS = {CODEC[n].frame_id for n in ("EMU_Truth", "EMU_TruthAzimuth", "EMU_TruthDrift")}


def _truth(frames: list) -> list:  # type: ignore[type-arg]
    return [f for f in frames if f.arbitration_id in TRUTH_IDS]


def test_no_faults_every_frame_arrives(tmp_path: Path) -> None:
    frames, emu = _run_recorded(tmp_path, Faults(), "emu_clean")
    imu = _imu(frames)
    assert len(imu) == IMU_FRAMES
    assert len(frames) - len(imu) == 3 * N_SAMPLES // 10 + 1  # truth at 10 Hz, three frames; the end of stream
    eos = CODEC["EMU_EndOfStream"]
    assert frames[-1].arbitration_id == eos.frame_id  # last: everything else was sent before it
    assert eos.decode(bytes(frames[-1].data))["Samples"] == N_SAMPLES
    assert eos.decode(bytes(frames[-1].data))["Reason"] == 0  # complete
    rx = ReceiveClassifier(CODEC)
    for f in frames:
        rx.classify(f)
    assert rx.counts[FrameClass.OK] == IMU_FRAMES + 1 and rx.rejected == 0
    assert emu.stats.frames_sent == len(frames)


def test_random_drop(tmp_path: Path) -> None:
    frames, emu = _run_recorded(tmp_path, Faults(drop_rate=0.1), "emu_drop")
    lost = IMU_FRAMES - len(_imu(frames))
    assert lost == emu.stats.faults.dropped
    assert abs(lost - 640) < 4 * (6400 * 0.1 * 0.9) ** 0.5  # binomial(6400, 0.1), four sigma


def test_burst_loses_exactly_the_window(tmp_path: Path) -> None:
    frames, _ = _run_recorded(tmp_path, Faults(burst=(Window(at_s=5.0, duration_s=0.5),)), "emu_burst")
    idx = [CODEC["IMU_Status"].decode(f.data)["SampleIndex"] for f in frames if f.arbitration_id == IDS["IMU_Status"]]
    missing = sorted(set(range(N_SAMPLES)) - set(idx))
    assert missing == list(range(500, 550))
    assert len(_imu(frames)) == IMU_FRAMES - 3 * 50 - 2 * 5  # and the sums of samples 509 .. 549


def test_silence_keeps_the_truth_and_loses_the_imu(tmp_path: Path) -> None:
    frames, _ = _run_recorded(tmp_path, Faults(silence=(Window(at_s=5.0, duration_s=3.0),)), "emu_silence")
    assert len(_imu(frames)) == IMU_FRAMES - 3 * 300 - 2 * 30
    assert len(_truth(frames)) == 3 * N_SAMPLES // 10  # the truth goes on


def test_duplicates(tmp_path: Path) -> None:
    frames, emu = _run_recorded(tmp_path, Faults(duplicate_rate=0.05), "emu_dup")
    rx = ReceiveClassifier(CODEC)
    for f in frames:
        rx.classify(f)
    log = emu.stats.faults
    assert len(_imu(frames)) == IMU_FRAMES + log.duplicated
    assert rx.counts[FrameClass.REPEATED] == log.duplicated
    assert abs(log.duplicated - 320) < 4 * (6400 * 0.05 * 0.95) ** 0.5


def test_bad_crc(tmp_path: Path) -> None:
    frames, emu = _run_recorded(tmp_path, Faults(bad_crc_rate=0.05), "emu_crc")
    rx = ReceiveClassifier(CODEC)
    for f in frames:
        rx.classify(f)
    log = emu.stats.faults
    assert rx.counts[FrameClass.WRONG_CRC] == log.bad_crc
    assert rx.counts[FrameClass.OK] + rx.counts[FrameClass.OK_SOME_LOST] == IMU_FRAMES - log.bad_crc + 1  # + the end
    assert abs(log.bad_crc - 320) < 4 * (6400 * 0.05 * 0.95) ** 0.5


def test_reorder_swaps_adjacent_frames(tmp_path: Path) -> None:
    frames, emu = _run_recorded(tmp_path, Faults(reorder_rate=0.05), "emu_reorder")
    order = {
        IDS["IMU_VelocityAccum"]: -2,
        IDS["IMU_AngleAccum"]: -1,
        IDS["IMU_Status"]: 0,
        IDS["IMU_DeltaVelocity"]: 1,
        IDS["IMU_DeltaAngle"]: 2,
    }
    keys, k_run = [], 0
    for f in _imu(frames):
        v = CODEC.by_id[f.arbitration_id].decode(f.data)
        tag = int(v.get("SampleIndex", v.get("SampleTag"))) % 16
        k = k_run + ((tag - k_run + 8) % 16) - 8  # the sample with this tag nearest the running one
        k_run = max(k_run, k)
        keys.append((k, order[f.arbitration_id]))
    # the swaps are disjoint adjacent transpositions of the (sample, Status < DV < DTH) order: each is
    # exactly one descent
    descents = sum(1 for a, b in itertools.pairwise(keys) if b < a)
    assert len(_imu(frames)) == IMU_FRAMES
    assert descents == emu.stats.faults.reordered
    assert abs(descents - 0.05 * 6400 / (1 + 0.05)) < 60  # about r per frame, minus the frames used


def test_stuck_axis(tmp_path: Path) -> None:
    frames, emu = _run_recorded(tmp_path, Faults(stuck=(Stuck(axis="DV_Z", at_s=5.0, duration_s=2.0),)), "emu_stuck")
    dv = [CODEC["IMU_DeltaVelocity"].decode(f.data) for f in frames if f.arbitration_id == IDS["IMU_DeltaVelocity"]]
    z = [round(v["DV_Z"] / 0.02) for v in dv]
    assert len(set(z[500:700])) == 1
    assert len(set(z[300:500])) > 1 and len(set(z[700:900])) > 1  # the sway moves it outside the window
    assert emu.stats.faults.stuck_samples == 200


def test_restart_resets_sample_index_and_counters(tmp_path: Path) -> None:
    frames, emu = _run_recorded(tmp_path, Faults(restart_s=(10.0,)), "emu_restart")
    st = [CODEC["IMU_Status"].decode(f.data) for f in frames if f.arbitration_id == IDS["IMU_Status"]]
    idx = [v["SampleIndex"] for v in st]
    assert idx[:1000] == list(range(1000)) and idx[1000:] == list(range(1000))
    assert [v["Counter"] for v in st[1000:1003]] == [0, 1, 2]
    assert [v["Restarted"] for v in st[998:1012]] == [0, 0] + [1] * 10 + [0, 0]
    assert emu.stats.faults.restarts == 1


def test_nothing_is_lost_in_a_paced_run_and_speed_is_kept(tmp_path: Path) -> None:
    sc = load_scenario("baseline")
    tx, rx = open_bus("virtual:emu_paced"), open_bus("virtual:emu_paced")
    try:
        emu = Emulator(sc, tx, seed=1, speed=4.0)
        t0 = time.perf_counter()
        emu.run(2.0)  # 2 s of scenario time at 4x: 0.5 s
        wall = time.perf_counter() - t0
        got = []
        while (m := rx.recv(0)) is not None:  # the virtual bus delivered every frame before send returned
            got.append(m)
    finally:
        tx.shutdown()
        rx.shutdown()
    assert len(got) == 3 * 200 + 2 * 20 + 3 * 20 + 1  # IMU, sums, truth, the end of stream
    # functional: it paces, never faster than 4x (a lower bound no load can break), and not much slower
    # (the jitter figures are in sdins bench)
    assert 0.5 - 0.02 <= wall <= wall_s(1.5), wall


def test_sigterm_stops_cleanly_after_a_whole_sample(tmp_path: Path) -> None:
    out = tmp_path / "sent.log"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sdins.tools.cli",
            "emulate",
            "--bus",
            "virtual:alone",
            "--scenario",
            "baseline",
            "--duration",
            "60",
            "--record",
            str(out),
            "--quiet",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # a second of frames is out (the recording has 2 s of IMU frames and truth: ~400 lines)
    wait_until(lambda: out.exists() and out.read_text().count("\n") > 400, "the emulator's first second", 30.0)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=20)
    assert proc.returncode == 130, stderr
    assert "emulated" in stdout and "Traceback" not in stderr
    frames = list(replay(out))
    ids = Counter(f.arbitration_id for f in frames)
    # every sample sent whole: as many status as velocity and angle frames
    assert ids[IDS["IMU_Status"]] == ids[IDS["IMU_DeltaVelocity"]] == ids[IDS["IMU_DeltaAngle"]] > 50
    assert ids[IDS["IMU_VelocityAccum"]] == ids[IDS["IMU_AngleAccum"]] == ids[IDS["IMU_Status"]] // 10


def test_wire_quanta_must_match_the_dbc(tmp_path: Path) -> None:
    sc = load_scenario("baseline")
    sc = sc.replace(imu=replace(sc.imu, accel_quantum_mps=0.01))
    bus = open_bus("virtual:quanta")
    try:
        with pytest.raises(ValueError, match=r"carries counts of 0\.02 m/s"):
            Emulator(sc, bus)
    finally:
        bus.shutdown()


def test_lateness_histogram_percentiles_within_its_bins(rng: np.random.Generator) -> None:
    from sdins.emulator.stats import LatenessHistogram

    x = rng.lognormal(8.0, 2.0, 50_000)  # microseconds to seconds
    h = LatenessHistogram()
    for v in x:
        h.add(float(v))
    assert len(h) == x.size and h.max_us == float(x.max())
    for p in (50.0, 90.0, 99.0, 99.9):
        want = float(np.percentile(x, p))
        bin_us = 1.0 if want < 1e5 else 1e3  # its resolution: 1 us to 100 ms, then 1 ms
        assert abs(h.percentile(p) - want) <= 2 * bin_us + 1e-3 * want, (p, h.percentile(p), want)


@pytest.mark.parametrize(("stdin", "status", "sends"), [("go\n", 0, True), ("", 130, False)])
def test_go_on_stdin_holds_the_first_frame_until_a_line_comes(
    stdin: str, status: int, sends: bool, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``--go-on-stdin`` (sdins demo's handshake on a shared bus): ``ready: BUS`` once the bus is open, then
    the run once a line comes; stdin's end before it (the launcher gone) is status 130 and no frame."""
    import io

    from sdins.tools.cli import main

    listen = open_bus("virtual:go_on_stdin")
    monkeypatch.setattr(sys, "stdin", io.StringIO(stdin))
    try:
        args = ["emulate", "--bus", "virtual:go_on_stdin", "--duration", "0.5", "--fast", "--quiet", "--go-on-stdin"]
        assert main(args) == status
        first = listen.recv(0.0)
    finally:
        listen.shutdown()
    assert capsys.readouterr().out.startswith("ready: virtual:go_on_stdin\n")
    assert (first is not None) == sends


def test_go_on_stdin_on_a_serial_line_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    from sdins.tools.cli import main

    assert main(["emulate", "--bus", "serial-pty", "--feed", "stim300", "--go-on-stdin"]) == 2
    assert "--go-on-stdin is a shared CAN bus's handshake" in capsys.readouterr().err
