"""filter_service.strapdown: frame (1) carried by the gyro increments with the earth rate taken out
(eq. 8), and the integrators m1 (z1), m2 (y1): against the defining recursion, a body at rest, and a
tilted one."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from sdins.filter_service.model import skew
from sdins.filter_service.strapdown import Strapdown
from sdins.protocol.attitude import mat_0b_from_angles
from sdins.protocol.units import ARCSEC_TO_RAD, GRAVITY_MPS2

T = 0.01


def test_the_frame_follows_the_defining_recursion_whatever_the_batching(rng: np.random.Generator) -> None:
    # mat_12 <- expm(-[w0] T) mat_12 expm([dtheta]) per sample, computed here with scipy's expm; the
    # implementation batches samples and orthonormalises every 100: the same frame to 1e-12.
    sd = Strapdown(latitude_deg=36.5, period_s=T)
    dtheta = rng.normal(0.0, 1e-3, size=(1000, 3))  # up to ~0.3 rad/s of rocking
    dv = rng.normal(0.0, 0.1, size=(1000, 3))
    cuts = np.sort(rng.choice(np.arange(1, 1000), size=40, replace=False))
    for a, b in zip(np.r_[0, cuts], np.r_[cuts, 1000], strict=True):
        sd.process(dtheta[a:b], dv[a:b])
    earth = expm(-skew(sd.omega_ie_0) * T)
    earth_half = expm(-skew(sd.omega_ie_0) * T / 2)
    mat, m = np.eye(3), np.zeros(2)
    for j in range(1000):
        dv_1 = earth_half @ mat @ expm(skew(dtheta[j] / 2)) @ dv[j]
        m += (dv_1[2], dv_1[1])
        mat = earth @ mat @ expm(skew(dtheta[j]))
    np.testing.assert_allclose(sd.mat_12, mat, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sd.m, m, rtol=1e-12, atol=1e-12)
    assert sd.samples == 1000


def test_samples_of_their_own_durations_turn_the_earth_rate_over_each(rng: np.random.Generator) -> None:
    # a feed's samples (a lost one held over three periods, a late clock): the earth rate is taken out
    # over each sample's own span, mat_12 <- expm(-[w0] d_j) mat_12 expm([dtheta_j]), to 1e-12
    sd = Strapdown(latitude_deg=-20.0, period_s=T)
    n = 250
    dtheta = rng.normal(0.0, 1e-3, size=(n, 3))
    dv = rng.normal(0.0, 0.1, size=(n, 3))
    d = rng.uniform(0.5 * T, 1.5 * T, size=n)
    d[[7, 120]] = 3 * T, 0.0  # a gap held over; a zero span
    sd.process(dtheta[:100], dv[:100], d[:100])
    sd.process(dtheta[100:], dv[100:], d[100:])
    mat, m = np.eye(3), np.zeros(2)
    w0 = skew(sd.omega_ie_0)
    for j in range(n):
        dv_1 = expm(-w0 * d[j] / 2) @ mat @ expm(skew(dtheta[j] / 2)) @ dv[j]
        m += (dv_1[2], dv_1[1])
        mat = expm(-w0 * d[j]) @ mat @ expm(skew(dtheta[j]))
    np.testing.assert_allclose(sd.mat_12, mat, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sd.m, m, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(("beta_arcsec", "gamma_arcsec"), [(0.0, 0.0), (1800.0, -900.0), (-36.0, 7200.0)])
def test_a_body_at_rest_integrates_gravity_through_its_tilt(beta_arcsec: float, gamma_arcsec: float) -> None:
    # A body fixed on the earth, azimuth 0 (the model's small-alpha case: the earth rate is taken out
    # in frame-0 components): its gyros read the earth rate in body axes, its accelerometers g along
    # the up vector. m1 grows as g beta t and m2 as -g gamma t (the exact angles of docs/model.md).
    # Frame (1) turns away from the body at Omega theta (eq. 15): 7.3e-4 of the tilt in 10 s, so the
    # sums agree to 1e-3 of what the largest tilt integrates to.
    sd = Strapdown(latitude_deg=36.5, period_s=T)
    beta, gamma = beta_arcsec * ARCSEC_TO_RAD, gamma_arcsec * ARCSEC_TO_RAD
    mat_0b = mat_0b_from_angles(0.0, beta, gamma)
    w_b = mat_0b.T @ sd.omega_ie_0
    f_b = mat_0b.T @ np.array([GRAVITY_MPS2, 0.0, 0.0])  # specific force: 1 g up (x0 is up)
    n = 1000  # 10 s
    m = sd.process(np.tile(w_b * T, (n, 1)), np.tile(f_b * T, (n, 1)))
    t = 10.0
    tol = 1e-3 * GRAVITY_MPS2 * max(abs(beta), abs(gamma)) * t + 1e-12
    np.testing.assert_allclose(m[-1, 0], GRAVITY_MPS2 * beta * t, rtol=0, atol=tol)
    np.testing.assert_allclose(m[-1, 1], -GRAVITY_MPS2 * gamma * t, rtol=0, atol=tol)


def test_reset_makes_the_body_frame_one_again() -> None:
    sd = Strapdown(latitude_deg=0.0, period_s=T)
    sd.process(np.full((10, 3), 1e-3), np.full((10, 3), 0.1))
    sd.reset()
    assert np.array_equal(sd.mat_12, np.eye(3)) and np.array_equal(sd.m, np.zeros(2)) and sd.samples == 0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"latitude_deg": 95.0, "period_s": T}, "latitude_deg"),
        ({"latitude_deg": 36.5, "period_s": 0.0}, "period_s must be > 0 s"),
        ({"latitude_deg": float("nan"), "period_s": T}, "latitude_deg"),
    ],
)
def test_bad_construction_is_refused(kwargs: dict, message: str) -> None:  # type: ignore[type-arg]
    with pytest.raises(ValueError, match=message):
        Strapdown(**kwargs)


def test_bad_increments_are_refused_and_leave_the_frame_unchanged() -> None:
    sd = Strapdown(latitude_deg=36.5, period_s=T)
    sd.process(np.full((5, 3), 1e-4), np.full((5, 3), 0.01))
    before = (sd.mat_12.copy(), sd.m.copy(), sd.samples)
    with pytest.raises(ValueError, match="finite"):
        sd.process(np.array([[np.nan, 0.0, 0.0]]), np.zeros((1, 3)))
    with pytest.raises(ValueError, match=r"shape \(M, 3\)"):
        sd.process(np.zeros((2, 3)), np.zeros((3, 3)))
    assert np.array_equal(sd.mat_12, before[0]) and np.array_equal(sd.m, before[1]) and sd.samples == before[2]
