"""filter_service.pairing: tags resolved to sample indices, orphans, restarts, imputation, and lost
counts recovered exactly from the IMU's running sums (also when the sums come late)."""

from __future__ import annotations

import numpy as np
import pytest

from sdins.filter_service.pairing import SHORT_MEAN, Sample, SamplePairer
from sdins.protocol.contract import ACCUM_MODULO, SAMPLE_TAG_MODULO

Q_DV, Q_DTH, T = 0.02, 1e-7, 0.01
ACCUM_EVERY = 10


class Imu:
    """A synthetic IMU: integer counts per sample (seeded), and the frames the protocol sends for them."""

    def __init__(self, n: int, seed: int) -> None:
        rng = np.random.default_rng(seed)
        self.dv = rng.integers(-3, 4, size=(n, 3))
        self.dth = rng.integers(-50, 51, size=(n, 3))
        self.cum_dv = np.cumsum(self.dv, axis=0)
        self.cum_dth = np.cumsum(self.dth, axis=0)

    def frames(self, k: int) -> list[tuple[str, tuple]]:  # type: ignore[type-arg]
        tag = k % SAMPLE_TAG_MODULO
        out: list[tuple[str, tuple]] = [("status", (k, T, False))]  # type: ignore[type-arg]
        if (k + 1) % ACCUM_EVERY == 0:  # the sums through this sample, just before its increments
            out.append(("accumulated", (tag, "dv", self.cum_dv[k] % ACCUM_MODULO)))
            out.append(("accumulated", (tag, "dtheta", self.cum_dth[k] % ACCUM_MODULO)))
        out.append(("velocity", (tag, self.dv[k] * Q_DV)))
        out.append(("angle", (tag, self.dth[k] * Q_DTH)))
        return out


def _feed(p: SamplePairer, frames: list[tuple[str, tuple]]) -> list[Sample]:  # type: ignore[type-arg]
    out: list[Sample] = []
    for kind, args in frames:
        out += getattr(p, kind)(*args)
    return out


def _pairer() -> SamplePairer:
    return SamplePairer(q_dv=Q_DV, q_dth=Q_DTH)


def test_a_clean_stream_comes_out_whole_in_order() -> None:
    imu = Imu(200, seed=1)
    p = _pairer()
    out = _feed(p, [f for k in range(200) for f in imu.frames(k)]) + p.flush()
    assert [s.index for s in out] == list(range(200))
    assert not any(s.imputed_dv or s.imputed_dtheta for s in out)
    np.testing.assert_allclose([s.dv for s in out], imu.dv * Q_DV, rtol=0, atol=1e-12)
    assert p.stats.complete == 200 and p.stats.corrected_counts == 0
    assert p.stats.syncs == 2 * 20  # every 10th sample, both instruments


def test_tags_resolve_to_the_nearest_index_so_swapped_frames_pair_up() -> None:
    imu = Imu(100, seed=2)
    frames = [f for k in range(100) for f in imu.frames(k)]
    rng = np.random.default_rng(3)
    for _ in range(60):  # swap neighbouring frames anywhere (within a sample or across two)
        i = int(rng.integers(0, len(frames) - 1))
        frames[i], frames[i + 1] = frames[i + 1], frames[i]
    p = _pairer()
    out = _feed(p, frames) + p.flush()
    assert [s.index for s in out] == list(range(100))
    np.testing.assert_allclose([s.dtheta for s in out], imu.dth * Q_DTH, rtol=0, atol=1e-15)


def test_increments_before_the_first_status_are_kept_and_matched() -> None:
    imu = Imu(40, seed=4)
    frames = [f for k in range(40) for f in imu.frames(k)]
    # the receiver starts mid-sample 5: its first frames are sample 5's increments, then 6's status
    start = next(i for i, (kind, args) in enumerate(frames) if kind == "velocity" and args[0] == 5)
    p = _pairer()
    out = _feed(p, frames[start:]) + p.flush()
    assert out[0].index == 5 and not out[0].imputed_dv and not out[0].imputed_dtheta
    assert [s.index for s in out] == list(range(5, 40))


