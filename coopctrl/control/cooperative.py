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
from .names import CONTROLLERS
from .robust import robust_term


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
        # F_da is read on the plant's clock: let it compute ahead (the loop evaluates the
        # object's path for the leader's reference ahead itself, compiled.prepare).
        if hasattr(force_reference, "sample_every"):
            force_reference.sample_every(self.period)
        self.adaptive = adaptive
        self.robust = robust
        self.robust_leader = robust_leader
        self.robust_follower = robust_follower
        self.leader = LeaderPositionControl(nominal.leader, position_gains or PositionGains())
        self.follower = FollowerForceControl(
            nominal.follower,
            nominal.task,
            stiffness,
            force_gains or ForceGains(),
            posture,
            posture_rest,
        )
        if self.follower.redundant and posture_rest is None:
            raise CoopCtrlError(
                f"the follower has {nominal.follower.nv} joints for a {nominal.task.dim}-D task:"
                " a redundant follower needs posture_rest (q_rest of its null-space posture)"
            )
        self.nominal_values = parameters.values(nominal)
        self.law = AdaptiveLaw(self.nominal_values, rates) if adaptive and len(parameters) else None
        #: The core's twin of this controller (coopctrl.compiled.CoreController), made
        #: by the first :meth:`step`.
        self.core = None

    @property
    def position_gains(self) -> PositionGains:
        """K_db, K_pb of eq 7: the leader law's own (``self.leader.gains``, the one copy the
        core reads too); setting them sets the leader's."""
        return self.leader.gains

    @position_gains.setter
    def position_gains(self, gains: PositionGains) -> None:
        self.leader.gains = gains

    @property
    def force_gains(self) -> ForceGains:
        """K_df, K_pf of eq 18: the follower law's own (``self.follower.gains``, the one
        copy the core reads too); setting them sets the follower's."""
        return self.follower.gains

    @force_gains.setter
    def force_gains(self, gains: ForceGains) -> None:
        self.follower.gains = gains

    @property
    def estimate(self) -> np.ndarray:
        """Phat (equal to Pbar when the controller does not adapt)."""
        return self.law.estimate.copy() if self.law is not None else self.nominal_values.copy()

    def reset(self) -> None:
        """Back to the initial estimate."""
        if self.law is not None:
            self.law.reset()

    def step(self, m: Measurement) -> ControlOutput:
        """Torques for one control period from a measurement (then updates Phat).

        Eq 7 (tau_b) and eq 18 (tau_a) on E = q_b - q_db, E_f = F_a - F_da, with the
        adaptive terms U_b1, U_f1 and eq 29 when adaptive, and the robust terms U_b2, U_f2
        of eq 31-33 on mu = 2 Y + C X when robust. The core's controller computes it
        (core/controller.cpp, through :class:`coopctrl.compiled.CoreController`, kept as
        ``self.core`` and rebuilt when the settings change); it calls back the methods
        that a subclass overrides (:data:`coopctrl.compiled.OVERRIDABLE`). Phat, the leader
        reference's warm start and ``extended``'s state go in before and come back after,
        so the Python objects hold them. The Python statement of this step is
        ``tests/oracle_control.py``, the oracle the core is held to. A controller whose
        parts the core cannot see (:func:`coopctrl.compiled.step_refusal`) is refused
        with a :class:`~coopctrl.errors.CoopCtrlError` that says why.
        """
        from .. import compiled  # compiled imports this module

        check_measurement(m)
        self.core = compiled.core_controller(self, self.core)
        return self.core.step(m)

    def robust_term(self, arm: str, mu: np.ndarray, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """U of eq 31-33 for ``arm`` ("leader": U_b2 on mu_b, E, Edot; "follower": U_f2 on
        mu_f, E_f, Edot_f).

        A subclass may override it to try another robust term; the core's controller (in
        a run's loop and in :meth:`step`) then calls it back twice a period and runs the
        rest compiled.
        """
        gains = self.robust_leader if arm == "leader" else self.robust_follower
        return robust_term(gains, mu, X, Y)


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
