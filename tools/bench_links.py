"""The links across processes, as a user runs them: the pty SLCAN link (ours beside python-can's own
slcan) and a serial IMU's pty, each from ``sdins emulate --fast`` in its own process to the service
here; and the serial decoder alone on the same bytes."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import can
import numpy as np

from sdins.filter_service.live import run_live
from sdins.filter_service.outputs import Outputs
from sdins.filter_service.service import ErectionService
from sdins.protocol.transport import open_bus


@contextmanager
def emulator_on_pty(
    args: Sequence[str], preexec: Callable[[], None] | None = None
) -> Iterator[tuple[subprocess.Popen[str], str]]:
    """``sdins emulate ARGS --quiet`` in a process of its own (a pty bus in ``ARGS``), and the pty's
    path, read from its first line; the process killed on the way out if it still runs."""
    emu = subprocess.Popen(
        [sys.executable, "-m", "sdins.tools.cli", "emulate", *args, "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        preexec_fn=preexec,
    )
    try:
        line = emu.stdout.readline() if emu.stdout else ""
        if not line.startswith("pty: "):
            raise RuntimeError(f"the emulator did not open its pty: {line!r}")
        yield emu, line.split()[1]
    finally:
        if emu.poll() is None:
            emu.kill()
            emu.wait()


def bench_slcan_two_processes(seconds: float = 600.0, receiver: str = "sdins") -> dict[str, Any]:
    """Throughput of the cross-process link as a user runs it: ``sdins emulate --bus pty --fast`` in its
    own process, the filter's runtime here (``open_bus`` -> ``ErectionService`` -> ``run_live``) on our
    SLCAN bus (``receiver="sdins"``) or on python-can's own ``slcan`` interface (``"python-can"``).
    Frames per second from the first frame received to the last; lost = sent - received."""
    import re

    args = ["--bus", "pty", "--scenario", "baseline", "--duration", str(seconds), "--fast"]
    first = last = 0.0
    with emulator_on_pty(args) as (emu, path):
        if receiver == "sdins":
            bus = open_bus(f"slcan:{path}")
        else:
            bus = can.Bus(interface="slcan", channel=path, sleep_after_open=0)
        service = ErectionService()
        outputs = Outputs(service, bus=bus)
        original = service.handle

        def handle(msg: Any) -> Any:
            nonlocal first, last
            last = time.perf_counter()
            if not first:
                first = last
            return original(msg)

        service.handle = handle  # type: ignore[method-assign,assignment]
        try:
            result = run_live(service, bus, outputs, stop=threading.Event(), idle_exit_s=3.0)
        finally:
            try:
                bus.shutdown()
            except can.CanError:
                pass
        out, _ = emu.communicate(timeout=60)
    m = re.search(r"sent (\d+) frames", out)
    sent = int(m.group(1)) if m else -1
    received = service.rx.total
    return {
        "receiver": receiver,
        "frames": sent,
        "received": received,
        "lost": sent - received,
        "seconds": last - first,
        "frames_per_s": received / (last - first),
        "epochs": outputs.epochs,
        "end": result.end.value,
    }


def bench_serial_two_processes(seconds: float = 30.0, feed: str = "stim300", rate_hz: float = 2000.0) -> dict[str, Any]:
    """Throughput of a serial IMU's link as a user runs it: ``sdins emulate --bus serial-pty:LINK --feed
    FEED --rate R --fast`` in its own process (the pty takes the bytes as fast as the reader drains
    them), the filter's runtime here (``SerialReader`` -> ``ErectionService.handle`` -> ``run_live``)
    with the feed's filter. Datagrams per second from the first read to the last; lost = sent - decoded.
    Beside it, the decoder alone on the same bytes in memory (framer and scaling, no filter)."""
    import re
    import tempfile
    from pathlib import Path

    from sdins.filter_service.feed_setup import FeedSetup, feed_filter_config
    from sdins.protocol.feeds.load import load_feed_profile
    from sdins.protocol.serial.port import SerialReader
    from sdins.protocol.serial.profile import SerialProfile, with_rate

    p = load_feed_profile(feed)
    if not isinstance(p, SerialProfile):
        raise ValueError(f"{feed}: not a serial profile")
    p = with_rate(p, rate_hz)
    with tempfile.TemporaryDirectory() as tmp:
        link = Path(tmp) / "imu"
        args = ["--bus", f"serial-pty:{link}", "--feed", feed, "--rate", f"{rate_hz:g}", "--scenario", "pad-default"]
        args += ["--duration", str(seconds), "--fast", "--peer-timeout", "5"]
        first = last = 0.0
        with emulator_on_pty(args) as (emu, _):
            reader = SerialReader(str(link), p.baud)  # (run_live takes a bus, a serial reader or a Link)
            service = ErectionService(feed_filter_config(p), feed=FeedSetup(p))
            original = service.handle

            def handle(item: object) -> Any:
                nonlocal first, last
                last = time.perf_counter()
                if not first:
                    first = last
                return original(item)

            service.handle = handle  # type: ignore[method-assign]
            outputs = Outputs(service)
            try:
                result = run_live(service, reader, outputs, stop=threading.Event(), idle_exit_s=3.0)
            finally:
                outputs.close()
                reader.close()
            out, _ = emu.communicate(timeout=60)
    m = re.search(r"sent (\d+) datagrams", out)
    sent = int(m.group(1)) if m else -1
    counts = service.front.decoder.counts  # type: ignore[union-attr]
    decoded = counts["datagrams"]
    return {
        "feed": feed,
        "rate_hz": rate_hz,
        "datagrams": sent,
        "decoded": decoded,
        "lost": sent - decoded,
        "noise_bytes": counts["noise_bytes"],
        "seconds": last - first,
        "datagrams_per_s": decoded / (last - first) if last > first else 0.0,
        "decoder_alone_per_s": _serial_decoder_alone_per_s(p),
        "end": result.end.value,
    }


def _serial_decoder_alone_per_s(p: Any, n: int = 20_000) -> float:
    """Datagrams per second through the serial decoder alone (framer and scaling, no filter): ``n``
    datagrams of profile ``p`` in memory, fed as a port's 4096-byte reads."""
    from sdins.protocol.serial.codec import SerialDecoder
    from sdins.protocol.serial.encode import SerialEncoder

    rng = np.random.default_rng(1)
    stream = b"".join(SerialEncoder(p).datagrams(rng.normal(0, 1e-6, (n, 3)), rng.normal(0, 1e-4, (n, 3))))
    dec = SerialDecoder(p)
    t0 = time.perf_counter()
    for i in range(0, len(stream), 4096):  # (a port's reads)
        dec.feed(stream[i : i + 4096], 0.0)
    return n / (time.perf_counter() - t0)
