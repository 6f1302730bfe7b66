"""Bad command lines and configurations: one line on stderr naming what is wrong, exit status 2, and
nothing half-started (no file or folder made, no bus left open: the conftest fixture fails a test that
leaks a virtual bus, and every case runs in an empty folder that must stay empty).

The cases run in-process through ``sdins.tools.cli.main`` (a CLI start costs ~1 s each); one test runs the
real ``sdins`` processes to show the exit status and stderr of the installed command.
"""

from __future__ import annotations

import errno
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from acme_imu import USER_DBC, USER_PROFILE

from sdins.tools.cli import main

ROOT = Path(__file__).resolve().parents[1]
BROAD_03 = ROOT / "tests" / "data" / "broad" / "03_undisturbed_slow_rotation_C_rest.npz"


def _no_kernel_can() -> str:
    """What the socketcan case must say on this machine: where the kernel has no AF_CAN, that it has
    none and what to use instead (and where it has one but no vcan0, just that it cannot open)."""
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as exc:
        if exc.errno == errno.EAFNOSUPPORT:
            return ": this machine has no kernel CAN"
    except AttributeError:  # no AF_CAN constant at all (not Linux)
        return ""
    return ""


NO_KERNEL_CAN = _no_kernel_can()

# (argv, text the one line must contain). {d} is the test's empty folder.
CASES: list[tuple[str, str]] = [
    # the command itself
    ("", "the following arguments are required: COMMAND"),
    ("frobnicate", "invalid choice: 'frobnicate'"),
    # filter
    ("filter", "give either --bus SPEC (live) or --replay FILE"),
    ("filter --bus virtual:e --replay {d}/a.log", "give either --bus SPEC (live) or --replay FILE"),
    ("filter --bus nonsense", "argument --bus: bus spec 'nonsense'"),
    ("filter --bus frob:x", "unknown interface 'frob'"),
    # (an interface no box has: where vcan0 exists the service would open it and wait, #37)
    ("filter --bus socketcan:nosuchcan0", "cannot open bus 'socketcan:nosuchcan0'" + NO_KERNEL_CAN),
    ("filter --bus kvaser:0", "cannot open bus 'kvaser:0': the kvaser driver is not usable on this machine"),
    ("filter --bus slcan:{d}/ttyNONE", "cannot open bus 'slcan:{d}/ttyNONE': slcan {d}/ttyNONE: no such serial port"),
    ("filter --bus slcan:/dev/ttyACM0@300000", "bitrate 300000 bit/s is not an SLCAN rate"),
    ("emulate --bus pty:/no/such/dir/imu", "the link's folder /no/such/dir does not exist"),
    ("control start", "--bus SPEC is needed to send (or --dry-run to print the frame)"),
    ("control start --bus virtual:e --counter 15", "argument --counter: expected an alive counter 0..14, got '15'"),
    ("control start --bus virtual:e --control-id 0x900", "argument --control-id: expected an 11-bit CAN ID"),
    ("control jump --bus virtual:e", "argument command: invalid choice: 'jump'"),
    ("control", "the following arguments are required: command"),
    ("filter --bus virtual:e --preset nope", "argument --preset: invalid choice: 'nope'"),
    ("filter --bus virtual:e --config {d}/missing.toml", "missing.toml: cannot read the config"),
    ("filter --bus virtual:e --config {d}/syntax.toml", "syntax.toml: not valid TOML"),
    ("filter --bus virtual:e --config {d}/key.toml", "unknown key(s) 'bogus'"),
    ("filter --bus virtual:e --config {d}/range.toml", "latitude_deg must be <= 90 deg"),
    ("filter --bus virtual:e --config {d}/tau.toml", "sway_tau_s must be > 0 s"),
    ("filter --bus virtual:e --dt -1", "argument --dt: expected a number > 0, got '-1'"),
    ("filter --bus virtual:e --dt abc", "argument --dt: expected a number > 0, got 'abc'"),
    ("filter --bus virtual:e --dt nan", "argument --dt: expected a number > 0, got 'nan'"),
    ("filter --bus virtual:e --epochs 0", "argument --epochs: expected an integer >= 1, got '0'"),
    ("filter --bus virtual:e --converged-arcsec -3", "argument --converged-arcsec: expected a number > 0"),
    ("filter --bus virtual:e --control-id 0x900", "argument --control-id: expected an 11-bit CAN ID"),
    ("filter --bus virtual:e --rerun {d}/x.txt", "expected a .rrd file, serve[:PORT], web[:[HOST:]PORT] or spawn"),
    ("filter --bus virtual:e --out /proc/nope/x.jsonl", "--out /proc/nope/x.jsonl: cannot create it"),
    ("filter --bus virtual:e --out {d}/f/x.jsonl --rerun /proc/nope/x.rrd", "--rerun /proc/nope/x.rrd: cannot"),
    ("filter --bus virtual:e --record-input {d}/x.txt", "--record-input {d}/x.txt: expected a .log, .asc or .blf"),
    ("filter --replay {d}/none.log", "none.log: no such recording"),
    ("filter --bus virtual:e --feed j1939 --heading-deg 400", "--heading-deg must be a finite angle in [-360, 360]"),
    ("filter --bus virtual:e --feed j1939 --mount 1,0,0,0,2,0,0,0,1", "--mount must be a rotation: it is not ortho"),
    ("filter --bus virtual:e --feed j1939 --mount 1,0,0,0,1,0,0,0,-1", "determinant -1 (a reflection"),
    (
        "filter --bus virtual:e --feed {d}/acme.toml",
        "[gyro]: unknown key(s) quantitty; expected some of exponent, quantity, resolution, signals, unit",
    ),
    ("filter --bus virtual:e --replay {d}/garbage.log --rerun spawn --feed j1939", "give either --bus SPEC"),
    ("filter --replay {d}/garbage.log --out {d}/o/x.jsonl", "garbage.log: not a valid .log recording"),
    # a serial IMU's line
    ("filter --bus serial:{d}/no-such-port --feed stim300", "cannot open serial port {d}/no-such-port at 921600"),
    (  # (the outputs are made before the link opens: what they made is taken back)
        "filter --bus serial:{d}/no-such-port --feed stim300 --out {d}/o/p/x.jsonl",
        "cannot open serial port {d}/no-such-port at 921600",
    ),
    (
        "filter --bus serial:{d}/no-such-port@115200 --feed stim300",
        "115200 bit/s carries 11520 bytes/s, but stim300's 38-byte datagrams at 2000 Hz need 76000",
    ),
    ("filter --bus serial:{d}/x --feed j1939", "a serial line carries a serial IMU's datagrams: give --feed stim300"),
    ("filter --bus virtual:e --feed stim300", "a serial IMU is read with --bus serial:<port>[@baud]"),
    ("filter --bus serial:{d}/x --feed stim300 --rate 300", "stim300 runs at 125, 250, 500, 1000, 2000 Hz, not 300"),
    ("filter --bus serial:{d}/x@fast --feed stim300", "baud 'fast' is not a number of bit/s"),
    ("filter --replay {d}/garbage.sdser --feed stim300", "not a serial recording (its first line is not"),
    ("filter --replay {d}/garbage.log --feed stim300", "a serial IMU's recording is a .sdser, .bin or .raw file"),
    ("filter --replay {d}/x.bin", "a serial line's recording needs a serial --feed"),
    (
        "filter --bus serial:{d}/x --feed stim300 --record-input {d}/r.log",
        "--record-input {d}/r.log: expected a .sdser",
    ),
    ("emulate --bus serial-pty", "a serial line carries a serial IMU: give --feed stim300"),
    ("emulate --bus pty --feed stim300", "--feed stim300 is a serial IMU: give --bus serial-pty[:LINK]"),
    ("emulate --bus serial-pty --feed j1939", "--feed j1939 is a can IMU: give --bus a CAN bus"),
    ("emulate --bus serial-pty:{d}/nope/imu --feed stim300", "expected serial-pty or serial-pty:<link> in a folder"),
    ("emulate --bus serial-pty --feed stim300 --record {d}/x.log", "--record {d}/x.log: expected a .sdser file"),
    ("emulate --bus virtual:e --samples {d}/x.npz", "--samples plays a recording through a feed profile"),
    ("emulate --bus virtual:e --feed j1939 --samples {d}/x.npz", "--samples {d}/x.npz: not a readable .npz"),
    ("emulate --bus virtual:e --feed j1939 --samples {d}/x.txt", "--samples {d}/x.txt: expected a .npz or .csv"),
    (
        f"emulate --bus virtual:e --feed j1939 --samples {BROAD_03} --duration 60",
        f"--duration 60 s: the recording {BROAD_03} holds 45.700 s",
    ),
    # emulate
    ("emulate --bus virtual:e --scenario nope", "scenario 'nope': no such file, and not a shipped scenario"),
    ("emulate --bus vcan0", "argument --bus: bus spec 'vcan0'"),
    ("emulate --bus virtual:e --rate 0", "rate_hz must be >= 1 Hz, got 0.0"),
    ("emulate --bus virtual:e --rate 5000", "rate_hz must be <= 2000 Hz, got 5000.0"),
    ("emulate --bus virtual:e --duration -1", "--duration must be > 0 s, got -1.0"),
    ("emulate --bus virtual:e --speed 0", "speed must be > 0 (a real-time factor), got 0.0"),
    ("emulate --bus virtual:e --seed -1", "argument --seed: expected an integer >= 0, got '-1'"),
    ("emulate --bus virtual:e --drop 2", "argument --drop: expected a fraction in 0..1, got '2'"),
    ("emulate --bus virtual:e --burst bad", "argument --burst: expected AT_S:DURATION_S, got 'bad'"),
    ("emulate --bus virtual:e --stuck q:1:2", "argument --stuck: expected AXIS:AT_S:DURATION_S"),
    ("emulate --bus virtual:e --record {d}/x.txt", "--record {d}/x.txt: expected a .log, .asc or .blf file"),
    ("emulate --bus virtual:e --record /proc/nope/x.log --duration 1", "--record /proc/nope/x.log: cannot create"),
    ("emulate --bus virtual:e --scenario {d}/bad-scenario.toml", "bad-scenario.toml"),
    # record
    ("record --bus nonsense --out {d}/r.log", "argument --bus: bus spec 'nonsense'"),
    ("record --bus virtual:e --out {d}/r.xyz", "--out {d}/r.xyz: expected a .log, .asc or .blf file"),
    ("record --bus virtual:e --out {d}/r.log --count 0", "argument --count: expected an integer >= 1"),
    ("record --bus virtual:e --out /proc/nope/r.log", "--out /proc/nope/r.log: cannot create it"),
    # reproduce
    ("reproduce --out {d}/rep --runs 1", "--runs must be >= 2"),
    ("reproduce --out {d}/rep --runs x", "argument --runs: expected an integer >= 1, got 'x'"),
    ("reproduce --out {d}/rep --duration 0.2", "at least one epoch"),
    ("reproduce --out {d}/rep --case nope", "argument --case: invalid choice: 'nope'"),
    ("reproduce --out /proc/nope", "--out /proc/nope: cannot create it"),
    # bench
    ("bench --runs 0", "argument --runs: expected an integer >= 1, got '0'"),
    ("bench --epochs 0", "argument --epochs: expected an integer >= 1, got '0'"),
    ("bench --service-seconds -5", "argument --service-seconds: expected a number > 0"),
    ("bench --json {d}/b.txt", "--json {d}/b.txt: expected a .json file"),
    # demo
    ("demo --out /proc/nope", "--out /proc/nope: cannot create it"),
    # authenticated control (docs/security.md)
    (
        "filter --bus virtual:e --control-key {d}/open.key",
        "key file {d}/open.key is open to group or others (mode 0644)",
    ),
    ("filter --bus virtual:e --control-key {d}/short.key", "expected 32 hex digits (an AES-128 key), got 8 characters"),
    ("filter --bus virtual:e --control-key {d}/none.key", "key file {d}/none.key: No such file or directory"),
    (
        "filter --bus virtual:e --config {d}/svc.toml",
        "[service] takes control_freshness, control_key, output_freshness, output_key; got ['bogus']",
    ),
    ("control reset --dry-run --key {d}/open.key", "make it readable by its owner alone (chmod 600 {d}/open.key)"),
    ("control reset --dry-run --key {d}/good.key --control-id 0x90", "--control-id applies to ERECT_Control"),
    ("keygen {d}/good.key", "key file {d}/good.key exists: a key is never overwritten"),
    ("emulate --bus virtual:e --inject-control jump@5", "--inject-control 'jump@5': expected COMMAND@AT[:EVERY]"),
    ("emulate --bus virtual:e --inject-control reset@x", "expected a time AT[:EVERY] in s after '@', got 'x'"),
    ("emulate --bus virtual:e --replay-control 081#ZZ@1", "--replay-control '081#ZZ@1': expected ID#HEX@AT[:EVERY]"),
    ("emulate --bus serial-pty --feed stim300 --inject-control reset@1", "send CAN frames: give a CAN bus"),
    ("filter --bus virtual:e --output-key {d}/open.key", "key file {d}/open.key is open to group or others"),
    ("verify --bus virtual:e --key {d}/none.key", "key file {d}/none.key: No such file or directory"),
    ("verify --bus virtual:e", "the following arguments are required: --key"),
    (
        "filter --bus virtual:e --control-key {d}/good.key --control-freshness /proc/nope/rx.fv",
        "freshness file /proc/nope/rx.fv: cannot write it",
    ),
]

