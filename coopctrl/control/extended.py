"""The fifth controller, ``extended``: the paper's adaptive-robust law plus four terms.

Beyond the paper (issue 14). The derivation (what each term does to the closed loops of
eq 8, 12, 25 and to eq 27, and what is still guaranteed) is in ``docs/extended.md``.
Signs follow the sensor convention of :mod:`coopctrl.plant`: F_a is the wrench the
follower applies to the object, the leader (with the object) receives +J_c^T F_a, the
follower -J_a^T F_a.

1. Coupling (leader, eq 7): tau_b gains -J_c(q_b)^T F_a, the measured wrench through the
   contact Jacobian of the leader's model, so that the coupling term -gamma F_a of eq 8
   cancels instead of being left to the robust term.
2. Contact feed-forward (follower, eq 18): the commanded joint acceleration gains
   J_a^-1 (xdd_c - Jdot_a J_a^-1 xd_c), i.e. tau_a gains Rbar = Hbar_a (J_a^-1 xdd_c +
   d(J_a^-1)/dt xd_c), the R of eq 17, with xd_c = J_c qd_b measured and xdd_c = J_c qdd_db
   + Jdot_c qd_b from the leader's *desired* acceleration.
3. :class:`ProjectedCompositeLaw` with :class:`~coopctrl.control.consistency.ConsistentSet`
   (eq 29): every update is projected, in Gamma's metric, onto the physically consistent
   estimates (mass above a floor, central second moment positive; the pseudo-inertia for
   bodies with first moments).
4. Composite adaptation (eq 29), per arm a :class:`MomentumPrediction`: the update gains
   a term -Gamma^-1 Phi^T K e from the prediction error e = Phi Phat + c of each arm's
   filtered generalised-momentum balance, which needs q, qd, the torques and the measured
   wrench only (no joint acceleration, no force derivative at all), weighted by a gate
   w = 1 / (1 + (|r| / r0)^4): it stops learning while the prediction error has a part r
   no parameter error can produce (an unknown disturbance).

With every added gain zero (:meth:`ExtendedGains.off`) and the same robust gains
(the shipped fig2, fig3 and fig2-follower give ``extended`` a b2 of its own) the
controller computes what ``adaptive-robust`` computes. The terms are computed once, by the core
(``core/extended.cpp``, which calls :meth:`ConsistentSet.project` back only when an
estimate leaves the set), in a run and in :meth:`ExtendedController.step` (the core's
single period, as for the paper's controllers); this module holds their gains and
state. Their Python statement, one function per term, is ``tests/oracle_extended.py``,
the oracle tests/test_extended.py and tests/test_oracle_control.py hold the core to.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import GainError, require_nonnegative, require_positive
from ..model import Arm
from ..parameters import ParameterSet
from .adaptive import AdaptiveLaw
from .consistency import ConsistentSet
from .cooperative import CooperativeController


@dataclass(frozen=True)
class ExtendedGains:
    """Gains of the four added terms (scenario table ``[extended]``).

    - ``coupling``: weight of term 1 (1: the measured wrench cancels the coupling; 0: off).
    - ``contact_feedforward``: weight of term 2 (1: R of eq 17 with qdd_db; 0: off).
    - ``projection``: term 3 on or off; ``floor``: the margins as a fraction of the
      initial estimate (m_min = floor m(0), and likewise the second moments).
    - ``composite``: kappa [1/s], the rate of term 4 (0: off); ``filter``: lambda
      [rad/s], the bandwidth of the prediction's low-pass filter; ``regularization``:
      delta, the excitation (relative to the strongest) below which a direction of the
      parameters is not identified; ``gate``: r0 [N m], the size of the part of the
      prediction error no parameter can explain at which term 4's weight halves (the
      gate w of the module docstring; 0: no gate); ``gate_adaptive``: whether the gate
      also scales eq 29's own term (false: it gates term 4 only).
    """

    coupling: float = 1.0
    contact_feedforward: float = 1.0
    projection: bool = True
    floor: float = 0.01
    composite: float = 50.0
    filter: float = 100.0
    regularization: float = 1e-6
    gate: float = 0.1
    gate_adaptive: bool = False

    def __post_init__(self) -> None:
        for name in ("coupling", "contact_feedforward", "composite", "regularization", "gate"):
            require_nonnegative(name, getattr(self, name), owner="ExtendedGains")
        require_positive("filter", self.filter, owner="ExtendedGains")
        if not 0.0 <= self.floor < 1.0:
            raise GainError(f"ExtendedGains: floor must be in [0, 1), got {self.floor!r}")
        for name in ("projection", "gate_adaptive"):
            if not isinstance(getattr(self, name), bool):
                raise GainError(
                    f"ExtendedGains: {name} must be true or false, got {getattr(self, name)!r}"
                )

    @classmethod
    def off(cls) -> ExtendedGains:
        """Every added term off: the controller is ``adaptive-robust``."""
        return cls(coupling=0.0, contact_feedforward=0.0, projection=False, composite=0.0)


# --------------------------------------------------------------------- term 4 (eq 29)


class MomentumPrediction:
    """Term 4's prediction error of one arm: its filtered generalised-momentum balance.

    The arm's momentum p = H(q) qd obeys dp/dt = tau + D + f - g(q) + C(q, qd)^T qd, with
    f the sensor's generalised force on it (+J_c^T F_a on the leader, -J_a^T F_a on the
    follower) and D the unknown disturbance; p and beta = g - C^T qd are linear in the
    parameters, p = Y_p P + p_r, beta = (Y_g - Y_c) P + beta_r
    (:meth:`ParameterSet.momentum_regressors`). Over the control period ending at t_k,
    with the torque tau_{k-1} held over it,

        eps_k(theta) = (p_k - p_{k-1}) / T + (beta_k + beta_{k-1}) / 2 - tau_{k-1}
                       - (f_k + f_{k-1}) / 2

    is the balance's defect for parameters theta: D averaged over the period, plus the
    trapezoid rule's O(T^2), at the true parameters. It is affine in theta,
    eps_k = Psi_k theta + c_k. Both sides are low-passed by one filter
    lambda / (s + lambda), discretised as y_k = y_{k-1} + a (x_k - y_{k-1}),
    a = 1 - exp(-lambda T): Phi_k = LPF(Psi), c_f = LPF(c), and the prediction error is
    e_k = Phi_k theta + c_f. (In continuous time Phi = lambda (Y_p - LPF(Y_p)) +
    LPF(Y_g - Y_c), the filtered-regressor form of Slotine and Li; no joint acceleration
    and no force derivative enter.)

    This object holds the filters' state (Phi, c_f and the last sample), which a run
    hands to the core and takes back; the core updates it (core/extended.cpp).
    """

    def __init__(
        self,
        parameters: ParameterSet,
        role: str,
        arm: Arm,
        period: float,
        bandwidth: float,
        nominal: np.ndarray,
    ) -> None:
        self.parameters = parameters
        self.role = role
        self.arm = arm
        self.period = float(period)
        self.coefficient = 1.0 - math.exp(-bandwidth * self.period)  # a
        self.nominal = np.asarray(nominal, dtype=float)  # Pbar of this arm's parameters
        self.columns = parameters.role_indices[role]
        size, nv = parameters.size(role), arm.nv
        self.Phi = np.zeros((nv, size))  # Phi_k, the filtered regressor
        self.offset = np.zeros(nv)  # c_f
        #: The last sample (p, beta, Y_p, Y_beta, f), None before the first update.
        self.previous: tuple[np.ndarray, ...] | None = None

    def reset(self) -> None:
        """Forget the filter states (a new run)."""
        self.Phi[:] = 0.0
        self.offset[:] = 0.0
        self.previous = None


# --------------------------------------------------------------------- term 3 (eq 29)


class ProjectedCompositeLaw(AdaptiveLaw):
    """Eq 29 with terms 3 and 4: Phat+ = Proj_Gamma(Phat - T Gamma^-1 (W^T mu + w Phi^T K e)).

    :meth:`advance` takes W^T mu + w Phi^T K e, w the gate (as :class:`AdaptiveLaw` takes
    W^T mu; with ``gate_adaptive`` the gate scales the whole sum) and
    projects the Euler step onto ``consistent`` in Gamma's metric; for an estimate that
    stays strictly consistent it is :class:`AdaptiveLaw`'s step exactly.
    """

    def __init__(
        self,
        initial: Sequence[float],
        rates: Sequence[float],
        consistent: ConsistentSet | None,
    ) -> None:
        super().__init__(initial, rates)
        self.consistent = consistent
        #: Control periods in which the projection moved the estimate.
        self.projections = 0

    def reset(self) -> None:
        super().reset()
        self.projections = 0

    def advance(self, projected: np.ndarray, dt: float) -> np.ndarray:
        previous = self.estimate
        step = super().advance(projected, dt)  # eq 29's Euler step (the core's)
        self.estimate = previous  # until the step is projected: a failed projection keeps it
        if self.consistent is not None:
            kept = self.consistent.project(step, previous, 1.0 / self.rates)
            if kept is not step and not np.array_equal(kept, step):
                self.projections += 1
            step = kept
        self.estimate = step
        return self.estimate


# ------------------------------------------------------------------------- controller


class ExtendedController(CooperativeController):
    """``adaptive-robust`` (eq 7, 18, 29, 31-33) with the four terms of the module docstring.

    Takes :class:`CooperativeController`'s arguments (adaptive and robust always on) and
    ``gains`` (:class:`ExtendedGains`). Sees :class:`~coopctrl.plant.Measurement` only.
    """

    def __init__(self, *args, gains: ExtendedGains | None = None, **kwargs) -> None:
        kwargs["adaptive"] = True
        kwargs["robust"] = True
        super().__init__(*args, **kwargs)
        self.gains = gains or ExtendedGains()
        consistent = None
        if self.gains.projection and len(self.parameters):
            consistent = ConsistentSet(
                self.parameters, self.system, self.nominal_values, self.gains.floor
            )
        if self.law is not None:
            self.law = ProjectedCompositeLaw(self.nominal_values, self.law.rates, consistent)
        self.predictions = {
            role: MomentumPrediction(
                self.parameters,
                role,
                self.system.arm(role),
                self.period,
                self.gains.filter,
                self.nominal_values[self.parameters.role_indices[role]],
            )
            for role in ("leader", "follower")
            if self.parameters.size(role) and self.gains.composite
        }
        #: Term 4's gate weight w per arm at the last period (1: learning, 0: gated).
        self.gate_weights: dict[str, float] = {}
        #: (tau_b, tau_a) of the last period: term 4's tau_{k-1}, None before the first.
        self.held_torques: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self) -> None:
        super().reset()
        for prediction in self.predictions.values():
            prediction.reset()
        self.held_torques = None
