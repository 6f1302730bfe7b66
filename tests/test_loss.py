"""Honest under loss, through the whole service: a lost frame, datagram or burst is bridged where it was
lost, charged to the states it disturbs, and said in the JSON (``feed.samples``: bridged, gaps by
length, the share of the sigma the losses added); junk is not a loss; running sums lose nothing.
The 40-seed table over every profile is ``sdins bench --only loss`` (docs/feeds.md)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
from feed_runs import replay_feed

from sdins.emulator.frames import FrameSource
from sdins.emulator.scenario import Window, load_scenario
from sdins.filter_service.feed import FeedSampler
from sdins.filter_service.feed_setup import FeedSetup, feed_filter_config
from sdins.filter_service.outputs import loss_text
from sdins.protocol.codec import Codec
from sdins.protocol.feeds import FeedDecoder, Reading, load_profile
from sdins.protocol.feeds.load import load_feed_profile
from sdins.protocol.serial.profile import with_rate
from sdins.tools.harness import run_scenario

AXES = ("beta", "gamma")


def _frames(profile: str, seconds: float, seed: int, drop: Any = None) -> list[can.Message]:
    """A pad-default recording of ``profile``'s frames and the truth, each stamped at its sample's end;
    ``drop(k, i)`` True loses the i-th IMU frame of sample k."""
    p = load_profile(profile)
    sc = load_scenario("pad-default").at_rate(1.0 / p.period_s)
    src = FrameSource(sc, Codec.load(), seed, feed=p)
    out, nth = [], {}
    for fr in src.next(round(seconds / p.period_s)):
        if fr.imu:
            i = nth[fr.k] = nth.get(fr.k, -1) + 1
            if drop is not None and drop(fr.k, i):
                continue
        msg = can.Message(arbitration_id=fr.arbitration_id, data=fr.data, is_extended_id=fr.extended)
        msg.timestamp = (fr.k + 1) * p.period_s
        out.append(msg)
    return out


def _sampled(profile: str, frames: list[can.Message]) -> tuple[list[Any], FeedSampler]:
    """The feed's frames of ``frames`` through its decoder and a sampler: the samples, the sampler."""
    p = load_profile(profile)
    dec, s = FeedDecoder(p), FeedSampler(p)
    out = []
    for m in frames:
        if dec.message_for(m) is not None:
            out += s.add_many(dec.feed(m))
    return out + s.add_many(dec.flush()) + s.flush(), s


def test_one_lost_frame_is_one_bridged_sample_charged_to_the_level(tmp_path: Path) -> None:
    """J1939's ACCS of one sample lost (its ARI came): one sample bridged, a gap of one; the level
    moves by less than the sigma it added, and the share of the sigma the loss added is said."""
    clean, _ = replay_feed(_frames("j1939", 60, 4), "j1939", tmp_path / "a.jsonl")
    lossy, _ = replay_feed(_frames("j1939", 60, 4, lambda k, i: k == 2500 and i == 0), "j1939", tmp_path / "b.jsonl")
    assert len(lossy) == len(clean) == 60
    s = lossy[-1]["feed"]["samples"]
    assert s["bridged"] == 1 and s["gaps"] == {"1": 1} and s["imputed"] == 1, s
    assert 0.0 < s["sigma_share"]["beta"] < 1.0 and 0.0 < s["sigma_share"]["gamma"] < 1.0
    assert "bridged" not in clean[-1]["feed"]["samples"] and "sigma_share" not in clean[-1]["feed"]["samples"]
    for a in AXES:
        added = np.sqrt(lossy[-1]["sigma_arcsec"][a] ** 2 - clean[-1]["sigma_arcsec"][a] ** 2)
        assert added > 0.0
        # the loss's effect on the level: within 3 of the sigma it added (a seeded draw, not a bound)
        assert abs(lossy[-1]["est_arcsec"][a] - clean[-1]["est_arcsec"][a]) < 3.0 * added, a
    assert lossy[:24] == clean[:24]  # (before the loss, at 25 s: the same epochs, bit for bit)
    _check_metrics(lossy[-1])


