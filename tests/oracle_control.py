"""The controllers in Python: the oracle the core's controller (``core/controller.cpp``,
``core/extended.cpp``) is checked against.

The readable statement of one control period, as ``CooperativeController.step`` and
``ExtendedController.step`` computed it before the core took it over:

    E = q_b - q_db, E_f = F_a - F_da, mu = 2 Y + C X                     (eq 25-26)
    tau_b = Hbar_b (qdd_db - K_db Edot - K_pb E + U_b) + nbar_b            (eq 7)
    tau_a = eq 18 at the follower's commanded acceleration                 (eq 17-18)
    U_b2, U_f2 = eq 31 with rho of eq 33                                   (eq 31-33)
    tau += W (Phat - Pbar); Phat <- Phat - T Gamma^-1 W^T mu               (eq 24, 29)

and ``extended``'s four terms (oracle_extended.py). :func:`oracle_step` works on
a controller's public parts with the single laws of oracle_laws.py; a single step that a
subclass overrides (``robust_term``, ``LeaderPositionControl.torque``,
``FollowerForceControl.torque``, ``AdaptiveLaw.advance``) it calls instead, as the core
calls it back, so oracle.py's loop drives it in place of the core.
test_oracle_control.py holds the core's single step to it term by term.
"""

from __future__ import annotations

import numpy as np
import oracle_laws as laws
import oracle_reference
import pinocchio as pin
from oracle_extended import (
    composite_direction,
    contact_acceleration,
    coupling_torque,
    disturbance_gate,
    prediction_error,
    prediction_update,
)
from oracle_linalg import invert_jacobian

from coopctrl.compiled import overridden
from coopctrl.control.adaptive import AdaptiveLaw
from coopctrl.control.cooperative import ControlOutput, CooperativeController
from coopctrl.control.extended import ExtendedController
from coopctrl.control.follower import FollowerForceControl
from coopctrl.control.leader import LeaderPositionControl
from coopctrl.plant import Measurement, check_measurement


def oracle_step(controller: CooperativeController, m: Measurement) -> ControlOutput:
    """One control period of ``controller`` in Python (then updates Phat), as its
    ``step`` computes it in the core."""
    if isinstance(controller, ExtendedController):
        return extended_step(controller, m)
    return cooperative_step(controller, m)


def robust(controller, arm: str, mu, X, Y):
    """U_b2 or U_f2 (eq 31-33): the subclass's ``robust_term`` if it has one."""
    if "robust_term" in overridden(controller, CooperativeController):
        return controller.robust_term(arm, mu, X, Y)
    gains = controller.robust_leader if arm == "leader" else controller.robust_follower
    return laws.robust_term(gains, mu, X, Y)


def leader_torque(controller, q, v, qdd_d, E, E_dot, U):
    """tau_b of eq 7: the subclass's ``LeaderPositionControl.torque`` if it has one."""
    if "torque" in overridden(controller.leader, LeaderPositionControl):
        return controller.leader.torque(q, v, qdd_d, E, E_dot, U)
    return laws.leader_torque(controller.leader, q, v, qdd_d, E, E_dot, U)


def follower_torque(controller, *arguments):
    """tau_a of eq 18: the subclass's ``FollowerForceControl.torque`` if it has one."""
    if "torque" in overridden(controller.follower, FollowerForceControl):
        return controller.follower.torque(*arguments)
    return laws.follower_torque(controller.follower, *arguments)


def advance(law, projected, dt: float) -> None:
    """Eq 29's step of ``law``: the subclass's ``advance`` if it has one."""
    if "advance" in overridden(law, AdaptiveLaw):
        law.advance(projected, dt)
    else:
        law.estimate = laws.adaptive_step(law.estimate, law.rates, projected, dt)


def follower_kinematics(follower: FollowerForceControl, q, v):
    """J_a, J_a^-1 (oracle_linalg's) and Jdot_a of the follower's tool, which the
    follower then holds as its last kinematics (as the core's hook leaves them)."""
    model, data = follower.arm.model, follower.arm.data
    pin.computeJointJacobiansTimeVariation(model, data, q, v)
    frame = follower.arm.tool_frame_id
    J = follower.task.jacobian(model, data, frame)
    J_dot = follower.task.jacobian_dot(model, data, frame)
    J_inv = invert_jacobian(J, "follower tool")
    follower.take_kinematics(q, J, J_inv)
    return J, J_inv, J_dot


def follower_acceleration(controller, m: Measurement, kinematics, force_acc):
    """beta of eq 18 at the follower's measured state (oracle_laws.joint_acceleration)."""
    J, J_inv, J_dot = kinematics
    return laws.joint_acceleration(
        controller.follower, m.q_follower, J, J_inv, J_dot, force_acc, m.wrench_rate,
        m.v_follower,
    )  # fmt: skip


