"""``sdins bench --only replay``: ``sdins filter --replay`` of 600 s recordings beside the plain reader.

What a user replaying field recordings waits on: each recording (the contract's native frames, a J1939
IMU's, a STIM300's serial capture) is read once by what a user would pick to read it alone (python-can's
``LogReader``; the capture's own reader, :func:`~sdins.protocol.serial.capture.read_capture`), then
replayed by ``sdins filter --replay`` as a user runs it, a process of its own. The start-up is the same
command on the recording's first second; the service's rate is at the margin (the 600 s run less
the 1 s one), so that start-up and rate are told apart.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NotRequired, TypedDict

import can

from sdins.emulator.emulate import Emulator
from sdins.emulator.scenario import load_scenario
from sdins.protocol.feeds.load import load_feed_profile
from sdins.protocol.serial.capture import CaptureWriter, read_capture
from sdins.protocol.serial.profile import SerialProfile, with_rate

#: (profile, rate in Hz: None for the profile's own or the scenario's) replayed, in order
RECORDINGS: tuple[tuple[str, float | None], ...] = (("native", None), ("j1939", None), ("stim300", 500.0))
DURATION_S = 600.0
START_S = 1.0  # the recording's first second: the start-up's run
SEED = 3
STAGED = ("j1939",)  # the recordings whose replay is also timed stage by stage (:func:`stages`)
STAGE_REPEATS = 3  # ... each stage the least of this many runs
STARTS = 3  # the start-up: the least of this many runs (the first may compile or load caches)


class StageFigures(TypedDict):
    """Where a CAN feed's replay spends its time, in one process (s): each stage of the service's path
    alone over the whole recording, read into memory first (the file's reading is the reader's row)."""

    decode_s: float  # the feed's decoder (:class:`~sdins.protocol.feeds.FeedDecoder`): frames to readings
    sample_s: float  # the sampler (:class:`~sdins.filter_service.feed.FeedSampler`): readings to samples
    service_s: float  # the whole service (``run_replay`` of the frames): the two, the filter and the epochs
    rest_s: float  # service_s less the two: the strapdown, the filter, the epochs and the outputs' events


class ReplayFigures(TypedDict):
    """One recording's figures (s, frames or datagrams)."""

    feed: str
    rate_hz: float
    items: int  # frames (CAN) or datagrams (serial) in the 600 s recording
    reader_s: float  # the plain reader over the whole file
    reader_per_s: float
    service_s: float  # sdins filter --replay of the whole file, the process's wall time
    startup_s: float  # ... of its first second
    service_per_s: float  # items / (service_s - startup_s): the rate at the margin
    ratio_to_reader: float  # (service_s - startup_s) / reader_s
    stages: NotRequired[StageFigures]  # the CAN feeds of STAGED: where the service's time goes


class _Line:
    """A serial line that keeps nothing (the emulator writes it; its recording is the capture)."""

    def write(self, data: bytes) -> bool:
        return True


def record(feed: str, rate_hz: float | None, folder: Path, duration_s: float = DURATION_S) -> tuple[Path, float]:
    """``duration_s`` of pad-default through ``feed``, as fast as possible, recorded into ``folder``
    (``.log`` for CAN, ``.sdser`` for a serial profile); returns the file and its rate, Hz."""
    sc = load_scenario("pad-default")
    profile = None
    if feed != "native":
        profile = load_feed_profile(feed)
        if rate_hz is not None and isinstance(profile, SerialProfile):
            profile = with_rate(profile, rate_hz)
        sc = sc.at_rate(1.0 / profile.period_s)
    rate = 1.0 / sc.period_s
    if isinstance(profile, SerialProfile):
        path = folder / f"{feed}.sdser"
        Emulator(sc, _Line(), seed=SEED, speed=None, feed=profile, record=path).run(duration_s)  # type: ignore[arg-type]
        return path, rate
    path = folder / f"{feed}.log"
    with can.Bus(interface="virtual", channel=f"bench-replay-{feed}", receive_own_messages=False) as bus:
        Emulator(sc, bus, seed=SEED, speed=None, feed=profile, record=path).run(duration_s)
    return path, rate


def _head(path: Path, seconds: float, baud: int | None, out: Path) -> Path:
    """The recording's first ``seconds``, written to ``out`` in its own form."""
    if baud is not None:
        with CaptureWriter(out, baud) as w:
            t0 = None
            for t, data in read_capture(path, baud):
                t0 = t if t0 is None else t0
                if t - t0 > seconds:
                    break
                w.write(data, t)
        return out
    with can.Logger(str(out)) as log:
        t0 = None
        for msg in can.LogReader(str(path)):
            t0 = msg.timestamp if t0 is None else t0
            if msg.timestamp - t0 > seconds:
                break
            log(msg)
    return out


