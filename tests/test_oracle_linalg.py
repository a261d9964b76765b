"""The Jacobian inverses (coopctrl.model.invert_jacobian and pseudo_inverse, computed by
the core: core/linalg.cpp ``task_inverse``) against their Python statement
(tests/oracle_linalg.py).

Seeded random Jacobians from well inside to singular (three scales; the smallest singular
value from 0 to 1 times max(1, sigma_max)): square ones of 2, 3, 4, 6 and 7 rows (the
planar arms, UR5, and the closed-form, LU and SVD paths) and wide ones (redundant arms:
the damped pseudo-inverse, undamped, damped and singular). Both call the same poses
singular (away from the threshold itself, where the decision is the round-off's) and
agree on the inverse to INVERSE_RTOL times cond(J) (a wide J's, which the core computes
from J J^T, times cond(J)^2); the core's shortcuts never invert a singular J, up to the
SVD's round-off at the threshold itself. Then the oracle's own shortcuts against numpy.
"""

from __future__ import annotations

import numpy as np
import oracle_linalg as oracle
import pytest

from coopctrl.errors import DimensionError, GainError, SingularityError, StateError
from coopctrl.model import DAMPING_SIGMA, MAX_DAMPING, invert_jacobian, pseudo_inverse
from coopctrl.twins import require_core

MIN_SIGMA = 1e-6  # invert_jacobian's default
#: Two inverses of one matrix by different factorisations, relative to its largest entry.
INVERSE_RTOL = 1e-14
#: How far (relative) from the singularity threshold a pose must be to be decided alike.
THRESHOLD_MARGIN = 1e-6
#: A closed-form inverse's error, relative and per unit of cond(J).
CLOSED_FORM_TOL = 1e-14
#: sigma_min computed by an SVD, relative to the threshold near it.
SVD_RTOL = 1e-8


def _jacobians(rows: int, columns: int, seed: int, per_case: int = 12):
    """(J, its singular values) from well inside to singular, at three scales."""
    rng = np.random.default_rng(seed)
    for scale in (1e-3, 1.0, 1e3):
        for closeness in (0.0, 1e-9, 1e-7, 1e-6, 1e-5, 1e-3, 0.03, 0.2, 1.0):
            for _ in range(per_case):
                U, _, _ = np.linalg.svd(rng.normal(size=(rows, rows)))
                _, _, Vt = np.linalg.svd(rng.normal(size=(columns, columns)))
                sigma = np.sort(rng.uniform(0.5, 2.0, rows))[::-1] * scale
                sigma[-1] = closeness * max(1.0, sigma[0])
                J = U @ np.diag(sigma) @ Vt[:rows]
                yield J, np.linalg.svd(J, compute_uv=False)


def _decided(sigma: np.ndarray) -> bool:
    """Whether the pose is clear of the threshold sigma_min = MIN_SIGMA max(1, sigma_max)."""
    bound = MIN_SIGMA * max(1.0, sigma[0])
    return abs(sigma[-1] / bound - 1.0) > THRESHOLD_MARGIN


def _outcome(function, J):
    try:
        return function(J, "test")
    except SingularityError:
        return None


@pytest.mark.parametrize(
    "shape", [(2, 2), (3, 3), (4, 4), (6, 6), (7, 7), (3, 4), (6, 7), (6, 9)], ids=str
)
def test_inverse_is_the_oracles(shape):
    rows, columns = shape
    inverted = refused = 0
    for J, sigma in _jacobians(rows, columns, seed=rows * 10 + columns):
        if not _decided(sigma):
            continue
        mine, theirs = _outcome(invert_jacobian, J), _outcome(oracle.invert_jacobian, J)
        assert (mine is None) == (theirs is None), f"sigma = {sigma}"
        if mine is None:
            refused += 1
            continue
        inverted += 1
        scale = np.abs(theirs).max()
        cond = sigma[0] / sigma[-1]
        # A wide J's J^T (J J^T + lambda^2 1)^-1 rounds as J J^T, whose condition is cond^2.
        allowed = INVERSE_RTOL * (cond if rows == columns else cond**2) * scale
        assert np.abs(mine - theirs).max() <= allowed, f"sigma = {sigma}"
    assert inverted > 100 and refused > 50