def errors(controller, m: Measurement):
    """q_db, its rates, F_da, its rates, and E, Edot, E_f, Edot_f, mu_b, mu_f (eq 25-26)."""
    q_d, qd_d, qdd_d = oracle_reference.evaluate(
        controller.leader_reference, m.t, controller.period
    )
    F_d, Fd_d, Fdd_d = controller.force_reference.evaluate(m.t)
    E, E_dot = controller.leader.errors(m.q_leader, m.v_leader, q_d, qd_d)
    E_f, E_f_dot = m.wrench - F_d, m.wrench_rate - Fd_d
    # 2 Y + C X; x + x is 2 x exactly, without a scalar-by-array product.
    mu_b = E_dot + E_dot + controller.position_gains.K_db * E
    mu_f = E_f_dot + E_f_dot + controller.force_gains.K_df * E_f
    return (q_d, qdd_d, F_d, Fdd_d), (E, E_dot, E_f, E_f_dot, mu_b, mu_f)


def cooperative_step(controller: CooperativeController, m: Measurement) -> ControlOutput:
    """Eq 7 + eq 18, with U_b1, U_f1 and eq 29 when adaptive, U_b2, U_f2 when robust."""
    check_measurement(m)
    (q_d, qdd_d, F_d, Fdd_d), (E, E_dot, E_f, E_f_dot, mu_b, mu_f) = errors(controller, m)
    if controller.robust:
        U_b = robust(controller, "leader", mu_b, E, E_dot)
        U_f = robust(controller, "follower", mu_f, E_f, E_f_dot)
    else:
        U_b, U_f = np.zeros_like(E), np.zeros_like(E_f)
    J, J_inv, J_dot = follower_kinematics(controller.follower, m.q_follower, m.v_follower)
    tau_b = leader_torque(controller, m.q_leader, m.v_leader, qdd_d, E, E_dot, U_b)
    tau_a = follower_torque(
        controller, m.q_follower, m.v_follower, m.wrench, m.wrench_rate, Fdd_d, E_f, E_f_dot,
        U_f, J, J_inv, J_dot,
    )  # fmt: skip
    # The law replaces its estimate when it updates, so this one stays as it is now.
    law = controller.law
    estimate = law.estimate if law is not None else controller.nominal_values.copy()
    if law is not None:
        tau_b, tau_a, projected = adaptive_terms(
            controller, m, qdd_d, Fdd_d, mu_b, mu_f, (J, J_inv, J_dot), tau_b, tau_a
        )
        advance(law, projected, controller.period)
    return output(tau_b, tau_a, q_d, F_d, (E, E_f), (E_dot, E_f_dot), (U_b, U_f), estimate)


def output(tau_b, tau_a, q_d, F_d, X, Y, U, estimate) -> ControlOutput:
    """The ControlOutput of one period, X, Y, U stacked leader first."""
    return ControlOutput(
        tau_b, tau_a, q_d, F_d, np.concatenate(X), np.concatenate(Y), np.concatenate(U), estimate
    )


def adaptive_terms(controller, m, qdd_d, Fdd_d, mu_b, mu_f, kinematics, tau_b, tau_a, extra=None):
    """The torques with W (Phat - Pbar) added, and W^T mu of eq 29 (eq 24).

    Eq 29 needs W^T mu only. Hbar is symmetric, so (Hbar_b^-1 W_b)^T mu_b is
    W_b^T (Hbar_b^-1 mu_b) and (K_pp J_a Hbar_a^-1 W_f)^T mu_f is
    W_f^T Hbar_a^-1 J_a^T K_pp mu_f: W itself is never formed. ``extra`` is added to the
    follower's alpha (``extended``'s contact feed-forward).
    """
    J = kinematics[0]
    parameters, system = controller.parameters, controller.system
    delta = controller.law.estimate - controller.nominal_values
    leader, follower = parameters.role_indices["leader"], parameters.role_indices["follower"]
    # W^T mu; W's rows are the leader's joints, then the follower's task coordinates.
    projected = np.zeros(len(parameters))
    if len(leader):
        W_b = parameters.regressor("leader", system.leader, m.q_leader, m.v_leader, qdd_d)
        tau_b = tau_b + W_b.dot(delta[leader])
        inverse_mu = controller.leader.inverse_inertia(m.q_leader).dot(mu_b)
        projected[leader] = W_b.T.dot(inverse_mu)
    if len(follower):
        alpha = follower_acceleration(controller, m, kinematics, Fdd_d)
        if extra is not None:
            alpha = alpha + extra
        W_f = parameters.regressor("follower", system.follower, m.q_follower, m.v_follower, alpha)
        tau_a = tau_a + W_f.dot(delta[follower])
        pushed = J.T.dot(controller.follower.stiffness * mu_f)
        projected[follower] = W_f.T.dot(
            controller.follower.inverse_inertia(m.q_follower).dot(pushed)
        )
    return tau_b, tau_a, projected