def test_late_duplicates_are_orphans_and_change_nothing() -> None:
    imu = Imu(60, seed=5)
    frames = [f for k in range(60) for f in imu.frames(k)]
    p = _pairer()
    out = _feed(p, frames[:120])
    late = ("velocity", (2 % SAMPLE_TAG_MODULO, np.array([9.0, 9.0, 9.0])))  # sample 2 again, long released
    out += _feed(p, [late, *frames[120:]]) + p.flush()
    assert p.stats.orphans == 1
    np.testing.assert_allclose([s.dv for s in out], imu.dv * Q_DV, rtol=0, atol=1e-12)


def test_lost_increments_are_imputed_and_recovered_exactly_from_the_running_sums() -> None:
    imu = Imu(300, seed=6)
    rng = np.random.default_rng(7)
    frames = [f for k in range(300) for f in imu.frames(k) if not (f[0] == "velocity" and rng.random() < 0.2)]
    p = _pairer()
    out = _feed(p, frames) + p.flush()
    assert [s.index for s in out] == list(range(300))
    assert sum(s.imputed_dv for s in out) > 30
    # wherever the IMU's sums came (every 10th sample), what was released so far equals them exactly
    released = np.cumsum([s.dv for s in out], axis=0) / Q_DV
    for k in range(ACCUM_EVERY - 1, 290, ACCUM_EVERY):
        np.testing.assert_allclose(released[k], imu.cum_dv[k], rtol=0, atol=1e-9, err_msg=f"sample {k}")
    assert p.stats.corrected_counts > 0 and any(s.synced for s in out)


def test_running_sums_that_come_after_their_sample_correct_the_next_one() -> None:
    imu = Imu(120, seed=8)
    frames: list[tuple[str, tuple]] = []  # type: ignore[type-arg]
    late = None
    for k in range(120):
        for f in imu.frames(k):
            if k == 39 and f[0] == "velocity":
                continue  # lost: imputed
            if k == 39 and f[0] == "accumulated" and f[1][1] == "dv":
                late = f  # sample 39's sums ...
                continue
            frames.append(f)
        if k == 45:
            frames.append(late)  # ... come after sample 45, when 39 is long released
    p = _pairer()
    out = _feed(p, frames) + p.flush()
    released = np.cumsum([s.dv for s in out], axis=0) / Q_DV
    assert out[39].imputed_dv and not out[39].synced
    assert np.abs(released[45] - imu.cum_dv[45]).max() > 0.5  # the imputed guess was off ...
    np.testing.assert_allclose(released[46], imu.cum_dv[46], rtol=0, atol=1e-9)  # ... until the next sample


def test_a_run_of_lost_samples_is_one_gap() -> None:
    imu = Imu(100, seed=9)
    frames = [f for k in range(100) for f in imu.frames(k) if not 40 <= k < 52]  # 12 samples of nothing
    p = _pairer()
    out = _feed(p, frames) + p.flush()
    lost = [s for s in out if 40 <= s.index < 52]
    assert len(lost) == 12 and all(s.imputed_dv and s.imputed_dtheta and s.gap == 12 for s in lost)
    assert p.stats.lost_samples == 12 and p.stats.gaps == [12]
    # imputed from the recent mean: short gaps use the last SHORT_MEAN received samples
    np.testing.assert_allclose(lost[0].dtheta, np.mean(imu.dth[40 - SHORT_MEAN : 40], axis=0) * Q_DTH, rtol=1e-12)


def test_an_imu_restart_releases_what_was_pending_and_starts_again() -> None:
    imu = Imu(100, seed=10)
    first = [f for k in range(60) for f in imu.frames(k)]
    again = Imu(30, seed=11)
    restarted = []
    for k in range(30):
        for kind, args in again.frames(k):
            restarted.append((kind, (k, T, k < 5)) if kind == "status" else (kind, args))
    p = _pairer()
    out = _feed(p, first + restarted) + p.flush()
    assert p.stats.restarts == 1
    idx = [s.index for s in out]
    assert idx == list(range(60)) + list(range(30))
    np.testing.assert_allclose([s.dv for s in out[60:]], again.dv * Q_DV, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"q_dv": 0.0, "q_dth": Q_DTH}, "q_dv must be > 0"),
        ({"q_dv": Q_DV, "q_dth": -1.0}, "q_dth must be > 0"),
        ({"q_dv": Q_DV, "q_dth": Q_DTH, "window": 9}, "window must be 1..8 samples"),
    ],
)
def test_bad_construction_is_refused(kwargs: dict, message: str) -> None:  # type: ignore[type-arg]
    with pytest.raises(ValueError, match=message):
        SamplePairer(**kwargs)
