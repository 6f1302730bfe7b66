"""Feed profiles (protocol/feeds, filter_service/feed.py): the known frames, the profiles' checks, every
frame counted, and each shipped profile and a user's own run end to end (emulator -> service)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import can
import cantools.j1939
import numpy as np
import pytest
from acme_imu import USER_DBC, USER_PROFILE
from feed_runs import replay_feed
from stall_run import check_no_sample_invented, run_pair

from sdins.emulator.scenario import load_scenario
from sdins.filter_service.feed import FeedSampler
from sdins.filter_service.feed_setup import FeedSetup, feed_filter_config
from sdins.filter_service.model import M1, M2
from sdins.filter_service.service import ErectionService
from sdins.protocol.crc import crc8
from sdins.protocol.feeds import SHIPPED, FeedDecoder, FeedEncoder, Reading, load_profile, parse_mount
from sdins.protocol.feeds.decode import j1939_pgn
from sdins.protocol.record import replay
from sdins.protocol.units import DEG_TO_RAD, RAD_TO_ARCSEC
from sdins.tools.cli import main
from sdins.tools.harness import run_scenario

ARI_ZERO = bytes.fromhex("007D007D007D0005")  # the known frame: 0 deg/s on every axis
ACCS_1G = bytes.fromhex("007D007DD5800000")  # vertical raw 0x80D5 = +9.81 m/s^2


FRAME_S = 2.5e-4  # one extended 8-byte frame's time on a 500 kbit/s bus: a sample's frames come this far apart


def _msg(can_id: int, data: bytes, ext: bool = True, t: float = 0.0) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=ext, timestamp=t)


def test_j1939_known_frames_decode_at_any_priority_and_lock_the_first_source() -> None:
    dec = FeedDecoder(load_profile("j1939"))
    assert dec.feed(_msg(0x0CF02A80, ARI_ZERO)) == []  # ARI, priority 3, SA 0x80
    (r,) = dec.feed(_msg(0x08F02D80, ACCS_1G, t=FRAME_S))  # ACCS, priority 2
    assert r.gyro is not None and r.accel is not None
    assert r.gyro.tolist() == [0.0, 0.0, 0.0]
    assert r.accel[2] == pytest.approx(9.81, abs=1e-12) and abs(r.accel[0]) < 1e-12
    T = load_profile("j1939").period_s
    # ACCS at priority 3
    (r,) = dec.feed(_msg(0x0CF02A80, ARI_ZERO, t=T)) + dec.feed(_msg(0x0CF02D80, ACCS_1G, t=T + FRAME_S))
    assert dec.source == 0x80
    dec.feed(_msg(0x0CF02AE2, ARI_ZERO))  # another source: counted, ignored
    dec.feed(_msg(0x18FEF100, bytes(8)))  # an unknown PGN: counted
    dec.feed(_msg(0x100, bytes(8), ext=False))  # a standard ID: not this feed's
    assert (dec.counts["other_source"], dec.counts["unknown_id"], dec.counts["samples"]) == (1, 2, 2)
    assert j1939_pgn(0x0CF02A80) == 61482 and j1939_pgn(0x08F02D80) == 61485


def test_a_start_burst_with_a_lost_frame_is_cut_where_the_samples_begin() -> None:
    """A service that starts late reads the queue at once: 100 samples' frames 20 us apart, the
    accelerometer frame (the first of a sample's two) of sample 30 lost, then 60 samples on time.
    Before the first frame of a sample is known the burst cannot be cut by time; it is held until the
    on-time stream says which frame leads, and then gives 160 readings (one incomplete), where cutting
    it without the leader joined sample 30's gyros with sample 31's accelerometers, and every sample
    after that half a sample apart."""
    p = load_profile("j1939")
    enc, dec = FeedEncoder(p), FeedDecoder(p)
    rng = np.random.default_rng(5)
    T, t, out = p.period_s, 0.0, []
    for k in range(160):
        w, f = rng.normal(0.0, 0.01, 3), np.array([0.3, -0.2, 9.8]) + rng.normal(0.0, 0.05, 3)  # rad/s, m/s^2
        for i, (fid, data, ext) in enumerate(enc.frames(k, (k + 1) * T, w, f)):
            t = max(t + 2e-5, 1.0) if k < 100 else (k + 1) * T + i * FRAME_S  # read at 1 s, then on time
            if not (k == 30 and dec.message_for(_msg(fid, data, ext)).name == "ACCS"):
                out += dec.feed(_msg(fid, data, ext, t))
    out += dec.flush()
    assert dec.leader is not None
    assert len(out) == 160, dec.counts
    assert [k for k, r in enumerate(out) if r.accel is None] == [30]
    assert all(r.gyro is not None and r.accel is not None for r in out[31:])


def test_j1939_pgn_agrees_with_cantools_over_every_pdu_format() -> None:
    """The decoder's PGN of a frame ID (a few integer operations, on every frame) is cantools' ``j1939``
    one for 2000 random 29-bit IDs and both ends of each PDU format range."""
    rng = np.random.default_rng(11)
    ids = [int(v) for v in rng.integers(0, 1 << 29, 2000)]
    ids += [(pf << 16) | (ps << 8) | 0x80 for pf in (0, 239, 240, 255) for ps in (0, 0xFF)]
    for can_id in ids:
        assert j1939_pgn(can_id) == cantools.j1939.pgn_from_frame_id(can_id), hex(can_id)


def test_j1939_source_given_takes_only_it() -> None:
    dec = FeedDecoder(load_profile("j1939"), source=0xE2)
    dec.feed(_msg(0x0CF02A80, ARI_ZERO))
    assert dec.counts["other_source"] == 1 and dec.counts["frames"] == 0
    with pytest.raises(ValueError, match=r"0\.\.253"):
        FeedDecoder(load_profile("j1939"), source=0x1FF)


@pytest.mark.parametrize("name", SHIPPED)
def test_every_profile_encodes_and_decodes_its_own_frames(name: str) -> None:
    p = load_profile(name)
    enc, dec = FeedEncoder(p), FeedDecoder(p)
    rng = np.random.default_rng(7)
    T = p.period_s
    for k in range(50):
        w = rng.normal(0.0, 0.02, 3)  # rad/s (a pad's: within the profiles' [limits])
        f = np.array([0.3, -0.2, 9.8]) + rng.normal(0.0, 0.1, 3)  # m/s^2
        gyro = w if p.gyro.quantity == "rate" else w * T
        accel = f if p.accel.quantity == "rate" else f * T
        out = []
        for i, (fid, data, ext) in enumerate(enc.frames(k, (k + 1) * T, gyro, accel)):
            out += dec.feed(_msg(fid, data, ext, (k + 1) * T + i * FRAME_S))
        (r,) = out
        assert r.gyro is not None and r.accel is not None
        # within one count (increments carry their remainder, so two counts bound one sample)
        assert np.abs(r.gyro - gyro).max() <= 2 * p.gyro.resolution_si * (1 if p.gyro.quantity == "rate" else 1.01)
        assert np.abs(r.accel - accel).max() <= 2 * p.accel.resolution_si
        if p.time == "device":
            assert r.device_s == pytest.approx((k + 1) * T, abs=p.tick_s)
    assert dec.counts["samples"] == 50 and enc.saturated == 0


def test_bosch_crc_and_counter_are_checked() -> None:
    p = load_profile("bosch-mm7")
    enc, dec = FeedEncoder(p), FeedDecoder(p)
    frames = enc.frames(3, 0.04, np.zeros(3), np.array([0.0, 0.0, 9.80665]))
    fid, data, ext = frames[0]
    bad = bytearray(data)
    bad[0] ^= 0x01
    assert dec.feed(_msg(fid, bytes(bad), ext)) == [] and dec.counts["bad_crc"] == 1
    assert crc8(data[:7], 0x1D, 0xFF, 0xFF) == data[7]
    # frames of two samples (counters 3 and 4) do not make one: the first sample ends incomplete when
    # the second is whole, with the axes its one frame carried (the rest NaN: bridged by the sampler)
    f4 = enc.frames(4, 0.05, np.zeros(3), np.array([0.0, 0.0, 9.80665]))
    out = dec.feed(_msg(*frames[1][:2], ext)) + dec.feed(_msg(*f4[0][:2], ext))
    assert out == [] and dec.counts["incomplete"] == 0
    out = [r for fr in f4[1:] for r in dec.feed(_msg(*fr[:2], ext))]
    assert [r.counter for r in out] == [3, 4] and out[1].complete  # counter 4's three frames: a sample
    part = out[0]  # counter 3's one frame of three: one gyro axis and one accelerometer axis
    assert not part.complete and part.gyro is not None and part.accel is not None
    assert np.count_nonzero(np.isfinite(part.gyro)) == 1 and np.count_nonzero(np.isfinite(part.accel)) == 1
    assert dec.counts["incomplete"] == 1


def test_bosch_frames_swapped_across_two_samples_or_sent_twice_lose_nothing() -> None:
    p = load_profile("bosch-mm7")
    enc, dec = FeedEncoder(p), FeedDecoder(p)
    g = np.array([0.0, 0.0, 9.80665])
    f5, f6, f7 = (enc.frames(k, 0.01 * (k + 1), np.full(3, 0.001 * k), g) for k in (5, 6, 7))
    wire = [f5[0], f5[1], f6[0], f5[2], f6[1], f6[1], f6[2], f7[0], f7[1], f7[2]]  # a swap; a repeat
    out = [r for fr in wire for r in dec.feed(_msg(*fr[:2], ext=False))]
    assert [r.counter for r in out] == [5, 6, 7] and all(r.complete for r in out), out
    assert [round(float(r.gyro[0]) / 0.001) for r in out] == [5, 6, 7]  # each with its own data (rad/s)
    assert dec.counts["repeated_frame"] == 1 and dec.counts["frames"] == 9 and dec.counts["incomplete"] == 0


@pytest.mark.parametrize("late_s", [1e-5, 0.003])
def test_j1939_a_lost_first_frame_does_not_pair_the_next_samples_across(late_s: float) -> None:
    """ACCS then ARI every 10 ms (the ARI 10 us or, read apart by a loaded host, 3 ms later: a sample's
    frames come within half a period); sample 30's ACCS lost: its ARI ends alone (incomplete) when
    sample 31's ACCS comes (the frame samples start with, learnt from the gaps), and 31 and 32 pair
    their own frames."""
    p = load_profile("j1939")
    enc, dec = FeedEncoder(p), FeedDecoder(p)
    g = np.array([0.0, 0.0, 9.80665])
    out = []
    for k in range(33):
        frames = enc.frames(k, 0.01 * k, np.array([0.001 * k, 0.0, 0.0]), g)
        for n, (fid, data, ext) in enumerate(frames):
            if not (k == 30 and n == 0):  # the first frame of sample 30 lost
                out += dec.feed(_msg(fid, data, ext, t=0.01 * k + late_s * n))
    out += dec.flush()
    assert len(out) == 33 and [r.complete for r in out[29:]] == [True, False, True, True], out[29:]
    gyro = [r.gyro for r in out if r.gyro is not None]
    assert [round(float(np.linalg.norm(w)) / 0.001) for w in gyro] == list(range(33))  # each sample its own rate


def test_j1939_the_frame_samples_start_with_is_learnt_past_the_burst_a_start_reads() -> None:
    """Joined mid-sample (sample 0's ACCS missed) with 100 samples queued while the service started,
    read at once 5 or 6 us apart (no gap says which frame leads: a median of them picks the ARI),
    then every 10 ms: the ACCS is learnt as the frame samples start with once the steady stream says
    so, and from there each reading pairs its own frames, also around a lost ACCS (sample 150's)."""
    p = load_profile("j1939")
    enc, dec = FeedEncoder(p), FeedDecoder(p)
    first = enc.frames(0, 0.0, np.zeros(3), np.array([0.0, 0.0, 9.80665]))[0][0]
    out = []
    for k in range(200):
        g = np.array([0.001 * (k % 80), 0.0, 0.0])  # each sample's own rate (within the 5 deg/s limit) ...
        f = np.array([0.02 * (k % 100), 0.0, 9.80665])  # ... and x acceleration (0.01 m/s^2 counts)
        for n, (fid, data, ext) in enumerate(enc.frames(k, 0.01 * k, g, f)):
            t = 11e-6 * k + 6e-6 * n if k < 100 else 0.01 * k + 1e-5 * n  # the burst: 5 and 6 us gaps
            if (k, n) not in {(0, 0), (150, 0)}:
                out += dec.feed(_msg(fid, data, ext, t=t))
    out += dec.flush()
    assert dec.leader == p.db.get_message_by_frame_id(first).name, dec.leader
    steady = [r for r in out if r.arrival_s >= 1.3]
    gyro_k = [round(float(r.gyro[0]) / 0.001) for r in steady if r.gyro is not None]
    accel_k = [round(float(r.accel[0]) / 0.02) for r in steady if r.accel is not None]
    assert gyro_k == [k % 80 for k in range(130, 200)], gyro_k  # one reading per sample, its own rate
    assert accel_k == [k % 100 for k in range(130, 200) if k != 150], accel_k  # and its own acceleration
    assert [r.complete for r in steady if r.accel is None] == [False], steady  # only 150 incomplete


def test_xsens_delta_v_uses_the_exponent_on_the_wire() -> None:
    p = load_profile("xsens-mti")
    dec = FeedDecoder(p)
    db = p.db
    t = db.get_message_by_name("SampleTime").encode({"SampleTimeFine": 100})
    dv = db.get_message_by_name("DeltaV").encode({"DeltaV_X": 1000, "DeltaV_Y": -2, "DeltaV_Z": 25700, "Exponent": 18})
    dq = db.get_message_by_name("DeltaQ").encode({"DeltaQ_W": 1.0, "DeltaQ_X": 0.0, "DeltaQ_Y": 0.0, "DeltaQ_Z": 0.0})
    out = dec.feed(_msg(5, t, False)) + dec.feed(_msg(0x31, dv, False)) + dec.feed(_msg(0x33, dq, False))
    (r,) = out
    assert r.accel is not None and r.accel.tolist() == [1000 * 2.0**-18, -2 * 2.0**-18, 25700 * 2.0**-18]
    assert r.device_s == pytest.approx(0.01)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"period_s": 0}, "period_s must be > 0"),
        ({"ids": "standard"}, "29-bit ID"),
        ({"group": "sometimes"}, "group must be one of"),
        (
            {"gyro": {"quantity": "rate", "signals": ["ARI.Nope", "ARI.RollRate", "ARI.YawRate"], "unit": "deg/s"}},
            "has no signal 'Nope'",
        ),
        (
            {"gyro": {"quantity": "rate", "signals": ["ARI.PitchRate", "ARI.RollRate", "ARI.YawRate"], "unit": "rpm"}},
            "unit must be one of",
        ),
        ({"mount": [1, 0, 0, 0, 1, 0, 0, 0, 2]}, "must be a rotation"),
        ({"colour": "red"}, "unknown key"),
        ({"arrival_jitter_s": 2.0}, "must be <= 1 s"),
        ({"crc": {"signal": "CRC", "poly": 0x11D}}, r"\[crc\] poly must be a byte \(1..255\), got 285"),
        ({"crc": {"signal": "CRC", "init": 1.5}}, r"\[crc\] init must be a byte \(0..255\)"),
    ],
)
def test_a_bad_profile_is_refused_with_the_key_named(tmp_path: Path, change: dict, match: str) -> None:
    import tomllib

    shipped = load_profile("j1939").path
    data = tomllib.loads(shipped.read_text())
    data.update(change)
    (tmp_path / "j1939.dbc").write_text((shipped.parent / "j1939.dbc").read_text())
    path = tmp_path / "bad.toml"
    path.write_text(_toml(data))
    with pytest.raises(ValueError, match=match):
        load_profile(path)


