"""The bridge (filter_service/bridge.py): a lost sample, instrument or axis filled from both sides, and
the variance of what the fill cannot know measured on the feed's own samples; a clean stream untouched.

The consistency checks are the pyins kind: over many seeded holes, RMS(error / sigma) of the fill near 1,
for one sample, ten and a 0.3 s burst, on a rough (white) signal and on a smooth one.
"""

from __future__ import annotations

import numpy as np
import pytest

from sdins.filter_service.bridge import Bridge
from sdins.filter_service.bridge_law import MIN_POSITIONS, History, gap_bucket, robust_mean_square
from sdins.filter_service.samples import Sample

T = 0.01  # s: a 100 Hz feed
NAN3 = np.full(3, np.nan)


def _stream(n: int, rng: np.random.Generator, white: float, amp: float = 2e-4, f_hz: float = 0.25) -> np.ndarray:
    """Per-sample increments (n, 3): a rocking's smooth part (``amp`` rad/s at ``f_hz``) and a white one."""
    t = (np.arange(n) + 0.5) * T
    phase = np.array([0.0, 1.0, 2.0])
    smooth = amp * np.sin(2 * np.pi * f_hz * t[:, None] + phase) * T
    return smooth + white * rng.standard_normal((n, 3))


def _run_holes(x: np.ndarray, holes: list[tuple[int, int]]) -> list[tuple[np.ndarray, np.ndarray]]:
    """The gyro stream ``x`` through a bridge with the holes (start, length) lost; per hole the fill's
    error over it (3,) and its variance (3,)."""
    b = Bridge(T, (np.zeros(3), np.zeros(3)))
    lost = {k for a, n in holes for k in range(a, a + n)}
    out: list[Sample] = []
    for k in range(x.shape[0]):
        gone = k in lost
        s = Sample(
            k, NAN3.copy() if gone else x[k].copy(), np.zeros(3), imputed_dtheta=gone, gap=int(gone), duration_s=T
        )
        out += b.push(s)
    out += b.flush()
    assert [s.index for s in out] == list(range(x.shape[0])), "every sample out, in order"
    res = []
    for a, n in holes:
        got = np.sum([out[k].dtheta for k in range(a, a + n)], axis=0)
        var = np.sum([out[k].bridge_var[:3] for k in range(a, a + n)], axis=0)
        res.append((got - x[a : a + n].sum(axis=0), var))
    return res


@pytest.mark.parametrize("n", [1, 10, 30])
@pytest.mark.parametrize("white", [1e-5, 0.0], ids=["rough", "smooth"])
def test_the_fills_error_is_within_its_sigma_for_one_sample_ten_and_a_burst(
    n: int, white: float, rng: np.random.Generator
) -> None:
    """RMS(error / sigma) over 120 holes x 3 axes within 0.8-1.2 on a signal with a white part (its
    sampling error is about 4 %; the law's own estimate adds a little): one law for every length.
    A smooth one's is covered (the winsorised mean square of a sine's errors is over its mean)."""
    gap = 3 * n + 60  # holes far apart: each bridged from clean windows
    starts = [1200 + i * gap for i in range(120)]
    x = _stream(starts[-1] + gap + 100, rng, white)
    res = _run_holes(x, [(a, n) for a in starts])
    e = np.array([r[0] for r in res])
    v = np.array([r[1] for r in res])
    assert np.all(v > 0)
    z = e / np.sqrt(v)
    rms = float(np.sqrt(np.mean(z**2)))
    if white > 0:
        assert 0.8 < rms < 1.2, (n, rms)
        # a white signal's one lost sample: V(1) = 1.5 sigma^2 (its own noise and half of each neighbour's)
        if n == 1:
            assert np.median(v) == pytest.approx(1.5 * white**2, rel=0.15)
    else:
        assert rms < 1.2, (n, rms)  # covered (a smooth rate's curvature: the winsorised mean over-covers a sine)
        held = np.array([np.abs(x[a : a + n].sum(axis=0) - n * x[a - 1]) for a in starts])
        # both sides beat the last value held: by far for a lost sample, by half for a burst (the windows'
        # centres are n apart from the hole: a sine's curvature over them)
        assert np.sqrt(np.mean(e**2)) < (0.05 if n == 1 else 0.5) * np.sqrt(np.mean(held**2)), n


def test_a_clean_stream_goes_through_untouched() -> None:
    b = Bridge(T, (np.full(3, 1e-12), np.full(3, 1e-12)))
    rng = np.random.default_rng(5)
    samples = [Sample(k, rng.normal(size=3), rng.normal(size=3), duration_s=T) for k in range(500)]
    copies = [(s.dtheta.copy(), s.dv.copy()) for s in samples]
    out = b.push_many(samples[:200]) + [r for s in samples[200:] for r in b.push(s)]
    assert [id(s) for s in out] == [id(s) for s in samples] and b.holding == 0
    for s, (dth, dv) in zip(out, copies, strict=True):
        assert np.array_equal(s.dtheta, dth) and np.array_equal(s.dv, dv) and s.bridge_var is None
    assert b.bridged == 0 and not b.gaps


