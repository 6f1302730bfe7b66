"""``sdins bench``: benchmarks that print a table and write JSON.

One registry of parts (:data:`PARTS`): each measures (:mod:`.bench_filter`, :mod:`.bench_service`),
prints its lines and returns its keys of the JSON. A full run is every part in order (``skip_service``
leaves out those that need processes and minutes); ``--only a,b`` runs the named ones and merges them
into the JSON, each with the date it was measured.
"""

from __future__ import annotations

import json
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .bench_filter import (
    bench_adaptive_monte_carlo,
    bench_campaign,
    bench_cli_help,
    bench_codec,
    bench_monte_carlo,
    bench_step,
    machine,
)
from .cliutil import check_output_path


@dataclass(frozen=True)
class BenchOptions:
    """What ``sdins bench`` measures and where it writes (its options, with the same defaults)."""

    runs: int = 10_000  # Monte Carlo runs
    epochs: int = 120  # epochs per run
    steps: int = 2000  # scalar steps timed
    codec_frames: int = 20_000  # frames timed per codec figure
    seed: int = 7
    skip_service: bool = False  # only the parts measured in this process (the filter, the codecs, the CLI)
    service_seconds: float = 60.0  # seconds of each service run
    latency_seconds: float = 300.0  # seconds (= epochs) of each two-process latency run: a p99 of 300
    jitter_seconds: float = 30.0  # seconds of each paced run
    slcan_seconds: float = 600.0  # seconds of 100 Hz data over the pty SLCAN link (210,000 frames)
    serial_seconds: float = 30.0  # seconds of 2000 Hz STIM300 data over the serial pty a run (60,000 datagrams)
    json: str | None = "bench.json"
    readme: str | None = None  # also regenerate the performance table of this Markdown file
    only: str | None = None  # run only these parts (PARTS, by name) and merge into json
    loss_seeds: int = 40  # Monte Carlo runs a cell of the loss table
    loss_workers: int = 0  # processes for it (0: one per CPU)
    loss_doc: str | None = None  # also regenerate the loss table of this Markdown file (docs/feeds.md)


# -- the parts: each measures, prints its lines, returns its keys of the JSON -------------------------
def _monte_carlo(args: BenchOptions) -> dict[str, Any]:
    scaling = []
    for n in sorted({n for n in (100, 1000, args.runs) if n <= args.runs}):
        mc = bench_monte_carlo(n, args.epochs, args.seed)
        mc["runs_per_s"] = n / mc["total_s"]
        scaling.append(mc)
        print(
            f"  Monte Carlo {n:6d} runs x {mc['epochs']} epochs (baseline): truth {mc['truth_s']:6.2f} s, "
            f"filter {mc['filter_s']:5.2f} s, total {mc['total_s']:6.2f} s ({mc['runs_per_s']:7.0f} runs/s)"
        )
    return {"monte_carlo_scaling": scaling, "monte_carlo": scaling[-1]}


def _step(args: BenchOptions) -> dict[str, Any]:
    st = bench_step(args.steps, args.seed)
    print(
        f"  one step: ours {st['ours_us']:.2f} us (validation, Phi/Q, predict, Joseph), "
        f"filterpy predict+update {st['filterpy_us']:.2f} us (Phi/Q prebuilt): x{st['speedup']:.2f} "
        f"(x{st['speedup_min']:.2f}-{st['speedup_max']:.2f} over {st['rounds']} rounds); x, P agree to "
        f"{st['max_x_diff']:.1e}, {st['max_P_diff']:.1e} of scale over {st['steps']} steps"
    )
    return {"step": st}


def _codec(args: BenchOptions) -> dict[str, Any]:
    cd = bench_codec(args.codec_frames)
    print("  codec, microseconds per frame (ours / cantools):")
    for name, r in cd.items():
        if name == "crc":
            continue
        print(
            f"    {name:18s} decode {r['ours_decode_us']:5.2f} / {r['cantools_decode_us']:5.2f}"
            f"  (x{r['cantools_decode_us'] / r['ours_decode_us']:.1f})"
            f"   encode {r['ours_encode_us']:5.2f} / {r['cantools_encode_us']:5.2f}"
            f"  (x{r['cantools_encode_us'] / r['ours_encode_us']:.1f})"
        )
    r = cd["crc"]
    print(
        f"  E2E CRC-8/SAE-J1850 of one frame: ours {r['ours_us']:.2f} us, crccheck {r['crccheck_us']:.2f} us"
        f" (x{r['crccheck_us'] / r['ours_us']:.1f}: ours kept, above the 3x bar)"
    )
    return {"codec": cd}


