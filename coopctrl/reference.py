"""Desired motions of section 6: the object's path, the leader's joint reference, F_da(t).

Each coordinate of the object's pose is a composite of sinusoids,

    x(t) = x_i + (x_f - x_i) s(t) + sum_k A_k (1 - cos(2 pi f_k t)),
    s(t) = t/T - sin(2 pi t/T) / (2 pi),

so it starts at rest at x_i, ends at x_f (when every f_k T is a whole number) and has
exact first and second derivatives. The leader's q_db, qd_db, qdd_db follow by inverse
kinematics of the grasp frame (positions) and the task Jacobian (rates), so they are
consistent to machine precision: :class:`LeaderReference` and
:class:`SpatialLeaderReference` run the core's reference (core/reference.cpp), the one
the loop runs; their Python statement is the tests' oracle (tests/oracle_reference.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from . import twins
from .errors import (
    DimensionError,
    GainError,
    ScenarioError,
)
from .model import TwoArmSystem

_TWO_PI = 2 * np.pi


@dataclass(frozen=True)
class Sinusoid:
    """One term A (1 - cos(2 pi f t)): amplitude A and frequency f [Hz]."""

    amplitude: float
    frequency: float


@dataclass(frozen=True)
class CompositeSinusoid:
    """A scalar signal: start value, end value over ``duration``, plus sinusoids."""

    start: float
    end: float
    duration: float  # [s]
    terms: tuple[Sinusoid, ...] = ()

    #: Loop invariants, grouped as the products are evaluated: (delta, w, delta w) with
    #: delta = end - start and w = 2 pi / duration, and per term (w_k, A_k, A_k w_k, A_k w_k^2).
    _transfer: tuple[float, float, float] = field(init=False, repr=False, compare=False)
    _terms: tuple[tuple[float, float, float, float], ...] = field(
        init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        if not self.duration > 0:
            raise GainError(f"reference duration must be > 0 s, got {self.duration!r}")
        delta, w = self.end - self.start, 2 * np.pi / self.duration
        object.__setattr__(self, "_transfer", (delta, w, delta * w))
        constants = []
        for term in self.terms:
            wk = 2 * np.pi * term.frequency
            constants.append((wk, term.amplitude, term.amplitude * wk, term.amplitude * wk**2))
        object.__setattr__(self, "_terms", tuple(constants))

    @property
    def constant(self) -> bool:
        """Whether the signal holds its start value (no transfer, no sinusoids)."""
        return self.end == self.start and not self.terms

    def evaluate(self, t: float) -> tuple[float, float, float]:
        """Value, first and second time derivative at time ``t`` [s] (held after the end)."""
        # math's sin and cos round as numpy's do for float64 scalars.
        return self._signal(t, min(max(t, 0.0), self.duration), t <= self.duration, math)

    def evaluate_many(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`evaluate` at each of ``times`` (one array per derivative)."""
        times = np.asarray(times, dtype=float)
        return self._signal(times, np.clip(times, 0.0, self.duration), times <= self.duration, np)

    def _signal(self, t, tau, running, functions):
        """The formula of the module docstring, for a time or an array of times.

        ``tau`` is ``t`` held within [0, duration], ``running`` whether ``t`` is before the
        end (the transfer's rates vanish after it), ``functions`` math or numpy.
        """
        T = self.duration
        delta, w, delta_w = self._transfer
        sine = functions.sin(w * tau)
        value = self.start + delta * (tau / T - sine / _TWO_PI)
        rate = delta * (1 - functions.cos(w * tau)) / T * running
        acceleration = delta_w * sine / T * running
        for wk, amplitude, amplitude_wk, amplitude_wk2 in self._terms:
            angle = wk * t
            cosine = functions.cos(angle)
            value = value + amplitude * (1 - cosine)
            rate = rate + amplitude_wk * functions.sin(angle)
            acceleration = acceleration + amplitude_wk2 * cosine
        return value, rate, acceleration


