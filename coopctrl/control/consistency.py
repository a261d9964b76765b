"""Physically consistent parameter estimates, and the projection that keeps them so.

A rigid body's inertial parameters are physically consistent when some mass density
produces them. With the body's dynamic parameters pi = (m, h = m c, I_o about the body
frame's origin) this is Wensing, Kim and Slotine's condition on the pseudo-inertia

    J(pi) = [[Sigma_o, h], [h^T, m]] >= 0,    Sigma_o = tr(I_o)/2 1 - I_o,

Sigma_o being the second moment of the density about the origin. By the congruence with
[[1, -c], [0, 1]], J(pi) >= 0 is m >= 0 with the central second moment
Sigma_c = tr(I_c)/2 1 - I_c >= 0 (Sigma_c >= 0 makes I_c >= 0 and adds the triangle
inequalities of its principal moments). The set the estimates are kept in has margins:

    m >= m_min,   J(pi) - diag(sigma_min 1, 0) >= 0  (Sigma_c >= sigma_min 1)    (space)

In the plane (rotation about the bodies' z axes, world x-y motion) only m, m c_x, m c_y
and Izz about the origin enter the dynamics; a planar density realises any of them with
Izz_c = Izz_o - |h|^2 / m > 0, so the planar pseudo-inertia

    [[Izz_o - I_min, h_x, h_y], [h_x, m, 0], [h_y, 0, m]] >= 0,   m >= m_min       (plane)

is the condition (Izz_c >= I_min). A body described by mass and central inertia (no first
moment adapted, :mod:`coopctrl.parameters`) has c fixed, so its condition separates:
m >= m_min, and Sigma_c >= sigma_min 1 (space) or Izz_c >= I_min (plane) if an inertia
entry is adapted. Every condition is a linear matrix inequality A(theta) = A_0 +
sum_i theta_i A_i >= 0 in the body's adapted parameters theta, so the set is convex.

:class:`ConsistentSet` projects an estimate onto this set in the metric of Gamma (the
Lyapunov function's eq 26 term <P~, Gamma P~>): for a convex set that holds the true
parameters the projection moves the estimate no farther from them in that metric, which
is what keeps eq 27 (see ``docs/extended.md``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import GainError, ParameterError
from ..model import TwoArmSystem
from ..parameters import BodyBlock, ParameterSet

_INERTIA_KINDS = ("Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


def pseudo_inertia(pi: np.ndarray) -> np.ndarray:
    """J(pi) = [[tr(I_o)/2 1 - I_o, h], [h^T, m]] of Pinocchio's dynamic parameters ``pi``."""
    m, h = pi[0], pi[1:4]
    xx, xy, yy, xz, yz, zz = pi[4:10]
    I_o = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    J = np.empty((4, 4))
    J[:3, :3] = 0.5 * np.trace(I_o) * np.eye(3) - I_o
    J[:3, 3] = J[3, :3] = h
    J[3, 3] = m
    return J


def planar_pseudo_inertia(pi: np.ndarray) -> np.ndarray:
    """[[Izz_o, h_x, h_y], [h_x, m, 0], [h_y, 0, m]]: >= 0 exactly when Izz_c >= 0, m >= 0."""
    m, hx, hy, zz = pi[0], pi[1], pi[2], pi[9]
    return np.array([[zz, hx, hy], [hx, m, 0.0], [hy, 0.0, m]])


def central_second_moment(pi: np.ndarray) -> np.ndarray:
    """Sigma_c = tr(I_c)/2 1 - I_c, the density's second moment about the centre of mass."""
    inertia = pin.Inertia.FromDynamicParameters(np.asarray(pi, dtype=float))
    I_c = inertia.inertia
    return 0.5 * np.trace(I_c) * np.eye(3) - I_c


def _central_izz(pi: np.ndarray) -> float:
    """Izz about the centre of mass: Izz_o - (h_x^2 + h_y^2) / m."""
    return float(pi[9] - (pi[1] ** 2 + pi[2] ** 2) / pi[0])


