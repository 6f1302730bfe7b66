"""``sdins demo`` (``make demo``): the emulator and the service as two processes on one link.

By default over the embedded pty SLCAN link (``--bus socketcan:vcan0`` where kernel CAN exists), the
paper baseline at 6x real time: a progress line with the time left, then a summary table (time to
10 arcsec, final errors against the truth, frame statistics), the rerun recording and a PNG of the
timelines. Ctrl-C stops both processes (each ends its own files properly) and the summary and the PNG
are made of what ran.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sdins.protocol.children import spawn
from sdins.protocol.errors import SdinsError
from sdins.protocol.transport import BusSpec, open_bus, parse_bus_spec

from .cliutil import StderrProgress, check_output_path
from .demo_plot import import_plotting, read_rows, timelines_png
from .demo_relay import Relay, say
from .summary import summarize, summary_markdown

CLI = [sys.executable, "-m", "sdins.tools.cli"]  # the two processes: emulate and filter


def _progress(rows: list[dict[str, Any]], duration: float, speed: float, started: float) -> str:
    r = rows[-1]
    e, s, tr = r["est_arcsec"], r["sigma_arcsec"], r["truth_arcsec"]
    err = "" if not tr else f"beta err {e['beta'] - tr['beta']:+8.2f}  gamma err {e['gamma'] - tr['gamma']:+8.2f}"
    left = max(0.0, (duration - r["t_s"]) / speed)
    elapsed = time.monotonic() - started
    return (
        f"[demo] t={r['t_s']:6.1f}/{duration:g} s  {r['state']:9s} {err}  sigma {s['beta']:7.2f} "
        f"{s['gamma']:7.2f} arcsec  elapsed {elapsed:4.0f} s, about {left:3.0f} s left   "
    )


def _stop(procs: list[subprocess.Popen[str]], timeout_s: float = 3.0) -> None:
    """SIGINT to each process still running (each ends its own files), then SIGKILL after ``timeout_s``."""
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout_s
    for proc in procs:
        try:
            proc.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _rerun_command() -> str:
    """How to start the rerun viewer from the user's shell: ``rerun`` when it is on PATH, else the
    project's venv's (a fresh shell has not activated it)."""
    import shutil

    if shutil.which("rerun"):
        return "rerun"
    venv = Path(sys.executable).parent / "rerun"
    return os.path.relpath(venv) if venv.exists() else "rerun"


def _truth_args() -> list[str]:
    """A serial demo's truth side channel on a loopback UDP port free now."""
    from sdins.filter_service.monitor import free_port  # (the filter's package imported only for this)

    return ["--truth", f"udp:{free_port(udp=True)}"]


END_GRACE_S = 60.0  # the emulator done: the service ends on its end of stream well inside this (a VM's pace)
DEMO_RATE_HZ = 250.0  # a serial feed's demo rate at most, unless --rate: a unit's 2000 Hz at 6x is 12000 datagrams/s


def demo_rate(profile: Any) -> float:
    """A serial profile's rate for the demo: the highest it allows up to ``DEMO_RATE_HZ`` that its baud
    rate carries (the profile's own when none is lower)."""
    from sdins.protocol.serial.profile import BITS_PER_BYTE_ON_THE_LINE

    fits = [
        r
        for r in profile.rates_hz
        if r <= DEMO_RATE_HZ and r * profile.layout.length <= profile.baud / BITS_PER_BYTE_ON_THE_LINE
    ]
    return float(max(fits)) if fits else float(profile.rate_hz)


def _checked(command: list[str]) -> None:
    """A child's command line parsed by its own parser and its inputs checked by its own code, here:
    a bad input is the child's own message, at once, before any folder or process (status 2)."""
    import importlib

    from .cli import build_parser

    args = build_parser().parse_args(command)  # (the child's parser: its error line, status 2)
    importlib.import_module(f".commands.{args.command}", __package__).check(args)


@dataclass(frozen=True)
class _Plan:
    """What the demo runs, checked: both children's commands (the service's without its link, known
    once the emulator has made it), the files it writes, and the words for its lines."""

    emu_cmd: list[str]
    filter_args: list[str]
    spec: BusSpec
    serial: bool
    files: tuple[Path, Path, Path, Path]  # jsonl, rrd, png, summary.md
    link: str  # the link, said
    what: str  # the run, said: scenario, feed, speed
    title: str  # the summary's title
    duration: float
    speed: float

    def filter_cmd(self, link: str) -> list[str]:
        return ["filter", "--bus", link, *self.filter_args]


