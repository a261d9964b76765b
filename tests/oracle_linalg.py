"""Jacobian inverses in Python: the oracle the core's (core/linalg.cpp ``task_inverse``,
which coopctrl.model.invert_jacobian and pseudo_inverse call) is held to.

As coopctrl.model and coopctrl._linalg computed them before the core took them over:
J^-1 of a square task Jacobian, singular when sigma_min < min_sigma max(1, sigma_max),
the SVD skipped when a cheap bound proves the pose regular (a 2 x 2 or 3 x 3 J then
inverted in closed form, a larger one's LAPACK inverse bounding sigma_min itself); and
the damped pseudo-inverse V diag(sigma / (sigma^2 + lambda^2)) U^T of a wide J, lambda = 0
while sigma_min >= 0.05, else lambda^2 = (1 - (sigma_min / 0.05)^2) 0.05^2. Small LAPACK
calls go straight to numpy's own routines (bit for bit numpy.linalg's).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from coopctrl.errors import SingularityError

try:  # numpy's private gufuncs behind numpy.linalg (numpy 1.x and 2.x)
    from numpy.linalg import _umath_linalg
except ImportError:  # pragma: no cover
    _umath_linalg = None

_EPS = float(np.finfo(float).eps)


def _finite(x: np.ndarray) -> bool:
    # A sum of squares is finite only if every entry is (an overflow only costs a rerun).
    flat = x if x.ndim == 1 else x.reshape(-1)
    return math.isfinite(flat.dot(flat))


@functools.lru_cache(maxsize=8)
def identity(n: int) -> np.ndarray:
    """The n x n identity, shared: never write to it."""
    eye = np.eye(n)
    eye.flags.writeable = False
    return eye


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``numpy.cross(a, b)`` for two 3-vectors, bit for bit, at a thirtieth of its cost.

    numpy.cross forms each component as one product minus another, as here; its cost is
    the axis handling around them (20 us against 0.6 us per call on this machine).
    """
    (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``numpy.linalg.solve(A, b)`` for one square float matrix; ``b`` a vector or a matrix."""
    if _umath_linalg is None:  # pragma: no cover
        return np.linalg.solve(A, b)
    gufunc = _umath_linalg.solve1 if b.ndim == 1 else _umath_linalg.solve
    x = gufunc(A, b, signature="dd->d")
    return x if _finite(x) else np.linalg.solve(A, b)


def inv(A: np.ndarray) -> np.ndarray:
    """``numpy.linalg.inv(A)`` for one square float matrix."""
    if _umath_linalg is None:  # pragma: no cover
        return np.linalg.inv(A)
    x = _umath_linalg.inv(A, signature="d->d")
    return x if _finite(x) else np.linalg.inv(A)


def surely_regular(J: np.ndarray, min_sigma: float) -> bool:
    """True if sigma_min(J) >= min_sigma max(1, sigma_max(J)) is certain without an SVD.

    For an n x n matrix (n = 2, 3; larger ones answer False), with F the Frobenius norm:
    sigma_max <= F and sigma_min >= |det| / (F^2 / (n-1))^((n-1)/2), because the product
    of the other n-1 singular values is at most that (AM-GM). A factor 2 and an allowance
    for the rounding of det keep the answer safe; False only means "look closer".
    """
    return regular_inverse(J, min_sigma) is not None


def proves_regular(J: np.ndarray, J_inv: np.ndarray, min_sigma: float) -> bool:
    """Whether ``J_inv``, a computed inverse of J, proves J regular.

    Regular means sigma_min(J) >= ``min_sigma`` max(1, sigma_max(J)), as in
    :func:`invert_jacobian`. The proof: sigma_min = 1 / ||J^-1||_2 >=
    1 / ||J^-1||_F and sigma_max <= ||J||_F; a factor 2 covers the rounding of the
    computed inverse (relative error about cond(J) times the unit roundoff, which the
    bound keeps far below 1/2). False only means "look closer".
    """
    frob = math.sqrt(_sum_of_squares(J))
    inverse_frob = math.sqrt(_sum_of_squares(J_inv))
    if not (math.isfinite(frob) and math.isfinite(inverse_frob)):
        return False
    return 2.0 * inverse_frob * min_sigma * max(1.0, frob) <= 1.0


def _sum_of_squares(x: np.ndarray) -> float:
    flat = x.reshape(-1)
    return float(flat.dot(flat))


def regular_inverse(J: np.ndarray, min_sigma: float) -> np.ndarray | None:
    """J^-1 in closed form (adjugate over determinant) if :func:`surely_regular`, else None.

    For the 2 x 2 and 3 x 3 Jacobians of the planar arms this is the cofactor sum that the
    regularity bound needs anyway; the bound keeps the closed form as accurate as LAPACK's
    (both err by about cond(J) times the unit roundoff).
    """
    n = J.shape[0]
    if n == 3:
        (a, b, c), (d, e, f), (g, h, i) = J.tolist()
        A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
        det = a * A + b * B + c * C
        frob2 = a * a + b * b + c * c + d * d + e * e + f * f + g * g + h * h + i * i
        product_bound = frob2 / 2.0
    elif n == 2:
        (a, b), (c, d) = J.tolist()
        det = a * d - b * c
        frob2 = a * a + b * b + c * c + d * d
        product_bound = math.sqrt(frob2)
    else:
        return None
    frob = math.sqrt(frob2)
    if not math.isfinite(frob) or frob == 0.0:
        return None
    allowance = 32.0 * _EPS * frob**n  # bounds the rounding of the cofactor sum
    if not abs(det) - allowance >= 2.0 * min_sigma * max(1.0, frob) * product_bound:
        return None
    r = 1.0 / det
    if n == 2:
        return np.array([[d * r, -b * r], [-c * r, a * r]])
    return np.array(
        [
            [A * r, (c * h - b * i) * r, (b * f - c * e) * r],
            [B * r, (a * i - c * g) * r, (c * d - a * f) * r],
            [C * r, (b * g - a * h) * r, (a * e - b * d) * r],
        ]
    )


def invert_jacobian(J: np.ndarray, what: str, min_sigma: float = 1e-6) -> np.ndarray:
    """J^-1 for a square task Jacobian, or :class:`SingularityError` near a singular pose.

    Singular when sigma_min < ``min_sigma`` max(1, sigma_max); the SVD that decides it is
    skipped when a cheap bound already proves the pose regular: a 2 x 2 or 3 x 3 J is then
    inverted in closed form (:func:`regular_inverse`), a larger one's
    LAPACK inverse bounds sigma_min itself (:func:`proves_regular`). A
    wide Jacobian (a redundant arm) gets the damped pseudo-inverse of :func:`pseudo_inverse`.
    """
    if J.shape[0] < J.shape[1]:
        return pseudo_inverse(J, what, min_sigma)
    if J.shape[0] != J.shape[1]:
        raise ValueError(f"{what}: Jacobian must be square or wide, got shape {J.shape}")
    inverse = regular_inverse(J, min_sigma)
    if inverse is not None:
        return inverse
    if J.shape[0] > 3:
        # Larger arms: the inverse itself bounds sigma_min, so the SVD only decides near
        # the threshold; the inverse returned is the one returned after the SVD.
        try:
            with np.errstate(all="ignore"):
                inverse = inv(J)
        except np.linalg.LinAlgError:
            inverse = None
        if inverse is not None and proves_regular(J, inverse, min_sigma):
            return inverse
    sigma = np.linalg.svd(J, compute_uv=False)
    if sigma[-1] < min_sigma * max(1.0, sigma[0]):
        raise SingularityError(
            f"{what}: Jacobian is singular (smallest singular value {sigma[-1]:.3g},"
            f" expected > {min_sigma * max(1.0, sigma[0]):.3g})"
        )
    return inv(J)


#: Below this smallest singular value the pseudo-inverse of a redundant arm is damped.
DAMPING_SIGMA = 0.05
#: The damping lambda reached at a singular pose.
MAX_DAMPING = 0.05


def pseudo_inverse(
    J: np.ndarray,
    what: str,
    min_sigma: float = 1e-6,
    damping_sigma: float = DAMPING_SIGMA,
    max_damping: float = MAX_DAMPING,
) -> np.ndarray:
    """Damped pseudo-inverse J^+ = V diag(sigma / (sigma^2 + lambda^2)) U^T of a wide J.

    The damping is zero while sigma_min >= ``damping_sigma``, so that J J^+ = I exactly
    and a null-space term (I - J^+ J) xi does not disturb the task; below it, lambda^2 =
    (1 - (sigma_min / damping_sigma)^2) ``max_damping``^2 keeps J^+ bounded
    (Maciejewski and Klein's variable damping). :class:`SingularityError` as in
    :func:`invert_jacobian` when the pose is singular.
    """
    U, sigma, Vt = np.linalg.svd(J, full_matrices=False)
    if sigma[-1] < min_sigma * max(1.0, sigma[0]):
        raise SingularityError(
            f"{what}: Jacobian is singular (smallest singular value {sigma[-1]:.3g},"
            f" expected > {min_sigma * max(1.0, sigma[0]):.3g})"
        )
    ratio = sigma[-1] / damping_sigma
    damping = 0.0 if ratio >= 1.0 else (1.0 - ratio**2) * max_damping**2
    return (Vt.T * (sigma / (sigma**2 + damping))).dot(U.T)
