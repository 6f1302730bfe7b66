"""Authenticated control (protocol/secoc.py, filter_service/control.py): the CMAC against RFC 4493, key
files, freshness across a restart and a wrap, 10^5 forged frames and every valid frame replayed
against the service, and a live run over the pty SLCAN link with the intruder emulator sending RESET
every second, with a key and without."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest
from timing import wall_s

from sdins.filter_service.config import ServiceConfig
from sdins.filter_service.service import ErectionService
from sdins.protocol.codec import Codec
from sdins.protocol.contract import ERECT_CONTROL_SECURED_ID, FRESHNESS_MODULO, Command, State
from sdins.protocol.control import command_frame
from sdins.protocol.secoc import (
    CONTROL_MAC_BITS,
    RESYNC_WINDOWS,
    FreshnessCounter,
    FreshnessVerifier,
    Verdict,
    control_frame,
)
from sdins.protocol.secoc_keys import KeyFileError, authenticator, cmac, key_check_value, load_key, write_key

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "sdins.tools.cli"]
RFC4493_KEY = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
RFC4493_MSG = bytes.fromhex(
    "6bc1bee22e409f96e93d7e117393172aae2d8a571e03ac9c9eb76fac45af8e5130c81c46a35ce411e5fbc1191a0a52ef"
    "f69f2445df4f9b17ad2b417be66c3710"
)


@pytest.mark.parametrize(
    ("n", "tag"),
    [
        (0, "bb1d6929e95937287fa37d129b756746"),
        (16, "070a16b46b4d4144f79bdd9dd04a287c"),
        (40, "dfa66747de9ae63030ca32611497c827"),
        (64, "51f0bebf7e3b9d92fc49741779363cfe"),
    ],
)
def test_the_cmac_is_rfc_4493s(n: int, tag: str) -> None:
    """RFC 4493 section 4, Examples 1-4 (AES-128, messages of 0, 16, 40 and 64 bytes)."""
    assert cmac(RFC4493_KEY, RFC4493_MSG[:n]).hex() == tag


def test_the_control_frame_is_its_documented_bytes() -> None:
    """Byte 0 the command, bytes 1-2 the freshness's low 16 bits little-endian, bytes 3-7 the CMAC's first
    5 bytes over ID (2 bytes big-endian) | byte 0 | the full freshness (8 bytes big-endian); the DBC reads
    the same fields."""
    fv = 0x1_2345_6789
    data = control_frame(RFC4493_KEY, int(Command.RESET), fv)
    mac = cmac(RFC4493_KEY, bytes([0x00, 0x81, 0x02]) + fv.to_bytes(8, "big"))[:5]
    assert data == bytes([0x02, 0x89, 0x67]) + mac
    values = Codec.load()["ERECT_ControlSecured"].decode(data)
    assert (values["Command"], values["Freshness"]) == (2, 0x6789)
    assert values["Authenticator"] == int.from_bytes(mac, "little")  # (the DBC's Intel reading of bytes 3-7)


def test_a_key_file_is_made_for_its_owner_alone_and_a_bad_one_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "k.key"
    key = write_key(path)
    assert (path.stat().st_mode & 0o777) == 0o600 and load_key(path) == key
    assert key_check_value(key) in path.read_text()  # (the comment line names it)
    with pytest.raises(KeyFileError, match="exists: a key is never overwritten"):
        write_key(path)
    path.chmod(0o640)
    with pytest.raises(KeyFileError, match=r"open to group or others \(mode 0640\).*chmod 600"):
        load_key(path)
    bad = tmp_path / "bad.key"
    bad.write_text("0123456789abcdef\n")
    bad.chmod(0o600)
    with pytest.raises(KeyFileError, match=r"expected 32 hex digits .* got 16 characters"):
        load_key(bad)
    with pytest.raises(KeyFileError, match="No such file"):
        load_key(tmp_path / "none.key")


def _service(verifier: FreshnessVerifier | None) -> ErectionService:
    return ErectionService(service=ServiceConfig(autostart=False), control_verifier=verifier)


def _secured(data: bytes) -> can.Message:
    return can.Message(arbitration_id=ERECT_CONTROL_SECURED_ID, data=data, is_extended_id=False)


@pytest.mark.parametrize("n", [10_000, pytest.param(100_000, marks=pytest.mark.slow)])  # (10^5: 7 s, test-slow)
def test_forged_frames_are_never_obeyed_and_every_valid_one_replayed_is_refused(n: int, tmp_path: Path) -> None:
    """10^5 forged frames (random authenticators and freshness bits, every command, the secured ID) to a
    service waiting for START: none obeyed, each counted ``auth_failed``; then 50 signed commands obeyed
    in order; then each of them sent again: 0 obeyed, each counted (replayed, or stale when older than
    the last)."""
    key = write_key(tmp_path / "k.key")
    svc = _service(FreshnessVerifier(key, tmp_path / "rx.fv"))
    rng = np.random.default_rng(24)
    commands = rng.integers(0, 16, n)
    lows = rng.integers(0, FRESHNESS_MODULO, n)
    macs = rng.integers(0, 256, (n, 5), dtype=np.uint8)
    for c, low, mac in zip(commands.tolist(), lows.tolist(), macs, strict=True):
        svc.handle(_secured(bytes([c]) + low.to_bytes(2, "little") + mac.tobytes()))
    a = svc.control.auth
    assert svc.state is State.WAITING and not svc.running and a["obeyed"] == 0, a
    assert a["auth_failed"] == n and svc.control.rejected_total == n, a  # (2^-40 per try: a forgery would be news)
    events = [d for k, d in svc.events if k == "control_refused"]
    assert len(events) == len(str(n)) and f"({n} auth_failed so far)" in events[-1], events  # 1, 10, ..., n: told
    sender = FreshnessCounter(tmp_path / "tx.fv")
    order = [Command.START, Command.STOP, Command.START, Command.RESET] * 12 + [Command.STOP, Command.START]
    valid = [control_frame(key, int(c), sender.take()) for c in order]
    seen = []
    for data in valid:
        svc.handle(_secured(data))
        seen.append((svc.running, svc.state))
    want = {Command.START: (True, State.ALIGNING), Command.STOP: (False, State.WAITING)}
    assert all(s == want.get(c, s) for c, s in zip(order, seen, strict=True)), seen
    assert a["obeyed"] == len(valid) and seen[-1] == (True, State.ALIGNING)
    for data in valid:  # every recorded valid frame, again
        svc.handle(_secured(data))
    assert a["obeyed"] == len(valid) and a["replayed"] + a["stale"] == len(valid), a
    assert a["replayed"] >= 1 and svc.running and svc.state is State.ALIGNING  # (nothing moved)


def test_an_unauthenticated_control_frame_is_refused_with_a_key_and_obeyed_without(tmp_path: Path) -> None:
    key = write_key(tmp_path / "k.key")
    start = command_frame("start", counter=0)
    keyed, open_ = _service(FreshnessVerifier(key)), _service(None)
    keyed.handle(start)
    open_.handle(start)
    assert not keyed.running and keyed.control.auth["auth_failed"] == 1 and keyed.control.summary()["rejected"] == 1
    assert keyed.events == [("control_refused", "auth_failed: 080#3510000000000000 not obeyed (1 auth_failed so far)")]
    assert open_.running and open_.control.summary() == {"authenticated": False, "frames": 1, "rejected": 0}
    signed = _secured(control_frame(key, int(Command.START), 1))
    open_.handle(signed)  # (no key: a secured frame is no control frame of this service; ignored)
    assert open_.control.frames == 1


def test_freshness_holds_across_a_restart_a_wrap_and_frames_never_heard(tmp_path: Path) -> None:
    """The receiver's last value is kept in its file: after a restart the frames it obeyed are refused and
    the sender's next ones obeyed. A sender starting 5 under a wrap of the 16 low bits crosses it; one
    that signed frames the receiver never heard is taken back within :data:`RESYNC_WINDOWS` cycles of
    the low bits, not beyond."""
    key = write_key(tmp_path / "k.key")
    rx, tx = tmp_path / "rx.fv", tmp_path / "tx.fv"
    tx.write_text(f"{FRESHNESS_MODULO - 5}\n")  # (the sender's file: the next value to use)
    sender = FreshnessCounter(tx)
    before = [control_frame(key, 2, sender.take()) for _ in range(4)]
    v = FreshnessVerifier(key, rx)
    assert [v.check_control(ERECT_CONTROL_SECURED_ID, d) for d in before] == [Verdict.OK] * 4
    v = FreshnessVerifier(key, rx)  # the service restarted
    assert [v.check_control(ERECT_CONTROL_SECURED_ID, d) for d in before] == [Verdict.STALE] * 3 + [Verdict.REPLAYED]
    sender = FreshnessCounter(tx)  # the sender restarted too: it carries on from its file
    after = [control_frame(key, 2, sender.take()) for _ in range(8)]  # across 2^16
    assert [v.check_control(ERECT_CONTROL_SECURED_ID, d) for d in after] == [Verdict.OK] * 8
    assert v.last[ERECT_CONTROL_SECURED_ID] == FRESHNESS_MODULO + 6 and int(rx.read_text()) == FRESHNESS_MODULO + 6
    fv = FRESHNESS_MODULO + 6 + (RESYNC_WINDOWS - 1) * FRESHNESS_MODULO + 10  # frames never heard, within reach
    assert v.check_control(ERECT_CONTROL_SECURED_ID, control_frame(key, 3, fv)) is Verdict.OK
    far = fv + RESYNC_WINDOWS * FRESHNESS_MODULO + 1
    assert v.check_control(ERECT_CONTROL_SECURED_ID, control_frame(key, 3, far)) is Verdict.AUTH_FAILED
    other = FreshnessVerifier(bytes(16))  # another key: nothing it did not sign
    assert other.check_control(ERECT_CONTROL_SECURED_ID, after[0]) is Verdict.AUTH_FAILED


def test_a_verifier_checks_its_arguments() -> None:
    with pytest.raises(ValueError, match="16 bytes, got 8"):
        FreshnessVerifier(bytes(8))
    with pytest.raises(ValueError, match="11-bit CAN ID"):
        authenticator(bytes(16), 0x800, b"", 1, CONTROL_MAC_BITS)
    with pytest.raises(ValueError, match="freshness value is >= 1"):
        control_frame(bytes(16), 1, 0)
    v = FreshnessVerifier(bytes(16))
    assert v.check_control(ERECT_CONTROL_SECURED_ID, b"\x12" + bytes(7)) is Verdict.AUTH_FAILED  # (high nibble set)
    assert v.check_control(ERECT_CONTROL_SECURED_ID, bytes(5)) is Verdict.AUTH_FAILED


def _live(tmp: Path, name: str, key: Path | None) -> tuple[list[dict], str]:
    """``sdins emulate --bus pty --taps 1 --inject-control reset@5:1`` (baseline, 50 s at 8x) into ``sdins
    filter --bus slcan:PTY``, with or without ``--control-key`` (and then ``--output-key`` too, with
    ``sdins verify`` on the tap); the filter's JSON lines, and what verify printed."""
    env = {**os.environ, "SDINS_STATE_DIR": str(tmp / "state")}
    emu = subprocess.Popen(
        [*CLI, "emulate", "--bus", "pty", "--taps", "1", "--scenario", "baseline", "--duration", "50",
         "--speed", "8", "--seed", "3", "--quiet", "--inject-control", "reset@5:1"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    out = tmp / f"{name}.jsonl"
    filt = verify = None
    v_out = ""
    try:
        line = emu.stdout.readline() if emu.stdout else ""
        tap = emu.stdout.readline() if emu.stdout else ""
        assert line.startswith("pty: ") and tap.startswith("tap: "), (line, tap)
        extra = [] if key is None else ["--control-key", str(key), "--output-key", str(key)]
        if key is not None:  # the consumer, on the tap before the service starts (it sees every output)
            verify = subprocess.Popen(
                [*CLI, "verify", "--bus", f"slcan:{tap.split()[1]}", "--key", str(key), "--idle-exit", "3"],
                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
            )  # fmt: skip
            said = verify.stderr.readline() if verify.stderr else ""
            assert said.startswith("[verify] key "), said
        filt = subprocess.Popen(
            [*CLI, "filter", "--bus", f"slcan:{line.split()[1]}", "--out", str(out), "--quiet", *extra],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        )  # fmt: skip
        f_out, f_err = filt.communicate(timeout=wall_s(120.0))
        e_out, _ = emu.communicate(timeout=wall_s(30.0))
        if verify is not None:
            v_out, v_err = verify.communicate(timeout=wall_s(30.0))
            assert verify.returncode == 0, (v_out, v_err)
    finally:
        for p in (filt, emu, verify):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    assert filt.returncode == 0 and emu.returncode == 0, (f_out, f_err)
    assert "injected 46" in e_out, e_out  # RESET at 5, 6, ..., 50 s
    said = "control authenticated" if key is not None else "control is unauthenticated"
    assert said in f_err, f_err
    return [json.loads(x) for x in out.read_text().splitlines()], v_out


@pytest.mark.slow  # (two live runs over the pty, 20 s: make test-slow; make test stays under its 5 min)
def test_an_intruder_sending_reset_every_second_is_refused_with_a_key_and_obeyed_without(tmp_path: Path) -> None:
    """The same run twice over the pty SLCAN link, the intruder's RESET every second from 5 s: with a key
    the erection runs to its end untouched (every epoch, sigma shrinking to CONVERGED, 46 refusals
    counted); without, the RESETs are obeyed (the filter back at its prior: the sigma jumps up again)."""
    key = tmp_path / "k.key"
    write_key(key)
    keyed, verified = _live(tmp_path, "keyed", key)
    epochs = [e for e in keyed if "epoch" in e]
    sig = [e["sigma_arcsec"]["beta"] for e in epochs]
    assert [e["epoch"] for e in epochs] == list(range(1, 51)), [e["epoch"] for e in epochs]
    assert all(b <= a * 1.001 for a, b in itertools.pairwise(sig)), sig  # (never back to the prior)
    assert epochs[-1]["state"] == "CONVERGED", epochs[-1]
    assert epochs[-1]["control"]["auth_failed"] >= 45 and epochs[-1]["control"]["obeyed"] == 0, epochs[-1]["control"]
    refused = [e for e in keyed if e.get("event") == "control_refused"]
    assert len(refused) == 2 and "080#" in refused[0]["detail"], refused  # the 1st and the 10th
    # the consumer on the tap: the ERECT_Estimate and ERECT_Status of the 50 epochs passed, none failed (the
    # emulator's hub closes the tap once the service has read the stream: the last epoch's may come after)
    counts = dict(kv.split(" ") for kv in verified.split(": ", 1)[1].strip().split(", "))
    assert 2 * 48 <= int(counts.pop("passed")) <= 2 * 50 and int(counts.pop("unfinished")) <= 1, verified
    assert set(counts.values()) == {"0"}, verified  # (unfinished: the tap closed between a frame and its MAC)
    open_ = [e for e in _live(tmp_path, "open", None)[0] if "epoch" in e]
    restarts = [e for e in open_ if e["epoch"] == 1]  # a RESET: the filter at its prior, the epochs from 1
    # (the first epoch, and one after each RESET but the last, at the run's end, after the last epoch)
    assert len(restarts) == 1 + 45 and open_[-1]["control"] == {"authenticated": False, "frames": 45, "rejected": 0}
    assert all(e["state"] != "CONVERGED" for e in open_)
    # each a first epoch from the prior (the same to 1e-6: only the epoch's data differ, not the filter's start)
    assert restarts[-1]["sigma_arcsec"] == pytest.approx(open_[0]["sigma_arcsec"], rel=1e-6)


def test_signed_outputs_pass_a_consumers_check_and_another_nodes_frames_fail(tmp_path: Path) -> None:
    """A service with an output key over 12 s of the baseline: each ERECT_Estimate and ERECT_Status is
    followed by its ERECT_Authenticator and passes the consumer's check; a changed estimate, an estimate
    with no authenticator and a recorded pair sent again fail, each counted as what it is."""
    from sdins.emulator.frames import FrameSource
    from sdins.emulator.scenario import load_scenario
    from sdins.filter_service.outputs import Outputs
    from sdins.protocol.secoc import OUTPUT_RESERVE, OutputSigner, OutputVerifier
    from sdins.protocol.transport import open_bus

    key = write_key(tmp_path / "k.key")
    counter = FreshnessCounter(tmp_path / "out-tx.fv", reserve=OUTPUT_RESERVE)
    codec = Codec.load()
    svc = ErectionService(codec=codec, output_signer=OutputSigner(key, counter))
    tx, rx = open_bus("virtual:signed_out"), open_bus("virtual:signed_out")
    outputs = Outputs(svc, bus=tx)
    try:
        for f in FrameSource(load_scenario("baseline"), codec, seed=5).next(1200):
            svc.handle(can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False))
        got = []
        while (m := rx.recv(timeout=0)) is not None:
            got.append(m)
    finally:
        outputs.close()
        tx.shutdown()
        rx.shutdown()
    assert outputs.epochs == 12 and svc.output_signer is not None and svc.output_signer.signed == 24
    assert int((tmp_path / "out-tx.fv").read_text()) == 1 + OUTPUT_RESERVE  # (one write for 4096 values)
    ids = [m.arbitration_id for m in got]
    assert ids.count(0x206) == 24 and all(ids[i + 1] == 0x206 for i, x in enumerate(ids) if x in (0x200, 0x203))
    consumer = OutputVerifier(key, tmp_path / "out-rx.fv", persist_s=3600.0)  # (no stall is that long)
    for m in got:
        consumer.feed(m.arbitration_id, bytes(m.data))
    assert consumer.counts["passed"] == 24 and consumer.failed == 0, consumer.counts
    # its file: written at the first value, then at most once per persist_s, and at the end
    assert int((tmp_path / "out-rx.fv").read_text()) == 1
    consumer.finish()
    assert int((tmp_path / "out-rx.fv").read_text()) == 24
    est, auth = next((m, got[i + 1]) for i, m in enumerate(got) if m.arbitration_id == 0x200)
    changed = bytearray(est.data)
    changed[3] ^= 0x01
    consumer.feed(0x200, bytes(changed))  # another node's estimate, the service's authenticator after it
    consumer.feed(0x206, bytes(auth.data))
    consumer.feed(0x200, bytes(est.data))  # an estimate with no authenticator ...
    consumer.feed(0x200, bytes(est.data))  # ... the next one came first
    consumer.feed(0x206, bytes(auth.data))  # (and this pair, recorded, sent again)
    c = consumer.counts
    assert (c["auth_failed"], c["unauthenticated"], c["replayed"] + c["stale"], c["passed"]) == (1, 1, 1, 24), c


def test_the_intruder_replays_a_recorded_frame_on_time_and_a_keyed_service_refuses_it(tmp_path: Path) -> None:
    """``--replay-control ID#HEX@AT:EVERY``: the frame sent again at AT and every EVERY s of scenario time
    (sample k's end); the first copy of a fresh signed START is obeyed, every later one is replayed. A
    service restarted on the same freshness file refuses it too."""
    from sdins.emulator.intruder import Intruder, parse_replay

    key = write_key(tmp_path / "k.key")
    frame = control_frame(key, int(Command.START), 7)
    inj = parse_replay(f"081#{frame.hex().upper()}@0.5:0.25")
    intruder = Intruder([inj], period_s=0.01)
    sent = [(k, msg) for k in range(200) for _, msg in intruder.frames(k)]
    assert [k for k, _ in sent] == [49, 74, 99, 124, 149, 174, 199], [k for k, _ in sent]  # 0.5, 0.75, ... 2.0 s
    assert all(bytes(m.data) == frame and m.arbitration_id == 0x081 for _, m in sent)
    svc = _service(FreshnessVerifier(key, tmp_path / "rx.fv"))
    svc.handle(sent[0][1])
    assert svc.running
    svc.handle(command_frame("stop", counter=0))  # (unauthenticated: refused, the service keeps running)
    for _, m in sent[1:]:
        svc.handle(m)
    assert svc.running and svc.control.auth["replayed"] == 6 and svc.control.auth["auth_failed"] == 1
    restarted = _service(FreshnessVerifier(key, tmp_path / "rx.fv"))
    restarted.handle(sent[0][1])
    assert not restarted.running and restarted.control.auth["replayed"] == 1  # (the last one obeyed before)
    restarted.handle(_secured(control_frame(key, int(Command.START), 8)))  # the sender's next
    assert restarted.running and restarted.control.auth["obeyed"] == 1


def test_the_config_files_service_table_gives_the_keys(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``[service] control_key`` and ``output_key`` in the filter's config TOML (paths relative to it) do
    what ``--control-key`` and ``--output-key`` do: a replay of the committed recording says so at the
    start, and its epochs carry the control counts."""
    from sdins.tools.cli import main

    write_key(tmp_path / "c.key")
    write_key(tmp_path / "o.key")
    cfg = tmp_path / "f.toml"
    cfg.write_text('[service]\ncontrol_key = "c.key"\noutput_key = "o.key"\ncontrol_freshness = "rx.fv"\n')
    out = tmp_path / "f.jsonl"
    blf = ROOT / "tests" / "data" / "golden_pad_20s.blf"
    assert main(["filter", "--replay", str(blf), "--config", str(cfg), "--out", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert f"freshness in {tmp_path / 'rx.fv'}" in err and "outputs signed by key" in err, err
    last = [json.loads(x) for x in out.read_text().splitlines()][-1]
    assert last["control"] == {"authenticated": True, "frames": 0, "rejected": 0, "obeyed": 0, "auth_failed": 0,
                               "replayed": 0, "stale": 0}  # fmt: skip


def test_a_freshness_file_that_cannot_be_written_is_logged_and_the_frames_still_checked(tmp_path: Path) -> None:
    """A disk gone read-only (or full) mid-run: the receiver's write fails, is counted and logged, and the
    checks go on in memory (a replay in this run is still refused); the sender never signs a value twice."""
    key = write_key(tmp_path / "k.key")
    gone = Path("/proc/sdins-no-such-folder")  # (procfs: read finds nothing, every write fails, root or not)
    v = FreshnessVerifier(key, gone / "rx.fv")
    frame = control_frame(key, 1, 5)
    assert v.check_control(ERECT_CONTROL_SECURED_ID, frame) is Verdict.OK and v.write_failed == 1
    assert v.check_control(ERECT_CONTROL_SECURED_ID, frame) is Verdict.REPLAYED
    sender = FreshnessCounter(gone / "tx.fv")
    assert [sender.take() for _ in range(3)] == [1, 2, 3] and sender.write_failed == 3