def _read_plain(path: Path, baud: int | None) -> tuple[int, float]:
    """The file read alone: its frames (python-can's LogReader) or datagrams' reads; (count, s)."""
    t = time.perf_counter()
    n = 0
    if baud is None:
        for _ in can.LogReader(str(path)):
            n += 1
    else:
        for _ in read_capture(path, baud):
            n += 1
    return n, time.perf_counter() - t


def _replay_s(path: Path, feed: str, rate_hz: float, folder: Path) -> float:
    """``sdins filter --replay`` of ``path`` in a process of its own, as a user runs it: its wall time, s."""
    argv = [sys.executable, "-m", "sdins.tools.cli", "filter", "--replay", str(path), "--quiet"]
    argv += ["--out", str(folder / f"{path.stem}.jsonl")]
    if feed != "native":
        argv += ["--feed", feed, "--rate", f"{rate_hz:g}"]
    # as a user's Python runs it: it keeps the modules' bytecode (a host that sets PYTHONDONTWRITEBYTECODE,
    # as the machines this project is built on do, compiles every module a replay imports at each start:
    # about 0.2 s, measured 2026-12-25)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    t = time.perf_counter()
    r = subprocess.run(argv, capture_output=True, text=True, check=False, env=env)
    wall = time.perf_counter() - t
    if r.returncode != 0:
        raise RuntimeError(f"sdins filter --replay {path.name} ended {r.returncode}: {r.stderr.strip()[-400:]}")
    return wall


def stages(path: Path, feed: str, rate_hz: float, repeats: int = STAGE_REPEATS) -> StageFigures:
    """The replay of CAN feed ``feed``'s recording ``path`` (at ``rate_hz``) stage by stage, in this
    process: the decoder alone over its frames, the sampler alone over the readings, then the whole
    service (as ``sdins filter --replay`` builds it) over the same frames; each the least of
    ``repeats`` runs, made anew each time (a host's noise only adds time)."""
    from sdins.filter_service.feed import FeedSampler
    from sdins.filter_service.live import run_replay
    from sdins.protocol.feeds import FeedDecoder, FeedProfile
    from sdins.protocol.record import replay
    from sdins.tools.cli import build_parser
    from sdins.tools.commands.filter_setup import check

    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats!r}")
    profile = load_feed_profile(feed)
    if not isinstance(profile, FeedProfile):
        raise ValueError(f"stages: {feed!r} is not a CAN feed profile")
    frames = list(replay(path))
    args = build_parser().parse_args(["filter", "--replay", str(path), "--feed", feed, "--rate", f"{rate_hz:g}"])
    decode_s = sample_s = service_s = math.inf
    for _ in range(repeats):
        decoder = FeedDecoder(profile)
        t = time.perf_counter()
        readings = [r for msg in frames for r in decoder.feed(msg)]
        decode_s = min(decode_s, time.perf_counter() - t)
        sampler = FeedSampler(profile)
        t = time.perf_counter()
        for r in readings:
            sampler.add(r)
        sample_s = min(sample_s, time.perf_counter() - t)
        service = check(args)
        t = time.perf_counter()
        run_replay(service, frames)
        service_s = min(service_s, time.perf_counter() - t)
    return StageFigures(
        decode_s=decode_s, sample_s=sample_s, service_s=service_s, rest_s=service_s - decode_s - sample_s
    )


def bench_replay(duration_s: float = DURATION_S, progress: bool = True) -> list[ReplayFigures]:
    """Each of :data:`RECORDINGS`: recorded, read plainly, replayed (module docstring)."""
    out: list[ReplayFigures] = []
    with tempfile.TemporaryDirectory(prefix="sdins-bench-replay-") as tmp:
        folder = Path(tmp)
        for feed, rate in RECORDINGS:
            if progress:
                print(f"  recording {duration_s:g} s of {feed} ...", flush=True)
            path, rate_hz = record(feed, rate, folder, duration_s)
            profile = None if feed == "native" else load_feed_profile(feed)
            baud = profile.baud if isinstance(profile, SerialProfile) else None
            n, reader_s = _read_plain(path, baud)
            if baud is not None:
                n = round(duration_s * rate_hz)  # (the datagrams, one a sample: the reads hold several)
            head = _head(path, START_S, baud, folder / f"head-{path.name}")
            startup_s = min(_replay_s(head, feed, rate_hz, folder) for _ in range(STARTS))  # (caches warm)
            service_s = _replay_s(path, feed, rate_hz, folder)
            margin = max(service_s - startup_s, 1e-9)
            row = ReplayFigures(
                feed=feed,
                rate_hz=rate_hz,
                items=n,
                reader_s=reader_s,
                reader_per_s=n / reader_s,
                service_s=service_s,
                startup_s=startup_s,
                service_per_s=n / margin,
                ratio_to_reader=margin / reader_s,
            )
            if feed in STAGED:
                if progress:
                    print(f"  {feed}: the replay stage by stage ...", flush=True)
                row["stages"] = stages(path, feed, rate_hz)
            out.append(row)
    return out