KEY_MODES = {"open.key": 0o644, "short.key": 0o600, "good.key": 0o600}  # (set, whatever the umask)
FILES = {
    "open.key": "00112233445566778899aabbccddeeff\n",
    "short.key": "00112233\n",
    "good.key": "00112233445566778899aabbccddeeff\n",
    "svc.toml": "[service]\nbogus = 1\n",
    "syntax.toml": "this is [not toml\n",
    "key.toml": "bogus = 1\n",
    "range.toml": "latitude_deg = 200\n",
    "tau.toml": "sway_tau_s = -1.0\n",
    "garbage.log": "garbage\n(1.0) vcan0 100#\n",
    "garbage.sdser": "garbage\n",
    "x.bin": "\x93\x00",
    "bad-scenario.toml": "[imu]\nrate_hz = -4\n",
    "acme.dbc": USER_DBC,
    "acme.toml": USER_PROFILE.replace('quantity = "rate"', 'quantitty = "rate"', 1),  # a typo in [gyro]
}


@pytest.fixture
def inputs(tmp_path: Path) -> Path:
    d = tmp_path / "in"
    d.mkdir()
    for name, text in FILES.items():
        (d / name).write_text(text, encoding="utf-8")
    for name, mode in KEY_MODES.items():
        (d / name).chmod(mode)
    return d


