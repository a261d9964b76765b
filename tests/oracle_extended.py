"""``extended``'s four terms in Python: the oracle the core's (core/extended.cpp) are
held to.

The package computes the terms once, in the core (coopctrl.control.extended holds their
gains and state, docs/extended.md their derivation); these are their readable
statements, as the package computed them before the core took them over, one function
per term: :func:`coupling_torque` (term 1, eq 7), :func:`contact_acceleration` (term 2,
eq 18), :func:`prediction_update`, :func:`prediction_error`, :func:`composite_direction`
and :func:`disturbance_gate` (term 4, eq 29); term 3's projection is
``ConsistentSet.project``, which the core calls back. tests/test_extended.py holds them
to the physics, tests/test_oracle_control.py the core to them.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

# ---------------------------------------------------------------------- term 1 (eq 7)


def coupling_torque(J_c: np.ndarray, wrench: np.ndarray, weight: float = 1.0) -> np.ndarray:
    """Term 1: -J_c(q_b)^T F_a, added to tau_b of eq 7.

    The leader with the object obeys H_b* qdd_b + n_b* = tau_b + D_b + J_c^T F_a
    (:mod:`coopctrl.plant`); with this torque the coupling in eq 8 becomes
    Hbar_b*^-1 (J_c - Jbar_c)^T F_a, zero since the kinematics are known exactly.
    Changes the leader's closed loop (eq 8, 12) only.
    """
    return -weight * J_c.T.dot(wrench)


# --------------------------------------------------------------------- term 2 (eq 18)


def contact_acceleration(
    J_inv: np.ndarray,
    J_dot: np.ndarray,
    J_c: np.ndarray,
    J_c_dot: np.ndarray,
    v_leader: np.ndarray,
    qdd_desired: np.ndarray,
    weight: float = 1.0,
) -> np.ndarray:
    """Term 2: J_a^-1 (xdd_c - Jdot_a J_a^-1 xd_c), added to the acceleration of eq 18.

    xd_c = J_c qd_b is the contact point's measured twist, xdd_c = J_c qdd_db + Jdot_c qd_b
    its acceleration with the leader's *desired* joint acceleration in place of the
    unmeasured one. Through the follower's RNEA this adds Rbar = Hbar_a (J_a^-1 xdd_c +
    d(J_a^-1)/dt xd_c), the R of eq 17, to tau_a (J_a^-1 is the damped pseudo-inverse J^+
    of a redundant follower). Changes the follower's closed loop (eq 20): R there becomes
    R - Rbar = H_a J_a^-1 J_c (qdd_b - qdd_db) + (H_a - Hbar_a)(...).
    """
    xd_c = J_c.dot(v_leader)
    xdd_c = J_c.dot(qdd_desired) + J_c_dot.dot(v_leader)
    return weight * J_inv.dot(xdd_c - J_dot.dot(J_inv.dot(xd_c)))


# --------------------------------------------------------------------- term 4 (eq 29)


def prediction_sample(prediction, q: np.ndarray, v: np.ndarray, external: np.ndarray):
    """p, beta of the nominal model and Y_p, Y_beta at one measurement, for ``prediction``
    (a MomentumPrediction: its arm, role and parameters)."""
    arm, role, parameters = prediction.arm, prediction.role, prediction.parameters
    model, data = arm.model, arm.data
    zero = np.zeros(arm.nv)
    gravity = pin.computeGeneralizedGravity(model, data, q).copy()
    momentum = pin.rnea(model, data, q, zero, v) - gravity  # Hbar(q) qd
    coriolis = pin.computeCoriolisMatrix(model, data, q, v)
    beta = gravity - coriolis.T.dot(v)
    Y_g = parameters.regressor(role, arm, q, zero, zero)
    Y_p, Y_c = parameters.momentum_regressors(role, arm, q, v)
    return momentum, beta, Y_p, Y_g - Y_c, np.asarray(external, dtype=float)


def prediction_update(
    prediction, q: np.ndarray, v: np.ndarray, external: np.ndarray, torque_previous
) -> None:
    """Take the measurement at t_k (and the torque held since t_{k-1}) into
    ``prediction``'s filters (MomentumPrediction's docstring): Phi, c_f, the sample."""
    sample = prediction_sample(prediction, q, v, external)
    previous, prediction.previous = prediction.previous, sample
    if previous is None or torque_previous is None:
        return
    p, beta, Y_p, Y_b, f = sample
    p0, beta0, Y_p0, Y_b0, f0 = previous
    T = prediction.period
    Psi = (Y_p - Y_p0) / T + 0.5 * (Y_b + Y_b0)
    defect = (p - p0) / T + 0.5 * (beta + beta0) - torque_previous - 0.5 * (f + f0)
    offset = defect - Psi.dot(prediction.nominal)
    a = prediction.coefficient
    prediction.Phi += a * (Psi - prediction.Phi)
    prediction.offset += a * (offset - prediction.offset)


def prediction_error(prediction, estimate: np.ndarray) -> np.ndarray:
    """e = Phi theta + c_f for the arm's parameters ``estimate``."""
    return prediction.Phi.dot(estimate) + prediction.offset


def composite_direction(
    Phi: np.ndarray, error: np.ndarray, rates: np.ndarray, kappa: float, delta: float
) -> tuple[np.ndarray, np.ndarray]:
    """Term 4's contribution Phi^T K e to W^T mu in eq 29, and the unexplained error r.

    K = kappa (S + nu 1)^-1 with S = Phi Gamma^-1 Phi^T and nu = delta tr(S): where Phi
    has full column rank, Gamma^-1 Phi^T K Phi = kappa 1 for nu -> 0, so every excited
    direction of the parameters converges at the rate kappa whatever the parameters'
    scales, and a direction excited less than delta times the strongest is left alone;
    K is positive semidefinite, which is what eq 27 needs. With y = (S + nu 1)^-1 e,
    Phi^T K e = kappa Phi^T y, and r = e - S y = nu y is the part of e outside Phi's
    range (to the same delta): what no parameter error can produce (one gives Phi P~).
    """
    if not Phi.size:
        return np.zeros(Phi.shape[1]), np.zeros(len(error))
    S = (Phi * rates).dot(Phi.T)
    scale = float(np.trace(S))
    if not scale > 0.0:
        return np.zeros(Phi.shape[1]), np.zeros(len(error))
    nu = (delta + 1e-12) * scale
    y = np.linalg.solve(S + nu * np.eye(len(S)), error)
    return kappa * Phi.T.dot(y), nu * y


def disturbance_gate(unexplained: np.ndarray, r0: float) -> float:
    """w = 1 / (1 + (|r| / r0)^4), the weight of term 4 (:func:`composite_direction`'s r).

    An unknown disturbance shows in r, the part of the prediction error that no
    parameter error can produce; while it acts term 4 (and with ``gate_adaptive`` eq 29's
    term too) stops learning instead of fitting the disturbance. ``r0`` = 0 turns the
    gate off (w = 1).
    """
    if not r0:
        return 1.0
    ratio = float(unexplained.dot(unexplained)) / (r0 * r0)
    return 1.0 / (1.0 + ratio * ratio)
