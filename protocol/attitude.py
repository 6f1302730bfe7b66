"""The angles of the contract, exactly (docs/model.md, "The angles, exactly"), and rotation helpers.

For a frame ``b`` with ``mat_0b`` (frame-b components to frame-0 components; frame 0 is x up,
y east, z north):

- beta, gamma: the horizontal components of the unit up vector in b's axes,
  ``up_b = mat_0b.T @ (1, 0, 0) = (sqrt(1 - beta**2 - gamma**2), -gamma, beta)``;
- alpha: the azimuth of b's y axis, ``atan2(north, east)`` of ``mat_0b[:, 1]``.

These are what the EMU_Truth and ERECT_Estimate signals carry (in arcsec). They equal the paper's
small angles to first order.

>>> mat = mat_0b_from_angles(0.01, -0.035, 0.07)
>>> [round(float(a), 12) for a in angles_from_mat_0b(mat)]
[0.01, -0.035, 0.07]
>>> bool(np.allclose(mat.T @ mat, np.eye(3), atol=1e-15))
True
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .units import EARTH_RATE_RAD_S

FloatArray = NDArray[np.floating[Any]]
UP_0 = np.array([1.0, 0.0, 0.0])


def mat_0b_from_angles(alpha: float, beta: float, gamma: float) -> FloatArray:
    """The rotation ``mat_0b`` of a frame with the exact angles (alpha, beta, gamma), rad.

    The frame is right-handed with its x axis pointing up-ish (``up_b[0] > 0``).

    Raises
    ------
    ValueError
        When ``beta**2 + gamma**2 >= 1`` (no such frame) or an angle is not finite.
    """
    if not all(math.isfinite(a) for a in (alpha, beta, gamma)):
        raise ValueError(f"angles must be finite, got {(alpha, beta, gamma)!r} rad")
    if beta * beta + gamma * gamma >= 1.0:
        raise ValueError(f"beta^2 + gamma^2 must be < 1, got beta={beta!r}, gamma={gamma!r} rad")
    # plain floats: 3x3 algebra is faster without numpy's per-call cost
    h = math.sqrt(1.0 - gamma * gamma)
    ca, sa = math.cos(alpha), math.sin(alpha)
    y0, y1, y2 = -gamma, h * ca, h * sa  # y axis: up component -gamma, azimuth alpha
    p0, p1, p2 = (1.0 + gamma * y0) / h, gamma * y1 / h, gamma * y2 / h  # up, projected normal to y, unit
    q0, q1, q2 = y1 * p2 - y2 * p1, y2 * p0 - y0 * p2, y0 * p1 - y1 * p0  # q = y x p
    a = beta / h
    b = -math.sqrt(max(0.0, 1.0 - a * a))
    z0, z1, z2 = a * p0 + b * q0, a * p1 + b * q1, a * p2 + b * q2  # up component a h = beta
    x0, x1, x2 = y1 * z2 - y2 * z1, y2 * z0 - y0 * z2, y0 * z1 - y1 * z0  # x = y x z, up sqrt(1-b^2-g^2)
    return np.array([[x0, y0, z0], [x1, y1, z1], [x2, y2, z2]])


def angles_from_mat_0b(mat_0b: FloatArray) -> FloatArray:
    """Exact (alpha, beta, gamma), rad, of a frame; ``mat_0b`` shape (3, 3) or (..., 3, 3)."""
    if mat_0b.shape == (3, 3):  # one frame: plain floats
        (_, up1, up2), (_, y1, _), (_, y2, _) = mat_0b.tolist()
        return np.array([math.atan2(y2, y1), up2, -up1])
    up_b = mat_0b[..., 0, :]  # first row of mat_0b = mat_b0 @ up_0
    y_0 = mat_0b[..., :, 1]
    alpha = np.arctan2(y_0[..., 2], y_0[..., 1])
    return np.stack([alpha, up_b[..., 2], -up_b[..., 1]], axis=-1)


def skew(w: FloatArray) -> FloatArray:
    """``[w]`` with ``skew(w) @ v == cross(w, v)``; w shape (..., 3)."""
    w = np.asarray(w, dtype=float)
    out = np.zeros((*w.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def rotvec_to_mat(rv: FloatArray) -> FloatArray:
    """Rodrigues: ``expm(skew(rv))``, rv shape (..., 3), accurate for tiny angles too.

    >>> m = rotvec_to_mat(np.array([0.0, 0.0, math.pi / 2]))
    >>> np.round(m @ np.array([1.0, 0.0, 0.0]), 12).tolist()
    [0.0, 1.0, 0.0]
    """
    rv = np.asarray(rv, dtype=float)
    theta2 = np.sum(rv * rv, axis=-1)[..., None, None]
    theta = np.sqrt(theta2)
    small = theta2 < 1e-8
    safe = np.where(small, 1.0, theta)
    # sin(t)/t and (1 - cos t)/t^2 with their series below 1e-4 rad (error < 1e-17)
    a = np.where(small, 1.0 - theta2 / 6.0 + theta2 * theta2 / 120.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0, (1.0 - np.cos(safe)) / (safe * safe))
    k = skew(rv)
    return np.eye(3) + a * k + b * (k @ k)


def mat_to_rotvec(mat: FloatArray) -> FloatArray:
    """Inverse of :func:`rotvec_to_mat` for rotations below pi, shape (..., 3, 3) -> (..., 3).

    >>> rv = np.array([1e-9, -2e-3, 0.4])
    >>> bool(np.allclose(mat_to_rotvec(rotvec_to_mat(rv)), rv, rtol=1e-12, atol=1e-18))
    True
    """
    mat = np.asarray(mat, dtype=float)
    vee = 0.5 * np.stack(
        [mat[..., 2, 1] - mat[..., 1, 2], mat[..., 0, 2] - mat[..., 2, 0], mat[..., 1, 0] - mat[..., 0, 1]],
        axis=-1,
    )
    s = np.linalg.norm(vee, axis=-1)  # sin(theta)
    c = 0.5 * (np.trace(mat, axis1=-2, axis2=-1) - 1.0)  # cos(theta)
    theta = np.arctan2(s, c)
    small = s < 1e-6
    safe = np.where(small, 1.0, s)
    factor = np.where(small, 1.0 + theta * theta / 6.0, theta / safe)
    return vee * factor[..., None]


def orthonormalize(mat: FloatArray) -> FloatArray:
    """The nearest rotation to ``mat`` (one symmetric correction step; for small drift from SO(3))."""
    return 1.5 * mat - 0.5 * mat @ mat.T @ mat


def earth_rate_0(latitude_rad: float) -> FloatArray:
    """The earth rate in frame 0 (x up, y east, z north) at a latitude, shape (3,), rad/s.

    >>> w = earth_rate_0(0.0)
    >>> float(w[0]), float(w[2]) == EARTH_RATE_RAD_S
    (0.0, True)
    """
    return EARTH_RATE_RAD_S * np.array([math.sin(latitude_rad), 0.0, math.cos(latitude_rad)])
