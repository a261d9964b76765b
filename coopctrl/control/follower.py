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

The law (beta and tau_a) is computed by the core (core/follower_law.cpp), the one statement
of eq 18 in the package; its Python statement is the oracle it is tested against
(tests/oracle_laws.py).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .. import twins
from ..errors import CoopCtrlError, DimensionError, GainError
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
        self.stiffness = stiffness
        self.gains = gains
        #: Whether the arm has more joints than task coordinates.
        self.redundant = nominal.nv > task.dim
        self.posture = posture or PostureGains()
        #: q_rest of the posture term (redundant arms); set before the run.
        self.rest = None if rest is None else np.array(rest, dtype=float)
        # (q, J, J^-1) of the last kinematics, and N = I - J^+ J of them once asked for.
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._null: np.ndarray | None = None

    @property
    def stiffness(self) -> np.ndarray:
        """K_pp: one stiffness > 0 per task coordinate (set a scalar for the same in all)."""
        return self._stiffness

    @stiffness.setter
    def stiffness(self, value) -> None:
        self._stiffness = _per_coordinate(value, self.task.dim)

    @property
    def compliance(self) -> np.ndarray:
        """K_pp^-1."""
        return 1.0 / self._stiffness

    @property
    def null(self) -> np.ndarray | None:
        """N = I - J^+ J at the last kinematics (a redundant arm's; None before any)."""
        if self._null is None and self.redundant and self._last is not None:
            _, J, J_inv = self._last
            self._null = np.eye(self.arm.nv) - J_inv.dot(J)
        return self._null

    def kinematics(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """J_a, J_a^-1 and Jdot_a of the follower's tool (kinematics are known exactly)."""
        model, data = self.arm.model, self.arm.data
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        frame = self.arm.tool_frame_id
        J = self.task.jacobian(model, data, frame)
        J_dot = self.task.jacobian_dot(model, data, frame)
        J_inv = invert_jacobian(J, "follower tool")
        self.take_kinematics(q, J, J_inv)
        return J, J_inv, J_dot

    def take_kinematics(self, q: np.ndarray, J: np.ndarray, J_inv: np.ndarray) -> None:
        """Make (q, J, J^-1) the state :meth:`joint_acceleration` works at (and N of a
        redundant arm, :attr:`null`): :meth:`kinematics` does, and so does the hook the
        core calls (:func:`coopctrl.compiled.part_hooks`) before a subclass's
        :meth:`torque`, with the kinematics the core computed."""
        self._last = (np.array(q, dtype=float), J, J_inv)
        self._null = None

    def _core_law(self):
        """The core's eq 18 (``_loop.FollowerLaw``) on this arm's twin, with today's gains."""
        K, posture = self.gains, self.posture
        return twins.require_core().FollowerLaw(
            twins.ArmTwin.of(self.arm),
            self.stiffness,
            K.K_df,
            K.K_pf,
            posture.K_p,
            posture.K_d,
            self.rest if self.redundant else None,
        )

    def joint_acceleration(
        self,
        J_inv: np.ndarray,
        J_dot: np.ndarray,
        force_acc: np.ndarray,
        wrench_rate: np.ndarray,
        v: np.ndarray | None = None,
    ) -> np.ndarray:
        """qdd_a = J_a^-1 K_pp^-1 force_acc + d(J_a^-1)/dt K_pp^-1 Fd_a: Fdd_a = force_acc
        (the core's, core/follower_law.cpp).

        For a redundant arm (``v`` = qd_a needed) the task part of beta in the module
        docstring, and the posture term N xi on top, at the state of the last
        :meth:`kinematics` (or :meth:`take_kinematics`).
        """
        if self.redundant and self._last is None:
            raise CoopCtrlError(
                "a redundant follower's joint_acceleration needs q and N: call kinematics(q, v)"
            )
        if v is None:
            if self.redundant:
                raise CoopCtrlError("a redundant follower's joint_acceleration needs v = qd_a")
            v = np.zeros(self.arm.nv)
        law = self._core_law()
        if self.redundant:
            q, J, _ = self._last
            law.set_kinematics(q, J, J_inv, J_dot, self.null)
        else:  # the square law reads neither q nor N
            law.set_kinematics(np.zeros(self.arm.model.nq), None, J_inv, J_dot)
        return law.joint_acceleration(force_acc, wrench_rate, v)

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
        """tau_a of eq 18 at (q, v) with the kinematics J, J^-1 (J^+), Jdot given (for a
        redundant arm N = I - J^+ J of those), computed by the core (core/follower_law.cpp).

        The core's controller computes this law itself; a subclass that overrides this
        method is called back by it each period (in a run's loop and in
        :meth:`CooperativeController.step`), the rest staying compiled, and reaches the
        core's eq 18 through ``super().torque``.
        """
        law = self._core_law()
        law.set_kinematics(q, J, J_inv, J_dot)
        return law.torque(q, v, wrench, wrench_rate, force_acc_d, E_f, E_f_dot, U)

    def inertia(self, q: np.ndarray) -> np.ndarray:
        """Hbar_a(q), the known estimate of the inertia of arm a."""
        return pin.crba(self.arm.model, self.arm.data, q)

    def inverse_inertia(self, q: np.ndarray) -> np.ndarray:
        """Hbar_a(q)^-1, by Pinocchio's inverse-inertia algorithm (symmetric)."""
        return pin.computeMinverse(self.arm.model, self.arm.data, q)


def _per_coordinate(stiffness, dim: int) -> np.ndarray:
    """K_pp as ``dim`` finite numbers > 0 (a scalar for every one), or a typed error."""
    values = np.asarray(stiffness, dtype=float)
    if values.ndim == 0:
        values = np.full(dim, float(values))
    if values.shape != (dim,):
        raise DimensionError(
            f"the sensor stiffness K_pp has shape {values.shape}; expected {dim} numbers"
            " (one per task coordinate) or one"
        )
    if not np.all((values > 0) & np.isfinite(values)):
        raise GainError(f"the sensor stiffness K_pp must be finite and > 0, got {values.tolist()}")
    return values.copy()
