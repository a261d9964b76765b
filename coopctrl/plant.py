"""The plant: the true two-arm system, simulated, behind a measurement-only interface.

Sign convention of the sensor (NOTES.md, "The sign of the contact force"): ``F_a`` is the
wrench that the follower's tool applies *to the object*, in world axes,

    F_a = K_pp (x_a - x_c)                                              (eq 16)

with x_a the follower's tool pose and x_c the contact point on the object. The object
(and so the leader) receives +F_a, the follower receives -F_a:

    H_b* qdd_b + n_b* = tau_b + D_b + J_c^T F_a                          (eq 6)
    H_a qdd_a + C_a   = tau_a + D_a - J_a^T F_a                          (eq 1)

so eq 1 of the paper is read with the opposite sign of F_a. For the paper's layout
(follower on the right, pushing in -x) a squeeze reads F_x < 0.

A controller sees only :class:`Measurement`; :class:`PlantInterface` is the boundary that
another simulator or a real robot could stand behind.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import pinocchio as pin

from .errors import DimensionError, DivergenceError, GainError, StateError
from .model import TwoArmSystem
from .parameters import set_parameters

Disturbance = Callable[[float], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Measurement:
    """What a controller may see: joint states, the sensor wrench and its rate, time."""

    t: float  # [s]
    q_leader: np.ndarray  # [rad]
    v_leader: np.ndarray  # [rad/s]
    q_follower: np.ndarray  # [rad]
    v_follower: np.ndarray  # [rad/s]
    wrench: np.ndarray  # F_a [N, N m], world axes
    wrench_rate: np.ndarray  # dF_a/dt [N/s, N m/s]


class PlantInterface(Protocol):
    """What the closed loop needs from a plant: measure, then apply held torques."""

    @property
    def time(self) -> float:
        """Current time [s]."""

    def measure(self) -> Measurement:
        """The current measurement."""

    def step(self, tau_leader: np.ndarray, tau_follower: np.ndarray, duration: float) -> None:
        """Apply the torques, held constant, for ``duration`` seconds."""


@dataclass(frozen=True)
class ParameterChange:
    """At time ``t`` [s] the true parameters named in ``values`` jump to those values."""

    t: float
    values: dict[str, float]


def sensor_stiffness(values: Sequence[float] | np.ndarray, dim: int) -> np.ndarray:
    """The diagonal of K_pp as an array, or :class:`GainError` unless every entry is > 0."""
    diagonal = np.asarray(values, dtype=float).reshape(-1)
    if diagonal.shape != (dim,):
        raise DimensionError(f"K_pp must have {dim} diagonal entries, got {diagonal.shape[0]}")
    if not np.all(np.isfinite(diagonal)) or np.any(diagonal <= 0.0):
        raise GainError(
            f"K_pp must be positive definite (every entry > 0), got {diagonal.tolist()}"
        )
    return diagonal


@dataclass
class SimulatedPlant:
    """The true two-arm system integrated with fixed-step RK4.

    ``system`` carries the true parameters (the plant owns it; controllers never get it).
    Each :meth:`step` holds the torques and takes ``substeps`` RK4 steps. ``changes`` are
    applied when the time reaches them, so align them with the control grid.
    """

    system: TwoArmSystem
    stiffness: np.ndarray
    q_leader: np.ndarray
    q_follower: np.ndarray
    v_leader: np.ndarray | None = None
    v_follower: np.ndarray | None = None
    disturbance: Disturbance | None = None
    changes: Sequence[ParameterChange] = ()
    substeps: int = 1
    max_speed: float = 100.0  # [rad/s] beyond this the run is declared diverged
    max_deflection: float = 1.0  # [m or rad] sensor deflection beyond which it diverged
    time: float = 0.0
    _pending: list[ParameterChange] = field(init=False)

    def __post_init__(self) -> None:
        dim = self.system.task.dim
        self.stiffness = sensor_stiffness(self.stiffness, dim)
        nb, na = self.system.leader.nv, self.system.follower.nv
        self.v_leader = np.zeros(nb) if self.v_leader is None else self.v_leader
        self.v_follower = np.zeros(na) if self.v_follower is None else self.v_follower
        self.q_leader = np.array(self.q_leader, dtype=float)
        self.q_follower = np.array(self.q_follower, dtype=float)
        self.v_leader = np.array(self.v_leader, dtype=float)
        self.v_follower = np.array(self.v_follower, dtype=float)
        self.system.leader.check_state(self.q_leader, self.v_leader)
        self.system.follower.check_state(self.q_follower, self.v_follower)
        if self.substeps < 1:
            raise GainError(f"substeps must be >= 1, got {self.substeps}")
        self._pending = sorted(self.changes, key=lambda change: change.t)
        self._apply_changes()

    @property
    def state(self) -> np.ndarray:
        """State vector [q_b, q_a, v_b, v_a]."""
        return np.concatenate([self.q_leader, self.q_follower, self.v_leader, self.v_follower])

    def _split(self, state: np.ndarray) -> tuple[np.ndarray, ...]:
        nb, na = self.system.leader.nv, self.system.follower.nv
        return (
            state[:nb],
            state[nb : nb + na],
            state[nb + na : 2 * nb + na],
            state[2 * nb + na :],
        )

    def sensor(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """F_a, dF_a/dt and the Jacobians J_c (leader) and J_a (follower) at ``state``."""
        q_b, q_a, v_b, v_a = self._split(state)
        system = self.system
        leader, follower = system.leader, system.follower
        pin.computeJointJacobians(leader.model, leader.data, q_b)
        pin.updateFramePlacement(leader.model, leader.data, system.contact_frame_id)
        pin.computeJointJacobians(follower.model, follower.data, q_a)
        pin.updateFramePlacement(follower.model, follower.data, follower.tool_frame_id)
        J_c = system.task.jacobian(leader.model, leader.data, system.contact_frame_id)
        J_a = system.task.jacobian(follower.model, follower.data, follower.tool_frame_id)
        deflection = system.task.deflection(
            follower.data.oMf[follower.tool_frame_id], leader.data.oMf[system.contact_frame_id]
        )
        wrench = self.stiffness * deflection
        wrench_rate = self.stiffness * (J_a @ v_a - J_c @ v_b)
        return wrench, wrench_rate, J_c, J_a

    def derivative(
        self, t: float, state: np.ndarray, tau_leader: np.ndarray, tau_follower: np.ndarray
    ) -> np.ndarray:
        """d(state)/dt of the closed system (eq 1, 6 and 16) for held torques."""
        q_b, q_a, v_b, v_a = self._split(state)
        wrench, _, J_c, J_a = self.sensor(state)
        tau_b = tau_leader + J_c.T @ wrench
        tau_a = tau_follower - J_a.T @ wrench
        if self.disturbance is not None:
            d_b, d_a = self.disturbance(t)
            tau_b = tau_b + d_b
            tau_a = tau_a + d_a
        leader, follower = self.system.leader, self.system.follower
        a_b = pin.aba(leader.model, leader.data, q_b, v_b, tau_b)
        a_a = pin.aba(follower.model, follower.data, q_a, v_a, tau_a)
        return np.concatenate([v_b, v_a, a_b, a_a])

    def measure(self) -> Measurement:
        """Joint states, sensor wrench F_a and its rate at the current time."""
        wrench, wrench_rate, _, _ = self.sensor(self.state)
        return Measurement(
            self.time,
            self.q_leader.copy(),
            self.v_leader.copy(),
            self.q_follower.copy(),
            self.v_follower.copy(),
            wrench,
            wrench_rate,
        )

    def step(self, tau_leader: np.ndarray, tau_follower: np.ndarray, duration: float) -> None:
        """Hold the torques for ``duration`` [s], integrating with ``substeps`` RK4 steps."""
        tau_leader = np.asarray(tau_leader, dtype=float)
        tau_follower = np.asarray(tau_follower, dtype=float)
        if not (np.all(np.isfinite(tau_leader)) and np.all(np.isfinite(tau_follower))):
            raise DivergenceError(
                f"t = {self.time:.4f} s: controller returned non-finite torques"
                f" (leader {tau_leader}, follower {tau_follower})"
            )
        h = duration / self.substeps
        state, t = self.state, self.time
        f = self.derivative
        for _ in range(self.substeps):
            k1 = f(t, state, tau_leader, tau_follower)
            k2 = f(t + h / 2, state + h / 2 * k1, tau_leader, tau_follower)
            k3 = f(t + h / 2, state + h / 2 * k2, tau_leader, tau_follower)
            k4 = f(t + h, state + h * k3, tau_leader, tau_follower)
            state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t += h
        self._set_state(state, t)
        self._apply_changes()

    def _set_state(self, state: np.ndarray, t: float) -> None:
        q_b, q_a, v_b, v_a = self._split(state)
        if not np.all(np.isfinite(state)):
            raise DivergenceError(f"t = {t:.4f} s: the plant state became NaN or infinite")
        speed = max(np.abs(v_b).max(), np.abs(v_a).max())
        if speed > self.max_speed:
            raise DivergenceError(
                f"t = {t:.4f} s: a joint speed reached {speed:.3g} rad/s"
                f" (limit {self.max_speed:g}); the closed loop diverged"
            )
        self.q_leader, self.q_follower = q_b.copy(), q_a.copy()
        self.v_leader, self.v_follower = v_b.copy(), v_a.copy()
        self.time = t
        deflection = np.abs(self.measure().wrench / self.stiffness).max()
        if deflection > self.max_deflection:
            raise DivergenceError(
                f"t = {t:.4f} s: the sensor deflection reached {deflection:.3g}"
                f" (limit {self.max_deflection:g}); the arms lost contact or crushed the object"
            )

    def _apply_changes(self) -> None:
        while self._pending and self._pending[0].t <= self.time + 1e-12:
            set_parameters(self.system, self._pending.pop(0).values)

    def energy(self) -> float:
        """Kinetic + gravity potential energy of both arms and object + sensor spring [J]."""
        system = self.system
        total = 0.0
        for arm, q, v in (
            (system.leader, self.q_leader, self.v_leader),
            (system.follower, self.q_follower, self.v_follower),
        ):
            total += pin.computeKineticEnergy(arm.model, arm.data, q, v)
            total += pin.computePotentialEnergy(arm.model, arm.data, q)
        wrench = self.measure().wrench
        return total + 0.5 * float(np.sum(wrench**2 / self.stiffness))


def check_measurement(measurement: Measurement) -> None:
    """Raise :class:`StateError` if any measured quantity is NaN or infinite."""
    for name in ("q_leader", "v_leader", "q_follower", "v_follower", "wrench", "wrench_rate"):
        value = getattr(measurement, name)
        if not np.all(np.isfinite(value)):
            raise StateError(
                f"measurement '{name}' at t = {measurement.t:.4f} s is not finite: {value}"
            )