def extended_step(controller: ExtendedController, m: Measurement) -> ControlOutput:
    """``adaptive-robust`` with term 1 (coupling, eq 7), term 2 (contact feed-forward,
    eq 18) and terms 3-4 in eq 29 (:func:`extended_update`)."""
    check_measurement(m)
    gains = controller.gains
    (q_d, qdd_d, F_d, Fdd_d), (E, E_dot, E_f, E_f_dot, mu_b, mu_f) = errors(controller, m)
    robust_b, robust_f = controller.robust_leader, controller.robust_follower
    U_b = laws.robust_term(robust_b, mu_b, E, E_dot)
    U_f = laws.robust_term(robust_f, mu_f, E_f, E_f_dot)
    J, J_inv, J_dot = follower_kinematics(controller.follower, m.q_follower, m.v_follower)
    _, J_c, J_c_dot = controller.system.contact_kinematics(m.q_leader, m.v_leader)
    tau_b = laws.leader_torque(controller.leader, m.q_leader, m.v_leader, qdd_d, E, E_dot, U_b)
    if gains.coupling:
        tau_b = tau_b + coupling_torque(J_c, m.wrench, gains.coupling)
    # Eq 18 with term 2's acceleration added to the commanded one (one RNEA call).
    force_gains = controller.force_gains
    M = Fdd_d - force_gains.K_df * E_f_dot - force_gains.K_pf * E_f
    beta = follower_acceleration(controller, m, (J, J_inv, J_dot), M + U_f)
    contact = None
    if gains.contact_feedforward:
        contact = contact_acceleration(
            J_inv, J_dot, J_c, J_c_dot, m.v_leader, qdd_d, gains.contact_feedforward
        )
        beta = beta + contact
    arm = controller.follower.arm
    tau_a = pin.rnea(arm.model, arm.data, m.q_follower, m.v_follower, beta) + J.T.dot(m.wrench)
    law = controller.law
    estimate = law.estimate if law is not None else controller.nominal_values.copy()
    if law is not None:
        # W at the acceleration eq 18 now commands (the contact feed-forward included).
        tau_b, tau_a, projected = adaptive_terms(
            controller, m, qdd_d, Fdd_d, mu_b, mu_f, (J, J_inv, J_dot), tau_b, tau_a, contact
        )
        extended_update(controller, m, J, J_c, projected)
    controller.held_torques = (tau_b, tau_a)
    return output(tau_b, tau_a, q_d, F_d, (E, E_f), (E_dot, E_f_dot), (U_b, U_f), estimate)


def extended_update(controller: ExtendedController, m, J, J_c, projected) -> None:
    """Eq 29 with term 4 (each arm's prediction, gated) and term 3 (the law's projection)."""
    law, gains = controller.law, controller.gains
    previous = controller.held_torques
    external = {"leader": J_c.T.dot(m.wrench), "follower": -J.T.dot(m.wrench)}
    states = {"leader": (m.q_leader, m.v_leader), "follower": (m.q_follower, m.v_follower)}
    for role, prediction in controller.predictions.items():
        columns = prediction.columns
        torque = None if previous is None else previous[0 if role == "leader" else 1]
        prediction_update(prediction, *states[role], external[role], torque)
        error = prediction_error(prediction, law.estimate[columns])
        direction, unexplained = composite_direction(
            prediction.Phi, error, law.rates[columns], gains.composite, gains.regularization
        )
        weight = disturbance_gate(unexplained, gains.gate)
        if gains.gate_adaptive:
            projected[columns] = weight * (projected[columns] + direction)
        else:
            projected[columns] = projected[columns] + weight * direction
        controller.gate_weights[role] = weight
    projected_advance(law, projected, controller.period)


def projected_advance(law, projected, dt: float) -> None:
    """Eq 29's Euler step with term 3: projected onto the law's consistent set in Gamma's
    metric when it leaves it (ProjectedCompositeLaw.advance)."""
    previous = law.estimate
    step = laws.adaptive_step(previous, law.rates, projected, dt)
    if law.consistent is not None:
        kept = law.consistent.project(step, previous, 1.0 / law.rates)
        if kept is not step and not np.array_equal(kept, step):
            law.projections += 1
        step = kept
    law.estimate = step
