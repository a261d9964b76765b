"""Inverse-dynamics force control of the follower (arm a), eq 17-18.

With the sensor convention of :mod:`coopctrl.plant` (F_a pushes on the object, so arm a
feels -J_a^T F_a), the force dynamics of eq 17 read

    rho_1 K_pp^-1 Fdd_a + rho_2 K_pp^-1 Fd_a + R = tau_a - J_a^T F_a - C_a,
    rho_1 = H_a J_a^-1,   rho_2 = H_a d(J_a^-1)/dt = -H_a J_a^-1 Jdot_a J_a^-1,

and the control law eq 18 is

    tau_a = rhobar_1 K_pp^-1 (M + U_f) + rhobar_2 K_pp^-1 Fd_a + J_a^T F_a + Cbar_a
    M = Fdd_da - K_df Edot_f - K_pf E_f,  E_f = F_a - F_da.                   (eq 18)

The sign of the J_a^T F_a term follows from the sensor convention, and U_f enters with a
plus sign (as U_b in eq 7, README "Conventions"). Since rhobar_1 x + rhobar_2 y = Hbar_a J_a^-1 (x -
Jdot_a J_a^-1 y), the first, second and last terms are one RNEA call on the nominal model.

Redundant arms (n joints > m task coordinates, README "Redundant arms"): J_a^-1 becomes
the damped pseudo-inverse J^+ (:func:`coopctrl.model.pseudo_inverse`, undamped away from
singularities, so J J^+ = I) and the commanded joint acceleration gains a null-space
posture term,

    beta = J^+ (K_pp^-1 (M + U_f) - Jdot (J^+ K_pp^-1 Fd_a + N qd_a)) + N xi,
    N = I - J^+ J,   xi = -K_p (q_a - q_rest) - K_d qd_a.

For a square J, N = 0 and this is eq 18 exactly. J N = 0, so the posture term does not
enter the task-space force dynamics; the N qd_a term keeps the velocity of the arm's
internal motion out of Jdot qd_a, which a square arm does not have.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .. import _linalg
from ..model import Arm, invert_jacobian
from ..taskspace import TaskSpace
from .gains import ForceGains, PostureGains


class FollowerForceControl:
    """Eq 18 on a nominal model of arm a, for a sensor of diagonal stiffness K_pp."""

    def __init__(
        self,
        nominal: Arm,
        task: TaskSpace,
        stiffness: np.ndarray,
        gains: ForceGains,
        posture: PostureGains | None = None,
        rest: np.ndarray | None = None,
    ):
        self.arm = nominal
        self.task = task
        self.compliance = 1.0 / np.asarray(stiffness, dtype=float)  # K_pp^-1
        self.stiffness = np.asarray(stiffness, dtype=float)
        self.gains = gains
        #: Whether the arm has more joints than task coordinates.
        self.redundant = nominal.nv > task.dim
        self.posture = posture or PostureGains()
        #: q_rest of the posture term (redundant arms); set before the run.
        self.rest = None if rest is None else np.array(rest, dtype=float)
        #: N = I - J^+ J at the last :meth:`kinematics` call (redundant arms).
        self.null: np.ndarray | None = None

    def kinematics(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """J_a, J_a^-1 and Jdot_a of the follower's tool (kinematics are known exactly)."""
        model, data = self.arm.model, self.arm.data
        self._q = q
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        frame = self.arm.tool_frame_id
        J = self.task.jacobian(model, data, frame)
        J_dot = self.task.jacobian_dot(model, data, frame)
        J_inv = invert_jacobian(J, "follower tool")
        if self.redundant:
            self.null = _linalg.identity(self.arm.nv) - J_inv.dot(J)
        return J, J_inv, J_dot

    def joint_acceleration(
        self,
        J_inv: np.ndarray,
        J_dot: np.ndarray,
        force_acc: np.ndarray,
        wrench_rate: np.ndarray,
        v: np.ndarray | None = None,
    ) -> np.ndarray:
        """qdd_a = J_a^-1 K_pp^-1 force_acc + d(J_a^-1)/dt K_pp^-1 Fd_a: Fdd_a = force_acc.

        For a redundant arm (``v`` = qd_a needed) the task part of beta in the module
        docstring, and the posture term N xi on top.
        """
        rate = J_inv.dot(self.compliance * wrench_rate)
        if not self.redundant:
            return J_inv.dot(self.compliance * force_acc - J_dot.dot(rate))
        return J_inv.dot(
            self.compliance * force_acc - J_dot.dot(rate + self.null.dot(v))
        ) + self.posture_acceleration(v)

    def posture_acceleration(self, v: np.ndarray) -> np.ndarray:
        """N xi, xi = -K_p (q - q_rest) - K_d qd, at the last :meth:`kinematics` state."""
        xi = -self.posture.K_p * (self._q - self.rest) - self.posture.K_d * v
        return self.null.dot(xi)

    def torque(
        self,
        q: np.ndarray,
        v: np.ndarray,
        wrench: np.ndarray,
        wrench_rate: np.ndarray,
        force_acc_d: np.ndarray,
        E_f: np.ndarray,
        E_f_dot: np.ndarray,
        U: np.ndarray,
        J: np.ndarray,
        J_inv: np.ndarray,
        J_dot: np.ndarray,
    ) -> np.ndarray:
        """tau_a of eq 18.

        The core computes this law itself (core/follower_law.cpp); a subclass that
        overrides this method is called back by the core's controller each period (in a
        run's loop and in :meth:`CooperativeController.step`), the rest staying compiled.
        """
        M = force_acc_d - self.gains.K_df * E_f_dot - self.gains.K_pf * E_f
        beta = self.joint_acceleration(J_inv, J_dot, M + U, wrench_rate, v)
        return pin.rnea(self.arm.model, self.arm.data, q, v, beta) + J.T.dot(wrench)

    def inertia(self, q: np.ndarray) -> np.ndarray:
        """Hbar_a(q), the known estimate of the inertia of arm a."""
        return pin.crba(self.arm.model, self.arm.data, q)

    def inverse_inertia(self, q: np.ndarray) -> np.ndarray:
        """Hbar_a(q)^-1, by Pinocchio's inverse-inertia algorithm (symmetric)."""
        return pin.computeMinverse(self.arm.model, self.arm.data, q)
