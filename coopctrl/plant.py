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
from typing import Protocol

import numpy as np
import pinocchio as pin

from . import twins
from .errors import DimensionError, DivergenceError, GainError, StateError
from .model import CombinedArms, TwoArmSystem
from .parameters import set_parameters
from .taskspace import TaskSpace
from .twins import arm_model, joint_inertias
from .uncertainty import Uncertainty

Disturbance = Callable[[float], tuple[np.ndarray, np.ndarray]]
_MEASURED = ("q_leader", "v_leader", "q_follower", "v_follower", "wrench", "wrench_rate")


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
    """The true two-arm system integrated with fixed-step RK4, in the core.

    ``system`` carries the true parameters (the plant owns it; controllers never get it).
    Each :meth:`step` holds the torques and takes ``substeps`` RK4 steps. ``changes`` are
    applied when the time reaches them, so align them with the control grid.

    Both arms are integrated as one Pinocchio model (:meth:`TwoArmSystem.combined`, kept
    in step with ``system`` through :attr:`TwoArmSystem.revision`), whose twin in the core
    (:func:`coopctrl.twins.arm_model`) the plant's core object (``core/plant.hpp``) owns:
    :meth:`measure`, :meth:`step`, :meth:`sensor` and :meth:`derivative` run there (eq 1,
    6 and 16; ``tests/oracle_plant.py`` states them in Python). This class keeps the
    state, the time, the truth and its changes, and evaluates the disturbance
    (:meth:`external_torque`, a function of time alone) at each RK4 step's start, middle
    and end for the core.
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
    _twin: object = field(init=False, repr=False)  # twins.core.ArmModel of _both
    _core: object = field(init=False, repr=False)  # twins.core.Plant on _twin
    _stored: np.ndarray | None = field(init=False, repr=False, default=None)  # see _current
    _revision: tuple[int, int] = field(init=False, repr=False)
    #: The state and stiffness the core's plant holds (its sensor kinematics are theirs).
    _synced: bytes | None = field(init=False, repr=False, default=None)
    _settings: tuple | None = field(init=False, repr=False, default=None)  # what it holds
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
        self._revision = self.system.revision
        self._build_core()
        self._pending = sorted(self.changes, key=lambda change: change.t)
        self._apply_changes()

    def _build_core(self) -> None:
        """The core's plant on a new twin of the combined model (tool, contact frames)."""
        both = self._both
        self._twin = arm_model(both.model, [both.tool_frame_id, both.contact_frame_id])
        spatial = bool(self.system.task.nonlinear_rate)
        self._core = twins.core.Plant(self._twin, both.leader_nv, 0, 1, spatial)
        self._synced = self._settings = None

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

    def _settle(self) -> object:
        """The core's plant with the current inertias, gravity, stiffness and limits."""
        self._refresh()
        core = self._core
        settings = (self.stiffness.tobytes(), self.substeps, self.max_speed, self.max_deflection)
        if settings != self._settings:
            core.stiffness = self.stiffness
            core.substeps = int(self.substeps)
            core.max_speed = float(self.max_speed)
            core.max_deflection = float(self.max_deflection)
            self._settings = settings
        return core

    def _sync(self) -> object:
        """:meth:`_settle`, and the plant's state and time handed to the core's plant (its
        sensor kinematics computed again only if the state or the stiffness changed)."""
        core = self._settle()
        state = self._current()
        key = state.tobytes() + self.stiffness.tobytes()
        if key != self._synced:
            core.set_state(state, self.time)
            self._synced = key
        core.time = self.time
        return core

    def sensor(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """F_a (eq 16), dF_a/dt and the Jacobians J_c (leader) and J_a (follower) at
        ``state``, by the core (one Jacobian pass)."""
        core = self._settle()
        wrench, rate, relative = core.sensor(np.ascontiguousarray(state, dtype=float))
        nb = self._both.leader_nv
        # relative = J_a - J_c on [q_b, q_a]: its leader block is -J_c, its follower block J_a.
        return wrench, rate, -relative[:, :nb], relative[:, nb:].copy()

    def external_torque(self, t: float) -> np.ndarray | None:
        """[D_b(t), D_a(t)], the disturbance's joint torques at ``t`` (None for none).

        A subclass may override it (it is evaluated ahead, at each RK4 step's start,
        middle and end, so it must depend on time alone); the values of the few latest
        times asked for are remembered.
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

    def disturbances(
        self, starts: np.ndarray, half: float, batch: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """[D_b, D_a] at each RK4 step's start (``starts``, its last the last step's end)
        and middle (start + ``half``), as the core's step takes them, or empty arrays.

        A class that overrides :meth:`external_torque` is asked at each time; else, with
        ``batch``, the disturbance's ``many`` (if it has one) gives them all at once (for
        a whole run; one step's few times cost less one at a time).
        """
        custom = "external_torque" in vars(self) or (
            type(self).external_torque is not SimulatedPlant.external_torque
        )
        if self.disturbance is None and not custom:
            return np.zeros(0), np.zeros(0)
        width = self.system.leader.nv + self.system.follower.nv
        many = None if custom or not batch else getattr(self.disturbance, "many", None)

        def rows(times: np.ndarray) -> np.ndarray:
            if many is not None:
                values = np.ascontiguousarray(many(times), dtype=float)
            else:
                values = [self.external_torque(t) for t in times.tolist()]
                values = [np.zeros(width) if value is None else value for value in values]
                values = np.array(values, dtype=float).reshape(len(times), -1)
            if values.shape != (len(times), width):
                raise DimensionError(
                    f"the disturbance must give one row of {width} torques [D_b, D_a]"
                    f" per time, got shape {values.shape} for {len(times)} times"
                )
            return values

        mids = np.array([t + half for t in starts[:-1].tolist()])
        return rows(starts), rows(mids)

    def derivative(
        self, t: float, state: np.ndarray, tau_leader: np.ndarray, tau_follower: np.ndarray
    ) -> np.ndarray:
        """d(state)/dt = [v, qdd] of the closed system (eq 1, 6 and 16) for held torques
        and the disturbance at ``t``, by the core (as an RK4 stage computes it)."""
        core = self._settle()
        torque = np.concatenate([tau_leader, tau_follower]).astype(float)
        disturbance = self.external_torque(t)
        if disturbance is not None:
            torque = torque + disturbance
        return core.derivative(np.ascontiguousarray(state, dtype=float), torque)

    def measure(self) -> Measurement:
        """Joint states, sensor wrench F_a and its rate (eq 16) at the current time."""
        wrench, wrench_rate = self._sync().measure()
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
        """Hold the torques for ``duration`` [s]: ``substeps`` RK4 steps of eq 1, 6 and 16
        in the core, then its divergence checks (:class:`DivergenceError`: non-finite
        torques or state, a joint speed above ``max_speed``, a deflection above
        ``max_deflection``; the plant keeps the state it stopped at)."""
        tau = np.concatenate([tau_leader, tau_follower]).astype(float)
        core = self._sync()
        h = duration / self.substeps
        at, mid = self.disturbances(clock(self.time, h, self.substeps + 1), h / 2, batch=False)
        message = core.step(tau, duration, at, mid)
        state = core.state()
        self.adopt(state, core.time)
        self._synced = state.tobytes() + self.stiffness.tobytes()
        if message:
            raise DivergenceError(message)
        self._apply_changes()

    def adopt(self, state: np.ndarray, t: float) -> None:
        """Take ``state`` = [q_b, q_a, v_b, v_a] and time ``t`` as the plant's, unchecked.

        For a loop that integrated this plant elsewhere (:mod:`coopctrl.compiled`) and
        checked each state as :meth:`step` does. ``state`` is kept, not copied.
        """
        nb, na = self.system.leader.nv, self.system.follower.nv
        self._synced = None
        # Views of the new state (see _current); no one else holds it.
        self._stored = state
        self.q_leader, self.q_follower = state[:nb], state[nb : nb + na]
        self.v_leader, self.v_follower = state[nb + na : 2 * nb + na], state[2 * nb + na :]
        self.time = t

    def combined_model(self) -> CombinedArms:
        """Both arms as the one Pinocchio model the plant integrates, current with the
        true system (for a loop that integrates this plant elsewhere)."""
        self._refresh()
        return self._both

    def core_model(self) -> object:
        """The core's twin of :meth:`combined_model` (``_loop.ArmModel``, frames tool and
        contact), current with the true system: the model the plant's core object steps,
        for a loop in the core (:mod:`coopctrl.compiled`) to step it too."""
        self._refresh()
        return self._twin

    def next_change(self) -> float | None:
        """The time of the next parameter change still to come, or None."""
        return self._pending[0].t if self._pending else None

    def apply_due_changes(self) -> bool:
        """Apply the parameter changes due at the plant's time, as :meth:`step` does at
        the end of each step; whether the truth changed."""
        revision = self.system.revision
        self._apply_changes()
        self._refresh()  # the twin, which a loop in the core may be stepping, now
        return self.system.revision != revision

    def _apply_changes(self) -> None:
        while self._pending and self._pending[0].t <= self.time + 1e-12:
            set_parameters(self.system, self._pending.pop(0).values)

    def _refresh(self) -> None:
        """Copy new inertias or gravity of ``system`` into the combined model and its
        twin in the core (``set_inertias``; a new gravity builds a new twin)."""
        if self.system.revision == self._revision:
            return
        gravity = self._both.model.gravity.linear.copy()
        self.system.update_combined(self._both)
        self._revision = self.system.revision
        if np.array_equal(gravity, self._both.model.gravity.linear):
            self._twin.set_inertias(joint_inertias(self._both.model))
        else:
            self._build_core()

    def energy(self) -> float:
        """Kinetic + gravity potential energy of both arms and object + sensor spring [J].

        A diagnostic of the true system, not a step of the plant, so it stays in Python on
        each arm's own Pinocchio model (an independent check of the core's integration);
        only the spring's F_a comes from :meth:`measure`.
        """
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


def clock(start: float, step: float, count: int) -> np.ndarray:
    """start, start + step, (start + step) + step, ...: the plant's clock, ``count`` times
    (numpy's cumsum adds in order, so each time has the bits of ``t += step``)."""
    increments = np.full(max(count, 1), float(step))
    increments[0] = start
    return np.cumsum(increments)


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
