"""The plant: the true two-arm system, simulated, behind a measurement-only interface.

Sign convention of the sensor (README "Conventions", "Sensor sign"): ``F_a`` is the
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

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np
import pinocchio as pin

from .errors import DimensionError, DivergenceError, GainError, StateError
from .model import CombinedArms, TwoArmSystem
from .parameters import set_parameters
from .taskspace import TaskSpace
from .uncertainty import Uncertainty

Disturbance = Callable[[float], tuple[np.ndarray, np.ndarray]]
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_MEASURED = ("q_leader", "v_leader", "q_follower", "v_follower", "wrench", "wrench_rate")


class _Sensor(NamedTuple):
    """What the plant knows of the sensor at one state: its wrench, the Jacobians' difference."""

    wrench: np.ndarray  # F_a = K_pp (x_a - x_c)
    relative: np.ndarray  # J_a - J_c, task rows, columns [q_b, q_a]
    placements: tuple[pin.SE3, pin.SE3] | None = None  # tool, contact (if the rate needs them)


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


def sensor_stiffness(
    values: Sequence[float] | np.ndarray, dim: int, task: TaskSpace | None = None
) -> np.ndarray:
    """The diagonal of K_pp as an array, or :class:`GainError` unless every entry is > 0.

    With ``task``, also what that task space requires (one rotational stiffness in space).
    """
    diagonal = np.asarray(values, dtype=float).reshape(-1)
    if diagonal.shape != (dim,):
        raise DimensionError(f"K_pp must have {dim} diagonal entries, got {diagonal.shape[0]}")
    if not np.all(np.isfinite(diagonal)) or np.any(diagonal <= 0.0):
        raise GainError(
            f"K_pp must be positive definite (every entry > 0), got {diagonal.tolist()}"
        )
    if task is not None:
        task.check_stiffness(diagonal)
    return diagonal