def _toml(data: dict) -> str:
    """A small TOML writer for the tests (tables one level deep)."""

    def value(v: object) -> str:
        if isinstance(v, str):
            return '"' + v + '"'
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + "}"
        return repr(v)

    lines = [f"{k} = {value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines += [f"[{k}]"] + [f"{kk} = {value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def test_parse_mount_refuses_what_is_no_rotation() -> None:
    assert parse_mount("0,0,1,1,0,0,0,1,0").tolist() == [[0, 0, 1], [1, 0, 0], [0, 1, 0]]
    for bad in ("1,2,3", "a,b,c,d,e,f,g,h,i", [1, 0, 0, 0, 1, 0, 0, 0, -1]):
        with pytest.raises(ValueError, match="mount"):
            parse_mount(bad)


# the arrival time base (stalls, bursts, drops, duplicates, a batching adapter): tests/test_arrival_clock.py


def _counted(profile: str, arrivals: list[tuple[float, int]]) -> tuple[list[int], FeedSampler]:
    """Slots given to readings with (arrival s, counter): the samples that are readings, in order
    (a sample imputed over a loss is left out), the stream ended after them."""
    s = FeedSampler(load_profile(profile))
    M = s.profile.counter_modulo
    idx = []
    for t, k in arrivals:
        r = Reading(t, None, np.zeros(3), np.array([0.0, 0.0, 9.8]), None if M == 0 else k % M)
        idx += [x.index for x in s.add(r) if not x.gap]
    idx += [x.index for x in s.flush() if not x.gap]  # (the samples after a hole wait for the bridge)
    return idx, s


def test_a_counted_arrival_feed_drops_a_repeated_and_an_older_sample() -> None:
    T = 0.01
    order = [0, 1, 2, 2, 4, 3, 5, 6]  # 2 sent twice; 3 and 4 swapped
    idx, s = _counted("bosch-mm7", [((n + 1) * T, k) for n, k in enumerate(order)])
    assert s.stats["repeated"] == 1 and s.stats["out_of_order"] == 1, s.stats
    assert idx == [0, 1, 2, 4, 5, 6] and s.stats["lost"] == 1, (idx, s.stats)  # 3 came after 4: imputed


# -- end to end ---------------------------------------------------------------------------------------
def _run(
    profile_name: str | Path,
    scenario: str = "baseline",
    *,
    seed: int = 1,
    mount: np.ndarray | None = None,
    alpha_deg: float | None = None,
    via: str = "direct",
    heading_deg: float | None = None,
):
    p = load_profile(profile_name)
    sc = load_scenario(scenario)
    sc = dataclasses.replace(sc, rate_hz=1.0 / p.period_s)
    if alpha_deg is not None:
        sc = dataclasses.replace(sc, misalignment=dataclasses.replace(sc.misalignment, alpha_deg=alpha_deg))
    setup = FeedSetup(p, mount=mount, heading_deg=heading_deg)
    return run_scenario(sc, seed, 61, via=via, config=feed_filter_config(p), feed=setup, jitter_s=0.002)


def _check_levelled(r, bound_sigma: float = 3.5, sigma_max_arcsec: float = 30.0) -> None:
    e, s = r.errors()[59, 1:], r.sigmas()[59, 1:]
    assert np.all(np.isfinite(e)), "the truth side channel reached the service"
    text = f"beta, gamma error {e * RAD_TO_ARCSEC} arcsec vs sigma {s * RAD_TO_ARCSEC}"
    assert np.all(np.abs(e) < bound_sigma * s), text
    assert np.all(s * RAD_TO_ARCSEC < sigma_max_arcsec), s * RAD_TO_ARCSEC
    assert not r.epochs[-1].faults, r.epochs[-1].faults


def test_a_user_profile_for_a_made_up_imu_runs_end_to_end(tmp_path: Path) -> None:
    (tmp_path / "acme.dbc").write_text(USER_DBC)
    (tmp_path / "acme.toml").write_text(USER_PROFILE)
    r = _run(tmp_path / "acme.toml")
    assert r.epochs[-1].feed is not None and r.epochs[-1].feed["profile"] == "acme"
    assert r.epochs[-1].feed["frames"]["samples"] == 61 * 50
    _check_levelled(r)


@pytest.mark.parametrize("name", SHIPPED)
def test_each_shipped_profile_levels_on_the_virtual_bus(name: str) -> None:
    r = _run(name, via="virtual")
    _check_levelled(r, sigma_max_arcsec=60.0)


def test_any_heading_and_a_mounting_not_the_identity_level_like_the_native_feed() -> None:
    # the sensor turned upside down about its x axis and the pad 115 deg from north: the profile's mount
    # composed with that turn is what the user gives
    flip = np.diag([1.0, -1.0, -1.0])
    p = load_profile("j1939")
    mount = p.mount @ flip.T
    r = _run("j1939", mount=mount, alpha_deg=-115.0)
    _check_levelled(r)
    assert r.epochs[-1].feed is not None and r.epochs[-1].feed["heading"] == "unknown"
    assert r.epochs[-1].sigma_body_rad[0] == math.pi  # said, not guessed
    known = _run("j1939", mount=mount, alpha_deg=-115.0, heading_deg=115.0)
    assert known.epochs[-1].feed is not None and known.epochs[-1].feed["heading"] == "given"
    _check_levelled(known)
    # the azimuth too, when told (against the scenario's: EMU_TruthAzimuth carries +-23 deg only)
    alpha_err = math.remainder(known.epochs[59].est_body_rad[0] + 115.0 * DEG_TO_RAD, 2 * math.pi)
    assert abs(alpha_err) < 3.5 * known.sigmas()[59, 0], alpha_err


def test_a_feed_whose_frames_never_match_is_a_fault_naming_the_profile() -> None:
    svc = ErectionService(feed_filter_config(load_profile("j1939")), feed=FeedSetup(load_profile("j1939")))
    for k in range(100):  # a Bosch unit on the bus, not a J1939 one
        svc.handle(_msg(0x174, bytes(8), ext=False, t=k * 0.01))
    svc.tick(0.0)
    assert svc.tick(1.0)
    assert "no_feed_frames" in svc.faults and svc.feed_problem is not None and "'j1939'" in svc.feed_problem
    assert svc.front is not None and svc.front.other_frames == 100


def test_a_mounting_that_leaves_the_body_x_axis_level_is_refused_clearly() -> None:
    p = load_profile("j1939")
    svc = ErectionService(feed_filter_config(p), feed=FeedSetup(p, mount=np.eye(3)))  # sensor z up -> body z
    enc = FeedEncoder(p)
    for k in range(1100):
        for fid, data, ext in enc.frames(k, (k + 1) * 0.01, np.zeros(3), np.array([0.0, 0.0, 9.81])):
            svc.handle(_msg(fid, data, ext, (k + 1) * 0.01))
    assert svc.feed_problem is not None and "--mount" in svc.feed_problem
    assert svc.state.name == "FAULT" and "coarse_level" in svc.faults


def test_heading_argument_is_checked() -> None:
    with pytest.raises(ValueError, match="heading_deg"):
        FeedSetup(load_profile("j1939"), heading_deg=float("nan"))


BURST_GAP_S = 5e-6  # frames queued behind a stall are read this far apart


def _stalled(frames: list[can.Message], at_s: float, stall_s: float) -> list[can.Message]:
    """``frames`` as a service stopped from ``at_s`` for ``stall_s`` (s after the first) reads them: the
    frames sent meanwhile arrive together at its end, :data:`BURST_GAP_S` apart, the rest on time."""
    out, t0, last = [], frames[0].timestamp, -math.inf
    for m in frames:
        t = m.timestamp
        if at_s <= t - t0 < at_s + stall_s:
            t = t0 + at_s + stall_s
        t = max(t, last + BURST_GAP_S)
        out.append(_at(m, t))
        last = t
    return out


def _at(m: can.Message, t: float) -> can.Message:
    return can.Message(
        timestamp=t,
        arbitration_id=m.arbitration_id,
        data=m.data,
        is_extended_id=m.is_extended_id,
        is_remote_frame=m.is_remote_frame,
        dlc=m.dlc,
        channel=m.channel,
    )


def test_j1939_with_frames_dropped_levels_the_same_through_host_stalls(tmp_path: Path) -> None:
    """A 40 s J1939 recording with 1 % of its frames dropped, read as a stalled service reads it (0.3, 1
    and 3 s): in the bursts a frame whose partner was dropped comes microseconds after the sample before;
    it is the next sample, not a duplicate (time does not tell there, its data does). So every sample
    is what the clean replay had, in its place (a sample a slot off moves the integrators by the sway's
    acceleration times a period, many quanta): the same counts, the same level to 0.01 sigma."""
    blf = tmp_path / "drop.blf"
    assert (
        main(
            [
                "emulate",
                "--bus",
                "virtual:burst_drop",
                "--feed",
                "j1939",
                "--scenario",
                "pad-default",
                "--seed",
                "1",
                "--duration",
                "40",
                "--drop",
                "0.01",
                "--fast",
                "--record",
                str(blf),
                "--quiet",
            ]
        )
        == 0
    )
    frames = list(replay(blf))
    clean, _ = replay_feed(frames, "j1939", tmp_path / "clean.jsonl")
    for at_s, stall_s in [(17.0, 0.3), (22.0, 1.0), (28.0, 3.0)]:
        frames = _stalled(frames, at_s, stall_s)
    got, _ = replay_feed(frames, "j1939", tmp_path / "stalled.jsonl")
    assert got[-1]["feed"]["clock"]["max_delay_s"] >= 3.0 - 0.01  # the stalls happened (3 s, less the line's slack)
    assert got[-1]["feed"]["samples"] == clean[-1]["feed"]["samples"], (got[-1]["feed"], clean[-1]["feed"])
    assert got[-1]["feed"]["frames"]["samples"] == clean[-1]["feed"]["frames"]["samples"]
    for axis in ("beta", "gamma"):
        d = got[-1]["est_arcsec"][axis] - clean[-1]["est_arcsec"][axis]
        assert abs(d) < 0.01 * clean[-1]["sigma_arcsec"][axis], (axis, d)


def test_cli_replay_of_a_j1939_recording_levels_a_navigation_grade_pad(tmp_path: Path) -> None:
    """``sdins emulate --feed j1939 --record`` then ``sdins filter --feed j1939 --mount ... --replay``:
    the issue's bar, |error| / sigma < 3.5 at 60 and 120 s and sigma < 12 arcsec at 120 s."""
    from sdins.tools.cli import main

    blf, out = tmp_path / "pad_j1939.blf", tmp_path / "erect.jsonl"
    assert (
        main(
            [
                "emulate",
                "--bus",
                "virtual:feed_record",
                "--feed",
                "j1939",
                "--scenario",
                "pad-default",
                "--seed",
                "5",
                "--duration",
                "121",
                "--fast",
                "--record",
                str(blf),
                "--quiet",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "filter",
                "--replay",
                str(blf),
                "--feed",
                "j1939",
                "--mount",
                "0,0,1,1,0,0,0,1,0",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    import json

    epochs = {e["epoch"]: e for e in map(json.loads, out.read_text().splitlines()) if "epoch" in e}
    for t in (60, 120):
        e = epochs[t]
        assert e["feed"]["profile"] == "j1939" and e["feed"]["frames"]["samples"] >= 100 * t
        for axis in ("beta", "gamma"):
            err = e["est_arcsec"][axis] - e["truth_arcsec"][axis]
            assert abs(err) < 3.5 * e["sigma_arcsec"][axis], (t, axis, err, e["sigma_arcsec"][axis])
    assert max(epochs[120]["sigma_arcsec"]["beta"], epochs[120]["sigma_arcsec"]["gamma"]) < 12.0
    shown = {t: (epochs[t]["est_arcsec"], epochs[t]["sigma_arcsec"]) for t in (60, 120)}
    print("j1939 replay at 60/120 s, arcsec:", shown)


def test_a_feed_across_processes_over_the_pty_slcan_link_rides_out_a_host_stall(tmp_path: Path) -> None:
    """``sdins emulate --bus pty --feed j1939 --speed 2`` -> SLCAN over a pseudo-terminal (29-bit 'T' lines)
    -> ``sdins filter --bus slcan:PTY --feed j1939``, the service stopped for 0.3 s once its first epoch is
    out (60 samples, 6x the profile's 50 ms of arrival jitter): every epoch, every sample, none invented,
    every epoch after the coarse window scored. The grid of stalls, speeds and a loaded host:
    tests/test_stall.py. (At 4x the 0.3 s fill the pty; a frame the emulator then gives up is counted.)"""
    run = run_pair(tmp_path, "j1939", speed=2.0, duration_s=24.0, stalls=[(1, 0.3)])
    assert [e["epoch"] for e in run.epochs] == list(range(1, 25))
    feed = run.epochs[-1]["feed"]
    failed = run.send_failed  # frames the emulator gave up on (0 unless the host was very busy)
    assert feed["frames"]["frames"] + failed == 4800 and feed["frames"]["samples"] >= 2400 - failed, feed
    assert feed["samples"].get("lost", 0) <= failed, feed  # late, not lost
    # the stall seen as a delay: the first frame sent after the stop began waits it less up to a period
    # (5 ms at 2x), and the line sits on the least delays (a few ms under a loaded host's): 0.3 s less 2 periods
    assert feed["clock"]["max_delay_s"] >= 0.3 - 2 * 0.005 and feed["clock"]["pace"] == 2.0, feed["clock"]
    assert "2400 samples sent, 2400 processed" in run.filter_out, run.filter_out
    check_no_sample_invented(run, coarse_epochs=10)


def test_a_bus_busy_with_other_frames_says_no_feed_frames_live(tmp_path: Path) -> None:
    """A J1939 service on a bus where a Bosch unit sends 1 kHz of frames: the queue is never empty, and
    still the fault and its event line come (the stale check runs however busy the bus)."""
    import json
    import threading

    from sdins.filter_service.live import run_live
    from sdins.filter_service.outputs import Outputs
    from sdins.protocol.transport import open_bus

    p = load_profile("j1939")
    svc = ErectionService(feed_filter_config(p), feed=FeedSetup(p))
    tx, rx = open_bus("virtual:busy_other"), open_bus("virtual:busy_other")
    out = tmp_path / "f.jsonl"
    outputs = Outputs(svc, out=str(out))
    done = threading.Event()

    def talk() -> None:
        import time

        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            tx.send(can.Message(arbitration_id=0x174, data=bytes(8), is_extended_id=False))
            time.sleep(0.001)  # the other node's pace (the stimulus, not a synchronisation)
        done.set()

    t = threading.Thread(target=talk)
    try:
        t.start()
        run_live(svc, rx, outputs, stop=threading.Event(), idle_exit_s=0.3)
        t.join()
    finally:
        outputs.close()
        tx.shutdown()
        rx.shutdown()
    events = [e for e in map(json.loads, out.read_text().splitlines()) if "event" in e]
    assert [e["event"] for e in events] == ["no_feed_frames"], events
    assert "'j1939'" in events[0]["detail"] and "no_feed_frames" in svc.faults


def test_a_feeds_long_gap_is_charged_the_sway_over_its_own_duration() -> None:
    """The noise of a gap of n samples is the sway's change over n periods of the feed (was: n epochs,
    since a feed's stream has no IMU_Status: 100 samples of j1939 charged as 100 s of sway, not 1 s)."""
    p = load_profile("j1939")
    svc = ErectionService(feed_filter_config(p), feed=FeedSetup(p))
    fn, tau, sigma = svc.config.sway_freq_hz, svc.config.sway_tau_s, svc.config.sigma_sway_mps
    d = 100 * p.period_s
    expected = 2.0 * sigma**2 * (1.0 - math.exp(-d / tau) * math.cos(2.0 * math.pi * fn * d))
    extra = svc._gap_noise(100)
    assert extra[M1] == pytest.approx(expected, rel=1e-12) and extra[M2] == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize(
    ("name", "mounted"),
    [(n, "profile") for n in ("stim300", "kvh-1750", "xsens-xbus", "bosch-mm7", "j1939", "xsens-mti-rates")]
    + [("stim300", "turned"), ("j1939", "turned")],  # (a turned mount: one serial, one CAN arrival feed)
)
def test_a_read_of_readings_at_once_gives_the_samples_one_by_one_does(name: str, mounted: str) -> None:
    """``add_many`` (one read's readings, the mount as one product) against ``add`` per reading, over a
    jittered stream with 2 % lost, an outage of 40 samples and reads of 1 to 9 readings."""
    from sdins.protocol.feeds.load import load_feed_profile

    p = load_feed_profile(name)
    rng = np.random.default_rng(23)
    T = p.period_s
    mount = None
    if mounted == "turned":  # (not a permutation: the products round, so the two may differ in the last bit)
        a, b = 0.3, -1.1
        ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
        mount = np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]]) @ np.array(
            [[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]]
        )
    one, many = FeedSampler(p, mount), FeedSampler(p, mount)
    n = 3000
    keep = rng.random(n) > 0.02
    keep[1200:1240] = False
    M = p.counter_modulo
    readings = []
    for k in np.flatnonzero(keep).tolist():
        t = 1.0 + k * T + abs(rng.normal(0.0, 0.2 * T))
        gyro = rng.normal(0.0, 1e-5, 3)
        accel = np.array([0.0, 0.0, 9.8]) * (T if p.accel.quantity == "increment" else 1.0) + rng.normal(0.0, 1e-4, 3)
        device = 1.0 + k * T if p.time == "device" else None
        readings.append(Reading(t, device, gyro, accel, k % M if M > 1 else None))
    got_one, got_many = [], []
    i = 0
    while i < len(readings):
        read = readings[i : i + int(rng.integers(1, 10))]
        for r in read:
            got_one += one.add(r)
        got_many += many.add_many(read)
        i += len(read)
    got_one += one.flush()
    got_many += many.flush()
    assert len(got_many) == len(got_one) and one.stats == many.stats, (one.stats, many.stats)
    assert one.stats["lost"] >= 40, one.stats  # (the outage, at least, was found)
    for s1, s2 in zip(got_one, got_many, strict=True):
        assert (s1.index, s1.gap, s1.span, s1.imputed_dtheta, s1.imputed_dv) == (
            s2.index, s2.gap, s2.span, s2.imputed_dtheta, s2.imputed_dv,
        ), (s1, s2)  # fmt: skip
        assert s1.duration_s == s2.duration_s
        # the profiles' mounts are permutations (exact either way); a turned one rounds within 4 ulp
        tol = 0.0 if mount is None else 4 * np.finfo(float).eps
        for v1, v2 in ((s1.dtheta, s2.dtheta), (s1.dv, s2.dv)):
            assert np.all(np.abs(v1 - v2) <= tol * np.max(np.abs(v1))), (s1.index, v1, v2)