def _check_metrics(record: dict[str, Any]) -> None:
    """``/metrics`` of an epoch's JSON line says what its ``feed.samples`` says of the losses."""
    from prometheus_client import generate_latest
    from prometheus_client.parser import text_string_to_metric_families

    from sdins.filter_service.monitor import ServiceMonitor, parse_listen

    mon = ServiceMonitor(parse_listen("127.0.0.1:0", "--metrics"))
    try:
        mon.epoch(record)
        fams = {f.name: f for f in text_string_to_metric_families(generate_latest(mon.registry).decode())}
    finally:
        mon.close()
    samples = record["feed"]["samples"]
    got = {x.labels["kind"]: x.value for x in fams["sdins_feed_samples"].samples if x.name.endswith("_total")}
    assert got == {k: float(v) for k, v in samples.items() if isinstance(v, int)}
    gaps = {x.labels["length"]: x.value for x in fams["sdins_feed_gaps"].samples if x.name.endswith("_total")}
    assert gaps == {k: float(v) for k, v in samples["gaps"].items()}
    share = {x.labels["angle"]: x.value for x in fams["sdins_loss_sigma_share"].samples}
    assert share == samples["sigma_share"]


def test_the_issues_lossy_replay_is_within_its_sigma_and_says_what_it_cost(tmp_path: Path) -> None:
    """The run the issue measured (j1939 on pad-default, 1 % of the frames lost, seed 8): it was 15.6
    sigma off with the lossless sigma; now the sigma carries the loss, and the level is within it."""
    sc = load_scenario("pad-default")
    sc = dataclasses.replace(sc, faults=dataclasses.replace(sc.faults, drop_rate=0.01))
    p = load_profile("j1939")
    r = run_scenario(sc, 8, 121, config=feed_filter_config(p), feed=FeedSetup(p))
    clean = run_scenario(load_scenario("pad-default"), 8, 121, config=feed_filter_config(p), feed=FeedSetup(p))
    e, s = r.errors(), r.sigmas()
    for t in (60, 120):
        z = np.abs(e[t - 1, 1:] / s[t - 1, 1:])
        assert np.all(z < 3.0), (t, z)
    assert np.all(s[119, 1:] > clean.sigmas()[119, 1:])
    samples = r.epochs[-1].feed["samples"]
    assert samples["bridged"] == samples["imputed"] > 100 and samples["gaps"]["1"] > 100
    assert loss_text(r.epochs[-1].feed).startswith(f"  bridged {samples['bridged']} (")


def test_a_whole_sample_the_arrival_clock_finds_lost_is_bridged_where_it_was_lost(rng: np.random.Generator) -> None:
    """J1939 has no counter: a sample lost whole is found by the clock half a second later. The samples
    after it wait for the clock's word, so the bridge fills the hole at its place, from both sides."""
    p = load_profile("j1939")
    s = FeedSampler(p)
    out = []
    rate = 1e-3 * np.sin(np.arange(3000) * 0.01)
    for k in range(3000):
        if k == 2000:
            continue
        r = Reading((k + 1) * 0.01 + float(rng.uniform(0, 0.002)), None, np.full(3, rate[k]), np.array([0, 0, 9.8]))
        out += s.add(r)
    out += s.flush()
    idx = [x.index for x in out]
    assert idx == list(range(3000)), "every slot once, in order"
    hole = out[2000]
    assert hole.gap == 1 and hole.imputed_dtheta and hole.imputed_dv and hole.bridge_var is not None
    # the rate there, from both sides (body = mount @ sensor: the profile's permutation)
    want = p.mount @ np.full(3, (rate[1999] + rate[2001]) / 2 * 0.01)
    assert hole.dtheta == pytest.approx(want, rel=1e-9)
    assert s.stats["lost"] == 1