class SampleTable:
    """Values of a function of time computed ahead on the caller's sampling grid.

    A caller that evaluates at t, t + period, (t + period) + period, ... (the plant's own
    clock) gets each value from a batch computed at those exact times; any other time is
    not in the table and the caller computes it on its own. ``compute`` maps an array of
    times to a list of rows, one per time.
    """

    def __init__(self, compute, size: int = 256) -> None:
        self.compute = compute
        self.size = size
        self.period: float | None = None
        self._index: dict[float, int] = {}
        self._rows: list = []
        self._last: float | None = None
        self._source: object = None

    def held_times(self) -> list[float]:
        """The times whose rows the table holds now, in order."""
        return sorted(self._index)

    def get(self, t: float, source: object = None):
        """The row at ``t`` if the table holds it or ``t`` continues the grid, else None.

        ``source``, what the rows are computed from: another object empties the table.
        """
        if source is not self._source:
            self._index, self._rows, self._last, self._source = {}, [], None, source
        index = self._index.get(t)
        if index is None:
            last, self._last = self._last, t
            if self.period is None or last is None or last + self.period != t:
                return None
            times = [t]
            for _ in range(self.size - 1):
                times.append(times[-1] + self.period)
            self._index = {time: i for i, time in enumerate(times)}
            self._rows = self.compute(np.array(times))
            index = 0
        self._last = t
        return self._rows[index]