def test_pseudo_inverse_damps_below_its_threshold_as_the_oracle():
    # Wide, sigma_min across DAMPING_SIGMA: undamped J J^+ = I above it, damped below.
    rng = np.random.default_rng(3)
    U, _, _ = np.linalg.svd(rng.normal(size=(6, 6)))
    _, _, Vt = np.linalg.svd(rng.normal(size=(7, 7)))
    for smallest in (0.2, 0.051, 0.049, 0.01, 1e-4):
        sigma = np.array([1.8, 1.5, 1.2, 1.0, 0.7, smallest])
        J = U @ np.diag(sigma) @ Vt[:6]
        mine, theirs = pseudo_inverse(J, "test"), oracle.pseudo_inverse(J, "test")
        allowed = INVERSE_RTOL * (sigma[0] / sigma[-1]) ** 2 * np.abs(theirs).max()
        np.testing.assert_allclose(mine, theirs, rtol=0, atol=allowed)
        if smallest > DAMPING_SIGMA:
            np.testing.assert_allclose(J @ mine, np.eye(6), rtol=0, atol=1e-12)
        else:
            assert np.abs(J @ mine - np.eye(6)).max() > 1e-3


def test_the_damping_constants_are_the_cores():
    core = require_core()
    assert (DAMPING_SIGMA, MAX_DAMPING) == (core.DAMPING_SIGMA, core.MAX_DAMPING)


def test_bad_jacobians_are_refused():
    with pytest.raises(DimensionError, match="square or wide, got shape"):
        invert_jacobian(np.zeros((4, 3)), "tall")
    with pytest.raises(DimensionError, match="square or wide, got shape"):
        invert_jacobian(np.zeros(3), "flat")
    with pytest.raises(DimensionError, match="pseudo-inverse is of a wide Jacobian"):
        pseudo_inverse(np.eye(3), "square")
    with pytest.raises(StateError, match="nan: Jacobian is not finite"):
        invert_jacobian(np.full((3, 3), np.nan), "nan")
    with pytest.raises(SingularityError, match="arm: Jacobian is singular"):
        invert_jacobian(np.diag([1.0, 1.0, 1e-9]), "arm")
    for bad in (-1.0, 0.0, np.nan, np.inf):
        with pytest.raises(GainError, match="min_sigma must be a finite number > 0"):
            invert_jacobian(np.eye(3), "arm", bad)


def test_oracles_lapack_shortcuts_are_numpy_linalg_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    for _ in range(200):
        A = rng.normal(size=(3, 3))
        b, B = rng.normal(size=3), rng.normal(size=(3, 2))
        np.testing.assert_array_equal(oracle.solve(A, b), np.linalg.solve(A, b))
        np.testing.assert_array_equal(oracle.solve(A, B), np.linalg.solve(A, B))
        np.testing.assert_array_equal(oracle.inv(A), np.linalg.inv(A))
    with pytest.raises(np.linalg.LinAlgError), np.errstate(invalid="ignore"):
        oracle.solve(np.zeros((3, 3)), b)


def test_oracles_cross_product_is_numpys_bit_for_bit() -> None:
    # The oracle reference's omega x r, over magnitudes from 1e-6 to 1e6 and signed zeros.
    rng = np.random.default_rng(11)
    for _ in range(2000):
        a = rng.normal(size=3) * 10.0 ** rng.integers(-6, 7)
        b = rng.normal(size=3) * 10.0 ** rng.integers(-6, 7)
        np.testing.assert_array_equal(oracle.cross(a, b), np.cross(a, b))
    for a, b in ((np.zeros(3), -np.ones(3)), (np.array([1.0, -0.0, 0.0]), np.ones(3))):
        np.testing.assert_array_equal(np.signbit(oracle.cross(a, b)), np.signbit(np.cross(a, b)))


