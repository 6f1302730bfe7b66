"""No process outlives its parent: ``sdins demo`` (its emulator and service) and ``sdins filter --rerun web
--metrics`` (its rerun server) killed by SIGINT, SIGTERM and SIGKILL leave none of their processes 5 s
later (the process table read by PID), and the ports are free. ``make test-slow``: a demo's start costs
seconds."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from netutil import listeners
from timing import wait_until, wall_s

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "sdins.tools.cli"]
SIGNALS = {"sigint": signal.SIGINT, "sigterm": signal.SIGTERM, "sigkill": signal.SIGKILL}
GONE_S = 5.0  # after the kill, every descendant is gone within this (the bound)


def _children() -> dict[int, list[int]]:
    """Every process's children, from /proc (the process table)."""
    out: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        out.setdefault(ppid, []).append(int(entry))
    return out


def _descendants(pid: int) -> set[int]:
    tree, found, todo = _children(), set(), [pid]
    while todo:
        for child in tree.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # (a zombie has ended; its parent reaps it)


def _kill_and_check(proc: subprocess.Popen[str], sig: signal.Signals, expect: int, ports: list[int] = ()) -> None:  # type: ignore[assignment]
    kids = _descendants(proc.pid)
    assert kids, "the command started no process"
    proc.send_signal(sig)
    try:
        proc.communicate(timeout=wall_s(30.0))
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    if sig is not signal.SIGKILL:
        assert proc.returncode == expect, (sig, proc.returncode)
    deadline = time.monotonic() + wall_s(GONE_S)
    kids |= _descendants(proc.pid)  # (and any a child started meanwhile)
    while (any(_alive(k) for k in kids) or any(listeners(p) for p in ports)) and time.monotonic() < deadline:
        kids |= {g for k in list(kids) for g in _descendants(k)}
        time.sleep(0.05)  # (a poll's pace: it ends once they are gone, at most wall_s(GONE_S))
    left = sorted(k for k in kids if _alive(k))
    for k in left:  # (a failure leaves nothing either)
        os.kill(k, signal.SIGKILL)
    assert not left, f"{sig.name}: processes {left} outlived their parent"
    for port in ports:
        assert not listeners(port), f"{sig.name}: port {port} still open {wall_s(GONE_S):.0f} s after"


@pytest.mark.parametrize("how", SIGNALS)
def test_a_killed_demo_leaves_no_process(how: str, tmp_path: Path) -> None:
    out = tmp_path / "demo"
    proc = subprocess.Popen(
        [*CLI, "demo", "--out", str(out), "--duration", "120", "--speed", "2"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        wait_until(lambda: (out / "demo.jsonl").exists() and '"epoch"' in (out / "demo.jsonl").read_text(),
                   "the demo's first epoch", 60.0, poll_s=0.1)  # fmt: skip
        _kill_and_check(proc, SIGNALS[how], 130)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


@pytest.mark.parametrize("how", SIGNALS)
def test_a_killed_service_with_a_web_viewer_and_metrics_leaves_no_process(how: str, tmp_path: Path) -> None:
    from sdins.filter_service.monitor import free_port

    web, metrics = free_port(), free_port()
    emu = subprocess.Popen(
        [*CLI, "emulate", "--bus", "pty", "--duration", "600", "--speed", "1", "--quiet"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert emu.stdout is not None
        line = emu.stdout.readline()
        assert line.startswith("pty: "), line
        out = tmp_path / "f.jsonl"
        proc = subprocess.Popen(
            [*CLI, "filter", "--bus", f"slcan:{line.split()[1]}", "--out", str(out), "--rerun", f"web:{web}",
             "--metrics", str(metrics), "--quiet"],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            wait_until(lambda: out.exists() and '"epoch"' in out.read_text(), "the service's first epoch", 60.0, 0.1)
            wait_until(lambda: bool(listeners(web)) and bool(listeners(metrics)), "the servers listening", 30.0)
            _kill_and_check(proc, SIGNALS[how], 130, ports=[web, metrics])
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    finally:
        emu.kill()
        emu.communicate()
