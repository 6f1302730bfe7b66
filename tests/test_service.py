"""filter_service.service and the filter CLI: end to end over the virtual bus, reproducibility, replay,
control, state machine, bad frames, accelerometer bias, restart of the service."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import can
import numpy as np
import pytest
from netutil import listeners
from timing import wait_until

from sdins.emulator.scenario import Faults, Window, load_scenario
from sdins.filter_service import ErectionFilter
from sdins.filter_service.config import ErectionConfig, ServiceConfig, preset
from sdins.filter_service.events import EstimateReady, Event
from sdins.filter_service.live import run_replay
from sdins.filter_service.outputs import Outputs
from sdins.filter_service.results import ErectFrames, estimate_signals
from sdins.filter_service.service import ErectionService
from sdins.protocol.codec import Codec
from sdins.protocol.contract import Command, State
from sdins.protocol.receive import FrameClass
from sdins.protocol.units import RAD_TO_ARCSEC
from sdins.tools.harness import run_scenario
from sdins.tools.summary import load_jsonl, summarize

ROOT = Path(__file__).resolve().parents[1]
CODEC = Codec.load()


def test_end_to_end_over_the_virtual_bus(tmp_path: Path) -> None:
    out = tmp_path / "run.jsonl"
    r = run_scenario(load_scenario("baseline"), seed=21, duration_s=60.0, via="virtual", out=str(out))
    assert len(r.epochs) == 60
    err, sig = r.errors(), r.sigmas()
    assert not np.isnan(err[:, 1:]).any()  # the truth was seen at every epoch
    for t in (30, 45, 60):
        assert np.all(np.abs(err[t - 1, 1:]) < 4 * sig[t - 1, 1:]), f"beta/gamma error beyond 4 sigma at {t} s"
    assert r.epochs[-1].state is State.CONVERGED and sig[-1, 1:].max() * RAD_TO_ARCSEC <= 10.0
    counts = r.service.rx.counts
    assert counts[FrameClass.OK] == 6000 * 3 + 600 * 2 + 1 and r.service.rx.rejected == 0  # + the end of stream
    rows = load_jsonl(out)
    assert len(rows) == 60 and rows[-1]["state"] == "CONVERGED" and rows[-1]["truth_arcsec"] is not None


def test_output_frames_are_the_contract_and_cantools_reads_them() -> None:
    import cantools

    from sdins.protocol.dbc import dbc_path

    db = cantools.database.load_file(str(dbc_path()))
    r = run_scenario(load_scenario("baseline"), seed=2, duration_s=5.0)
    frames = ErectFrames(r.service.codec).frames(r.epochs[-1])
    names = [CODEC.by_id[f.arbitration_id].name for f in frames]
    assert names == [
        "ERECT_Estimate",
        "ERECT_Sigma",
        "ERECT_Azimuth",
        "ERECT_Status",
        "ERECT_Counters",
        "ERECT_AzimuthState",
    ]
    est = db.decode_message(frames[0].arbitration_id, frames[0].data)
    assert est["EST_BETA"] == pytest.approx(r.epochs[-1].est_body_rad[1] * RAD_TO_ARCSEC, abs=0.006)
    status = db.decode_message(frames[3].arbitration_id, frames[3].data)
    assert str(status["State"]) == r.epochs[-1].state.name and status["Epoch"] == 5
    assert all(CODEC.by_id[f.arbitration_id].crc_ok(bytes(f.data)) for f in frames)


def test_json_lines_reproduce_the_frame1_state_offline_to_1e9(tmp_path: Path) -> None:
    # With frame loss and a 3 s silence, so that imputed data (q_extra, r_extra) and missing epochs
    # (predict) are part of what is reproduced.
    sc = load_scenario("baseline").replace(faults=Faults(drop_rate=0.1, silence=(Window(at_s=20.0, duration_s=3.0),)))
    out = tmp_path / "run.jsonl"
    run_scenario(sc, seed=4, duration_s=40.0, via="virtual", out=str(out))
    rows = load_jsonl(out)
    assert any(not r["updated"] for r in rows) and any(r["r_extra"] for r in rows)
    f = ErectionFilter()
    scale = np.sqrt(np.diag(f.model.P0)) + 1e-3
    for row in rows:
        est = f.step(row["m_mps"], row["q_extra"], row["r_extra"]) if row["updated"] else f.predict(row["q_extra"])
        np.testing.assert_array_less(np.abs(est.x - np.array(row["frame1_x"])) / scale, 1e-9)


def test_replay_of_a_recorded_run_reproduces_the_live_estimates_exactly(tmp_path: Path) -> None:
    import threading

    from sdins.emulator.emulate import Emulator
    from sdins.filter_service.live import run_live
    from sdins.protocol.transport import open_bus

    sc = load_scenario("pad-default").replace(faults=Faults(drop_rate=0.05))
    rec, live_out, replay_out = tmp_path / "in.blf", tmp_path / "live.jsonl", tmp_path / "replay.jsonl"
    tx, rx = open_bus("virtual:replay_exact"), open_bus("virtual:replay_exact")
    try:
        Emulator(sc, tx, seed=8, speed=None).run(20.0)
        svc = ErectionService()
        outputs = Outputs(svc, bus=rx, out=live_out)
        run_live(svc, rx, outputs, stop=threading.Event(), idle_exit_s=0.2, record_input=str(rec))
        outputs.close()
    finally:
        tx.shutdown()
        rx.shutdown()
    svc2 = ErectionService()
    outputs2 = Outputs(svc2, out=replay_out)
    run_replay(svc2, rec, outputs2)
    outputs2.close()
    live, rep = load_jsonl(live_out), load_jsonl(replay_out)
    assert len(live) == len(rep) == 20
    for a, b in zip(live, rep, strict=True):
        assert a["est_arcsec"] == b["est_arcsec"] and a["frame1_x"] == b["frame1_x"] and a["frames"] == b["frames"]


def _ctrl(cmd: Command, counter: int, arb: int = 0x080) -> can.Message:
    c = CODEC["ERECT_Control"]
    data = bytearray(c.encode({"Command": int(cmd)}, counter=counter))
    if arb != c.frame_id:  # the CRC's data ID is the frame's own ID
        from sdins.protocol.e2e import e2e_crc

        data[0] = e2e_crc(arb, data)
    return can.Message(arbitration_id=arb, data=bytes(data), is_extended_id=False)


def _frames(seconds: float, seed: int = 1) -> list[can.Message]:
    from sdins.emulator.frames import FrameBuilder
    from sdins.emulator.imu import ImuEmulator

    sc = load_scenario("baseline")
    fb = FrameBuilder(sc, CODEC, sc.faults)
    frs = fb.build(ImuEmulator(sc, seed).generate(round(seconds * sc.rate_hz)))
    return [can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False) for f in frs]


def test_control_from_the_configured_id_only() -> None:
    svc = ErectionService(service=ServiceConfig(autostart=False, control_id=0x081))
    frames = _frames(6.0)
    assert sum(len(svc.handle(m)) for m in frames[:600]) == 0 and svc.state is State.WAITING
    svc.handle(_ctrl(Command.START, 0))  # the DBC's ID, not the configured one: ignored
    assert not svc.running and svc.control.rejected_total == 1
    svc.handle(_ctrl(Command.START, 0, arb=0x081))
    assert svc.running
    n = sum(len(svc.handle(m)) for m in frames[600:])
    assert n >= 3 and svc.state is State.ALIGNING  # sample 0 is the first received after START
    svc.handle(_ctrl(Command.RESET, 1, arb=0x081))
    assert svc.filter.epoch == 0 and svc.n_samples == 0
    svc.handle(_ctrl(Command.STOP, 2, arb=0x081))
    assert svc.state is State.WAITING and not svc.running
    bad = _ctrl(Command.START, 3, arb=0x081)
    bad.data[0] ^= 0xFF  # wrong CRC: refused
    svc.handle(bad)
    assert not svc.running and svc.control.rejected_total == 2


def test_bad_frames_are_counted_never_raised_and_good_data_goes_on() -> None:
    rng = np.random.default_rng(5)
    good = _frames(10.0)
    svc_clean, svc = ErectionService(), ErectionService()
    clean = [r for m in good for r in svc_clean.handle(m)]
    results = []
    junk_count = 0
    for m in good:
        results += svc.handle(m)
        if rng.random() < 0.2:
            junk_count += 1
            kind = rng.integers(0, 4)
            if kind == 0:
                j = can.Message(arbitration_id=0x7FF, data=rng.bytes(8), is_extended_id=False)
            elif kind == 1:
                j = can.Message(arbitration_id=m.arbitration_id, data=rng.bytes(3), is_extended_id=False)
            elif kind == 2:
                j = can.Message(arbitration_id=0x100, data=rng.bytes(8), is_extended_id=False)  # bad CRC
            else:
                j = can.Message(arbitration_id=0x1ABCDE, data=rng.bytes(8), is_extended_id=True)
            results += svc.handle(j)
    assert len(results) == len(clean) == 10
    for a, b in zip(results, clean, strict=True):
        np.testing.assert_array_equal(a.x, b.x)  # the junk changed nothing
    assert svc.rx.rejected >= junk_count - 5  # (a random payload can, rarely, carry a valid CRC)
    assert svc.rx.total == len(good) + junk_count


def test_silence_raises_fault_and_it_clears() -> None:
    sc = load_scenario("baseline").replace(faults=Faults(silence=(Window(at_s=20.0, duration_s=5.0),)))
    r = run_scenario(sc, seed=6, duration_s=60.0)
    states = [e.state for e in r.epochs]
    assert State.FAULT in states[20:26]
    assert all(s is not State.FAULT for s in states[27:]) and states[-1] is State.CONVERGED
    missing = [e for e in r.epochs if not e.updated]
    assert len(missing) >= 4 and all("missing_epoch" in e.faults for e in missing)
    err, sig = r.errors(), r.sigmas()
    assert np.all(np.abs(err[-1, 1:]) < 4 * sig[-1, 1:])  # resynchronised: the error is the sigma's again


def test_stale_input_is_a_fault_by_time() -> None:
    svc = ErectionService(service=ServiceConfig(stale_s=0.5))
    for m in _frames(2.0):
        m.timestamp = 100.0
        svc.handle(m)
    assert not svc.tick(100.3)
    assert svc.tick(100.7) and svc.state is State.FAULT


@pytest.mark.slow  # over 8 s: make test-slow (make test stays under its 5 min)
def test_an_accelerometer_bias_shows_as_tilt_plus_b_over_g_and_the_summary_says_so() -> None:
    # Each seed with and without a 100 micro-g bias on z: the same sway, drift and quantization draws,
    # so the difference of the errors is the bias's effect alone: b/g = 1e-4 rad = 20.6 arcsec on beta,
    # nothing on gamma. Tolerance 2 arcsec: the quantization of the two runs differs by up to a count.
    sc = load_scenario("baseline")
    biased = sc.replace(imu=replace(sc.imu, accel_bias_ug=(0.0, 0.0, 100.0)))
    expected = 100e-6 * RAD_TO_ARCSEC
    last = None
    for seed in range(2):
        r0 = run_scenario(sc, seed=seed, duration_s=120.0)
        r1 = run_scenario(biased, seed=seed, duration_s=120.0)
        d = (r1.errors()[-30:] - r0.errors()[-30:]).mean(axis=0) * RAD_TO_ARCSEC
        assert d[1] == pytest.approx(expected, abs=2.0)
        assert abs(d[2]) < 2.0
        last = r1
    assert last is not None
    s = summarize([e.to_json() for e in last.epochs])
    assert any("accelerometer bias b_z" in n and "micro-g" in n for n in s["notes"])


def test_large_tilt_body_angles_match_the_truth() -> None:
    r = run_scenario(load_scenario("large-tilt"), seed=3, duration_s=120.0)
    err, sig = r.errors(), r.sigmas()
    for t in (60, 120):
        assert np.all(np.abs(err[t - 1, 1:]) < 4 * sig[t - 1, 1:])
    assert abs(r.epochs[-1].est_body_rad[2] * RAD_TO_ARCSEC - 4 * 3600) < 30  # gamma = 4 deg, exactly defined


@pytest.mark.slow  # 27 s of two processes: in CI's test-slow, keeping make test under 5 minutes
def test_service_killed_and_restarted_mid_run_converges_again(tmp_path: Path) -> None:
    # Two processes over the pty SLCAN link: the emulator (10x real time) and the service; the service
    # is killed (SIGKILL) 40 s into the run and a new one opens the same pty.
    emu = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sdins.tools.cli",
            "emulate",
            "--bus",
            "pty",
            "--scenario",
            "baseline",
            "--seed",
            "12",
            "--duration",
            "150",
            "--speed",
            "10",
            "--quiet",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = emu.stdout.readline() if emu.stdout else ""
        assert line.startswith("pty: "), line
        path = line.split()[1]

        def service(out: Path) -> subprocess.Popen[str]:
            return subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "sdins.tools.cli",
                    "filter",
                    "--bus",
                    f"slcan:{path}",
                    "--out",
                    str(out),
                    "--idle-exit",
                    "2",
                    "--quiet",
                ],
                cwd=ROOT,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )

        first = service(tmp_path / "a.jsonl")
        wait_until(lambda: len(_rows(tmp_path / "a.jsonl")) >= 40, "40 epochs of the first service", 60.0)
        os.kill(first.pid, signal.SIGKILL)
        first.wait(10)
        second = service(tmp_path / "b.jsonl")
        second.communicate(timeout=120)
        emu.communicate(timeout=60)
    finally:
        for p in (emu,):
            if p.poll() is None:
                p.kill()
    a, b = _rows(tmp_path / "a.jsonl"), _rows(tmp_path / "b.jsonl")
    assert len(a) >= 40 and len(b) >= 90
    s = summarize(b)
    assert s["first_converged_s"] is not None and s["first_converged_s"] <= 60  # the normal time: ~45 s
    for name in ("beta", "gamma"):
        assert abs(s[name]["final_error_arcsec"]) < 4 * s[name]["final_sigma_arcsec"]


def _rows(path: Path) -> list[dict]:  # type: ignore[type-arg]
    if not path.exists():
        return []
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip().endswith("}")]


@pytest.mark.slow  # over 8 s: make test-slow (make test stays under its 5 min)
def test_rerun_recording_and_a_server_bound_to_localhost(tmp_path: Path) -> None:
    # A recorded run replayed with --rerun FILE.rrd: the file holds every timeline and a blueprint
    # (read back with the rerun CLI, no viewer); --rerun serve listens on 127.0.0.1 only.
    rec = tmp_path / "in.log"
    from sdins.emulator.emulate import Emulator
    from sdins.protocol.transport import open_bus

    bus = open_bus("virtual:rerun_rec")
    try:
        Emulator(load_scenario("baseline"), bus, seed=1, speed=None, record=rec).run(12.0)
    finally:
        bus.shutdown()
    rrd = tmp_path / "run.rrd"
    proc = subprocess.run(
        [sys.executable, "-m", "sdins.tools.cli", "filter", "--replay", str(rec), "--rerun", str(rrd), "--quiet"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    rerun_exe = Path(sys.executable).parent / "rerun"
    printed = subprocess.run(
        [str(rerun_exe), "rrd", "print", str(rrd)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
        env={**os.environ, "RERUN_ANALYTICS": "0"},
    ).stdout
    for path in (
        "/angles/beta/estimate",
        "/angles/beta/truth",
        "/error/gamma/plus_3_sigma",
        "/integrators/m1",
        "/innovation/nis",
        "/frames/OK",
        "/state/state",
    ):
        assert path in printed, path
    assert "/view/" in printed  # the default blueprint
    port = 9000 + os.getpid() % 500
    svc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sdins.tools.cli",
            "filter",
            "--replay",
            str(rec),
            "--rerun",
            f"serve:{port}",
            "--quiet",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_until(lambda: bool(listeners(port)) or svc.poll() is not None, f"a listener on port {port}", 30.0)
        addrs = listeners(port)
        svc.communicate(timeout=60)
    finally:
        if svc.poll() is None:
            svc.kill()
    assert addrs == {"127.0.0.1"}
    assert svc.returncode == 0
    # the server ended with the service (its whole process group): the port is free, no process left
    assert listeners(port) == set(), f"port {port} still listened on after the service ended"
    left = subprocess.run(
        ["pgrep", "-f", f"rerun --bind 127.0.0.1 --port {port}"], capture_output=True, text=True, check=False
    )
    assert left.returncode == 1, left.stderr  # (1: no process matched; 2 would be pgrep's own error)
    assert left.stdout.strip() == "", f"rerun server left running: pids {left.stdout.split()}"


def test_a_filter_quantum_that_is_not_the_wires_is_a_config_error() -> None:
    with pytest.raises(ValueError, match=r"quantum_mps = 0.01 m/s in the filter config, but the wire .* 0.02 m/s"):
        ErectionService(ErectionConfig(quantum_mps=0.01))  # (the DBC says 0.02)


def test_a_refused_imu_status_says_why_by_kind() -> None:
    from sdins.protocol.codec import Codec

    codec = Codec.load()
    svc = ErectionService()
    values = {
        "SampleIndex": 0,
        "SamplePeriod": 0.003,
        "Fault": 0,
        "GyroSaturated": 0,
        "AccelSaturated": 0,
        "Restarted": 0,
    }  # (1 s is not whole samples of 3 ms)
    status = codec.encode_frame("IMU_Status", values, counter=0)
    assert svc.handle(status) == []
    assert svc.native.status_problems == {"period_not_dividing": 1}
    assert "SamplePeriod 0.003 s" in svc.native.last_status_problem["period_not_dividing"]
    assert svc.content_rejected == 1


def test_the_closing_samples_truth_is_taken_after_its_estimate_went_out() -> None:
    """The emulator's truth frames of the sample that closes an epoch arrive just before its IMU frames
    (in one read, on a serial link). They are held back until the epoch's estimate is out, so that they
    are not on its latency path. The epoch still scores that sample's truth, and counts every frame."""
    from sdins.emulator.emulate import Emulator
    from sdins.protocol.transport import open_bus

    tx, src = open_bus("virtual:truth_after"), open_bus("virtual:truth_after")
    try:
        Emulator(load_scenario("baseline"), tx, seed=5, speed=None).run(4.0)
        frames = []
        while (m := src.recv(0)) is not None:
            frames.append(m)
    finally:
        tx.shutdown()
        src.shutdown()
    truth_ids = {CODEC[n].frame_id for n in ("EMU_Truth", "EMU_TruthAzimuth")}
    service = ErectionService()
    classified_at_estimate: list[int] = []

    class Recorder:  # the service's sink: what was classified when the estimate came
        def on_event(self, event: Event) -> None:
            if isinstance(event, EstimateReady):
                classified_at_estimate.append(service.rx.total)

    service.attach(Recorder())
    handled, epochs, last_truth = 0, 0, {}
    for m in frames:
        if m.arbitration_id in truth_ids:
            last_truth.update(CODEC.decode_frame(m)[1])
        results = service.handle(m)
        handled += 1
        for r in results:
            epochs += 1
            # the closing sample's EMU_Truth, EMU_TruthAzimuth and EMU_TruthDrift waited for the estimate
            assert classified_at_estimate[-1] == handled - 3, (r.epoch, classified_at_estimate[-1], handled)
            assert sum(r.frames.values()) == handled, (r.epoch, r.frames)
            assert r.truth_lag_samples == 0, r.epoch
            assert r.truth_rad is not None, r.epoch
            want = [last_truth["TRUE_ALPHA"], last_truth["TRUE_BETA"], last_truth["TRUE_GAMMA"]]
            np.testing.assert_allclose(r.truth_rad * RAD_TO_ARCSEC, want, rtol=0, atol=1e-6)  # (float rounding)
    assert epochs == 4


