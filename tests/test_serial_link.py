"""A serial IMU end to end: the emulator's STIM300 datagrams on a line (a recording, a pseudo-terminal
across processes) into ``sdins filter --feed stim300``, levelled against the emulator's own truth.

The truth is the emulator's (:class:`sdins.emulator.imu.ImuEmulator` with the run's seed), never the
filter's model. The bound is the one the CAN feeds are held to: the final beta and gamma within 3.5 of
the filter's own sigma (a 1-in-2000 miss for a consistent filter, per axis).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from timing import wait_until, wall_s

from sdins.emulator.emulate import Emulator
from sdins.emulator.imu import ImuEmulator
from sdins.emulator.scenario import Scenario, Window, load_scenario
from sdins.protocol.feeds.load import load_feed_profile
from sdins.protocol.serial.capture import read_capture
from sdins.protocol.serial.codec import SerialDecoder
from sdins.protocol.serial.port import SerialPty, SerialReader
from sdins.protocol.serial.profile import with_rate
from sdins.protocol.slcan import LinkLostError
from sdins.protocol.units import RAD_TO_ARCSEC
from sdins.tools.cli import main

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "sdins.tools.cli"]
BOUND_SIGMA = 3.5


def _scenario(rate_hz: float) -> Scenario:
    """pad-default at a serial IMU's rate, as ``sdins emulate --feed`` makes it."""
    return load_scenario("pad-default").at_rate(rate_hz)


def _truth_arcsec(rate_hz: float, seed: int, n: int) -> Any:
    """The body's (alpha, beta, gamma) at the end of each of the first ``n`` samples, arcsec."""
    return ImuEmulator(_scenario(rate_hz), seed).generate(n).truth_angles_rad * RAD_TO_ARCSEC


def _epochs(path: Path) -> list[dict[str, Any]]:
    return [e for e in map(json.loads, path.read_text().splitlines()) if "epoch" in e]


def _check_level(e: dict[str, Any], truth: Any) -> None:
    t = truth[e["sample_index"]]
    for axis, i in (("beta", 1), ("gamma", 2)):
        err, sigma = e["est_arcsec"][axis] - t[i], e["sigma_arcsec"][axis]
        assert abs(err) < BOUND_SIGMA * sigma, f"{axis}: error {err:.1f} arcsec, sigma {sigma:.1f} (epoch {e['epoch']})"


def _end_counts(out: str) -> dict[str, int]:
    """The feed's counts on the end line of ``sdins filter`` (``feed NAME: noise_bytes 0, datagrams 9, ...``)."""
    m = re.search(r"feed [\w.-]+: (.*?), other nodes'", out)
    assert m is not None, out
    return {k: int(v) for k, v in (x.rsplit(" ", 1) for x in m.group(1).split(", "))}


class _Line:
    """What the emulator writes a serial line to, kept (the emulator's ``write`` side, in-process)."""

    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, data: bytes) -> bool:
        self.data += data
        return True