@dataclass(frozen=True)
class TaskReference:
    """A vector signal, one :class:`CompositeSinusoid` per task coordinate."""

    coordinates: tuple[CompositeSinusoid, ...]
    #: x, xd, xdd of a reference whose every coordinate is constant, else None.
    _fixed: tuple[list[float], list[float], list[float]] | None = field(
        init=False, repr=False, compare=False
    )
    _table: SampleTable = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        fixed = all(c.constant for c in self.coordinates)
        values = [c.start for c in self.coordinates], [0.0] * len(self.coordinates)
        object.__setattr__(self, "_fixed", (*values, values[1]) if fixed else None)
        object.__setattr__(self, "_table", SampleTable(self._rows))

    def sample_every(self, period: float | None) -> None:
        """Expect calls at t, t + period, ...: their values are then computed in batches."""
        self._table.period = period

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """x(t), xd(t), xdd(t)."""
        if self._fixed is not None:
            rows = self._fixed
        else:
            rows = self._table.get(t)
            if rows is None:
                rows = list(zip(*[c.evaluate(t) for c in self.coordinates], strict=True))
        x, xd, xdd = np.array(rows)
        return x, xd, xdd

    def evaluate_many(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """x, xd, xdd at each of ``times``: three arrays of shape (len(times), dim)."""
        x, xd, xdd = zip(*[c.evaluate_many(times) for c in self.coordinates], strict=True)
        return np.array(x).T, np.array(xd).T, np.array(xdd).T

    def _rows(self, times: np.ndarray) -> list:
        x, xd, xdd = self.evaluate_many(times)
        return np.stack((x, xd, xdd), axis=1).tolist()


def task_reference(
    start: Sequence[float],
    end: Sequence[float],
    duration: float,
    terms: Sequence[Sequence[Sinusoid]] | None = None,
) -> TaskReference:
    """A :class:`TaskReference` from start and end vectors and per-coordinate sinusoids."""
    if len(start) != len(end):
        raise ScenarioError(f"reference start {list(start)} and end {list(end)} differ in size")
    terms = terms or [()] * len(start)
    if len(terms) != len(start):
        raise ScenarioError(f"reference has {len(start)} coordinates but {len(terms)} term lists")
    return TaskReference(
        tuple(
            CompositeSinusoid(float(s), float(e), float(duration), tuple(k))
            for s, e, k in zip(start, end, terms, strict=True)
        )
    )


def tool_in_object(system: TwoArmSystem) -> pin.SE3:
    """The leader's tool frame in the object's frame (fixed: the object is welded on)."""
    leader = system.leader
    pin.forwardKinematics(leader.model, leader.data, pin.neutral(leader.model))
    pin.updateFramePlacements(leader.model, leader.data)
    world_object = leader.data.oMf[system.object_frame_id]
    return world_object.actInv(leader.data.oMf[leader.tool_frame_id])


class _CoreReference:
    """What both leader references share: the core's reference (core/reference.cpp) on
    the twin of the nominal leader, kept current with it (:class:`~coopctrl.twins.ArmTwin`)."""

    _spatial = False

    def __init__(self, system: TwoArmSystem, object_path: TaskReference, q_guess) -> None:
        self.system = system
        self.object_path = object_path
        self._tool_in_object = tool_in_object(system)
        self._bound = self._twin = None
        self.core().restart(self._checked(q_guess))

    def _checked(self, q) -> np.ndarray:
        q = np.array(q, dtype=float)
        nq = self.system.leader.model.nq
        if q.shape != (nq,) or not np.all(np.isfinite(q)):
            raise DimensionError(
                f"leader reference: q_guess must be {nq} finite numbers, got"
                f" {np.round(q, 6).tolist()}"
            )
        return q

    @property
    def q_guess(self) -> np.ndarray:
        """Where the next IK starts: the last solution (a copy of the core's)."""
        return self._bound.state()[0]

    @q_guess.setter
    def q_guess(self, q) -> None:
        """Start the next IK from ``q``, with no last solution."""
        self.core().restart(self._checked(q))

    def _free(self) -> list[int]:
        return list(range(self.system.leader.nv))

    def core(self):
        """The core's reference this one runs (``_loop.LeaderReference``, what the loop's
        warm start is handed to and taken from), rebuilt with its state when the leader's
        twin is new (:class:`~coopctrl.twins.ArmTwin`)."""
        twin = twins.ArmTwin.of(self.system.leader)
        if self._bound is not None and twin is self._twin:
            return self._bound
        state = self._bound.state() if self._bound is not None else None  # None: new
        bound = twins.require_core().LeaderReference(
            twin,
            self.system.leader.tool_frame_id,
            self._spatial,
            self._tool_in_object.homogeneous,
            self._free(),
        )
        if state is not None and state[1]:
            bound.restore(state[0], state[2])
        elif state is not None:
            bound.restart(state[0])
        self._bound, self._twin = bound, twin
        return bound

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_db, qd_db, qdd_db at time ``t``."""
        x, xd, xdd = self.object_path.evaluate(t)
        failure, message, out = self.core().evaluate(t, x, xd, xdd)
        if failure:
            raise twins.failure_error(failure)(message)
        return out

    def warm_start(self) -> tuple[bool, list]:
        """What the IK starts from besides ``q_guess``: whether ``q_guess`` is the last
        solution, and the latest (t, q, qd, qdd) of the Stormer start, oldest first
        (empty unless it is)."""
        q, known, history = self._bound.state()
        if not known:
            return False, []
        n, nv = len(q), self.system.leader.nv
        recent = [
            (float(row[0]), row[1 : 1 + n], row[1 + n : 1 + n + nv], row[1 + n + nv :])
            for row in history
        ]
        return True, recent

    def resume(self, q_guess: np.ndarray, known: bool, recent: list) -> None:
        """Continue from the warm start another loop left (see :meth:`warm_start`):
        ``q_guess`` as the last solution when ``known``, with the rows of ``recent``; else
        ``q_guess`` as a fresh start."""
        q = self._checked(q_guess)
        bound = self.core()
        if not known:
            bound.restart(q)
            return
        nv = self.system.leader.nv
        rows = []
        for row in recent:
            t, q_row, qd, qdd = row
            sizes = tuple(np.shape(value) for value in (q_row, qd, qdd))
            if sizes != ((len(q),), (nv,), (nv,)):
                raise DimensionError(
                    f"leader reference: each row of recent must be (t, q, qd, qdd) with"
                    f" {len(q)}, {nv} and {nv} numbers, got shapes {sizes}"
                )
            rows.append(np.concatenate(([t], q_row, qd, qdd)))
        bound.restore(q, np.array(rows, dtype=float).reshape(len(rows), 1 + len(q) + 2 * nv))

    def _motion(self, t: float):
        x, xd, xdd = self.object_path.evaluate(t)
        return twins.require_core().tool_motion(
            self._spatial, self._tool_in_object.homogeneous, x, xd, xdd
        )


class LeaderReference(_CoreReference):
    """q_db(t), qd_db(t), qdd_db(t) of a planar leader from the object's desired pose.

    The object's frame follows ``object_path``; the leader's tool (welded to the grasp) is
    placed accordingly: p_t = p_o + R(phi) r, pd_t = pd_o + phid S r_w and
    pdd_t = pdd_o + phidd S r_w - phid^2 r_w (S = rot(90 deg), r_w = R(phi) r). Damped
    Newton IK puts the tool there, warm-started from the previous call's solution, and
    qd = J^-1 xd, qdd = J^-1 (xdd - Jdot qd). After four calls in a row on an even time
    grid the IK starts instead from q_db predicted by the four-point Stormer formula (q
    and qd at the last call, qdd at the last four: exact for a cubic qdd), within about
    1e-15 of the solution; the IK checks it and iterates if not, so every q_db returned
    meets the tolerance (1e-12) whatever the start. All of it is the core's
    (core/reference.cpp), the reference the loop runs.
    """

    def __init__(self, system: TwoArmSystem, object_path: TaskReference, q_guess) -> None:
        if system.task.nonlinear_rate or system.leader.nv != system.task.dim:
            raise ScenarioError(
                f"{system.leader.name}: a LeaderReference is of a square planar leader (3"
                f" joints in the plane); this one has {system.leader.nv} joints in the"
                f" {system.task.name} task (use SpatialLeaderReference, which holds joints)"
            )
        super().__init__(system, object_path, q_guess)

    def tool_pose(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The tool's desired task pose (x, y, phi), rate and acceleration at ``t``."""
        _, pose, rate, acceleration = self._motion(t)
        return pose, rate, acceleration


class SpatialLeaderReference(_CoreReference):
    """q_db, qd_db, qdd_db for a spatial leader from the object's desired pose.

    ``object_path`` gives (x, y, z, roll, pitch, yaw) of the object's frame, R =
    Rz(y) Ry(p) Rx(r), whose world angular velocity is omega = y' e_z + p' a_y + r' a_x
    (a_y = Rz(y) e_y, a_x = Rz(y) Ry(p) e_x) and its rate alpha = y'' e_z + p'' a_y +
    r'' a_x + y' e_z x p' a_y + (y' e_z + p' a_y) x r' a_x; the tool follows as a point of
    the rigid object: v_t = v + omega x r, a_t = a + alpha x r + omega x (omega x r). A
    redundant leader is resolved by holding the joints named in ``held_joints`` at their
    values in ``q_guess`` (the reference of eq 7 must be unique): the free joints F form a
    square arm, qd_F = J_F^-1 xd, qdd_F = J_F^-1 (xdd - Jdot qd), and q_db, qd_db, qdd_db
    stay exact. The IK and its Stormer start are :class:`LeaderReference`'s (the core's).
    """

    _spatial = True

    def __init__(
        self,
        system: TwoArmSystem,
        object_path: TaskReference,
        q_guess,
        held_joints: Sequence[str] = (),
    ) -> None:
        self.held_joints = tuple(held_joints)
        self._free_joints = free_joints(system.leader, self.held_joints, system.task.dim)
        super().__init__(system, object_path, q_guess)

    @property
    def free(self) -> np.ndarray:
        """Indices (in v) of the joints that move to follow the path."""
        return self._free_joints.copy()

    def _free(self) -> list[int]:
        return [int(i) for i in self._free_joints]

    def tool_motion(self, t: float) -> tuple[pin.SE3, np.ndarray, np.ndarray]:
        """Desired placement, twist and acceleration of the leader's tool at ``t``."""
        placement, _, twist, acceleration = self._motion(t)
        return pin.SE3(placement), twist, acceleration


def free_joints(arm, held: Sequence[str], dim: int) -> np.ndarray:
    """Velocity indices of the joints of ``arm`` not in ``held``; they must number ``dim``."""
    model = arm.model
    names = [model.names[j] for j in range(1, model.njoints)]
    held_indices = []
    for name in held:
        matches = [j for j in range(1, model.njoints) if model.names[j].endswith(name)]
        if len(matches) != 1:
            raise ScenarioError(
                f"{arm.name}: held joint '{name}' is not a joint of the arm; joints:"
                f" {', '.join(names)}"
            )
        held_indices.append(model.joints[matches[0]].idx_v)
    free = np.array([i for i in range(arm.nv) if i not in held_indices], dtype=np.intp)
    if len(free) != dim:
        raise ScenarioError(
            f"{arm.name} has {arm.nv} joints and {len(held_indices)} held, so {len(free)} follow"
            f" the path; the {dim}-D task needs exactly {dim} (hold {arm.nv - dim} joints"
            " of a redundant leader, e.g. system.leader_held_joints)"
        )
    return free
