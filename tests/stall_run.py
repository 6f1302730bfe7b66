"""Two processes over the pty SLCAN link with the service's host stopped mid-run (``kill -STOP``, then
``-CONT``): what a busy laptop, a garbage collection or a USB adapter's latency timer does to a live
service. Shared by tests/test_feeds.py (a short stall, ``make test``) and tests/test_stall.py (the
grid, ``make test-slow``)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from timing import wait_until, wall_s

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "sdins.tools.cli"]


@dataclass
class PairRun:
    """What the two processes said and wrote."""

    epochs: list[dict[str, Any]]
    filter_out: str
    filter_err: str
    filter_rc: int
    emu_out: str
    emu_rc: int

    @property
    def send_failed(self) -> int:
        """Frames the emulator gave up writing (its end line's ``send failed N``)."""
        m = re.search(r"send failed (\d+)", self.emu_out)
        assert m, self.emu_out
        return int(m.group(1))

    @property
    def sent_processed(self) -> tuple[int, int]:
        """(samples sent, samples processed) from the service's end line."""
        m = re.search(r"(\d+) samples sent, (\d+) processed", self.filter_out)
        assert m, self.filter_out + self.filter_err
        return int(m.group(1)), int(m.group(2))


def _wait_for_epoch(out: Path, n: int, timeout_s: float) -> None:
    """Until the JSON file has ``n`` epochs (a sign the stream runs, not a guess at its timing)."""
    wait_until(lambda: out.exists() and out.read_text().count('"epoch"') >= n, f"epoch {n} in {out}", timeout_s)


def run_pair(
    tmp: Path,
    feed: str,
    *,
    speed: float,
    duration_s: float,
    stalls: list[tuple[int, float]],
    scenario: str = "pad-default",
    emulate: list[str] | None = None,
    seed: int = 1,
) -> PairRun:
    """``sdins emulate --bus pty --feed FEED`` into ``sdins filter --bus slcan:PTY --feed FEED``; the
    service is stopped for ``s`` seconds once its JSON has epoch ``n``, for each ``(n, s)`` of ``stalls``."""
    args = [
        "emulate",
        "--bus",
        "pty",
        "--feed",
        feed,
        "--scenario",
        scenario,
        "--duration",
        str(duration_s),
        "--speed",
        str(speed),
        "--seed",
        str(seed),
        "--quiet",
        *(emulate or []),
    ]
    emu = subprocess.Popen([*CLI, *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    filt: subprocess.Popen[str] | None = None
    out = tmp / f"{Path(feed).stem}-{speed:g}.jsonl"
    try:
        line = emu.stdout.readline() if emu.stdout else ""
        assert line.startswith("pty: "), line
        filt = subprocess.Popen(
            [*CLI, "filter", "--bus", f"slcan:{line.split()[1]}", "--feed", feed, "--out", str(out), "--quiet"],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline = time.monotonic() + wall_s(60.0 + 2.0 * duration_s / speed)
        for n, s in stalls:
            _wait_for_epoch(out, n, 60.0 + 2.0 * duration_s / speed)
            filt.send_signal(signal.SIGSTOP)
            time.sleep(s)  # the stall itself (the stimulus, not a synchronisation)
            filt.send_signal(signal.SIGCONT)
        f_out, f_err = filt.communicate(timeout=max(1.0, deadline - time.monotonic()))
        e_out, _ = emu.communicate(timeout=60)
    finally:
        for p in (filt, emu):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGCONT)
                p.kill()
                p.wait()
    epochs = [e for e in map(json.loads, out.read_text().splitlines()) if "epoch" in e]
    return PairRun(epochs, f_out, f_err, filt.returncode, e_out, emu.returncode)


@contextmanager
def busy_cores(n: int | None = None) -> Iterator[int]:
    """Every core kept busy by another process for the duration (a loaded host); yields how many."""
    n = n or os.cpu_count() or 1
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield n
    finally:
        for p in procs:
            p.kill()
            p.wait()


def check_no_sample_invented(run: PairRun, coarse_epochs: int, bound_sigma: float = 3.5) -> None:
    """Processed equals sent; what was lost is what the feed never delivered; every epoch after the
    coarse window scored against the truth; the final level within ``bound_sigma``."""
    assert run.filter_rc == 0 and run.emu_rc == 0, run.filter_err
    sent, processed = run.sent_processed
    assert processed == sent, (sent, processed, run.epochs[-1]["feed"])
    feed = run.epochs[-1]["feed"]
    lost, readings = feed["samples"].get("lost", 0), feed["frames"]["samples"]
    early = feed["samples"].get("early", 0)
    # On a loaded host a reading now and then is a loss found and then a reading too early for its slot
    # (seen: 2 in 4000 with drops, 0 without): counted, and the count stays exact net of them.
    assert early <= max(2, sent // 1000), feed
    assert lost - early == sent - readings, feed  # lost: exactly the samples of which no frame came
    unscored = [e["epoch"] for e in run.epochs if e["epoch"] > coarse_epochs and e.get("truth_arcsec") is None]
    assert not unscored, f"epochs not scored against the truth: {unscored}"
    last = run.epochs[-1]
    for axis in ("beta", "gamma"):
        err = last["est_arcsec"][axis] - last["truth_arcsec"][axis]
        assert abs(err) < bound_sigma * last["sigma_arcsec"][axis], (axis, err, last["sigma_arcsec"][axis])