@pytest.mark.parametrize(
    ("feed", "rate"),
    [
        ("stim300", 500.0),
        pytest.param("kvh-1750", 250.0, marks=pytest.mark.slow),
        pytest.param("xsens-xbus", 100.0, marks=pytest.mark.slow),
    ],
)
def test_a_recording_with_drops_and_bad_checksums_levels_to_the_truth(
    feed: str, rate: float, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """40 s of each shipped serial profile (20,000 STIM300 datagrams at 500 Hz, 10,000 KVH 1750 messages
    at 250 Hz, 4,000 Xbus MTData2 at 100 Hz; the last two in ``make test-slow``), 1 % dropped and 0.5 %
    with a byte flipped, recorded by the emulator (.sdser) and as the bare bytes (.bin): ``sdins filter
    --replay`` finds every good datagram, counts each flipped one as a bad checksum, loses exactly the
    missing samples (the datagram counter says which), and levels within 3.5 sigma of the truth. The bare bytes give the
    same samples (their times are the stream's average, but the counter places them)."""
    seed, duration = 7, 40.0
    p = with_rate(load_feed_profile(feed), rate)
    sc = _scenario(rate)
    sc = sc.replace(faults=dataclasses.replace(sc.faults, drop_rate=0.01, bad_crc_rate=0.005))
    line, rec = _Line(), tmp_path / "stim.sdser"
    stats = Emulator(sc, line, seed=seed, speed=None, feed=p, record=rec).run(duration)  # type: ignore[arg-type]
    (tmp_path / "stim.bin").write_bytes(bytes(line.data))
    n = round(duration * rate)
    log = stats.faults
    assert stats.samples == n and log.dropped > n / 200 and log.bad_crc > n / 400, (stats.samples, log)
    truth = _truth_arcsec(rate, seed, n)
    finals = []
    for name in ("stim.sdser", "stim.bin"):
        out = tmp_path / f"{name}.jsonl"
        argv = ["filter", "--replay", str(tmp_path / name), "--feed", feed, "--rate", f"{rate:g}", "--out", str(out)]
        assert main([*argv, "--quiet"]) == 0
        frames = _end_counts(capsys.readouterr().out)  # (the whole stream's: the last epoch may end before it)
        epochs = _epochs(out)
        samples, last = epochs[-1]["feed"]["samples"], epochs[-1]["sample_index"]
        assert frames["bad_checksum"] == log.bad_crc, frames  # a flipped byte: that datagram's checksum
        assert frames["datagrams"] == n - log.dropped - log.bad_crc, (frames, samples, last)
        missing = log.lost_samples | log.unreadable
        assert len(missing) == log.dropped + log.bad_crc, log
        assert samples["lost"] == sum(k <= last for k in missing), (samples, log)  # (by the last epoch's sample)
        assert samples["bridged"] == samples["lost"], samples  # (each lost datagram bridged, and nothing else)
        assert frames["noise_bytes"] == p.layout.length * log.bad_crc, frames  # (the bad datagrams' bytes, no more)
        _check_level(epochs[-1], truth)
        finals.append(epochs[-1]["est_arcsec"])
    # the same samples from either file: the estimate agrees to rounding (1e-9 relative: same process)
    for axis in ("beta", "gamma"):
        assert finals[0][axis] == pytest.approx(finals[1][axis], rel=1e-9), axis


def test_a_burst_longer_than_the_counter_is_one_gap_bridged_as_long_as_it_was(tmp_path: Path) -> None:
    """0.3 s of a 500 Hz STIM300's datagrams lost (150 samples; its sample counter wraps every 64): the
    counter sees 22, the arrival clock the two whole cycles, and the bridge one gap of 150 where it
    was. (A bare capture's bytes come at the stream's mean rate: only the counter's 22 show there.)"""
    rate = 500.0
    p = with_rate(load_feed_profile("stim300"), rate)
    sc = _scenario(rate)
    sc = sc.replace(faults=dataclasses.replace(sc.faults, burst=(Window(at_s=20.0, duration_s=0.3),)))
    rec, out = tmp_path / "b.sdser", tmp_path / "b.jsonl"
    stats = Emulator(sc, _Line(), seed=3, speed=None, feed=p, record=rec).run(30.0)  # type: ignore[arg-type]
    assert stats.faults.burst_lost == 150
    assert (
        main(["filter", "--replay", str(rec), "--feed", "stim300", "--rate", "500", "--out", str(out), "--quiet"]) == 0
    )
    samples = _epochs(out)[-1]["feed"]["samples"]
    assert samples["lost"] == samples["bridged"] == 150 and samples["gaps"] == {"100-999": 1}, samples
    _check_level(_epochs(out)[-1], _truth_arcsec(rate, 3, round(30 * rate)))


@pytest.mark.parametrize(
    ("feed", "rate"),
    [  # (make test's budget: a serial line across processes is test_the_emulator_gone_is_a_lost_link_status_3's)
        pytest.param("stim300", 250.0, marks=pytest.mark.slow),
        pytest.param("kvh-1750", 250.0, marks=pytest.mark.slow),
        pytest.param("xsens-xbus", 100.0, marks=pytest.mark.slow),
    ],
)
def test_a_serial_imu_over_a_pty_across_processes(feed: str, rate: float, tmp_path: Path) -> None:
    """``sdins emulate --bus serial-pty:LINK --feed FEED --rate R --speed 6`` into ``sdins filter
    --bus serial:LINK --feed FEED --rate R --epochs 30 --record-input``, for each shipped serial
    profile: every datagram read whole (none lost, no noise), the level within 3.5 sigma of the truth,
    and the recording replays to the same estimates. The emulator notices the reader gone and ends
    with status 3."""
    seed = 5
    link = tmp_path / "imu"
    emu = subprocess.Popen(
        [*CLI, "emulate", "--bus", f"serial-pty:{link}", "--feed", feed, "--rate", f"{rate:g}", "--scenario",
         "pad-default", "--seed", str(seed), "--duration", "600", "--speed", "6", "--peer-timeout", "1", "--quiet"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    live, rec = tmp_path / "live.jsonl", tmp_path / "live.sdser"
    try:
        assert emu.stdout is not None
        line = emu.stdout.readline()
        assert line.startswith("pty: ") and link.is_symlink(), line
        filt = subprocess.run(
            [*CLI, "filter", "--bus", f"serial:{link}", "--feed", feed, "--rate", f"{rate:g}", "--epochs", "30",
             "--out", str(live), "--record-input", str(rec), "--quiet"],
            cwd=ROOT, capture_output=True, text=True, timeout=wall_s(60.0),
        )  # fmt: skip
        assert filt.returncode == 0, filt.stderr
        e_out, e_err = emu.communicate(timeout=wall_s(30.0))
    finally:
        if emu.poll() is None:
            emu.kill()
            emu.wait()
    assert emu.returncode == 3 and "did not come back" in e_err, (emu.returncode, e_err)
    assert "datagrams" in e_out and "faults none" in e_out, e_out
    assert "ended: max_epochs" in filt.stdout, filt.stdout
    epochs = _epochs(live)
    assert len(epochs) == 30
    summary = epochs[-1]["feed"]
    assert summary["frames"].get("bad_checksum", 0) == 0 and summary["frames"]["noise_bytes"] == 0, summary
    assert summary["samples"].get("lost", 0) == 0, summary["samples"]
    assert summary["frames"]["datagrams"] >= epochs[-1]["sample_index"] + 1 >= 30 * rate  # (30 epochs of 1 s)
    _check_level(epochs[-1], _truth_arcsec(rate, seed, epochs[-1]["sample_index"] + 1))
    replayed = tmp_path / "replayed.jsonl"
    assert main(["filter", "--replay", str(rec), "--feed", feed, "--rate", f"{rate:g}", "--out", str(replayed),
                 "--epochs", "30", "--quiet"]) == 0  # fmt: skip
    again = _epochs(replayed)
    assert [e["sample_index"] for e in again] == [e["sample_index"] for e in epochs]
    for a, b in zip(again, epochs, strict=True):  # the same reads at the same times: the same samples
        for axis in ("beta", "gamma"):
            assert a["est_arcsec"][axis] == pytest.approx(b["est_arcsec"][axis], rel=1e-9, abs=1e-9), a["epoch"]


def test_a_line_of_noise_ends_without_a_level_and_says_why(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """20 s of random bytes at 921600 bit/s (a wrong baud rate looks like this): every byte counted
    as noise, the stale check's FAULT no_feed_frames as an event naming the profile's header, and
    status 4 with one line."""
    rng = np.random.default_rng(3)
    raw = rng.integers(0, 256, size=20 * 92160, dtype=np.uint8).tobytes()
    (tmp_path / "noise.bin").write_bytes(raw)
    out = tmp_path / "o.jsonl"
    assert main(["filter", "--replay", str(tmp_path / "noise.bin"), "--feed", "stim300", "--out", str(out)]) == 4
    err = capsys.readouterr().err
    assert "no level: FAULT no_feed_frames" in err and "no datagram of serial profile 'stim300' (header 93" in err
    events = [e for e in map(json.loads, out.read_text().splitlines()) if e.get("event") == "no_feed_frames"]
    assert len(events) == 1 and "noise_bytes" in events[0]["detail"], events


@pytest.mark.slow  # (6 s of pty runs: make test-slow, for make test's 5 min)
def test_the_emulator_gone_is_a_lost_link_status_3(tmp_path: Path) -> None:
    """The emulator stopped (SIGTERM) under a reading service: the port's end is FAULT link_lost, an
    event in the JSON lines, and status 3; the epochs before it are kept."""
    link = tmp_path / "imu"
    emu = subprocess.Popen(
        [*CLI, "emulate", "--bus", f"serial-pty:{link}", "--feed", "stim300", "--rate", "125", "--scenario",
         "pad-default", "--duration", "600", "--speed", "4", "--quiet"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    out = tmp_path / "o.jsonl"
    filt: subprocess.Popen[str] | None = None
    try:
        assert emu.stdout is not None and emu.stdout.readline().startswith("pty: ")
        filt = subprocess.Popen(
            [*CLI, "filter", "--bus", f"serial:{link}", "--feed", "stim300", "--rate", "125", "--out", str(out),
             "--quiet"],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        wait_until(lambda: out.exists() and len(_epochs(out)) >= 2, "the service's second epoch", timeout_s=60.0)
        emu.send_signal(signal.SIGTERM)
        emu.wait(timeout=wall_s(10.0))
        f_out, f_err = filt.communicate(timeout=wall_s(20.0))
    finally:
        for p in (filt, emu):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    assert filt.returncode == 3, (filt.returncode, f_err)
    assert "link lost" in f_out and "serial port" in f_out, f_out
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert any(e.get("event") == "link_lost" for e in lines), lines[-3:]
    assert len([e for e in lines if "epoch" in e]) >= 2


def test_a_line_without_the_feeds_datagrams_is_refused_in_a_second(tmp_path: Path) -> None:
    """A port whose bytes are not the profile's (here random bytes, as a wrong baud rate gives):
    ``sdins filter --bus serial:PTY --feed stim300`` ends after the first second with one line that
    names the profile and what came instead (FAULT no_feed_frames), status 4: the run ended without a
    level, as a CAN feed that never matched does."""
    line = SerialPty()
    stop = threading.Event()
    rng = np.random.default_rng(11)

    def talk() -> None:  # an IMU at another baud rate: bytes, and never a datagram
        while not stop.is_set():
            line.write(rng.integers(0, 256, size=200, dtype=np.uint8).tobytes())
            stop.wait(0.01)  # (the line's pace, not a synchronisation)

    writer = threading.Thread(target=talk, daemon=True)
    writer.start()
    try:
        r = subprocess.run(
            [*CLI, "filter", "--bus", f"serial:{line.path}", "--feed", "stim300", "--quiet"],
            cwd=ROOT, capture_output=True, text=True, timeout=wall_s(30.0),
        )  # fmt: skip
    finally:
        stop.set()
        writer.join()
        line.close(drain_timeout=0.0)
    err = [x for x in r.stderr.strip().splitlines() if not x.startswith("[filter] listening on serial:")]
    assert r.returncode == 4 and len(err) == 1, (r.returncode, r.stderr)
    assert "FAULT no_feed_frames" in err[0], err
    assert "no datagram of serial profile 'stim300' (header 93, 38 bytes)" in err[0] and "noise_bytes" in err[0], err


@pytest.mark.slow
def test_sdins_record_keeps_a_serial_line_that_replays_whole(tmp_path: Path) -> None:
    """``sdins record --bus serial:LINK --feed stim300 --count N`` beside the emulator: a .sdser file of
    at least N bytes whose datagrams all decode (the first and last may be cut by the start and the
    count), in order, their counter stepping by one sample each."""
    link = tmp_path / "imu"
    emu = subprocess.Popen(
        [*CLI, "emulate", "--bus", f"serial-pty:{link}", "--feed", "stim300", "--rate", "250", "--scenario",
         "pad-default", "--duration", "600", "--speed", "2", "--peer-timeout", "1", "--quiet"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    out = tmp_path / "line.sdser"
    try:
        assert emu.stdout is not None and emu.stdout.readline().startswith("pty: ")
        r = subprocess.run(
            [*CLI, "record", "--bus", f"serial:{link}", "--feed", "stim300", "--out", str(out), "--count", "38000",
             "--quiet"],
            cwd=ROOT, capture_output=True, text=True, timeout=wall_s(60.0),
        )  # fmt: skip
        emu.communicate(timeout=wall_s(30.0))
    finally:
        if emu.poll() is None:
            emu.kill()
            emu.wait()
    assert r.returncode == 0 and "bytes in" in r.stdout, (r.returncode, r.stdout, r.stderr)
    p = with_rate(load_feed_profile("stim300"), 250.0)
    dec = SerialDecoder(p)
    readings = [x for t, data in read_capture(out, p.baud) for x in dec.feed(data, t)]
    assert len(readings) >= 999 and dec.counts["bad_checksum"] == 0, dec.counts
    steps = {(b.counter - a.counter) % p.counter_modulo for a, b in itertools.pairwise(readings)}
    assert steps == {1}, steps
    times = [x.arrival_s for x in readings]
    assert times == sorted(times)


@pytest.mark.slow
def test_every_serial_fault_is_counted_and_costs_only_its_samples(tmp_path: Path) -> None:
    """``sdins emulate`` with every fault a serial line has (``--drop``, ``--bad-crc``, ``--byte-drop``,
    ``--byte-insert``, ``--cut-short``, ``--power-up-noise``, ``--status-invalid``, ``--stuck``), 60 s of
    STIM300 at 500 Hz recorded, then replayed: the good datagrams are exactly those sent unharmed,
    exactly the harmed and flagged ones are lost (the counter says so), the noise bytes are counted,
    and the level stays within 3.5 sigma of the truth."""
    rec, out, seed = tmp_path / "faults.sdser", tmp_path / "o.jsonl", 9
    faults = ["--drop", "0.004", "--bad-crc", "0.004", "--byte-drop", "0.004", "--byte-insert", "0.004",
              "--cut-short", "0.004", "--power-up-noise", "700", "--status-invalid", "20:0.1",
              "--stuck", "DV_Z:30:1"]  # fmt: skip
    # the emulator as fast as it can into a pty a thread here drains; it records what it sent
    argv = ["emulate", "--bus", "serial-pty", "--feed", "stim300", "--rate", "500", "--scenario", "pad-default",
            "--seed", str(seed), "--duration", "60", "--fast", "--record", str(rec), "--quiet", *faults]  # fmt: skip
    emu = subprocess.Popen([*CLI, *argv], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert emu.stdout is not None
        first = emu.stdout.readline()
        assert first.startswith("pty: "), first
        reader = SerialReader(first.split()[1], 921600)
        done = threading.Event()

        def drain() -> None:
            try:
                while not done.is_set():
                    reader.read()
            except LinkLostError:
                pass  # (the emulator closed the pty: its run is over)

        t = threading.Thread(target=drain, daemon=True)
        t.start()
        e_out, e_err = emu.communicate(timeout=wall_s(120.0))
        done.set()
        t.join(timeout=wall_s(5.0))
        reader.close()
    finally:
        if emu.poll() is None:
            emu.kill()
            emu.wait()
    assert emu.returncode == 0, e_err
    summary = dict(kv.rsplit(" ", 1) for kv in (first + e_out).split("faults ", 1)[1].strip().split(", "))
    n = 30000
    harmed = sum(int(summary.get(k, 0)) for k in ("dropped", "bad_crc", "byte_dropped", "byte_inserted", "cut_short"))
    flagged = int(summary["status_invalid"])
    assert flagged == 50 and int(summary["noise_bytes"]) == 700 and harmed > 500, summary
    assert main(["filter", "--replay", str(rec), "--feed", "stim300", "--rate", "500", "--out", str(out),
                 "--quiet"]) == 0  # fmt: skip
    e = _epochs(out)[-1]
    frames, samples = e["feed"]["frames"], e["feed"]["samples"]
    assert frames["datagrams"] == n - harmed, frames
    unreadable = int(summary["unreadable_samples"])  # harmed or flagged (a flagged one may be harmed too)
    assert max(harmed, flagged) < unreadable <= harmed + flagged, summary
    assert samples["lost"] == unreadable, (samples, summary)
    # each flagged datagram that came whole: the gyros' group and the accelerometers' counted
    assert frames["invalid_status"] == 2 * (unreadable - harmed), frames
    assert frames["noise_bytes"] >= 700, frames
    sc = load_scenario("pad-default").at_rate(500.0)
    truth = ImuEmulator(sc, seed).generate(n).truth_angles_rad * RAD_TO_ARCSEC
    _check_level(e, truth)


def test_the_docs_made_up_serial_imu_runs_end_to_end(tmp_path: Path) -> None:
    """docs/feeds.md's ACME-S1 profile, as written there: its datagrams emulated (60 s at 200 Hz, 1 %
    dropped) and recorded, then ``sdins filter --replay --feed acme-s1.toml``: 33-byte datagrams, every
    good one found, exactly the dropped samples lost, the level within 3.5 sigma of the truth."""
    text = (ROOT / "docs" / "feeds.md").read_text(encoding="utf-8")
    block = text[text.index("# acme-s1.toml") :]
    (tmp_path / "acme-s1.toml").write_text(block[: block.index("```")], encoding="utf-8")
    path, seed, rate = tmp_path / "acme-s1.toml", 4, 200.0
    p = load_feed_profile(str(path))
    assert p.layout.length == 33 and p.rate_hz == rate
    sc = load_scenario("pad-default").at_rate(rate)
    sc = sc.replace(faults=dataclasses.replace(sc.faults, drop_rate=0.01))
    rec, out = tmp_path / "acme.sdser", tmp_path / "acme.jsonl"
    stats = Emulator(sc, _Line(), seed=seed, speed=None, feed=p, record=rec).run(60.0)  # type: ignore[arg-type]
    assert main(["filter", "--replay", str(rec), "--feed", str(path), "--out", str(out), "--quiet"]) == 0
    e = _epochs(out)[-1]
    n = round(60.0 * rate)
    assert e["feed"]["frames"]["datagrams"] == n - stats.faults.dropped, e["feed"]["frames"]
    assert e["feed"]["samples"]["lost"] == stats.faults.dropped > 50, e["feed"]["samples"]
    _check_level(e, _truth_arcsec(rate, seed, n))


@pytest.mark.slow
def test_reconnect_on_a_serial_line_keeps_the_state(tmp_path: Path) -> None:
    """``sdins filter --bus serial:LINK --feed stim300 --reconnect``: the IMU's port vanishes after 8 s
    (a USB adapter unplugged) and comes back behind the same name, the IMU having sampled on: the run
    goes on (``link_lost`` then ``link_restored``, every epoch numbered on), the samples of the outage
    are lost and imputed (by their time: the counter wrapped), and the filter keeps its state."""
    from sdins.emulator.frames import FrameSource
    from sdins.protocol.codec import Codec

    rate = 250.0
    p = with_rate(load_feed_profile("stim300"), rate)
    source = FrameSource(_scenario(rate), Codec.load(), 9, feed=p)
    datagrams = [f.data for f in source.next(round(40 * rate)) if f.imu]
    link, out = tmp_path / "ttyIMU", tmp_path / "o.jsonl"
    line = SerialPty(link=str(link))
    filt = subprocess.Popen(
        [*CLI, "filter", "--bus", f"serial:{link}", "--feed", "stim300", "--rate", "250", "--reconnect",
         "--epochs", "20", "--out", str(out), "--quiet"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    T, k, outage = 1.0 / rate, 0, 0
    try:
        assert line.wait_open(wall_s(30.0))
        start = time.monotonic()

        def send_until(n: int, t0: float, k0: int) -> int:  # paced at the IMU's rate from sample k0 at t0
            k = k0
            while k < n and filt.poll() is None:
                time.sleep(max(0.0, t0 + (k - k0 + 1) * T - time.monotonic()))  # (the IMU's pace)
                line.write(datagrams[k])
                k += 1
            return k

        k = send_until(round(8 * rate), start, 0)
        gone = time.monotonic()
        line.close(drain_timeout=1.0)  # unplugged
        wait_until(lambda: out.exists() and "link_lost" in out.read_text(), "the filter to see the link lost", 30.0)
        line = SerialPty(link=str(link))  # plugged in again: a new pty behind the same name
        assert line.wait_open(wall_s(30.0)), "the filter did not reopen the port"
        back = time.monotonic()
        outage = round((back - gone) / T)  # the samples the IMU made while unplugged
        send_until(len(datagrams), back, k + outage)
        f_out, f_err = filt.communicate(timeout=wall_s(30.0))
    finally:
        if filt.poll() is None:
            filt.kill()
            filt.wait()
        line.close(drain_timeout=0.0)
    assert filt.returncode == 0, f_err
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert [e["event"] for e in lines if "event" in e] == ["link_lost", "link_restored"]
    epochs = [e for e in lines if "epoch" in e]
    assert [e["epoch"] for e in epochs] == list(range(1, 21))
    lost = epochs[-1]["feed"]["samples"]["lost"]
    assert abs(lost - outage) <= 0.05 * rate, (lost, outage)  # (within 50 ms: the arrival clock's jitter)
    assert epochs[-1]["feed"]["clock"]["restarts"] <= 1
    sigma = [e["sigma_arcsec"]["beta"] for e in epochs]
    # the state was kept: a filter begun again would be back at its prior (sigma 1,500 arcsec at epoch 1);
    # the outage's imputed samples widen it (150 -> 240 measured) and it shrinks on from there
    assert max(sigma[8:]) < 0.2 * sigma[0] and sigma[-1] < sigma[8], sigma
    assert "reopened 1x" in f_out, f_out


def test_epochs_fewer_than_the_coarse_window_ends_a_live_serial_run_at_that_many(tmp_path: Path) -> None:
    """``--epochs 5`` live on a serial line: the coarse window closes its ten epochs at once, and the
    run writes five of them and ends (``ended: max_epochs``), as a replay does."""
    link, out = tmp_path / "imu", tmp_path / "f.jsonl"
    emu = subprocess.Popen(
        [*CLI, "emulate", "--bus", f"serial-pty:{link}", "--feed", "stim300", "--rate", "250", "--scenario",
         "pad-default", "--duration", "20", "--speed", "8", "--quiet"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert emu.stdout is not None and emu.stdout.readline().startswith("pty: ")
        filt = subprocess.run(
            [*CLI, "filter", "--bus", f"serial:{link}", "--feed", "stim300", "--rate", "250", "--epochs", "5",
             "--out", str(out), "--quiet"],
            cwd=ROOT, capture_output=True, text=True, timeout=wall_s(60.0),
        )  # fmt: skip
    finally:
        emu.kill()
        emu.communicate()
    assert filt.returncode == 0 and "ended: max_epochs" in filt.stdout, filt.stdout + filt.stderr
    assert [e["epoch"] for e in _epochs(out)] == [1, 2, 3, 4, 5]
