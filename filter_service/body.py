"""The body's exact angles and their sigma from frame (1)'s estimate: ``mat_0b = mat_01 @ mat_12``.

Frame (1)'s small angles ``theta = (alpha, beta, gamma)`` (the filter's) are a rotation ``mat_01``;
the strapdown carries ``mat_12`` (frame 1 to the body). The body's angles are those of their product,
exactly (``docs/model.md``); their sigma goes through the Jacobian of that map. Beyond
:data:`MAX_TILT_RAD` the erection model means nothing: the angles are then reported as they are.

>>> import numpy as np
>>> x = np.zeros(12); x[1] = 1e-3
>>> body_angles(x, np.eye(3)).round(9).tolist() == [0.0, 0.001, 0.0]  # frame 2 on frame 1: the same angles
True
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sdins.protocol.attitude import angles_from_mat_0b, mat_0b_from_angles

from .model import ALPHA, GAMMA

FloatArray = NDArray[np.floating[Any]]
MAX_TILT_RAD = 0.5  # beyond this tilt (28.6 deg) the erection model means nothing: FAULT "diverged"
JACOBIAN_STEP_RAD = 1e-7  # the central difference's step


def in_domain(theta: ArrayLike) -> bool:
    """True for a tilt the erection model can mean: finite, beta and gamma within :data:`MAX_TILT_RAD`."""
    t = np.asarray(theta, dtype=float)
    return bool(np.all(np.isfinite(t))) and float(t[1] ** 2 + t[2] ** 2) < MAX_TILT_RAD**2


def body_angles(x: ArrayLike, mat_12: FloatArray) -> FloatArray:
    """The body's exact (alpha, beta, gamma), rad, from the state ``x`` (shape (12,)) and ``mat_12``
    (shape (3, 3)); a diverged estimate (not :func:`in_domain`) as it is."""
    theta = np.array(np.asarray(x)[ALPHA : GAMMA + 1], dtype=float)
    if not in_domain(theta):  # diverged (garbage accepted, or a wrong model): no exact angles
        return theta
    return angles_from_mat_0b(mat_0b_from_angles(*theta) @ mat_12)


def body_sigma(x: ArrayLike, P: ArrayLike, mat_12: FloatArray) -> FloatArray:
    """The sigma of :func:`body_angles`, rad, shape (3,): ``sqrt(diag(J P_theta J'))`` with ``J`` the
    map's Jacobian (central differences; alpha's row left out across its +-pi wrap)."""
    theta = np.array(np.asarray(x)[ALPHA : GAMMA + 1], dtype=float)
    P_theta = np.asarray(P)[ALPHA : GAMMA + 1, ALPHA : GAMMA + 1]
    if not in_domain(theta):
        return np.sqrt(np.maximum(np.diag(P_theta), 0.0))

    def body(th: FloatArray) -> FloatArray:
        return angles_from_mat_0b(mat_0b_from_angles(*th) @ mat_12)

    h = JACOBIAN_STEP_RAD
    J = np.empty((3, 3))
    for j in range(3):
        d = np.zeros(3)
        d[j] = h
        J[:, j] = (body(theta + d) - body(theta - d)) / (2 * h)
    J[0] = np.where(np.abs(J[0]) > 1e3, 0.0, J[0])  # alpha wraps at +-pi: no Jacobian across it
    return np.sqrt(np.maximum(np.diag(J @ P_theta @ J.T), 0.0))
