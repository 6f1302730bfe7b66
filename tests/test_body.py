"""filter_service/body.py: the body's exact angles and their sigma from frame (1)'s estimate."""

from __future__ import annotations

import numpy as np

from sdins.filter_service.body import MAX_TILT_RAD, body_angles, body_sigma, in_domain
from sdins.protocol.attitude import angles_from_mat_0b, mat_0b_from_angles


def test_the_body_angles_are_those_of_mat_01_times_mat_12() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        x = np.zeros(12)
        x[:3] = rng.normal(0.0, 0.01, 3)
        mat_12 = mat_0b_from_angles(*rng.normal(0.0, 0.05, 3))
        want = angles_from_mat_0b(mat_0b_from_angles(*x[:3]) @ mat_12)
        np.testing.assert_allclose(body_angles(x, mat_12), want, rtol=0, atol=1e-15)  # the same product


def test_with_frame_2_on_frame_1_the_sigma_is_the_filters() -> None:
    """mat_12 = I at small angles: the map is the identity to first order, so J P J' is P's block (to the
    central difference's error, about h^2: 1e-14 relative)."""
    x = np.zeros(12)
    x[:3] = [1e-4, -2e-4, 3e-4]
    P = np.diag(np.arange(1.0, 13.0)) * 1e-8
    np.testing.assert_allclose(body_sigma(x, P, np.eye(3)), np.sqrt(np.diag(P)[:3]), rtol=1e-6)


def test_a_diverged_estimate_is_reported_as_it_is() -> None:
    x = np.zeros(12)
    x[1] = 1.1 * MAX_TILT_RAD
    P = np.eye(12) * 4.0
    assert not in_domain(x[:3]) and not in_domain([0.0, np.nan, 0.0]) and in_domain([3.0, 0.1, 0.1])
    assert body_angles(x, mat_0b_from_angles(0.1, 0.0, 0.0)).tolist() == x[:3].tolist()
    assert body_sigma(x, P, np.eye(3)).tolist() == [2.0, 2.0, 2.0]
