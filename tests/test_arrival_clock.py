"""The arrival clock (filter_service/arrival_clock.py) and the arrival-timed sampler on it: a host stall,
the burst after it and a loaded host delay samples and never invent one; a loss is found once it has
lasted; a reading earlier than the clock allows is a duplicate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sdins.filter_service.arrival_clock import ArrivalClock
from sdins.filter_service.feed import FeedSampler
from sdins.protocol.feeds import Reading, load_profile

T = 0.01  # the shipped CAN profiles' period, s
ACCEL = np.array([0.0, 0.0, 9.8])


def _arrivals(
    n: int,
    rng: np.random.Generator,
    *,
    period: float = T,
    jitter: float = 0.003,
    stalls: dict[int, float] | None = None,
    drain_s: float = 5e-5,
) -> list[float]:
    """Arrival times of samples 0..n-1 of an IMU of ``period``: read up to ``jitter`` late, and held by a
    host stall of ``stalls[k]`` seconds from sample k's due time on; what queued behind the stall is read
    one ``drain_s`` after another."""
    stalls = stalls or {}
    out: list[float] = []
    free = -np.inf  # when the host takes the next reading
    for k in range(n):
        due = (k + 1) * period + float(rng.uniform(0.0, jitter))
        if k in stalls:
            free = due + stalls[k]
        a = max(due, free)
        if out and a <= out[-1]:
            a = out[-1] + drain_s
        free = a + drain_s if a > due else free
        out.append(a)
    return out


def _run(
    profile: str, arrivals: list[float], keep: list[int] | None = None, jitter_s: float | None = None
) -> tuple[list[int], FeedSampler]:
    """Feed a sampler the readings ``keep`` (indices, default all) at their arrivals, then end the stream;
    returns the slots of the readings (imputed samples left out) and the sampler."""
    p = load_profile(profile)
    if jitter_s is not None:
        p = dataclasses.replace(p, arrival_jitter_s=jitter_s)
    s = FeedSampler(p)
    M = p.counter_modulo
    slots: list[int] = []
    for k in range(len(arrivals)) if keep is None else keep:
        r = Reading(arrivals[k], None, np.zeros(3), ACCEL, k % M if M > 1 else None)
        slots += [x.index for x in s.add(r) if not x.gap]
    slots += [x.index for x in s.flush() if not x.gap]  # (samples held until the clock judged them)
    return slots, s


def test_the_line_is_the_lower_envelope_and_the_period_is_measured(rng: np.random.Generator) -> None:
    # an IMU 150 ppm slow, at 4x real time (an emulator's --speed 4), read 0..5 ms late, two stalls
    period = T / 4 * (1 + 150e-6)
    arr = _arrivals(4000, rng, period=period, jitter=0.005, stalls={900: 0.3, 2500: 1.0})
    clock = ArrivalClock(T, window_s=0.5)
    for j, a in enumerate(arr):
        clock.add(j, a)
    # the slope from the lower envelope over 4000 samples: to 1 ppm of a 5 ms jitter's floor (the least
    # of 4000 uniform delays is within ~5 ms / 4000 of zero at both ends)
    assert clock.period_s == pytest.approx(period, rel=2e-6), clock.state()
    delays = np.array([clock.delay(j, a) for j, a in enumerate(arr)])
    assert delays.min() > -1e-6, "the line is under every point"
    assert clock.max_delay_s == pytest.approx(1.0, abs=0.006), clock.state()


@pytest.mark.parametrize("stall_s", [0.1, 0.3, 1.0, 3.0])
@pytest.mark.parametrize("profile", ["j1939", "bosch-mm7"])
def test_a_host_stall_and_its_burst_lose_nothing_and_invent_nothing(
    profile: str, stall_s: float, rng: np.random.Generator
) -> None:
    arr = _arrivals(1500, rng, stalls={700: stall_s})
    slots, s = _run(profile, arr)
    assert slots == list(range(1500)), f"{profile} stall {stall_s} s: {s.stats}"
    assert s.stats["lost"] == 0 and s.stats["early"] == 0, s.stats
    assert s.next_index == 1500  # never more samples than the IMU sent
    assert s.clock_state()["max_delay_s"] >= stall_s


@pytest.mark.parametrize("profile", ["j1939", "bosch-mm7"])
def test_drops_are_found_exactly_and_the_slots_come_right(profile: str, rng: np.random.Generator) -> None:
    """5 % of the samples dropped at random (and a stall): exactly those are lost, and each reading is back
    in its own slot within the clock's window after the last drop."""
    n = 3000
    arr = _arrivals(n, rng, stalls={1500: 0.3})
    keep = [k for k in range(n) if not (rng.uniform() < 0.05 and 100 < k < 2500)]
    slots, s = _run(profile, arr, keep)
    dropped = n - len(keep)
    assert s.stats["lost"] == dropped and s.next_index == n, (s.stats, dropped)
    settled = [i for i, k in enumerate(keep) if k > 2600]  # after the last drop, one window and more
    assert [slots[i] for i in settled] == [keep[i] for i in settled]