@dataclass(frozen=True)
class _Block:
    """One linear matrix inequality A_0 + sum_i theta_i A_i >= 0 on a body's parameters."""

    what: str
    A0: np.ndarray  # constant part, at theta = 0
    A: np.ndarray  # k x size x size, one slice per adapted parameter of the body

    def matrix(self, theta: np.ndarray) -> np.ndarray:
        size = self.A0.shape[0]
        return self.A0 + theta.dot(self.A.reshape(len(theta), -1)).reshape(size, size)

    def rows(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(a, b) with the inequality reading a theta + b >= 0 row by row, if A(theta) is
        diagonal (then it is positive semidefinite exactly when its diagonal is >= 0)."""
        size = self.A0.shape[0]
        off = ~np.eye(size, dtype=bool)
        if np.any(self.A0[off]) or np.any(self.A[:, off]):
            return None
        return self.A[:, range(size), range(size)].T.copy(), np.diag(self.A0).copy()


@dataclass(frozen=True)
class _Body:
    """A body's adapted parameters (their indices) and the inequalities that bind them."""

    name: str
    indices: np.ndarray
    blocks: tuple[_Block, ...]

    @property
    def linear(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(a, b): a theta + b >= 0, when every inequality of the body is linear (diagonal)."""
        rows = [block.rows() for block in self.blocks]
        if any(row is None for row in rows):
            return None
        return np.vstack([a for a, _ in rows]), np.concatenate([b for _, b in rows])


class ConsistentSet:
    """The physically consistent estimates of a :class:`ParameterSet`, with margins.

    The margins are ``floor`` times the initial estimate's own values: m_min = floor m(0),
    sigma_min = floor lambda_min(Sigma_c(0)) in space, I_min = floor Izz_c(0) in the
    plane. ``initial`` (the estimate Phat(0)) must lie strictly inside the set.
    """

    def __init__(
        self,
        parameters: ParameterSet,
        nominal: TwoArmSystem,
        initial: Sequence[float],
        floor: float = 0.01,
        *,
        require_inside: bool = True,
    ) -> None:
        if not 0.0 <= floor < 1.0:
            raise GainError(f"the consistency floor must be in [0, 1), got {floor!r}")
        self.floor = float(floor)
        self.planar = nominal.task.dim == 3
        initial = np.asarray(initial, dtype=float)
        bodies = []
        for block in parameters.bodies:
            inertia = nominal.arm(block.role).bodies[block.body].inertia
            bodies.append(self._body(block, inertia.toDynamicParameters(), initial))
        self.bodies = tuple(body for body in bodies if body.blocks)
        self._linear = [body.linear for body in self.bodies]
        #: The smallest eigenvalue of each inequality at the initial estimate.
        self.margins = self._margins(initial, require_inside)

    # -- construction ------------------------------------------------------------------

    def _body(self, block: BodyBlock, pi_nominal: np.ndarray, initial: np.ndarray) -> _Body:
        """The inequalities of one body as affine functions of its adapted parameters."""
        theta0 = initial[block.indices]
        # pi(theta) = pi_nominal + B (theta - theta_nominal); the nominal system holds Phat(0).
        pi0 = pi_nominal - block.B.dot(theta0)

        def pi_of(theta: np.ndarray) -> np.ndarray:
            return pi0 + block.B.dot(theta)

        start = pi_of(theta0)
        functions = []
        if "mass" in block.kinds or block.standard:
            m_min = self.floor * start[0]
            functions.append(
                (f"{block.body}: mass", lambda p, m_min=m_min: np.array([[p[0] - m_min]]))
            )
        inertia_adapted = any(kind in _INERTIA_KINDS for kind in block.kinds)
        if block.standard:
            if self.planar:
                I_min = self.floor * _central_izz(start)
                functions.append(
                    (
                        f"{block.body}: planar pseudo-inertia",
                        lambda p, I_min=I_min: planar_pseudo_inertia(p) - np.diag([I_min, 0, 0]),
                    )
                )
            else:
                sigma_min = self.floor * float(np.linalg.eigvalsh(central_second_moment(start))[0])
                functions.append(
                    (
                        f"{block.body}: pseudo-inertia",
                        lambda p, s=sigma_min: pseudo_inertia(p) - np.diag([s, s, s, 0.0]),
                    )
                )
        elif inertia_adapted:
            # Mass and central inertia: c fixed, so I_c = I_o - m S(c) is affine in theta.
            c = start[1:4] / start[0]
            if self.planar:
                I_min = self.floor * _central_izz(start)
                functions.append(
                    (
                        f"{block.body}: central Izz",
                        lambda p, c=c, I_min=I_min: np.array(
                            [[p[9] - p[0] * (c[0] ** 2 + c[1] ** 2) - I_min]]
                        ),
                    )
                )
            else:
                sigma_min = self.floor * float(np.linalg.eigvalsh(central_second_moment(start))[0])
                functions.append(
                    (
                        f"{block.body}: central second moment",
                        lambda p, c=c, s=sigma_min: _sigma_c_fixed_com(p, c) - s * np.eye(3),
                    )
                )
        blocks = []
        k = len(block.indices)
        for what, function in functions:
            A0 = function(pi_of(np.zeros(k)))
            A = np.array([function(pi_of(np.eye(k)[i])) - A0 for i in range(k)])
            if np.any(A):
                blocks.append(_Block(what, A0, A))
        return _Body(block.body, block.indices, tuple(blocks))

    def _margins(self, initial: np.ndarray, require_inside: bool) -> dict[str, float]:
        margins = {}
        for body in self.bodies:
            theta = initial[body.indices]
            for block in body.blocks:
                smallest = float(np.linalg.eigvalsh(block.matrix(theta))[0])
                margins[block.what] = smallest
                if require_inside and not smallest > 0.0:
                    raise ParameterError(
                        f"the initial estimate is not strictly physically consistent"
                        f" ({block.what}: smallest eigenvalue {smallest:.3g} with the floor"
                        f" {self.floor:g}); give a physical initial estimate"
                    )
        return margins

    # -- queries -------------------------------------------------------------------------

    def inequalities(self) -> list[dict]:
        """Each body's test as data (what the core checks before it calls :meth:`project`):
        ``indices`` of its adapted parameters, ``linear`` = (a, b) with a theta + b >= 0
        when all its inequalities are linear (else None), and ``blocks``, the LMIs
        (A_0, A) with A_0 + sum_i theta_i A[i] > 0."""
        return [
            {
                "indices": [int(i) for i in body.indices],
                "linear": linear,
                "blocks": [(block.A0, block.A) for block in body.blocks],
            }
            for body, linear in zip(self.bodies, self._linear, strict=True)
        ]

    def contains(self, estimate: np.ndarray, strict: bool = True) -> bool:
        """Whether ``estimate`` satisfies every inequality (with the margins)."""
        for body in self.bodies:
            theta = estimate[body.indices]
            for block in body.blocks:
                if not _positive(block.matrix(theta), strict):
                    return False
        return True

    def project(self, target: np.ndarray, previous: np.ndarray, metric: np.ndarray) -> np.ndarray:
        """The point of the set nearest ``target`` in the metric diag(``metric``) (= Gamma).

        ``target`` is returned unchanged when it lies strictly inside. Otherwise each body
        whose parameters left the set is projected (the metric is diagonal and the
        inequalities are per body, so the projection separates by body): a body whose
        inequalities are all linear (diagonal matrices: bounds, triangle inequalities of
        a diagonal inertia) by the exact solution of that small quadratic programme
        (:func:`_polyhedral_projection`), any other by
        a log-barrier Newton method started from ``previous`` (strictly inside), which
        ends within about sqrt(2 n t_end) of the exact projection in the metric's norm, n
        the barrier's order and t_end = 1e-12 times 1/2 |previous|^2 in that norm. The
        result is always strictly inside.
        """
        result = target
        for body, linear in zip(self.bodies, self._linear, strict=True):
            theta = result[body.indices]
            if linear is not None:
                a, b = linear
                if np.all(a.dot(theta) + b >= 0.0):
                    continue
                if result is target:
                    result = np.array(target, dtype=float)
                result[body.indices] = _polyhedral_projection(a, b, theta, metric[body.indices])
                continue
            if all(_positive(block.matrix(theta), True) for block in body.blocks):
                continue
            if result is target:
                result = np.array(target, dtype=float)
            result[body.indices] = _barrier_projection(
                body.blocks, theta, previous[body.indices], metric[body.indices]
            )
        return result


def _sigma_c_fixed_com(pi: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Sigma_c of a body whose centre of mass c is fixed: I_c = I_o - m S(c), linear in pi."""
    m = pi[0]
    xx, xy, yy, xz, yz, zz = pi[4:10]
    I_o = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    I_c = I_o - m * (c.dot(c) * np.eye(3) - np.outer(c, c))
    return 0.5 * np.trace(I_c) * np.eye(3) - I_c


def _positive(matrix: np.ndarray, strict: bool) -> bool:
    """Whether a small symmetric matrix is positive definite (or semidefinite)."""
    if matrix.shape == (1, 1):
        value = matrix[0, 0]
        return bool(value > 0.0) if strict else bool(value >= 0.0)
    if strict:
        try:
            np.linalg.cholesky(matrix)
        except np.linalg.LinAlgError:
            return False
        return True
    return bool(np.linalg.eigvalsh(matrix)[0] >= 0.0)


def _polyhedral_projection(
    a: np.ndarray, b: np.ndarray, target: np.ndarray, metric: np.ndarray
) -> np.ndarray:
    """argmin 1/2 |theta - target|^2_G subject to a theta + b >= m, exactly.

    The active sets are tried from the smallest: for a set S, theta = target + G^-1 a_S^T
    lambda with a_S theta + b_S = m_S; the first whose multipliers are >= 0 and whose
    theta satisfies every row is the optimum (KKT conditions of a strictly convex
    programme). m = 1e-9 (|a| |target| + |b|) keeps the result strictly inside a theta +
    b >= 0, so that a positive-definiteness test of the same rows passes.
    """
    from itertools import combinations

    inverse = 1.0 / np.asarray(metric, dtype=float)
    rows = len(b)
    margin = 1e-9 * (np.abs(a).dot(np.abs(target)) + np.abs(b))
    b = b - margin
    tolerance = 1e-3 * margin
    for count in range(1, min(rows, len(target)) + 1):
        for active in combinations(range(rows), count):
            A = a[list(active)]
            M = (A * inverse).dot(A.T)
            try:
                multipliers = np.linalg.solve(M, -(A.dot(target) + b[list(active)]))
            except np.linalg.LinAlgError:
                continue
            if np.any(multipliers < 0.0):
                continue
            theta = target + inverse * A.T.dot(multipliers)
            if np.all(a.dot(theta) + b >= -tolerance):
                return theta
    raise ParameterError("the consistent set is empty: no estimate satisfies its inequalities")


def _log_barrier(blocks, theta) -> float | None:
    """-sum log det A_b(theta), or None where some A_b is not positive definite."""
    value = 0.0
    for block in blocks:
        try:
            L = np.linalg.cholesky(block.matrix(theta))
        except np.linalg.LinAlgError:
            return None
        value -= 2.0 * float(np.log(np.diag(L)).sum())
    return value


def _barrier_derivatives(blocks, theta) -> tuple[np.ndarray, np.ndarray]:
    """Gradient -tr(A^-1 A_i) and Hessian tr(A^-1 A_i A^-1 A_j) of the log barrier."""
    k = len(theta)
    gradient, hessian = np.zeros(k), np.zeros((k, k))
    for block in blocks:
        inverse = np.linalg.inv(block.matrix(theta))
        products = np.matmul(inverse, block.A)  # A^-1 A_i, one slice each
        gradient -= np.einsum("kii->k", products)
        hessian += np.einsum("iab,jba->ij", products, products)
    return gradient, hessian


def _barrier_projection(blocks, target, start, metric) -> np.ndarray:
    """argmin 1/2 |theta - target|^2_G - t log det A(theta) for t down to t_end, from a
    strictly feasible ``start``: damped Newton steps whose backtracking keeps A > 0.

    t starts at the step's squared length in the metric and ends at 1e-12 times the
    estimate's own (1/2 theta^T G theta), so the result is inside by a margin that does
    not shrink with the step.
    """
    G = np.asarray(metric, dtype=float)
    theta = np.array(start, dtype=float)
    barrier = _log_barrier(blocks, theta)
    if barrier is None:
        raise ParameterError("the previous estimate is not strictly physically consistent")
    if not np.all(np.isfinite(target)):
        raise ParameterError(f"the updated estimate is not finite: {target.tolist()}")
    size = 0.5 * float(G.dot(theta**2)) + np.finfo(float).tiny
    t_end = 1e-12 * size
    t = max(0.5 * float(G.dot((target - theta) ** 2)), t_end)
    while True:
        last = t <= t_end
        for _ in range(100):
            gradient, hessian = _barrier_derivatives(blocks, theta)
            g = G * (theta - target) + t * gradient
            try:
                step = -np.linalg.solve(np.diag(G) + t * hessian, g)
            except np.linalg.LinAlgError:
                step = -np.linalg.lstsq(np.diag(G) + t * hessian, g, rcond=None)[0]
            decrement = -float(g.dot(step))  # the squared Newton decrement
            if not decrement > (1e-6 if last else 1e-2) * t:
                break
            objective = 0.5 * float(G.dot((theta - target) ** 2)) + t * barrier
            length = 1.0
            while length > 1e-12:
                candidate = theta + length * step
                trial = _log_barrier(blocks, candidate)
                if trial is not None:
                    new = 0.5 * float(G.dot((candidate - target) ** 2)) + t * trial
                    if new <= objective - 0.25 * length * decrement:
                        break
                length *= 0.5
            else:
                break
            theta, barrier = candidate, trial
        if last:
            return theta
        t = max(t * 0.05, t_end)


def consistency_violations(
    parameters: ParameterSet, nominal: TwoArmSystem, estimates: np.ndarray
) -> int:
    """How many rows of ``estimates`` are not physically consistent (no margins).

    The test is :class:`ConsistentSet`'s with a zero floor: m >= 0 and, where inertia
    entries are adapted, Sigma_c >= 0 in space (the pseudo-inertia for bodies with first
    moments) or Izz_c >= 0 in the plane, the entries not adapted held at the values of
    ``nominal``, the controller's model (which holds the initial estimate).
    """
    rows = np.atleast_2d(np.asarray(estimates, dtype=float))
    if not len(parameters) or not rows.size:
        return 0
    check = ConsistentSet(
        parameters, nominal, parameters.values(nominal), 0.0, require_inside=False
    )
    bad = np.zeros(len(rows), dtype=bool)
    for body in check.bodies:
        theta = rows[:, body.indices]
        for block in body.blocks:
            size = block.A0.shape[0]
            matrices = block.A0 + theta.dot(block.A.reshape(len(body.indices), -1)).reshape(
                -1, size, size
            )
            bad |= np.linalg.eigvalsh(matrices)[:, 0] < 0.0
    return int(bad.sum())


__all__ = [
    "ConsistentSet",
    "central_second_moment",
    "consistency_violations",
    "planar_pseudo_inertia",
    "pseudo_inertia",
]
