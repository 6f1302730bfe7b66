"""protocol.attitude: the exact angles and the rotation helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sdins.protocol.attitude import (
    angles_from_mat_0b,
    mat_0b_from_angles,
    mat_to_rotvec,
    orthonormalize,
    rotvec_to_mat,
    skew,
)

ANGLE = st.floats(-0.6, 0.6)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(alpha=st.floats(-3.1, 3.1), beta=ANGLE, gamma=ANGLE)
def test_angles_round_trip_and_definition(alpha: float, beta: float, gamma: float) -> None:
    mat = mat_0b_from_angles(alpha, beta, gamma)
    np.testing.assert_allclose(mat.T @ mat, np.eye(3), atol=1e-14)
    assert np.linalg.det(mat) == pytest.approx(1.0, abs=1e-14)
    up_b = mat.T @ np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(up_b, [math.sqrt(1 - beta**2 - gamma**2), -gamma, beta], atol=1e-14)
    y0 = mat[:, 1]
    assert math.atan2(y0[2], y0[1]) == pytest.approx(alpha, abs=1e-12)
    np.testing.assert_allclose(angles_from_mat_0b(mat), [alpha, beta, gamma], atol=1e-12)


def test_small_angles_match_the_paper_to_first_order() -> None:
    # eq. 14: [D_1^0] = mat_01 = I + [theta] for small theta; the exact frame differs at second
    # order only: (3e-4 rad)^2 = 9e-8.
    th = np.array([2e-4, -3e-4, 1e-4])
    assert np.max(np.abs(mat_0b_from_angles(*th) - (np.eye(3) + skew(th)))) < 1e-7


def test_impossible_angles_are_refused() -> None:
    with pytest.raises(ValueError, match="beta"):
        mat_0b_from_angles(0.0, 0.8, 0.7)
    with pytest.raises(ValueError, match="finite"):
        mat_0b_from_angles(float("nan"), 0.0, 0.0)


@pytest.mark.parametrize("rv", [[0, 0, 0], [1e-12, 0, 0], [1e-5, -2e-5, 3e-5], [0.3, -0.2, 1.1], [0, 3.0, 0]])
def test_rotvec_round_trip(rv: list[float]) -> None:
    r = np.array(rv, dtype=float)
    m = rotvec_to_mat(r)
    np.testing.assert_allclose(m.T @ m, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(mat_to_rotvec(m), r, rtol=1e-10, atol=1e-15)


def test_rotvec_to_mat_is_the_matrix_exponential(rng: np.random.Generator) -> None:
    from scipy.linalg import expm

    for _ in range(20):
        r = rng.normal(0, 0.5, 3)
        np.testing.assert_allclose(rotvec_to_mat(r), expm(skew(r)), atol=1e-14)


def test_orthonormalize_removes_small_drift() -> None:
    m = rotvec_to_mat(np.array([0.1, 0.2, 0.3])) + 1e-6
    o = orthonormalize(m)
    assert np.max(np.abs(o.T @ o - np.eye(3))) < 1e-10  # one step: 1e-6 -> ~1e-11 (quadratic)
    o = orthonormalize(o)
    assert np.max(np.abs(o.T @ o - np.eye(3))) < 1e-15