@pytest.mark.parametrize("n", [2, 3])
def test_oracles_closed_form_inverse_is_lapacks_within_the_conditioning(n: int) -> None:
    rng = np.random.default_rng(8)
    inverted = 0
    for _ in range(2000):
        J = rng.normal(size=(n, n)) * 10.0 ** rng.uniform(-1, 1)
        inverse = oracle.regular_inverse(J, MIN_SIGMA)
        assert (inverse is not None) == oracle.surely_regular(J, MIN_SIGMA)
        if inverse is None:
            continue
        inverted += 1
        expected = np.linalg.inv(J)
        error = np.abs(inverse - expected).max() / np.abs(expected).max()
        assert error <= CLOSED_FORM_TOL * np.linalg.cond(J)
    assert inverted > 1000


def _near_singular(n: int, seed: int, per_case: int):
    """(J, its exact singular values) for n x n Jacobians from well inside to singular:
    three scales, and the smallest singular value from 0 to 1 times max(1, sigma_max)."""
    rng = np.random.default_rng(seed)
    for scale in (1e-3, 1.0, 1e3):
        for closeness in (0.0, 1e-9, 1e-7, 1e-6 * (1 - 1e-9), 1e-6 * (1 + 1e-9), 1e-5, 1e-3, 1.0):
            for _ in range(per_case):
                U, _, Vt = np.linalg.svd(rng.normal(size=(n, n)))
                sigma = np.sort(rng.uniform(0.5, 2.0, n))[::-1] * scale
                sigma[-1] = closeness * max(1.0, sigma[0])
                J = U @ np.diag(sigma) @ Vt
                yield J, np.linalg.svd(J, compute_uv=False)


@pytest.mark.parametrize("n", [2, 3])
def test_oracles_regularity_shortcut_never_passes_a_singular_jacobian(n: int) -> None:
    for J, exact in _near_singular(n, seed=6, per_case=100):
        if oracle.surely_regular(J, MIN_SIGMA):
            assert exact[-1] >= MIN_SIGMA * max(1.0, exact[0])


@pytest.mark.parametrize("n", [4, 6, 7])
def test_oracles_inverse_bound_never_passes_a_singular_jacobian(n: int) -> None:
    # Larger square arms (UR5: 6): the computed inverse proves regularity, else the SVD.
    proven = 0
    for J, exact in _near_singular(n, seed=9, per_case=60):
        try:
            with np.errstate(all="ignore"):
                inverse = oracle.inv(J)
        except np.linalg.LinAlgError:
            continue
        if oracle.proves_regular(J, inverse, MIN_SIGMA):
            proven += 1
            assert exact[-1] >= MIN_SIGMA * max(1.0, exact[0])
            np.testing.assert_array_equal(oracle.invert_jacobian(J, "test"), np.linalg.inv(J))
    assert proven > 300  # the shortcut is taken where the pose is well inside


@pytest.mark.parametrize("n", [2, 3, 4, 6, 7])
def test_the_core_never_inverts_a_singular_jacobian(n: int) -> None:
    # Its shortcuts (the closed form of 2 x 2 and 3 x 3, the LU inverse's bound on larger
    # ones) decide only far from the threshold; near it the SVD decides, to its round-off.
    inverted = 0
    for J, exact in _near_singular(n, seed=19, per_case=40):
        inverse, message = require_core().task_inverse(J, "test", MIN_SIGMA)
        bound = MIN_SIGMA * max(1.0, exact[0])
        if inverse is None:
            assert "Jacobian is singular" in message
            assert exact[-1] < bound * (1 + SVD_RTOL)
        else:
            inverted += 1
            assert exact[-1] >= bound * (1 - SVD_RTOL), f"sigma = {exact}"
    assert inverted > 300