@pytest.mark.parametrize(("argv", "expected"), CASES, ids=[c[0] or "(none)" for c in CASES])
def test_bad_input_is_one_line_exit_2_and_nothing_started(
    argv: str,
    expected: str,
    inputs: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)  # a relative default output (bench.json, results/) would land here
    args = [a.replace("{d}", str(inputs)) for a in argv.split()]
    before = sorted(p.name for p in inputs.iterdir())
    try:
        status = main(args)
    except SystemExit as exc:  # argparse
        status = exc.code
    out, err = capsys.readouterr()
    lines = err.splitlines()
    command = args[0] if args and not args[0].startswith("frob") else ""
    assert status == 2, f"exit {status}; stderr: {err!r}"
    assert len(lines) == 1, f"expected one line, got {len(lines)}: {err!r}"
    assert lines[0].startswith(f"sdins {command}: error: " if command else "sdins: error: "), lines[0]
    assert expected.replace("{d}", str(inputs)) in lines[0], lines[0]
    assert "Traceback" not in err and out == "", (out, err)
    assert sorted(p.name for p in inputs.iterdir()) == before, "a file was made next to the inputs"
    assert list(work.iterdir()) == [], f"something was made: {list(work.iterdir())}"


def test_the_installed_command_exits_2_with_one_line(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for argv, expected in [
        (["filter", "--bus", "virtual:e", "--dt", "abc"], "argument --dt: expected a number > 0, got 'abc'"),
        (["emulate", "--bus", "virtual:e", "--rate", "5000"], "rate_hz must be <= 2000 Hz"),
        (["record", "--bus", "virtual:e", "--out", str(tmp_path / "a.txt")], "expected a .log, .asc or .blf file"),
        # a driver that is missing: python-can's own log line ("Kvaser canlib is unavailable.") is not printed
        (["filter", "--bus", "kvaser:0"], "the kvaser driver is not usable on this machine"),
    ]:
        proc = subprocess.run(
            [sys.executable, "-m", "sdins.tools.cli", *argv],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            check=False,
            timeout=60,
            env=env,
        )
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.count("\n") == 1 and expected in proc.stderr, proc.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("bus", ["pty:{d}/held", "serial-pty:{d}/held"])
def test_a_pty_name_another_emulator_holds_is_refused_naming_it(
    bus: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """One owner per pty name: a second emulator on a name a live one holds is refused in one line,
    status 2, naming the holder's PID (here this process holds it), and the name is left as it was."""
    from sdins.protocol.pty_link import PtyLink

    held = PtyLink(str(tmp_path / "held"), "/dev/pts/0")
    try:
        argv = ["emulate", "--bus", bus.replace("{d}", str(tmp_path)), "--duration", "1", "--quiet"]
        if bus.startswith("serial"):
            argv += ["--feed", "stim300"]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"pty name {tmp_path / 'held'} is held by process {os.getpid()}" in err, err
        assert os.readlink(tmp_path / "held") == "/dev/pts/0"
    finally:
        held.close()
    assert not (tmp_path / "held").exists()


DEMO_CASES: list[tuple[str, str]] = [
    # sdins demo: each refused by the demo's or its children's own checks, before a folder or a process
    ("demo --preset adaptiv", "argument --preset: invalid choice: 'adaptiv' (choose from 'baseline'"),
    ("demo --rate 0", "argument --rate: expected a number > 0, got '0'"),
    ("demo --duration -5", "argument --duration: expected a number > 0, got '-5'"),
    ("demo --seed x", "argument --seed: expected an integer >= 0, got 'x'"),
    ("demo --scenario nope", "scenario 'nope': no such file, and not a shipped scenario"),
    ("demo --feed nope", "unknown feed 'nope': expected native, one of bosch-mm7"),
    ("demo --feed stim300 --rate 333", "stim300 runs at 125, 250, 500, 1000, 2000 Hz, not 333"),
    ("demo --feed stim300 --bus virtual:e", "--feed stim300 is a serial IMU: the demo runs it over a serial pty"),
    ("demo --feed j1939 --rate 50", "--rate 50 Hz: feed 'j1939' runs at 100 Hz (its period_s)"),
    ("demo --bus socketcan:nosuchcan0", "cannot open bus 'socketcan:nosuchcan0'" + NO_KERNEL_CAN),
]


@pytest.mark.parametrize(("argv", "expected"), DEMO_CASES, ids=[c[0] for c in DEMO_CASES])
def test_a_bad_demo_input_is_one_line_and_no_folder(
    argv: str, expected: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The demo's default folder (results/demo) is relative: nothing may appear in the working folder."""
    monkeypatch.chdir(tmp_path)
    try:
        status = main(argv.split())
    except SystemExit as exc:  # argparse
        status = exc.code
    out, err = capsys.readouterr()
    assert status == 2, f"exit {status}; stderr: {err!r}"
    assert out == "" and err.count("\n") == 1 and err.startswith("sdins demo: error: "), (out, err)
    assert expected in err, err
    assert list(tmp_path.iterdir()) == [], f"something was made: {list(tmp_path.iterdir())}"


def test_a_typo_in_the_demo_is_refused_at_once_by_the_installed_command(tmp_path: Path) -> None:
    """``sdins demo --preset adaptiv`` as a user types it: status 2 and argparse's own line, well inside
    5 s (one interpreter start; the bound goes through the slack factor) and no folder."""
    import time

    from timing import wall_s

    t0 = time.monotonic()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "sdins.tools.cli", "demo", "--preset", "adaptiv"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=wall_s(60), env=env)  # fmt: skip
    took = time.monotonic() - t0
    assert proc.returncode == 2 and "invalid choice: 'adaptiv'" in proc.stderr, proc.stderr
    assert took < wall_s(5.0), f"{took:.1f} s"
    assert list(tmp_path.iterdir()) == []


def _stim300_datagrams(rate_hz: float, seconds: float) -> bytes:
    """A STIM300 at ``rate_hz`` on a still, level pad: its datagrams as the line carries them."""
    import numpy as np

    from sdins.protocol.serial.encode import SerialEncoder
    from sdins.protocol.serial.profile import load_serial_profile, with_rate

    p = with_rate(load_serial_profile("stim300"), rate_hz)
    enc = SerialEncoder(p)
    up = np.array([0.0, 0.0, 9.80665 * p.period_s])  # (sensor z up: the datagram's own axes)
    return b"".join(enc.datagram(np.zeros(3), up) for _ in range(int(seconds * rate_hz)))


def test_a_serial_line_at_another_rate_is_one_line_status_4(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A STIM300 at 500 Hz read as ``--rate 1000``: its counter (internal samples) steps by 4, not 2;
    the run ends at once without a level, FAULT no_feed_frames naming the rate the line carries, status
    4 (docs/cli.md and docs/feeds.md say the same)."""
    line = tmp_path / "line.bin"
    line.write_bytes(_stim300_datagrams(500.0, 4.0))
    out = tmp_path / "o.jsonl"
    status = main(["filter", "--replay", str(line), "--feed", "stim300", "--rate", "1000", "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 4, err
    assert "come at 500 Hz, not the 1000 Hz of --rate: their counter steps by 4, not 2 (give --rate 500)" in err
    events = [e for e in map(json.loads, out.read_text().splitlines()) if "event" in e]
    assert [e["event"] for e in events] == ["no_feed_frames"], events
    assert not [e for e in map(json.loads, out.read_text().splitlines()) if "epoch" in e]


def test_the_same_line_at_its_own_rate_levels(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The control of the case above: the same datagrams read at 500 Hz are taken (epochs, status 0)."""
    line = tmp_path / "line.bin"
    line.write_bytes(_stim300_datagrams(500.0, 4.0))
    out = tmp_path / "o.jsonl"
    assert main(["filter", "--replay", str(line), "--feed", "stim300", "--rate", "500", "--out", str(out)]) == 0
    assert "come at" not in capsys.readouterr().err
    assert [e for e in map(json.loads, out.read_text().splitlines()) if "epoch" in e]


def test_a_filter_gone_non_finite_during_a_replay_is_status_5_with_its_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The filter's 4th update forced non-finite (the compiled epoch's own check says so): not bad
    input (status 2) but a failure during the run, status 5 with one line; the 3 epochs before it are
    in the JSON, whole lines."""
    import sdins.filter_service.erection as erection

    kernel, calls = erection.epoch_kernel, [0]

    def failing(*args: object) -> tuple[float, bool]:
        nis, ok = kernel(*args)
        calls[0] += 1
        return nis, ok and calls[0] != 4

    monkeypatch.setattr(erection, "epoch_kernel", failing)
    out = tmp_path / "o.jsonl"
    status = main(["filter", "--replay", str(ROOT / "tests" / "data" / "golden_pad_20s.blf"), "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 5, err
    assert "the filter failed during the run: filter update produced a non-finite state" in err, err
    epochs = [e for e in map(json.loads, out.read_text().splitlines()) if "epoch" in e]
    assert [e["epoch"] for e in epochs] == [1, 2, 3]


def test_the_demos_web_port_in_use_names_web(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                             monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    """``sdins demo --web PORT`` on a port a listener holds: the line names ``--web``, the option the
    user typed (not the ``--rerun web:PORT`` the demo would pass its service), status 2, no folder."""
    monkeypatch.chdir(tmp_path)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["demo", "--web", str(port)]) == 2
    err = capsys.readouterr().err
    assert err == f"sdins demo: error: --web: cannot listen on 127.0.0.1:{port}: the port is in use\n", err
    assert "--rerun" not in err, err
    assert list(tmp_path.iterdir()) == []