def _plan(
    *,
    out: str | Path,
    bus: str,
    scenario: str,
    seed: int,
    duration: float,
    speed: float,
    preset: str,
    rate_hz: float | None,
    feed: str | None,
    web: str | None,
    metrics: str | None,
    allow_remote: bool,
) -> _Plan:
    """Every input checked (by the children's own code, and the bus opened once where it is not a pty)
    before a folder or a process is made; the plan of the run."""
    from sdins.protocol.feeds.load import load_feed_profile

    profile = None if feed is None else load_feed_profile(feed)
    serial = profile is not None and profile.link == "serial"
    if serial and rate_hz is None:
        rate_hz = demo_rate(profile)
    if serial and bus != "pty":
        raise ValueError(f"--feed {feed} is a serial IMU: the demo runs it over a serial pty (leave --bus at pty)")
    spec = parse_bus_spec(bus)
    folder = check_output_path(out, "--out", directory=True)
    watch: list[str] = []
    if web is not None:  # (checked here too: a port in use is refused before the emulator starts)
        from sdins.filter_service.rerun_log import plan_targets

        plan_targets([f"web:{web}"], allow_remote=allow_remote, option="--web")
        watch += ["--rerun", f"web:{web}"]
    if metrics is not None:
        from sdins.filter_service.monitor import check_port_free, parse_listen

        check_port_free(parse_listen(metrics, "--metrics", allow_remote=allow_remote), "--metrics")
        watch += ["--metrics", metrics]
    if watch and allow_remote:
        watch.append("--allow-remote")
    feed_args = [] if feed is None else ["--feed", feed] + ([] if rate_hz is None else ["--rate", str(rate_hz)])
    truth_args = _truth_args() if serial else []
    emu_args = ["--scenario", scenario, "--seed", str(seed), "--duration", str(duration), "--speed", str(speed)]
    if rate_hz is not None and feed is None:
        emu_args += ["--rate", str(rate_hz)]
    files = tuple(folder / n for n in ("demo.jsonl", "demo.rrd", "demo_timelines.png", "summary.md"))
    link = "a serial pty (truth on a loopback UDP port)" if serial else bus
    plan = _Plan(
        emu_cmd=["emulate", "--bus", "serial-pty" if serial else bus, *emu_args, *feed_args, *truth_args, "--quiet"]
        + ([] if spec.is_pty else ["--go-on-stdin"]),  # (a shared bus: it starts beside the service, waits)
        filter_args=[
            "--out",
            str(files[0]),
            "--rerun",
            str(files[1]),
            *(["--idle-exit", "5"] if spec.is_pty else []),  # (a shared bus: it ends on the end of stream)
            "--preset",
            preset,
            *feed_args,
            *truth_args,
            "--quiet",
            *watch,
        ],
        spec=spec,
        serial=serial,
        files=files,  # type: ignore[arg-type]
        link=link,
        what=f"{scenario}{', ' + feed if feed else ''}, {speed:g}x real time",
        title=f"# sdins demo: {scenario}, seed {seed}, {duration:g} s at {speed:g}x over {link}, "
        f"feed {feed or 'native'}, filter {preset}",
        duration=duration,
        speed=speed,
    )
    _checked(plan.emu_cmd)
    _checked(plan.filter_cmd("serial:/dev/null" if serial else "slcan:/dev/null" if spec.is_pty else bus))
    if not spec.is_pty:  # a bus this machine cannot open is refused before any file or folder is made
        open_bus(spec).shutdown()
    return plan


def run_demo(
    *,
    out: str | Path,
    bus: str,
    scenario: str,
    seed: int,
    duration: float,
    speed: float,
    preset: str = "baseline",
    rate_hz: float | None = None,
    feed: str | None = None,
    web: str | None = None,
    metrics: str | None = None,
    allow_remote: bool = False,
) -> int:
    """Run the demo into ``out``; exit status 0, or 130 when interrupted (with the files of what ran).

    ``feed`` names an IMU profile the emulator speaks and the service reads (``docs/feeds.md``): a
    CAN profile on ``bus``, a serial one over a serial pty with the truth beside it on a loopback UDP
    port. ``web`` (``[HOST:]PORT``) also streams the service's timelines to rerun's web viewer, and
    ``metrics`` serves its ``/metrics`` and ``/status``; their URLs are printed as the service has them.
    Every input is checked (by the children's own code) before a folder or a process is made.
    """
    plan = _plan(
        out=out, bus=bus, scenario=scenario, seed=seed, duration=duration, speed=speed, preset=preset,
        rate_hz=rate_hz, feed=feed, web=web, metrics=metrics, allow_remote=allow_remote,
    )  # fmt: skip
    plan.files[0].parent.mkdir(parents=True, exist_ok=True)
    for path in plan.files:
        path.unlink(missing_ok=True)
    threading.Thread(target=import_plotting, daemon=True).start()  # ready for the PNG, even after Ctrl-C
    start = time.monotonic()
    procs: list[subprocess.Popen[str]] = []
    try:
        emu, filt, relay = _start(plan, procs)
        say(
            f"[demo] emulator ({plan.what}) -> {plan.link} -> service "
            f"({duration:g} s of pad time in about {duration / speed:.0f} s)"
        )
        interrupted = _follow(plan, emu, filt, procs, start)
        emu_out = _finish(emu, filt, relay, procs, interrupted)
    finally:
        _stop(procs, timeout_s=1.0)
    return _report(plan, emu_out, interrupted, start)