def test_a_bosch_frame_lost_keeps_the_axes_its_sample_did_get() -> None:
    out, s = _sampled("bosch-mm7", _frames("bosch-mm7", 20, 3, lambda k, i: k == 1200 and i == 1))
    hole = next(x for x in out if x.index == 1200)
    assert hole.bridge_var is not None and hole.imputed_dtheta and hole.imputed_dv
    v = hole.bridge_var.reshape(2, 3)
    assert np.count_nonzero(v[0]) == 1 and np.count_nonzero(v[1]) == 1, "one axis of each instrument bridged"
    assert s.bridge.bridged == 1 and s.stats["lost"] == 0


def test_an_xsens_sample_whose_time_frame_was_lost_keeps_its_data() -> None:
    """Its DeltaV and DeltaQ came: placed between the samples around it (``time_inferred``), nothing bridged."""
    p = load_profile("xsens-mti")
    first = p.messages.index(p.time_signal.message)  # (the time frame is sent first)
    out, s = _sampled("xsens-mti", _frames("xsens-mti", 20, 3, lambda k, i: k == 900 and i == first))
    assert [x.index for x in out] == list(range(2000))
    assert s.stats["time_inferred"] == 1 and s.bridge.bridged == 0 and not s.stats["lost"]


def test_running_sums_lose_nothing_when_datagrams_are_lost() -> None:
    """The integrated STIM300: 3 % of its datagrams lost and a 0.3 s burst cost no sigma (the next
    datagram brings what the lost ones held), and the level is where the lossless run's is."""
    p = with_rate(load_feed_profile("stim300-integrated"), 250.0)
    sc = load_scenario("pad-default").at_rate(250.0)
    lossy = dataclasses.replace(
        sc, faults=dataclasses.replace(sc.faults, drop_rate=0.03, burst=(Window(at_s=30.0, duration_s=0.3),))
    )
    kw: dict[str, Any] = {"config": feed_filter_config(p), "feed": FeedSetup(p)}
    a, b = run_scenario(sc, 12, 61, **kw), run_scenario(lossy, 12, 61, **kw)
    samples = b.epochs[-1].feed["samples"]
    assert samples["bridged"] > 400 and samples["gaps"]["10-99"] == 1, samples  # (the burst: 75 samples)
    assert b.sigmas()[-1, 1:] == pytest.approx(a.sigmas()[-1, 1:], rel=1e-3)
    assert np.abs(b.errors()[-1, 1:] - a.errors()[-1, 1:]).max() < 0.5 * a.sigmas()[-1, 1:].min()
    # nothing lost for good: no process noise charged but the first datagram's (its own increment is not
    # known: the sums started before the reader did), in the lossless run as in this one
    assert all(r.q_extra is None for r in b.epochs[1:]) and a.epochs[0].q_extra is not None


def test_the_loss_tables_chance_line_is_what_a_consistent_filter_draws() -> None:
    """The bench's chance line (how often a consistent filter's cell misses the bars at N seeds) against
    draws of a consistent filter's error / sigma: 20000 cells of 10 seeds, seeded apart from the line's
    own. Tolerance 1.5 points: the Monte Carlo's standard error on a 54 % share is 0.35 points, and on
    the 15 % and 10 % shares 0.26 and 0.21."""
    import re

    from sdins.tools.bench_loss import BAR, BEYOND_3, chance_note

    seeds, cells = 10, 20000
    z = np.random.default_rng(34).standard_normal((cells, 4, seeds))  # 4 RMS (2 axes, 2 times) a cell
    rms = np.sqrt((z**2).mean(axis=2))
    rms_off = (rms < BAR[0]) | (rms > BAR[1])
    beyond = (np.abs(z) > 3.0).reshape(cells, -1).mean(axis=1) > BEYOND_3
    drawn = [100 * (rms_off.any(axis=1) | beyond).mean(), 100 * rms_off.mean(), 100 * beyond.mean()]
    said = [float(v) for v in re.findall(r"([0-9.]+) %", chance_note(seeds, list(BAR), BEYOND_3))]
    assert len(said) == 3 and np.allclose(said, drawn, atol=1.5), (said, drawn)