def _emulator(args: BenchOptions) -> dict[str, Any]:
    from .bench_service import bench_emulator_bus, bench_emulator_fast

    ef = bench_emulator_fast(1.0)
    print(f"  emulator, 1 h of 100 Hz pad data generated and encoded: {ef['seconds']:.1f} s ({ef['frames']} frames)")
    eb = bench_emulator_bus(60.0)
    print(
        f"  emulator --fast onto a virtual bus with one receiver: {eb['frames_per_s']:.0f} frames/s "
        f"(python-can copies each frame per receiver), {eb['received']}/{eb['frames']} received"
    )
    return {"emulator_fast": ef, "emulator_bus": eb}


def _jitter(args: BenchOptions) -> dict[str, Any]:
    from .bench_service import bench_jitter

    out = {}
    for rate in (100.0, 1000.0):
        j = out[f"jitter_{rate:g}hz"] = bench_jitter(rate, args.jitter_seconds)
        print(
            f"  paced {rate:g} Hz, send-time deviation from the schedule: p50 {j['p50_us']:.0f} us, "
            f"p99 {j['p99_us']:.0f} us, max {j['max_us']:.0f} us over {j['samples']} samples"
        )
    return out


def _service(args: BenchOptions) -> dict[str, Any]:
    from .bench_report import service_row
    from .bench_service import bench_service

    sv = bench_service(args.service_seconds)  # a 1 kHz IMU at its own rate; the capacity flat out
    print("  " + ": ".join(service_row(sv)))
    return {"service_throughput": sv}


def _rerun(args: BenchOptions) -> dict[str, Any]:
    from .bench_service import bench_rerun

    rr = bench_rerun()
    print(
        f"  rerun logging (batched send_columns, headless .rrd): {rr['per_epoch_us']:.0f} us per epoch, "
        f"{100 * rr['fraction_of_1s_epoch']:.3f} % of a 1 s epoch (a 1 kHz IMU's epoch has 1000 samples)"
    )
    return {"rerun_logging": rr}


def _latency(args: BenchOptions) -> dict[str, Any]:
    from .bench_service import bench_latency, bench_latency_two_processes

    lp = bench_latency_two_processes(args.latency_seconds)
    print(
        f"  service latency at 100 Hz, emulator in its own process (pty link): epoch's last frame received "
        f"-> ERECT_Estimate sent: p50 {lp['p50_ms']:.2f} ms, p99 {lp['p99_ms']:.2f} ms, "
        f"max {lp['max_ms']:.2f} ms over {lp['epochs']} epochs"
    )
    la = bench_latency(args.service_seconds)
    print(
        f"  the same with emulator and service in one process (one GIL), virtual bus, send -> send: "
        f"p50 {la['p50_ms']:.2f} ms, p99 {la['p99_ms']:.2f} ms, max {la['max_ms']:.2f} ms"
    )
    return {"service_latency_100hz_two_processes": lp, "service_latency_100hz_one_process": la}


def _slcan(args: BenchOptions) -> dict[str, Any]:
    from .bench_links import bench_slcan_two_processes

    out: dict[str, Any] = {}
    for receiver in ("sdins", "python-can"):
        seconds = args.slcan_seconds if receiver == "sdins" else args.slcan_seconds / 3
        r = out[f"slcan_two_processes_{receiver.replace('-', '_')}"] = bench_slcan_two_processes(seconds, receiver)
        print(
            f"  two processes over the pty SLCAN link, emulate --fast -> {receiver} slcan -> service: "
            f"{r['frames_per_s']:,.0f} frames/s, {r['received']}/{r['frames']} received, {r['lost']} lost"
        )
    return out


SERIAL_TRIALS = 3