def test_the_axes_that_came_are_kept_and_only_the_lost_ones_are_charged(rng: np.random.Generator) -> None:
    """A Bosch MM7's lost frame takes one axis of each instrument: the others are the sample's own."""
    b = Bridge(T, (np.zeros(3), np.zeros(3)))
    x = _stream(600, rng, 1e-5)
    v = _stream(600, rng, 1e-3)
    out: list[Sample] = []
    for k in range(600):
        dth, dv = x[k].copy(), v[k].copy()
        part = k == 400
        if part:
            dth[2] = np.nan
            dv[1] = np.nan
        out += b.push(Sample(k, dth, dv, imputed_dtheta=part, imputed_dv=part, gap=int(part), duration_s=T))
    out += b.flush()
    s = out[400]
    assert s.dtheta[:2].tolist() == x[400, :2].tolist() and s.dv[[0, 2]].tolist() == v[400, [0, 2]].tolist()
    assert np.isfinite(s.dtheta).all() and np.isfinite(s.dv).all()
    assert s.bridge_var is not None and s.persists
    assert s.bridge_var[[0, 1, 3, 5]].tolist() == [0.0, 0.0, 0.0, 0.0] and s.bridge_var[2] > 0 and s.bridge_var[4] > 0
    assert b.bridged == 1 and b.gaps == {"1": 1}


def test_a_running_sums_hole_adds_up_to_the_total_its_carrier_brought(rng: np.random.Generator) -> None:
    """Integrated readings: the hole's total comes with the next reading; the fill spreads it, nothing
    is lost for good (persists False), and the carrier says the sums are whole again."""
    b = Bridge(T, (np.zeros(3), np.zeros(3)), integrated=(True, True))
    x = _stream(800, rng, 1e-5)
    out: list[Sample] = []
    hole = range(500, 504)
    for k in range(800):
        if k == hole.start:
            out += b.push(Sample(k, NAN3.copy(), NAN3.copy(), True, True, gap=4, duration_s=4 * T, span=4))
        if k in hole:
            continue
        carrier = k == hole.stop
        dth = x[hole.start : k + 1].sum(axis=0) if carrier else x[k].copy()
        out += b.push(Sample(k, dth, np.zeros(3), duration_s=T, carrier=carrier))
    out += b.flush()
    filled = next(s for s in out if s.index == hole.start)
    carrier = next(s for s in out if s.index == hole.stop)
    total = filled.dtheta + carrier.dtheta
    assert total == pytest.approx(x[hole.start : hole.stop + 1].sum(axis=0), rel=1e-12, abs=1e-18)
    assert not filled.persists and carrier.recovers and filled.bridge_var is not None
    assert b.gaps == {"2-9": 1} and b.bridged == 4


def test_a_hole_at_the_streams_start_waits_for_the_history_the_law_needs(rng: np.random.Generator) -> None:
    b = Bridge(T, (np.zeros(3), np.zeros(3)))
    x = _stream(300, rng, 1e-5)
    out = b.push(Sample(0, x[0].copy(), np.zeros(3), duration_s=T))
    out += b.push(Sample(1, NAN3.copy(), np.zeros(3), imputed_dtheta=True, gap=1, duration_s=T))
    k = 2
    while not out[1:] and k < 300:
        out += b.push(Sample(k, x[k].copy(), np.zeros(3), duration_s=T))
        k += 1
    assert k - 2 >= MIN_POSITIONS, "held until the law could be measured"
    assert out[1].bridge_var is not None and out[1].bridge_var[:3].min() > 0


def test_the_robust_mean_square_is_a_variance_and_a_stray_value_barely_moves_it(rng: np.random.Generator) -> None:
    e = rng.normal(0.0, 2.0, size=(20_000, 3))
    assert robust_mean_square(e) == pytest.approx(np.full(3, 4.0), rel=0.03)
    e[0] = 1e6  # one stray value: capped at 3 robust sigmas
    assert robust_mean_square(e) == pytest.approx(np.full(3, 4.0), rel=0.03)


def test_the_history_ring_keeps_the_newest_rows_in_order() -> None:
    h = History(16)
    h.write_many(np.arange(30, dtype=float)[:, None] * np.ones(3))
    h.write(np.full(3, 30.0))
    assert h.n == 31 and h.oldest == 15 and h.get(28, 31)[:, 0].tolist() == [28.0, 29.0, 30.0]
    h.write(np.array([np.nan, 1.0, 1.0]), span=2)
    assert h.nan[(h.n - 1) % 16] and h.get(31, 33)[:, 1].tolist() == [1.0, 1.0]
    with pytest.raises(ValueError, match="at least 8"):
        History(4)


def test_gap_buckets_name_every_length() -> None:
    assert [gap_bucket(n) for n in (1, 2, 9, 10, 99, 100, 5000)] == [
        "1",
        "2-9",
        "2-9",
        "10-99",
        "10-99",
        "100-999",
        "1000+",
    ]


def test_a_bad_period_is_refused() -> None:
    with pytest.raises(ValueError, match="period_s"):
        Bridge(0.0, (np.zeros(3), np.zeros(3)))
