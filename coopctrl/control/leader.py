"""Inverse-dynamics position control of the leader (arm b), eq 7.

    tau_b = Hbar_b* (qdd_db - K_db Edot - K_pb E + U_b) + nbar_b*              (eq 7)

with E = q_b - q_db. Two sign readings differ from the print (README "Conventions"): the nonlinear
term is compensated with +nbar_b* (the model is written H* qdd + n* = tau), and U_b enters
with a plus sign, so that the closed loop reads Edd + K_db Edot + K_pb E = U_b + ... as
in eq 8, 12 and 25. Hbar_b* and nbar_b* come from Pinocchio's RNEA on the controller's
nominal model of arm b with the object, which is the "known estimate".

The law is computed by the core (core/leader_law.hpp), the one statement of eq 7 in the
package; its Python statement is the oracle it is tested against (tests/oracle_laws.py).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .. import twins
from ..model import Arm
from .gains import PositionGains


class LeaderPositionControl:
    """Eq 7 on a nominal model of arm b with the object."""

    def __init__(self, nominal: Arm, gains: PositionGains) -> None:
        self.arm = nominal
        self.gains = gains

    def errors(
        self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """E = q_b - q_db and its rate."""
        return q - q_d, v - qd_d

    def torque(
        self,
        q: np.ndarray,
        v: np.ndarray,
        qdd_d: np.ndarray,
        E: np.ndarray,
        E_dot: np.ndarray,
        U: np.ndarray,
    ) -> np.ndarray:
        """tau_b of eq 7: RNEA of the nominal model at the commanded acceleration
        qdd_d - K_db Edot - K_pb E + U, computed by the core (core/leader_law.hpp).

        The core's controller computes this law itself; a subclass that overrides this
        method is called back by it each period (in a run's loop and in
        :meth:`CooperativeController.step`), the rest staying compiled, and reaches the
        core's eq 7 through ``super().torque``. The core's twin of the nominal arm follows
        the model through :attr:`~coopctrl.model.Arm.revision`.
        """
        core, K = twins.require_core(), self.gains
        return core.leader_torque(
            twins.ArmTwin.of(self.arm), K.K_db, K.K_pb, q, v, qdd_d, E, E_dot, U
        )

    def inertia(self, q: np.ndarray) -> np.ndarray:
        """Hbar_b*(q), the known estimate of the inertia of arm b with the object."""
        return pin.crba(self.arm.model, self.arm.data, q)

    def inverse_inertia(self, q: np.ndarray) -> np.ndarray:
        """Hbar_b*(q)^-1, by Pinocchio's inverse-inertia algorithm (symmetric)."""
        return pin.computeMinverse(self.arm.model, self.arm.data, q)
