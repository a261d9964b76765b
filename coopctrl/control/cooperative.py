"""The four controllers of the paper's panels, from one composition of eq 7, 18, 29, 31.

- ``inverse-dynamics``: eq 7 and eq 18 with the fixed known estimates (panels a);
- ``adaptive``: plus the adaptive terms U_b1, U_f1 and the law eq 29;
- ``robust``: plus the robust terms U_b2, U_f2 of eq 31-33;
- ``adaptive-robust``: both (panels b);
- ``extended``: adaptive-robust plus the four terms beyond the paper of
  :mod:`coopctrl.control.extended` (not one of the paper's panels).

The adaptive term enters as U_b1 = -Hbar_b*^-1 W_b (Pbar_b - Phat_b) (eq 11-12), i.e. the
torque gains W_b(q_b, qd_b, qdd_db) (Phat_b - Pbar_b); likewise U_f1 = -K_pp rhobar_1^-1
W_f (Pbar_f - Phat_f) adds W_f(q_a, qd_a, alpha) (Phat_f - Pbar_f) (eq 19-20).
A controller sees :class:`~coopctrl.plant.Measurement` only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import CoopCtrlError, GainError
from ..model import TwoArmSystem
from ..parameters import ParameterSet
from ..plant import Measurement, check_measurement
from ..reference import LeaderReference, TaskReference
from .adaptive import AdaptiveLaw
from .follower import FollowerForceControl
from .gains import ForceGains, PositionGains, PostureGains, RobustGains
from .leader import LeaderPositionControl
from .robust import robust_bound, robust_control

#: Controller names and whether they use (adaptive, robust) terms.
CONTROLLERS: dict[str, tuple[bool, bool]] = {
    "inverse-dynamics": (False, False),
    "adaptive": (True, False),
    "robust": (False, True),
    "adaptive-robust": (True, True),
    "extended": (True, True),
}


@dataclass(frozen=True)
class ControlOutput:
    """Torques for both arms and what the controller computed on the way."""

    tau_leader: np.ndarray
    tau_follower: np.ndarray
    q_desired: np.ndarray  # q_db
    wrench_desired: np.ndarray  # F_da
    X: np.ndarray  # [E; E_f]
    Y: np.ndarray  # [Edot; Edot_f]
    U: np.ndarray  # [U_b2; U_f2]
    estimate: np.ndarray  # Phat before this period's update


class CooperativeController:
    """Leader eq 7 + follower eq 18, with optional adaptive (eq 29) and robust (eq 31) terms.

    ``nominal`` is the controller's own model, built with the known estimates Pbar; it is
    never the plant's system. ``rates`` is the diagonal of Gamma^-1, one per parameter.
    A redundant follower needs ``posture_rest`` (its q_rest; ``posture`` gains default to
    :class:`PostureGains`).
    """

    def __init__(
        self,
        nominal: TwoArmSystem,
        parameters: ParameterSet,
        leader_reference: LeaderReference,
        force_reference: TaskReference,
        stiffness: np.ndarray,
        period: float,
        *,
        position_gains: PositionGains | None = None,
        force_gains: ForceGains | None = None,
        robust_leader: RobustGains | None = None,
        robust_follower: RobustGains | None = None,
        posture: PostureGains | None = None,
        posture_rest: np.ndarray | None = None,
        rates: Sequence[float] = (),
        adaptive: bool = True,
        robust: bool = True,
    ) -> None:
        if not period > 0:
            raise GainError(f"control period must be > 0 s, got {period!r}")
        if robust and (robust_leader is None or robust_follower is None):
            raise CoopCtrlError("the robust terms need RobustGains for the leader and the follower")
        self.system = nominal
        self.parameters = parameters
        self.leader_reference = leader_reference
        self.force_reference = force_reference
        self.period = float(period)
        # The loop samples both references on the plant's clock: let them compute ahead.
        for reference in (leader_reference, force_reference):
            if hasattr(reference, "sample_every"):
                reference.sample_every(self.period)
        self.adaptive = adaptive
        self.robust = robust
        self.position_gains = position_gains or PositionGains()
        self.force_gains = force_gains or ForceGains()
        self.robust_leader = robust_leader
        self.robust_follower = robust_follower
        self.leader = LeaderPositionControl(nominal.leader, self.position_gains)
        self.follower = FollowerForceControl(
            nominal.follower, nominal.task, stiffness, self.force_gains, posture, posture_rest
        )
        if self.follower.redundant and posture_rest is None:
            raise CoopCtrlError(
                f"the follower has {nominal.follower.nv} joints for a {nominal.task.dim}-D task:"
                " a redundant follower needs posture_rest (q_rest of its null-space posture)"
            )
        self.nominal_values = parameters.values(nominal)
        self.law = AdaptiveLaw(self.nominal_values, rates) if adaptive and len(parameters) else None
        self._leader_columns = _index(parameters.role_indices["leader"])
        self._follower_columns = _index(parameters.role_indices["follower"])

    @property
    def estimate(self) -> np.ndarray:
        """Phat (equal to Pbar when the controller does not adapt)."""
        return self.law.estimate.copy() if self.law is not None else self.nominal_values.copy()

    def reset(self) -> None:
        """Back to the initial estimate."""
        if self.law is not None:
            self.law.reset()

    def step(self, m: Measurement) -> ControlOutput:
        """Torques for one control period from a measurement (then updates Phat)."""
        check_measurement(m)
        q_d, qd_d, qdd_d = self.leader_reference.evaluate(m.t)
        F_d, Fd_d, Fdd_d = self.force_reference.evaluate(m.t)
        E, E_dot = self.leader.errors(m.q_leader, m.v_leader, q_d, qd_d)
        E_f, E_f_dot = m.wrench - F_d, m.wrench_rate - Fd_d
        # 2 Y + C X; x + x is 2 x exactly, without a scalar-by-array product.
        mu_b = E_dot + E_dot + self.position_gains.K_db * E
        mu_f = E_f_dot + E_f_dot + self.force_gains.K_df * E_f
        if self.robust:
            U_b = self.robust_term("leader", mu_b, E, E_dot)
            U_f = self.robust_term("follower", mu_f, E_f, E_f_dot)
        else:
            U_b, U_f = np.zeros_like(E), np.zeros_like(E_f)
        J, J_inv, J_dot = self.follower.kinematics(m.q_follower, m.v_follower)
        tau_b = self.leader.torque(m.q_leader, m.v_leader, qdd_d, E, E_dot, U_b)
        tau_a = self.follower.torque(
            m.q_follower,
            m.v_follower,
            m.wrench,
            m.wrench_rate,
            Fdd_d,
            E_f,
            E_f_dot,
            U_f,
            J,
            J_inv,
            J_dot,
        )
        # The law replaces its estimate when it updates, so this one stays as it is now.
        estimate = self.law.estimate if self.law is not None else self.nominal_values.copy()
        if self.law is not None:
            tau_b, tau_a = self._adapt(m, qdd_d, Fdd_d, mu_b, mu_f, J, J_inv, J_dot, tau_b, tau_a)
        return ControlOutput(
            tau_b,
            tau_a,
            q_d,
            F_d,
            np.concatenate([E, E_f]),
            np.concatenate([E_dot, E_f_dot]),
            np.concatenate([U_b, U_f]),
            estimate,
        )

    def robust_term(self, arm: str, mu: np.ndarray, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """U of eq 31-33 for ``arm`` ("leader": U_b2 on mu_b, E, Edot; "follower": U_f2 on
        mu_f, E_f, Edot_f).

        A subclass may override it to try another robust term; the compiled loop then
        calls it back each period and runs the rest compiled.
        """
        gains = self.robust_leader if arm == "leader" else self.robust_follower
        return robust_control(gains, mu, robust_bound(gains, X, Y))

    def _adapt(self, m, qdd_d, Fdd_d, mu_b, mu_f, J, J_inv, J_dot, tau_b, tau_a):
        """Add the adaptive torques W (Phat - Pbar) and advance Phat by eq 29."""
        tau_b, tau_a, projected = self._adaptive_terms(
            m, qdd_d, Fdd_d, mu_b, mu_f, J, J_inv, J_dot, tau_b, tau_a
        )
        self.law.advance(projected, self.period)
        return tau_b, tau_a

    def _adaptive_terms(
        self, m, qdd_d, Fdd_d, mu_b, mu_f, J, J_inv, J_dot, tau_b, tau_a, extra_alpha=None
    ):
        """The torques with W (Phat - Pbar) added, and W^T mu of eq 29.

        Eq 29 needs W^T mu only. Hbar is symmetric, so (Hbar_b^-1 W_b)^T mu_b is
        W_b^T (Hbar_b^-1 mu_b) and (K_pp J_a Hbar_a^-1 W_f)^T mu_f is
        W_f^T Hbar_a^-1 J_a^T K_pp mu_f: W itself is never formed. ``extra_alpha`` is added
        to the follower's alpha (a law that commands more acceleration, as ``extended``).
        """
        delta = self.law.estimate - self.nominal_values
        # W^T mu; W's rows are the leader's joints, then the follower's task coordinates.
        projected = np.zeros(len(self.parameters))
        if self.parameters.size("leader"):
            W_b = self.parameters.regressor(
                "leader", self.system.leader, m.q_leader, m.v_leader, qdd_d
            )
            tau_b = tau_b + W_b.dot(delta[self._leader_columns])
            projected[self._leader_columns] = W_b.T.dot(
                self.leader.inverse_inertia(m.q_leader).dot(mu_b)
            )
        if self.parameters.size("follower"):
            alpha = self.follower.joint_acceleration(
                J_inv, J_dot, Fdd_d, m.wrench_rate, m.v_follower
            )
            if extra_alpha is not None:
                alpha = alpha + extra_alpha
            W_f = self.parameters.regressor(
                "follower", self.system.follower, m.q_follower, m.v_follower, alpha
            )
            tau_a = tau_a + W_f.dot(delta[self._follower_columns])
            projected[self._follower_columns] = W_f.T.dot(
                self.follower.inverse_inertia(m.q_follower).dot(
                    J.T.dot(self.follower.stiffness * mu_f)
                )
            )
        return tau_b, tau_a, projected


def _index(columns: np.ndarray) -> slice | np.ndarray:
    """``columns`` as a slice when they are consecutive, so that indexing makes a view."""
    if len(columns) and np.array_equal(columns, np.arange(columns[0], columns[0] + len(columns))):
        return slice(int(columns[0]), int(columns[0]) + len(columns))
    return columns


def make_controller(name: str, *, extended=None, **kwargs) -> CooperativeController:
    """The controller called ``name`` (one of :data:`CONTROLLERS`).

    ``extended`` (:class:`~coopctrl.control.extended.ExtendedGains`) are the added terms'
    gains of ``extended`` (defaults if None); the other controllers ignore it.
    """
    if name not in CONTROLLERS:
        raise CoopCtrlError(f"unknown controller '{name}'; choose one of {', '.join(CONTROLLERS)}")
    if name == "extended":
        from .extended import ExtendedController

        return ExtendedController(gains=extended, **kwargs)
    adaptive, robust = CONTROLLERS[name]
    return CooperativeController(adaptive=adaptive, robust=robust, **kwargs)