def _start(
    plan: _Plan, procs: list[subprocess.Popen[str]]
) -> tuple[subprocess.Popen[str], subprocess.Popen[str], Relay]:
    """Both children, in the order their link needs (a pty's maker first; else the service listening
    before the IMU talks), each in ``procs`` as soon as it runs; the emulator, the service, its relay."""
    spec = plan.spec
    if spec.is_pty:  # the emulator makes the link, then waits for its peer
        emu = spawn([*CLI, *plan.emu_cmd], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        procs.append(emu)
        line = emu.stdout.readline() if emu.stdout else ""
        if not line.startswith("pty: "):
            emu.wait(timeout=10)
            raise ChildFailedError(
                f"the emulator did not open a pty: {line.strip()!r} {emu.stderr.read() if emu.stderr else ''}"
            )
        filter_bus = f"{'serial' if plan.serial else 'slcan'}:{line.split()[1]}"
    else:  # a shared bus: both start at once, the emulator holding its first frame (--go-on-stdin)
        filter_bus = spec.text
        emu = spawn([*CLI, *plan.emu_cmd], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        procs.append(emu)
    filt = spawn([*CLI, *plan.filter_cmd(filter_bus)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    procs.append(filt)
    relay = Relay(filt)
    if not relay.listening(filt):  # (its own line: the service has opened the link)
        raise ChildFailedError(f"the service did not start (status {filt.poll()}): {relay.text().strip()[-600:]}")
    if not spec.is_pty:  # the service listens before the IMU starts talking
        line = emu.stdout.readline() if emu.stdout else ""  # (its "ready:" once its bus is open, or its end)
        if not line.startswith("ready: ") or emu.stdin is None:
            emu.wait(timeout=10)
            raise ChildFailedError(
                f"the emulator did not start: {line.strip()!r} {emu.stderr.read() if emu.stderr else ''}"
            )
        emu.stdin.write("go\n")
        emu.stdin.flush()  # (left open: communicate() closes it)
    return emu, filt, relay


def _follow(
    plan: _Plan,
    emu: subprocess.Popen[str],
    filt: subprocess.Popen[str],
    procs: list[subprocess.Popen[str]],
    start: float,
) -> bool:
    """The status line until the service ends (or the emulator fails); True when Ctrl-C stopped it."""
    status = StderrProgress(sys.stdout)  # (a terminal: one line over itself; a log: a line every 10 s)
    emu_ended: float | None = None
    try:
        while filt.poll() is None:
            if emu.poll() not in (None, 0):  # the emulator failed: its message now, not at the end
                break
            if emu.poll() == 0 and emu_ended is None:
                emu_ended = time.monotonic()
            if emu_ended is not None and time.monotonic() - emu_ended > END_GRACE_S:
                status.end()
                say(f"[demo] the service did not end {END_GRACE_S:g} s after the emulator: stopping it")
                _stop(procs)
                break
            rows = read_rows(plan.files[0])
            if rows:
                status.show(_progress(rows, plan.duration, plan.speed, start))
            time.sleep(0.5)  # (the status line's pace, not a synchronisation)
    except KeyboardInterrupt:
        status.end()
        say("[demo] interrupted: stopping both processes, then the summary of what ran")
        _stop(procs)
        return True
    status.end()
    return False


def _finish(
    emu: subprocess.Popen[str],
    filt: subprocess.Popen[str],
    relay: Relay,
    procs: list[subprocess.Popen[str]],
    interrupted: bool,
) -> str:
    """Both children ended (one that failed stops the other at once); the emulator's stdout, or
    :class:`ChildFailedError` with both messages."""
    if not interrupted and (filt.poll() not in (None, 0) or emu.poll() not in (None, 0)):
        _stop(procs, timeout_s=3.0)
    emu_out, emu_err = emu.communicate(timeout=30)
    filt.wait(timeout=30)
    f_err = relay.text()
    if not interrupted and (filt.returncode != 0 or emu.returncode != 0):
        raise ChildFailedError(
            f"a process failed: emulator status {emu.returncode} {emu_err.strip()[-400:]}; "
            f"service status {filt.returncode} {f_err.strip()[-400:]}"
        )
    return emu_out


def _report(plan: _Plan, emu_out: str, interrupted: bool, start: float) -> int:
    """The summary and the PNG of what ran, printed and written; the demo's status."""
    jsonl, rrd, png, summary_md = plan.files
    rows = read_rows(jsonl)
    if not rows:
        if interrupted:
            print("[demo] no epoch had closed yet: nothing to summarise", file=sys.stderr)
            return 130
        raise ChildFailedError("the service wrote no epochs")
    s = summarize(rows)
    timelines_png(rows, png)
    table = summary_markdown(s)
    emu_line = emu_out.strip().splitlines()[-1] if emu_out.strip() else ""
    title = plan.title + (f" (interrupted at t = {rows[-1]['t_s']:g} s)" if interrupted else "")
    text = f"{title}\n\n{table}\n\nemulator: {emu_line}\n"
    summary_md.write_text(text, encoding="utf-8")
    print(text)
    print(
        f"[demo] wrote {jsonl}, {rrd} (open with: {_rerun_command()} {rrd}), {png}, {summary_md} "
        f"in {time.monotonic() - start:.0f} s"
    )
    return 130 if interrupted else 0


class ChildFailedError(SdinsError):
    """A process the demo started failed during the run (its own message in the text): status 1."""