def test_a_malformed_truth_frame_held_back_is_counted_and_harms_nothing() -> None:
    """A held-back truth frame of a wrong length (the EMU_* side channel has no E2E) is counted at its
    epoch's close (WRONG_DLC), its values are not taken, and the estimates are those without it."""
    from sdins.emulator.emulate import Emulator
    from sdins.protocol.transport import open_bus

    tx, src = open_bus("virtual:truth_bad"), open_bus("virtual:truth_bad")
    try:
        Emulator(load_scenario("baseline"), tx, seed=6, speed=None).run(2.0)
        frames = []
        while (m := src.recv(0)) is not None:
            frames.append(m)
    finally:
        tx.shutdown()
        src.shutdown()
    truth_id = CODEC["EMU_Truth"].frame_id
    # the EMU_Truth of epoch 1's closing sample: the last one before the 100th IMU_DeltaAngle
    dth_id = CODEC["IMU_DeltaAngle"].frame_id
    closing = [i for i, m in enumerate(frames) if m.arbitration_id == dth_id][99]
    bad_at = max(i for i in range(closing) if frames[i].arbitration_id == truth_id)
    corrupt = list(frames)
    corrupt[bad_at] = can.Message(arbitration_id=truth_id, data=bytes(frames[bad_at].data)[:5], is_extended_id=False)
    clean, dirty = ErectionService(), ErectionService()
    a = [r for m in frames for r in clean.handle(m)]
    b = [r for m in corrupt for r in dirty.handle(m)]
    assert len(a) == len(b) == 2
    assert b[0].frames["WRONG_DLC"] == 1 and a[0].frames["WRONG_DLC"] == 0
    np.testing.assert_array_equal(a[0].est_body_rad, b[0].est_body_rad)
    np.testing.assert_array_equal(a[1].est_body_rad, b[1].est_body_rad)
    assert b[0].truth_lag_samples > 0  # the corrupt truth was not taken: the one before it was scored
    assert b[1].truth_lag_samples == 0 and b[1].frames["WRONG_DLC"] == 1  # (counts are cumulative)