def test_an_outage_longer_than_the_counter_is_found_in_whole_cycles(rng: np.random.Generator) -> None:
    # bosch-mm7's counter (modulo 16) sees 3 of 23 lost at once; the other 16 (a cycle) once they last and
    # the pace is held (the first 1024 readings: the outage at 3 s is judged then)
    arr = _arrivals(1500, rng)
    keep = [k for k in range(1500) if k not in (210, 211, 212) and not 300 <= k < 320]
    slots, s = _run("bosch-mm7", arr, keep)
    assert s.stats["lost"] == 23 and s.next_index == 1500, s.stats
    assert slots[-100:] == keep[-100:]


def test_a_reading_before_the_clock_allows_is_a_duplicate_and_dropped(rng: np.random.Generator) -> None:
    arr = _arrivals(400, rng, jitter=0.002)
    extra = sorted(arr + [arr[k] + 1e-5 for k in (150, 250, 251)])  # three sent by no IMU, 10 us after real ones
    slots, s = _run("j1939", extra)
    assert s.stats["early"] == 3 and s.stats["lost"] == 0 and s.next_index == 400, s.stats
    assert slots == list(range(400))  # the IMU's own readings, each in its slot


def test_a_slow_adapter_batches_without_losses(rng: np.random.Generator) -> None:
    """A USB adapter's 16 ms latency timer: readings come in bunches at the timer's ticks (each one
    late by up to 16 ms), the host also stalls: nothing lost, nothing invented."""
    due = [(k + 1) * T for k in range(2000)]
    tick = 0.016
    arr = [float(np.ceil(d / tick) * tick) + 1e-6 * k for k, d in enumerate(due)]
    arr[1200:1260] = [max(a, arr[1200] + 0.5) + 1e-6 * i for i, a in enumerate(arr[1200:1260])]
    slots, s = _run("j1939", arr)
    assert slots == list(range(2000)) and s.stats["lost"] == 0, s.stats


@pytest.mark.parametrize("clump_s", [0.0, 0.024])
def test_a_late_start_read_at_once_then_in_clumps_invents_nothing(clump_s: float, rng: np.random.Generator) -> None:
    """A service that starts 3 s late reads 300 samples' queue at once (the line's first points are a
    flat run, not the clock), then reads as it comes or in 24 ms clumps (a loaded host), with a 1 s stall:
    only the last reading of a run that came faster than the IMU can send is a point of the line, the
    line is ready once its own points span enough, and the stream's last readings (late in the last
    clump) are not taken for losses at the end."""
    arr = _arrivals(3000, rng, jitter=0.001, stalls={2000: 1.0})
    arr = [max(a, 3.0) for a in arr]
    if clump_s:
        arr = [float(np.ceil(a / clump_s) * clump_s) for a in arr]
    for k in range(1, len(arr)):
        arr[k] = max(arr[k], arr[k - 1] + 2e-5)  # read one after another
    slots, s = _run("j1939", arr)
    assert slots == list(range(3000)) and s.stats["lost"] == 0 and s.stats["early"] == 0, s.stats
    assert [x.gap for x in s.flush()] == [] and s.next_index == 3000, s.clock_state()


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="period_s"):
        ArrivalClock(0.0, 1.0)
    with pytest.raises(ValueError, match="window_s"):
        ArrivalClock(0.01, float("nan"))
    c = ArrivalClock(0.01, 1.0)
    c.add(5, 0.0)
    with pytest.raises(ValueError, match="increase"):
        c.add(5, 0.01)
