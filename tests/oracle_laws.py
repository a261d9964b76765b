"""The paper's single laws in Python: the oracle the core's (core/leader_law.hpp,
core/follower_law.cpp, core/robust.hpp, core/adaptive.hpp) are held to.

The package computes each of them once, in the core (``LeaderPositionControl.torque``,
``FollowerForceControl.torque`` and ``joint_acceleration``, ``robust_term``,
``AdaptiveLaw.advance`` call it); these are their readable statements, as the package
computed them before the core took them over:

    tau_b = Hbar_b (qdd_db - K_db Edot - K_pb E + U_b) + nbar_b          (eq 7)
    beta  = J^-1 (K_pp^-1 (M + U_f) - Jdot J^-1 K_pp^-1 Fd_a)            (eq 18, square)
    beta  = J^+ (K_pp^-1 (M + U_f) - Jdot (J^+ K_pp^-1 Fd_a + N qd_a)) + N xi (redundant)
    tau_a = RNEA(q_a, qd_a, beta) + J_a^T F_a,  M = Fdd_da - K_df Edot_f - K_pf E_f
    U = -rho mu / max(|mu|, eps),  rho = b1 + b2 |X| + b3 |Y|            (eq 31, 33)
    Phat <- Phat - T Gamma^-1 W^T mu                                      (eq 29)

test_oracle_laws.py holds the package's (the core's) to these on seeded random inputs.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin


def leader_torque(leader, q, v, qdd_d, E, E_dot, U) -> np.ndarray:
    """tau_b of eq 7 for ``leader`` (a LeaderPositionControl): its nominal arm and gains."""
    gains = leader.gains
    command = qdd_d - gains.K_db * E_dot - gains.K_pb * E + U
    return pin.rnea(leader.arm.model, leader.arm.data, q, v, command)


def joint_acceleration(follower, q, J, J_inv, J_dot, force_acc, wrench_rate, v) -> np.ndarray:
    """beta of eq 18 for ``follower`` (a FollowerForceControl) at Fdd_a = ``force_acc``,
    with a redundant arm's null-space terms (follower.py's docstring)."""
    compliance = 1.0 / follower.stiffness
    rate = J_inv.dot(compliance * wrench_rate)
    if not follower.redundant:
        return J_inv.dot(compliance * force_acc - J_dot.dot(rate))
    null = np.eye(follower.arm.nv) - J_inv.dot(J)
    posture = follower.posture
    xi = -posture.K_p * (q - follower.rest) - posture.K_d * v
    return J_inv.dot(compliance * force_acc - J_dot.dot(rate + null.dot(v))) + null.dot(xi)


def follower_torque(
    follower, q, v, wrench, wrench_rate, force_acc_d, E_f, E_f_dot, U, J, J_inv, J_dot
) -> np.ndarray:
    """tau_a of eq 18: one RNEA of the nominal follower at beta, plus J_a^T F_a."""
    gains = follower.gains
    M = force_acc_d - gains.K_df * E_f_dot - gains.K_pf * E_f
    beta = joint_acceleration(follower, q, J, J_inv, J_dot, M + U, wrench_rate, v)
    arm = follower.arm
    return pin.rnea(arm.model, arm.data, q, v, beta) + J.T.dot(wrench)


def _norm(x: np.ndarray) -> float:
    return math.sqrt(x.dot(x))


def robust_bound(gains, X: np.ndarray, Y: np.ndarray) -> float:
    """rho of eq 33."""
    return gains.b1 + gains.b2 * _norm(X) + gains.b3 * _norm(Y)


def robust_term(gains, mu: np.ndarray, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """U of eq 31 with rho of eq 33."""
    return (-robust_bound(gains, X, Y) / max(_norm(mu), gains.eps)) * mu


def adaptive_step(estimate, rates, projected, dt: float) -> np.ndarray:
    """Phat after one explicit Euler step of eq 29 for a known W^T mu."""
    return estimate + dt * (-rates * projected)