def _serial(args: BenchOptions) -> dict[str, Any]:
    from .bench_links import bench_serial_two_processes

    # (two processes on a shared host: the rate swings with how the reads fall; the median of three runs)
    runs = [bench_serial_two_processes(args.serial_seconds) for _ in range(SERIAL_TRIALS)]
    rates = sorted(r["datagrams_per_s"] for r in runs)
    r = {**sorted(runs, key=lambda x: x["datagrams_per_s"])[len(runs) // 2], "runs_datagrams_per_s": rates}
    r["lost"] = max(x["lost"] for x in runs)
    target = 20_000.0  # datagrams/s: ten times a 2 kHz IMU (issue #23)
    print(
        f"  two processes over the serial pty, emulate --feed stim300 --rate 2000 --fast -> serial -> service: "
        f"{r['datagrams_per_s']:,.0f} datagrams/s, the median of {len(runs)} ({', '.join(f'{x:,.0f}' for x in rates)}; "
        f"{r['datagrams_per_s'] / target:.2f} of the 20,000/s asked), {r['decoded']}/{r['datagrams']} decoded, "
        f"at most {r['lost']} lost; the decoder alone {r['decoder_alone_per_s']:,.0f} datagrams/s"
    )
    return {"serial_two_processes_stim300": r}


def _auth(args: BenchOptions) -> dict[str, Any]:
    from .bench_auth import bench_checks, bench_epoch_latency

    c = bench_checks(args.codec_frames)
    print(
        f"  authenticated control, per frame: E2E CRC check {c['e2e_crc_us']:.2f} us; a secured frame's check "
        f"{c['secured_ok_us']:.1f} us authentic, {c['secured_forged_us']:.1f} us forged (every candidate "
        f"freshness); an output signed {c['output_sign_us']:.1f} us, checked by a consumer "
        f"{c['output_verify_us']:.1f} us"
    )
    out: dict[str, Any] = {"auth_checks": c}
    if not args.skip_service:  # (a service run: the parts that run the service are left out with it)
        lat = out["auth_epoch_latency"] = bench_epoch_latency()
        print(
            f"  epoch latency, closing frame -> outputs sent, keys off / on: p50 {lat['off']['p50_ms']:.3f} / "
            f"{lat['on']['p50_ms']:.3f} ms, p99 {lat['off']['p99_ms']:.3f} / {lat['on']['p99_ms']:.3f} ms "
            f"over {lat['on']['epochs']} epochs"
        )
    return out


def _adaptive(args: BenchOptions) -> dict[str, Any]:
    import os

    from sdins.filter_service.config import preset

    from .bench_service import bench_latency_two_processes

    mc = bench_adaptive_monte_carlo(args.runs, args.epochs, args.seed)
    print(
        f"  adaptive Monte Carlo {mc['runs']} runs x {mc['epochs']} epochs, {mc['models']} models: truth "
        f"{mc['truth_s']:.2f} s, filter {mc['filter_s']:.2f} s, total {mc['total_s']:.2f} s "
        f"(compile or cache load first: {mc['warmup_s']:.1f} s)"
    )
    # each process on its own CPU when there are two: the emulator stands in for an IMU, which does not
    # share the service's CPU (on shared CPUs its sample generation competes with the service's epoch)
    mine = sorted(os.sched_getaffinity(0))
    cpus = (mine[0], mine[1]) if len(mine) >= 2 else None
    lp: dict[str, Any] = dict(bench_latency_two_processes(args.latency_seconds, preset("adaptive"), cpus))
    plain = bench_latency_two_processes(args.latency_seconds, None, cpus)  # the same run's plain service
    lp["plain"] = plain
    where = f" (emulator on CPU {cpus[0]}, service on CPU {cpus[1]})" if cpus else ""
    print(
        f"  adaptive service latency at 100 Hz, emulator in its own process (pty link){where}: "
        f"p50 {lp['p50_ms']:.2f} ms, p99 {lp['p99_ms']:.2f} ms, max {lp['max_ms']:.2f} ms over {lp['epochs']} "
        f"epochs; the plain service just after: p50 {plain['p50_ms']:.2f}, p99 {plain['p99_ms']:.2f}, "
        f"max {plain['max_ms']:.2f} ms"
    )
    return {"adaptive_monte_carlo": mc, "adaptive_latency_100hz_two_processes": lp}


LOSS_BEGIN = "<!-- loss-table: generated by sdins bench --only loss --loss-doc docs/feeds.md -->"
LOSS_END = "<!-- loss-table end -->"


def _loss(args: BenchOptions) -> dict[str, Any]:
    from .bench_loss import loss_table, render_table

    t = loss_table(args.loss_seeds, args.loss_workers or None, progress=print)
    table = render_table(t)
    print(table)
    if args.loss_doc:
        doc = Path(args.loss_doc)
        text = doc.read_text(encoding="utf-8")
        a, b = text.index(LOSS_BEGIN) + len(LOSS_BEGIN), text.index(LOSS_END)
        doc.write_text(text[:a] + "\n" + table + "\n" + text[b:], encoding="utf-8")
        print(f"  updated the loss table of {doc}")
    return {"loss": t}


def _bridge(args: BenchOptions) -> dict[str, Any]:
    from .bench_loss import bridge_cost

    c = bridge_cost()
    cl, lo, ep = c["clean"], c["lossy"], c["epoch_close"]
    print(
        f"  the bridge, j1939 at 100 Hz: the sampler {cl['sampler_us_per_sample']:.1f} us a sample clean, "
        f"{lo['sampler_us_per_sample']:.1f} us with {100 * c['drop']:g} % of the frames lost ({lo['bridged']} of "
        f"{lo['samples']} bridged); the whole service {cl['service_us_per_frame']:.1f} / "
        f"{lo['service_us_per_frame']:.1f} us a frame; an epoch's step {ep['plain_us']:.1f} us, with a "
        f"bridge's charge and the shadow filter {ep['owed_us']:.1f} us"
    )
    return {"bridge_cost": c}


def _replay(args: BenchOptions) -> dict[str, Any]:
    from .bench_replay import DURATION_S, bench_replay
    from .bench_report import stages_text

    rows = bench_replay(DURATION_S)
    for r in rows:
        unit = "frames" if r["feed"] != "stim300" else "datagrams"
        reader = "python-can's LogReader" if unit == "frames" else "the capture's plain read"
        print(
            f"  sdins filter --replay, {DURATION_S:g} s of {r['feed']} at {r['rate_hz']:g} Hz "
            f"({r['items']:,} {unit}): {r['service_s']:.2f} s, start-up {r['startup_s']:.2f} s, "
            f"{r['service_per_s']:,.0f} {unit}/s at the margin; {reader} {r['reader_s']:.3f} s "
            f"({r['reader_per_s']:,.0f}/s): the service {r['ratio_to_reader']:.1f}x its time"
        )
        if "stages" in r:
            print(f"    {r['feed']}, in one process: {stages_text(**r['stages'])}")
    return {"replay": {"duration_s": DURATION_S, "rows": rows}}


def _campaign(args: BenchOptions) -> dict[str, Any]:
    return {"campaign": bench_campaign()}


def _cli(args: BenchOptions) -> dict[str, Any]:
    r = bench_cli_help()
    print(
        f"  sdins filter --help: median {r['median_s'] * 1e3:.0f} ms, max {r['max_s'] * 1e3:.0f} ms "
        f"over {r['repeats']} starts"
    )
    return {"cli_help": r}


@dataclass(frozen=True)
class Part:
    """A benchmark part: its name (``--only``), its run, and whether it needs processes and minutes."""

    name: str
    run: Callable[[BenchOptions], dict[str, Any]]
    service: bool = False


#: Every part, in the order a full run measures them.
PARTS: tuple[Part, ...] = (
    Part("monte_carlo", _monte_carlo),
    Part("step", _step),
    Part("codec", _codec),
    Part("emulator", _emulator, service=True),
    Part("jitter", _jitter, service=True),
    Part("service", _service, service=True),
    Part("rerun", _rerun, service=True),
    Part("latency", _latency, service=True),
    Part("slcan", _slcan, service=True),
    Part("serial", _serial, service=True),
    Part("auth", _auth),
    Part("adaptive", _adaptive, service=True),
    Part("campaign", _campaign, service=True),
    Part("replay", _replay, service=True),
    Part("bridge", _bridge),
    Part("loss", _loss, service=True),
    Part("cli", _cli),
)


def run_bench(args: BenchOptions) -> int:
    """Run the benchmarks (:data:`PARTS`), print the table, write the JSON (and the docs' table)."""
    if args.json:
        check_output_path(args.json, "--json", suffixes=(".json",))
    if args.readme:
        from .bench_report import BEGIN

        if BEGIN not in Path(args.readme).read_text(encoding="utf-8"):
            raise ValueError(f"--table {args.readme}: no generated-table marker in it")
    results: dict[str, Any] = {"python": platform.python_version(), "numpy": np.__version__, "machine": machine()}
    if args.only:
        return _run_only(args, results)
    print("sdins bench")
    for part in PARTS:
        if not (part.service and args.skip_service):
            results.update(part.run(args))
    _write(args, results)
    return 0


def _run_only(args: BenchOptions, results: dict[str, Any]) -> int:
    """Run the named parts and merge them into the existing JSON (each part keeps its own date)."""
    names = [p for p in (args.only or "").split(",") if p]
    by_name = {p.name: p for p in PARTS}
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise ValueError(f"--only {args.only}: unknown part(s) {', '.join(unknown)}; expected {', '.join(by_name)}")
    old: dict[str, Any] = {}
    if args.json and Path(args.json).exists():
        old = json.loads(Path(args.json).read_text(encoding="utf-8"))
    print(f"sdins bench --only {args.only}")
    new: dict[str, Any] = {}
    for part in PARTS:  # (in the registry's order, whatever the order asked)
        if part.name in names:
            new.update(part.run(args))
    today = time.strftime("%Y-%m-%d")
    for value in new.values():
        if isinstance(value, dict):
            value["measured"] = today
    _write(args, {**old, **new})
    return 0


def _write(args: BenchOptions, results: dict[str, Any]) -> None:
    """The JSON (``--json``) and the docs' generated table (``--table``)."""
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
        print(f"  wrote {args.json}")
    if args.readme:
        from .bench_report import update_readme

        update_readme(Path(args.readme), results)
        print(f"  updated the performance table of {args.readme}")