@dataclass
class SimulatedPlant:
    """The true two-arm system integrated with fixed-step RK4.

    ``system`` carries the true parameters (the plant owns it; controllers never get it).
    Each :meth:`step` holds the torques and takes ``substeps`` RK4 steps. ``changes`` are
    applied when the time reaches them, so align them with the control grid.

    Both arms are integrated as one Pinocchio model (:meth:`TwoArmSystem.combined`, kept
    in step with ``system`` through :attr:`TwoArmSystem.revision`), so an RK4 evaluation
    is one Jacobian pass, two frame placements and Jacobians, and one ABA. The sensor
    kinematics of the current state are kept: they serve :meth:`measure` and the next
    step's first RK4 stage. ``disturbance`` must be a function of time alone, since its
    values are reused.
    ``uncertainty`` (sensor noise, quantisation, delay, torque limits) is applied by the
    loop between :meth:`measure` (the truth) and the controller.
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
    #: What the loop puts between the truth and the controller (None: nothing).
    uncertainty: Uncertainty | None = None
    _pending: list[ParameterChange] = field(init=False)
    _both: CombinedArms = field(init=False, repr=False)
    _data: pin.Data = field(init=False, repr=False)
    #: (model, data, tool frame, contact frame, task) of the combined model, for the loop.
    _frames: tuple = field(init=False, repr=False)
    _stages: np.ndarray = field(init=False, repr=False)  # RK4 stage derivatives, row each
    _stored: np.ndarray | None = field(init=False, repr=False, default=None)  # see _current
    _revision: tuple[int, int] = field(init=False, repr=False)
    _sensed: tuple[bytes, _Sensor] | None = field(init=False, repr=False, default=None)
    _disturbed: dict[float, np.ndarray] = field(init=False, repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        dim = self.system.task.dim
        self.stiffness = sensor_stiffness(self.stiffness, dim, self.system.task)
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
        self._both = self.system.combined()
        self._data = self._both.model.createData()
        both = self._both
        self._stages = np.zeros((4, both.model.nq + both.model.nv))
        self._frames = (
            both.model,
            self._data,
            both.tool_frame_id,
            both.contact_frame_id,
            self.system.task,
        )
        self._revision = self.system.revision
        self._pending = sorted(self.changes, key=lambda change: change.t)
        self._apply_changes()

    @property
    def state(self) -> np.ndarray:
        """State vector [q_b, q_a, v_b, v_a] (a new array)."""
        return np.concatenate([self.q_leader, self.q_follower, self.v_leader, self.v_follower])

    def _current(self) -> np.ndarray:
        """The state vector, without a copy while q and v are the views a step left.

        A step stores its result and sets q_leader ... v_follower to views of it, so a
        change made in place shows in it; an attribute given another array gets a copy.
        """
        state = self._stored
        if (
            state is not None
            and self.q_leader.base is state
            and self.q_follower.base is state
            and self.v_leader.base is state
            and self.v_follower.base is state
        ):
            return state
        return self.state

    def _split(self, state: np.ndarray) -> tuple[np.ndarray, ...]:
        nb, na = self.system.leader.nv, self.system.follower.nv
        return (
            state[:nb],
            state[nb : nb + na],
            state[nb + na : 2 * nb + na],
            state[2 * nb + na :],
        )

    def _sense(self, state: np.ndarray) -> _Sensor:
        """F_a and the task rows of J_a - J_c at ``state`` (one kinematics pass).

        The state (and stiffness) of the last call is remembered, so asking again for it
        costs nothing.
        """
        key = state.tobytes() + self.stiffness.tobytes()
        if self._sensed is not None and self._sensed[0] == key:
            return self._sensed[1]
        sensed = self._kinematics(state[: self._both.model.nq])
        self._sensed = (key, sensed)
        return sensed

    def _kinematics(self, q: np.ndarray) -> _Sensor:
        """F_a and the task rows of J_a - J_c at joint positions ``q`` = [q_b, q_a].

        A task space whose deflection rate needs the two placements (space) keeps them.
        """
        model, data, tool, contact, task = self._frames
        pin.computeJointJacobians(model, data, q)
        tool_placement = pin.updateFramePlacement(model, data, tool)
        contact_placement = pin.updateFramePlacement(model, data, contact)
        deflection = task.deflection(tool_placement, contact_placement)
        # J_a - J_c on [q_b, q_a]: its leader block is -J_c, its follower block J_a.
        relative = (
            pin.getFrameJacobian(model, data, tool, _LWA)
            - pin.getFrameJacobian(model, data, contact, _LWA)
        ).take(task.row_index, 0)
        placements = (
            (tool_placement.copy(), contact_placement.copy()) if task.nonlinear_rate else None
        )
        return _Sensor(self.stiffness * deflection, relative, placements)

    def _rate(self, sensed: _Sensor, state: np.ndarray) -> np.ndarray:
        """dF_a/dt = K_pp de/dt; in the plane de/dt = J_a qd_a - J_c qd_b (-J_c is the
        leader block of J_a - J_c), in space the task's exact rate of the SO(3) log."""
        both = self._both
        v = state[both.model.nq :]
        nb = both.leader_nv
        relative = sensed.relative
        contact_twist = relative[:, :nb].dot(v[:nb])  # -J_c qd_b
        rate = relative[:, nb:].dot(v[nb:]) + contact_twist
        if sensed.placements is not None:
            rate = self.system.task.deflection_rate(*sensed.placements, rate, -contact_twist)
        return self.stiffness * rate

    def sensor(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """F_a, dF_a/dt and the Jacobians J_c (leader) and J_a (follower) at ``state``."""
        sensed = self._sense(state)
        nb = self._both.leader_nv
        J_c, J_a = -sensed.relative[:, :nb], sensed.relative[:, nb:].copy()
        return sensed.wrench.copy(), self._rate(sensed, state), J_c, J_a

    def external_torque(self, t: float) -> np.ndarray | None:
        """[D_b(t), D_a(t)], the disturbance's joint torques at ``t`` (None for none).

        A subclass may override it (the compiled loop evaluates it ahead, at each RK4
        step's start and middle, so it must depend on time alone); the values of the few
        latest times an RK4 step asks for are remembered.
        """
        if self.disturbance is None:
            return None
        value = self._disturbed.get(t)
        if value is None:
            if len(self._disturbed) > 4:
                self._disturbed.clear()
            d_b, d_a = self.disturbance(t)
            value = self._disturbed[t] = np.concatenate([d_b, d_a])
        return value

    def _acceleration(
        self, q: np.ndarray, v: np.ndarray, torque: np.ndarray, sensed: _Sensor | None = None
    ) -> np.ndarray:
        """qdd of both arms (eq 1, 6 and 16) under the held joint torques ``torque``.

        The arms feel ``torque`` plus the sensor's generalised forces: -J_a^T F_a on the
        follower and +J_c^T F_a on the leader, i.e. -(J_a - J_c)^T F_a on [q_b, q_a].
        ``sensed`` is the sensor at ``q`` if known; the combined model must be fresh.
        """
        sensed = sensed if sensed is not None else self._kinematics(q)
        return pin.aba(
            self._both.model, self._data, q, v, torque - sensed.relative.T.dot(sensed.wrench)
        )

    def _held(self, tau: np.ndarray, t: float) -> np.ndarray:
        """The joint torques at time ``t``: the controller's ``tau`` plus the disturbance."""
        disturbance = self.external_torque(t)
        return tau if disturbance is None else tau + disturbance

    def _evaluate(self, t: float, state: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """d(state)/dt for the held torques ``tau`` = [tau_b, tau_a] (eq 1, 6 and 16).

        The combined model must be fresh (:meth:`_refresh`).
        """
        n = self._both.model.nq
        v = state[n:]
        acceleration = self._acceleration(state[:n], v, self._held(tau, t), self._sense(state))
        return np.concatenate((v, acceleration))

    def derivative(
        self, t: float, state: np.ndarray, tau_leader: np.ndarray, tau_follower: np.ndarray
    ) -> np.ndarray:
        """d(state)/dt of the closed system (eq 1, 6 and 16) for held torques."""
        self._refresh()
        return self._evaluate(t, state, np.concatenate([tau_leader, tau_follower]))

    def measure(self) -> Measurement:
        """Joint states, sensor wrench F_a and its rate at the current time."""
        state = self._current()
        sensed = self._sense(state)
        return Measurement(
            self.time,
            self.q_leader.copy(),
            self.v_leader.copy(),
            self.q_follower.copy(),
            self.v_follower.copy(),
            sensed.wrench.copy(),
            self._rate(sensed, state),
        )

    def step(self, tau_leader: np.ndarray, tau_follower: np.ndarray, duration: float) -> None:
        """Hold the torques for ``duration`` [s], integrating with ``substeps`` RK4 steps."""
        tau_leader = np.asarray(tau_leader, dtype=float)
        tau_follower = np.asarray(tau_follower, dtype=float)
        tau = np.concatenate([tau_leader, tau_follower])
        if not math.isfinite(tau.dot(tau)) and not np.all(np.isfinite(tau)):
            raise DivergenceError(
                f"t = {self.time:.4f} s: controller returned non-finite torques"
                f" (leader {tau_leader}, follower {tau_follower})"
            )
        self._refresh()
        h = duration / self.substeps
        half = h / 2
        # The stage steps as 0-d arrays: a 0-d array times a vector costs less than a float.
        step_half, step_full = np.array(half), np.array(h)
        weights = np.array([h / 6, h / 3, h / 3, h / 6])
        n = self._both.model.nq
        acceleration = self._acceleration
        k1, k2, k3, k4 = stages = self._stages
        state, t = self._current(), self.time
        for _ in range(self.substeps):
            # Classic RK4; each row of ``stages`` is one stage's d(state)/dt = [v, qdd].
            # The first stage's kinematics are those of the state (kept by _sense).
            held, held_mid = self._held(tau, t), self._held(tau, t + half)
            v = k1[:n] = state[n:]
            k1[n:] = acceleration(state[:n], v, held, self._sense(state))
            x = state + step_half * k1
            v = k2[:n] = x[n:]
            k2[n:] = acceleration(x[:n], v, held_mid)
            x = state + step_half * k2
            v = k3[:n] = x[n:]
            k3[n:] = acceleration(x[:n], v, held_mid)
            x = state + step_full * k3
            v = k4[:n] = x[n:]
            k4[n:] = acceleration(x[:n], v, self._held(tau, t + h))
            state = state + weights.dot(stages)
            t += h
        self._set_state(state, t)
        self._apply_changes()

    def _set_state(self, state: np.ndarray, t: float) -> None:
        # The dot product is finite only if every entry is; else look closer.
        if not math.isfinite(state.dot(state)) and not np.all(np.isfinite(state)):
            raise DivergenceError(f"t = {t:.4f} s: the plant state became NaN or infinite")
        speed = max(map(abs, state[self._both.model.nq :].tolist()))
        if speed > self.max_speed:
            raise DivergenceError(
                f"t = {t:.4f} s: a joint speed reached {speed:.3g} rad/s"
                f" (limit {self.max_speed:g}); the closed loop diverged"
            )
        self.adopt(state, t)
        deflection = max(map(abs, (self._sense(state).wrench / self.stiffness).tolist()))
        if deflection > self.max_deflection:
            raise DivergenceError(
                f"t = {t:.4f} s: the sensor deflection reached {deflection:.3g}"
                f" (limit {self.max_deflection:g}); the arms lost contact or crushed the object"
            )

    def adopt(self, state: np.ndarray, t: float) -> None:
        """Take ``state`` = [q_b, q_a, v_b, v_a] and time ``t`` as the plant's, unchecked.

        For a loop that integrated this plant elsewhere (:mod:`coopctrl.compiled`) and
        checked each state as :meth:`step` does. ``state`` is kept, not copied.
        """
        q_b, q_a, v_b, v_a = self._split(state)
        self._sensed = None
        # Views of the new state (see _current); no one else holds it.
        self._stored = state
        self.q_leader, self.q_follower, self.v_leader, self.v_follower = q_b, q_a, v_b, v_a
        self.time = t

    def combined_model(self) -> CombinedArms:
        """Both arms as the one Pinocchio model the plant integrates, current with the
        true system (for a loop that integrates this plant elsewhere)."""
        self._refresh()
        return self._both

    def next_change(self) -> float | None:
        """The time of the next parameter change still to come, or None."""
        return self._pending[0].t if self._pending else None

    def apply_due_changes(self) -> bool:
        """Apply the parameter changes due at the plant's time, as :meth:`step` does at
        the end of each step; whether the truth changed."""
        revision = self.system.revision
        self._apply_changes()
        return self.system.revision != revision

    def _apply_changes(self) -> None:
        while self._pending and self._pending[0].t <= self.time + 1e-12:
            set_parameters(self.system, self._pending.pop(0).values)

    def _refresh(self) -> None:
        """Copy new inertias or gravity of ``system`` into the combined model."""
        if self.system.revision != self._revision:
            self.system.update_combined(self._both)
            self._revision = self.system.revision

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
    m = measurement
    values = np.concatenate(
        (m.q_leader, m.v_leader, m.q_follower, m.v_follower, m.wrench, m.wrench_rate)
    )
    # The dot product is finite only if every entry is; else look at each field.
    if math.isfinite(values.dot(values)):
        return
    for name in _MEASURED:
        value = getattr(measurement, name)
        if not np.all(np.isfinite(value)):
            raise StateError(
                f"measurement '{name}' at t = {measurement.t:.4f} s is not finite: {value}"
            )