@pytest.mark.parametrize("name", ["baseline", "adaptive"])
def test_the_estimate_goes_out_as_soon_as_the_filter_has_it_and_the_rest_of_the_epoch_follows(name: str) -> None:
    """ERECT_Estimate is on the bus when the frame that closes the epoch has been handled, before the
    epoch's result is emitted (its sigma, state and counters follow then); every ERECT frame's alive
    counter steps by one, and the estimate's values are the result's (the adaptive filter's is sent
    from the bank's mean before its covariance is summed: the same numbers)."""
    from sdins.emulator.emulate import Emulator
    from sdins.protocol.receive import ReceiveClassifier
    from sdins.protocol.transport import open_bus

    tx, src = open_bus("virtual:est_first_in"), open_bus("virtual:est_first_in")
    out, listen = open_bus("virtual:est_first_out"), open_bus("virtual:est_first_out")
    try:
        Emulator(load_scenario("baseline"), tx, seed=4, speed=None).run(5.0)
        frames = []
        while (m := src.recv(0)) is not None:
            frames.append(m)
        service = ErectionService(preset(name))
        outputs = Outputs(service, bus=out)
        ahead: list[list[can.Message | None]] = []

        class OnBus:  # a sink after the outputs: what is on the bus when the estimate is ready
            def on_event(self, event: Event) -> None:
                if isinstance(event, EstimateReady):
                    ahead.append([listen.recv(0) for _ in range(2)])

        service.attach(OnBus())
        rx = ReceiveClassifier(CODEC)
        epochs = 0
        for m in frames:
            results = service.handle(m)
            if not results:
                continue
            assert len(ahead) == 1, f"one estimate before the epoch closed, got {len(ahead)}"
            first = ahead.pop()
            assert first[1] is None and first[0] is not None, "exactly one frame out when the estimate is ready"
            codec, values = CODEC.decode_frame(first[0])
            assert codec.name == "ERECT_Estimate", codec.name
            r = results[0]  # (the wire's resolution: 0.01 arcsec)
            want = estimate_signals(r.epoch, r.est_body_rad)
            assert {k: values[k] for k in want} == pytest.approx(want, abs=0.01)  # (the wire's 0.01 arcsec)
            rest = []
            while (f := listen.recv(0)) is not None:
                rest.append(f)
            assert [CODEC.by_id[f.arbitration_id].name for f in rest] == [
                "ERECT_Sigma",
                "ERECT_Azimuth",
                "ERECT_Status",
                "ERECT_Counters",
                "ERECT_AzimuthState",
            ]
            for f in [first[0], *rest]:
                got = rx.classify(f)
                assert got.frame_class is FrameClass.OK, (epochs, CODEC.by_id[f.arbitration_id].name, got)
            epochs += 1
        outputs.close()
        assert epochs == 5
    finally:
        for b in (tx, src, out, listen):
            b.shutdown()
