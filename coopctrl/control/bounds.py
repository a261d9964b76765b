"""Estimates of the robust bound rho = b1 + b2 |X| + b3 |Y| (eq 32-33) and condition eq 34.

For each arm, along the desired motion (perfect tracking) and at every corner of a box of
true parameter values, the terms of eq 30 are evaluated with the closed loop of eq 7 / 18:

    leader:   Omega_2 = H*^-1 Hbar* - I,
              a_1 = Omega_2 qdd_db + H*^-1 (nbar* - n* + J_c^T F_da + D_b),
    follower: Omega_2 = K_pp J_a (H_a^-1 Hbar_a - I) J_a^-1 K_pp^-1,
              a_1 = K_pp J_a H_a^-1 ((Hbar_a - H_a) beta_d + nbar_a - n_a + D_a)
                    - K_pp (xdd_c - Jdot_a J_a^-1 xd_c),

with a_2 = -K_p Omega_2, a_3 = -K_d Omega_2, and eq 33 gives b_i = |a_i| / (1 - |Omega_2|).
|Omega_2| < 1 is condition eq 34. These are worst cases of the sampled points, not proofs.
In space the same formulas hold with 6-D twists; a redundant follower uses J^+ for J^-1
(its null-space posture term is left out of beta_d).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from .. import budget as sizes
from ..budget import Budget
from ..errors import ScenarioError
from ..keys import HUGE, TINY
from ..kinematics import joint_rates, solve_ik
from ..model import invert_jacobian
from ..parameters import set_parameters
from ..scenario import Scenario


@dataclass(frozen=True)
class RobustBounds:
    """b1, b2, b3 of eq 33 for one arm and the largest |Omega_2| met (eq 34)."""

    b1: float
    b2: float
    b3: float
    eq34_max: float


def estimate_bounds(
    scenario: Scenario,
    parameter_bounds: dict[str, tuple[float, float]],
    *,
    samples: int = 40,
    disturbance_bound: tuple[np.ndarray, np.ndarray] | None = None,
    budget: Budget | None = None,
) -> dict[str, RobustBounds]:
    """b1..b3 for the leader and the follower of a scenario, over a box of true parameters.

    ``parameter_bounds`` maps parameter names (``object.mass``) to (low, high) true values;
    ``disturbance_bound`` is the largest |D_b|, |D_a| per joint (default: the scenario's
    pulses added up). ``budget`` limits the samples' memory and work (:mod:`coopctrl.budget`).
    """
    from ..build import build_run

    for name, (low, high) in parameter_bounds.items():
        if not (TINY <= low <= high <= HUGE):
            raise ScenarioError(
                f"bounds of '{name}' must satisfy {TINY:g} <= low <= high <= {HUGE:g},"
                f" got {low}, {high}",
                key=name,
                value=(low, high),
            )
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 2:
        raise ScenarioError(f"samples must be a whole number >= 2, got {samples!r}", value=samples)
    budget = budget or Budget()
    run = build_run(scenario, "inverse-dynamics", budget=budget)
    controller, truth = run.controller, run.plant.system
    nominal = controller.system
    K_pp = run.plant.stiffness
    corners = list(itertools.product(*parameter_bounds.values())) or [()]
    budget.check(
        sizes.bounds(samples, len(corners), truth.leader.nv, truth.follower.nv, truth.task.dim)
    )
    names = list(parameter_bounds)
    if disturbance_bound is None:
        d_b = np.zeros(truth.leader.nv)
        d_a = np.zeros(truth.follower.nv)
        for arm, _, _, torque in run.pulses:
            target = d_b if arm == "leader" else d_a
            target += np.abs(torque)
        disturbance_bound = (d_b, d_a)
    d_b, d_a = disturbance_bound
    position, force = controller.position_gains, controller.force_gains
    times = np.linspace(0.0, run.duration, samples)
    states = []
    q_a = run.plant.q_follower.copy()
    for t in times:
        q_b, qd_b, qdd_b = controller.leader_reference.evaluate(t)
        F_d, Fd_d, Fdd_d = controller.force_reference.evaluate(t)
        contact, J_c, J_c_dot = truth.contact_kinematics(q_b, qd_b)
        xd_c = J_c @ qd_b
        xdd_c = J_c @ qdd_b + J_c_dot @ qd_b
        target = truth.task.displaced(contact, F_d / K_pp)
        tool = truth.follower.tool_frame_id
        q_a = solve_ik(truth, "follower", tool, target, q_a, what=f"follower at t = {t:.2f} s")
        qd_a, _ = joint_rates(
            truth, "follower", tool, q_a, xd_c + Fd_d / K_pp, np.zeros(truth.task.dim)
        )
        states.append((q_b, qd_b, qdd_b, F_d, Fd_d, Fdd_d, q_a, qd_a, xd_c, xdd_c, J_c))
    worst = {"leader": np.zeros(4), "follower": np.zeros(4)}
    for corner in corners:
        plant = truth.copy()
        set_parameters(plant, dict(zip(names, corner, strict=True)))
        for q_b, qd_b, qdd_b, F_d, Fd_d, Fdd_d, q_a, qd_a, xd_c, xdd_c, J_c in states:
            H, n = plant.leader_dynamics(q_b, qd_b)
            H_bar, n_bar = nominal.leader_dynamics(q_b, qd_b)
            omega2 = np.linalg.solve(H, H_bar) - np.eye(len(q_b))
            a1 = omega2 @ qdd_b + np.linalg.solve(H, n_bar - n + J_c.T @ F_d)
            a1_norm = np.linalg.norm(a1) + np.linalg.norm(np.linalg.solve(H, d_b))
            _worst(worst["leader"], omega2, a1_norm, position.K_pb, position.K_db)
            H_a, n_a = plant.follower_dynamics(q_a, qd_a)
            H_a_bar, n_a_bar = nominal.follower_dynamics(q_a, qd_a)
            _, J_a, J_a_dot = plant.tool_kinematics(q_a, qd_a)
            J_inv = invert_jacobian(J_a, "follower tool")  # J^+ for a redundant arm
            beta = J_inv @ (Fdd_d / K_pp - J_a_dot @ (J_inv @ (Fd_d / K_pp)))
            inner = np.linalg.solve(H_a, H_a_bar) - np.eye(len(q_a))
            omega2_f = (K_pp[:, None] * (J_a @ inner @ J_inv)) / K_pp[None, :]
            map_ = K_pp[:, None] * (J_a @ np.linalg.inv(H_a))
            a1_f = map_ @ ((H_a_bar - H_a) @ beta + n_a_bar - n_a)
            a1_f -= K_pp * (xdd_c - J_a_dot @ (J_inv @ xd_c))
            a1_norm_f = np.linalg.norm(a1_f) + np.linalg.norm(map_ @ d_a)
            _worst(worst["follower"], omega2_f, a1_norm_f, force.K_pf, force.K_df)
    return {arm: RobustBounds(*values[:3], values[3]) for arm, values in worst.items()}


def _worst(store: np.ndarray, omega2: np.ndarray, a1: float, K_p: float, K_d: float) -> None:
    """Fold one sample into the running maxima [b1, b2, b3, |Omega_2|] (eq 33)."""
    size = float(np.linalg.norm(omega2, 2))
    store[3] = max(store[3], size)
    if size >= 1.0:
        store[:3] = np.inf
        return
    scale = 1.0 / (1.0 - size)
    store[:3] = np.maximum(store[:3], scale * np.array([a1, K_p * size, K_d * size]))


__all__ = ["RobustBounds", "estimate_bounds"]
