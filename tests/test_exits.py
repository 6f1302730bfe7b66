"""Exits that tell the truth: each command's end, its status and its one line (tools/commands/*)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from timing import wall_s

from sdins.protocol.codec import Codec
from sdins.protocol.record import replay
from sdins.tools.cli import main

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "sdins.tools.cli"]


@pytest.fixture(scope="module")
def j1939_15s(tmp_path_factory: pytest.TempPathFactory) -> Path:
    blf = tmp_path_factory.mktemp("exits") / "j1939.blf"
    assert (
        main(
            [
                "emulate",
                "--bus",
                "virtual:exits",
                "--feed",
                "j1939",
                "--scenario",
                "pad-default",
                "--duration",
                "15",
                "--fast",
                "--record",
                str(blf),
                "--quiet",
            ]
        )
        == 0
    )
    return blf


def _events(path: Path) -> list[dict]:  # type: ignore[type-arg]
    return [e for e in map(json.loads, path.read_text().splitlines()) if "event" in e]


def _run(*args: str, env: dict[str, str] | None = None, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*CLI, *args], cwd=ROOT, capture_output=True, text=True, timeout=wall_s(timeout), check=False, env=env
    )


def test_record_ends_with_status_0_at_the_emulators_end_of_stream(tmp_path: Path) -> None:
    emu = subprocess.Popen(
        [*CLI, "emulate", "--bus", "pty", "--duration", "3", "--quiet"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = emu.stdout.readline() if emu.stdout else ""
        assert line.startswith("pty: "), line
        out = tmp_path / "r.log"
        rec = _run("record", "--bus", f"slcan:{line.split()[1]}", "--out", str(out), "--quiet")
        emu.communicate(timeout=wall_s(30))
    finally:
        if emu.poll() is None:
            emu.kill()
    assert rec.returncode == 0, rec.stderr
    assert "(the emulator's end of stream)" in rec.stdout and rec.stderr == "", (rec.stdout, rec.stderr)
    frames = list(replay(out))
    assert frames[-1].arbitration_id == Codec.load()["EMU_EndOfStream"].frame_id  # recorded, and the last
    assert emu.returncode == 0


def _main(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """``sdins ARGS`` in this process (the CLI's own main, as the installed command runs it)."""
    rc = main(list(args))
    out, err = capsys.readouterr()
    return rc, out, err


def test_a_feed_that_never_matches_is_a_fault_event_and_status_4(
    j1939_15s: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "w.jsonl"
    rc, _, err = _main(
        capsys, "filter", "--replay", str(j1939_15s), "--feed", "bosch-mm7", "--out", str(out), "--quiet"
    )
    assert rc == 4, err
    events = _events(out)
    assert [e["event"] for e in events] == ["no_feed_frames"] and "bosch-mm7" in events[0]["detail"], events
    last = err.strip().splitlines()[-1]
    assert last.startswith("sdins filter: no level: FAULT no_feed_frames: no frame of feed profile 'bosch-mm7'")
    assert "the first" in last  # counts at the time of the fault, said as such (the end line has the totals)


def test_a_mounting_that_never_levels_is_a_fault_event_and_status_4(
    j1939_15s: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "m.jsonl"
    rc, _, err = _main(
        capsys,
        "filter",
        "--replay",
        str(j1939_15s),
        "--feed",
        "j1939",
        "--mount",
        "1,0,0,0,1,0,0,0,1",
        "--out",
        str(out),
        "--quiet",
    )
    assert rc == 4, err
    assert {e["event"] for e in _events(out)} == {"coarse_level"}
    assert "no level: FAULT coarse_level" in err and "set --mount" in err


def test_epochs_ends_a_replay_too(j1939_15s: Path, tmp_path: Path) -> None:
    out = tmp_path / "e.jsonl"
    assert (
        main(["filter", "--replay", str(j1939_15s), "--feed", "j1939", "--epochs", "3", "--out", str(out), "--quiet"])
        == 0
    )
    assert [json.loads(x)["epoch"] for x in out.read_text().splitlines() if '"epoch"' in x] == [1, 2, 3]


def test_idle_exit_also_when_no_frame_ever_comes(capsys: pytest.CaptureFixture[str]) -> None:
    t0 = time.monotonic()
    rc, out, err = _main(capsys, "filter", "--bus", "virtual:silent_idle", "--idle-exit", "1", "--quiet")
    took = time.monotonic() - t0
    assert rc == 0 and "ended: idle" in out, (out, err)
    assert 1.0 <= took < wall_s(5.0), took  # one second of nothing, not forever


def test_rerun_spawn_without_a_viewer_on_path_is_one_line_and_status_2(
    j1939_15s: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("PATH", "/usr/bin:/bin")  # no venv on PATH: no rerun viewer
    rc, _, err = _main(capsys, "filter", "--replay", str(j1939_15s), "--feed", "j1939", "--rerun", "spawn")
    assert rc == 2 and err.count("\n") == 1, err
    assert "no rerun viewer on PATH" in err and "Traceback" not in err


def test_demo_on_a_bus_this_machine_cannot_open_is_refused_before_any_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "demo"  # (an interface no box has: where vcan0 exists the demo would run on it)
    rc, _, err = _main(capsys, "demo", "--bus", "socketcan:nosuchcan0", "--out", str(out))
    assert rc == 2 and err.count("\n") == 1, err
    assert "cannot open bus 'socketcan:nosuchcan0'" in err
    assert not out.exists()


@pytest.mark.slow  # (6 s of pty runs: make test-slow, for make test's 5 min)
def test_the_emulator_ends_when_its_pty_peer_is_gone_and_says_so() -> None:
    emu = subprocess.Popen(
        [*CLI, "emulate", "--bus", "pty", "--duration", "600", "--quiet", "--peer-timeout", "1"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = emu.stdout.readline() if emu.stdout else ""
        filt = _run("filter", "--bus", f"slcan:{line.split()[1]}", "--epochs", "2", "--quiet")
        t0 = time.monotonic()
        _, err = emu.communicate(timeout=wall_s(30))
        took = time.monotonic() - t0
    finally:
        if emu.poll() is None:
            emu.kill()
    assert filt.returncode == 0, filt.stderr
    assert emu.returncode == 3, err
    assert "the peer closed" in err and "did not come back" in err, err
    assert took < wall_s(5.0), took  # its second of grace, not the 600 s it was asked for


def test_the_demos_hint_opens_the_viewer_from_a_fresh_shell(monkeypatch: pytest.MonkeyPatch) -> None:
    from sdins.tools.demo import _rerun_command

    monkeypatch.setenv("PATH", "/usr/bin:/bin")  # a fresh shell: the venv not activated
    cmd = _rerun_command()
    assert cmd.endswith("bin/rerun") and Path(cmd).exists(), cmd  # the venv's viewer, by its path
    monkeypatch.setenv("PATH", f"{Path(sys.executable).parent}:/usr/bin:/bin")
    assert _rerun_command() == "rerun"
