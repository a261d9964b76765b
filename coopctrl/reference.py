"""Desired motions of section 6: the object's path, the leader's joint reference, F_da(t).

Each coordinate of the object's pose is a composite of sinusoids,

    x(t) = x_i + (x_f - x_i) s(t) + sum_k A_k (1 - cos(2 pi f_k t)),
    s(t) = t/T - sin(2 pi t/T) / (2 pi),

so it starts at rest at x_i, ends at x_f (when every f_k T is a whole number) and has
exact first and second derivatives. The leader's q_db, qd_db, qdd_db follow by inverse
kinematics of the grasp frame (positions) and the task Jacobian (rates), so they are
consistent to machine precision.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from . import _linalg
from .errors import GainError, ScenarioError
from .kinematics import (
    FrameState,
    frame_rates,
    newton_ik,
    newton_ik_spatial,
    spatial_frame_rates,
)
from .model import TwoArmSystem, invert_jacobian

_TWO_PI = 2 * np.pi
#: Weights of qdd at t1, t1 - h, t1 - 2h, t1 - 3h in q(t1 + h) - q1 - h qd1, over h^2:
#: the explicit four-point Stormer formula (exact when qdd is a cubic in t).
_STORMER = (323 / 360, -11 / 15, 53 / 120, -19 / 180)
#: How even (relative to the step) the last times must be for the prediction.
_EVEN_GRID = 1e-9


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


@dataclass
class LeaderReference:
    """q_db(t), qd_db(t), qdd_db(t) for the leader from the object's desired pose.

    The object's frame follows ``object_path``; the leader's tool (welded to the grasp) is
    placed accordingly. IK is warm-started from the previous call, and reuses that call's
    kinematics at the solution while ``q_guess`` is still that solution. After three
    calls in a row on an even time grid it starts instead from q_db predicted by the
    four-point Stormer formula: q and qd at the last call and qdd at the last four, which
    are exact (from the path's rates), give q at the next time exactly for a cubic qdd.
    That start is within about 1e-15 of the solution, so it meets the IK tolerance
    (1e-12) as it is; the IK checks it and iterates if not, so every q_db returned meets
    the tolerance whatever the start.
    """

    system: TwoArmSystem
    object_path: TaskReference
    q_guess: np.ndarray
    _tool_in_object: pin.SE3 = field(init=False)
    _offset: tuple[float, float] = field(init=False, repr=False)
    _angle: float = field(init=False, repr=False)
    _solution: tuple[bytes, FrameState] | None = field(init=False, repr=False, default=None)
    #: The tool's pose, rate and acceleration, computed ahead on the caller's grid.
    _motions: SampleTable = field(init=False, repr=False)
    #: (t, q, qd, qdd) of the latest calls in a row, newest last (at most four).
    _recent: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = field(
        init=False, repr=False, default_factory=list
    )

    def __post_init__(self) -> None:
        self._tool_in_object = tool_in_object(self.system)
        self.q_guess = np.array(self.q_guess, dtype=float)
        offset = self._tool_in_object.translation[:2].tolist()
        self._offset = (offset[0], offset[1])
        rotation = self._tool_in_object.rotation
        self._angle = float(np.arctan2(rotation[1, 0], rotation[0, 0]))
        self._motions = SampleTable(self._tool_rows)

    def sample_every(self, period: float | None) -> None:
        """Expect calls at t, t + period, ...: the tool's motion is then computed in batches.

        Only the path is batched; the inverse kinematics stay one call at a time.
        """
        self._motions.period = period

    def sampled_times(self) -> list[float]:
        """The times whose tool motion :meth:`sample_every` has computed ahead (held now)."""
        return self._motions.held_times()

    def object_to_tool(
        self, x: np.ndarray, xd: np.ndarray, xdd: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Tool pose, rate and acceleration (task coordinates) for an object motion.

        Planar rigid-body kinematics: p_t = p_o + R(phi) r, so
        pd_t = pd_o + phid S r_w and pdd_t = pdd_o + phidd S r_w - phid^2 r_w, S = rot(90 deg).
        """
        pose, rate, acc = self._tool_motion(x.tolist(), xd.tolist(), xdd.tolist(), math)
        return np.array(pose), np.array(rate), np.array(acc)

    def _tool_motion(self, x, xd, xdd, functions):
        """:meth:`object_to_tool` on three floats each (``math``) or three arrays (numpy)."""
        o0, o1 = self._offset
        (x0, x1, x2), (xd0, xd1, xd2), (xdd0, xdd1, xdd2) = x, xd, xdd
        c, s = functions.cos(x2), functions.sin(x2)
        r0, r1 = c * o0 - s * o1, s * o0 + c * o1  # r_w; S r_w = (-r1, r0)
        spin = xd2**2
        pose = [x0 + r0, x1 + r1, x2 + self._angle]
        rate = [xd0 + xd2 * -r1, xd1 + xd2 * r0, xd2]
        acc = [xdd0 + xdd2 * -r1 - spin * r0, xdd1 + xdd2 * r0 - spin * r1, xdd2]
        return pose, rate, acc

    def _tool_rows(self, times: np.ndarray) -> np.ndarray:
        """(pose, rate, acc) of the tool at each of ``times``: shape (len(times), 3, 3)."""
        x, xd, xdd = self.object_path.evaluate_many(times)
        motion = self._tool_motion(x.T, xd.T, xdd.T, np)
        return np.array(motion).transpose(2, 0, 1).copy()

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_db, qd_db, qdd_db at time ``t``."""
        motion = self._motions.get(t, self.object_path)
        if motion is None:
            motion = self.object_to_tool(*self.object_path.evaluate(t))
        pose, rate, acc = motion
        leader = self.system.leader
        known = self._solution
        guess = self.q_guess
        if known is None or known[0] != guess.tobytes():
            self._recent.clear()  # q_guess was replaced: the latest solutions lead elsewhere
        else:
            predicted = self._predict(t)
            guess = guess if predicted is None else predicted
        solution = newton_ik(
            leader,
            self.system.task,
            leader.tool_frame_id,
            pose,
            guess,
            jacobian=True,
            what=lambda: f"leader at t = {t:.3f} s",
        )
        q = self.q_guess = solution.q
        self._solution = (q.tobytes(), solution)
        what = f"leader at t = {t:.3f} s"
        J_inv = invert_jacobian(solution.jacobian, what)
        qd, qdd = frame_rates(
            leader,
            self.system.task,
            leader.tool_frame_id,
            q,
            solution.jacobian,
            rate,
            acc,
            what,
            inverse=J_inv,
        )
        # The next prediction starts from q refined by one Newton step of its residual, so
        # that residuals left inside the tolerance do not add up along the path.
        recent = self._recent
        recent.append((t, q - J_inv.dot(solution.error), qd, qdd))
        if len(recent) > len(_STORMER):
            del recent[0]
        return q, qd, qdd

    def warm_start(self) -> tuple[FrameState | None, list]:
        """What the IK starts from besides ``q_guess``: the kinematics at ``q_guess`` while
        it is the last solution (else None), and the latest (t, q, qd, qdd) of the
        Stormer start, newest last (empty unless the solution is known)."""
        known = self._solution
        if known is None or known[0] != self.q_guess.tobytes():
            return None, []
        return known[1], list(self._recent)

    def resume(self, q_guess: np.ndarray, solution: FrameState | None, recent: list) -> None:
        """Continue from the warm start another loop left (see :meth:`warm_start`)."""
        self.q_guess = np.array(q_guess, dtype=float)
        self._solution = (self.q_guess.tobytes(), solution) if solution is not None else None
        self._recent[:] = recent

    def _predict(self, t: float) -> np.ndarray | None:
        """q_db at ``t`` from the latest solutions, if they lie on an even grid ending at t.

        q(t1 + h) = q1 + h qd1 + h^2 (w1 qdd1 + w2 qdd2 + w3 qdd3 + w4 qdd4), qdd_i at
        t1 - (i - 1) h: the double integral of the cubic through the four qdd.
        """
        recent = self._recent
        if len(recent) < len(_STORMER):
            return None
        (t4, _, _, qdd4), (t3, _, _, qdd3), (t2, _, _, qdd2), (t1, q1, qd1, qdd1) = recent
        h = t - t1
        allowed = _EVEN_GRID * h
        if not (
            h > 0
            and abs(t1 - t2 - h) <= allowed
            and abs(t2 - t3 - h) <= allowed
            and abs(t3 - t4 - h) <= allowed
        ):
            return None
        h2 = h * h
        w1, w2, w3, w4 = _STORMER
        weights = np.array([1.0, h, h2 * w1, h2 * w2, h2 * w3, h2 * w4])
        return weights.dot(np.array((q1, qd1, qdd1, qdd2, qdd3, qdd4)))


def rpy_motion(
    rpy: np.ndarray, rpy_rate: np.ndarray, rpy_acc: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotation, world angular velocity and angular acceleration of R = Rz(y) Ry(p) Rx(r).

    With a_y = Rz(y) e_y and a_x = Rz(y) Ry(p) e_x (the axes of the later rotations in
    world axes), omega = y' e_z + p' a_y + r' a_x, and since a_y' = y' e_z x a_y and
    a_x' = (y' e_z + p' a_y) x a_x,
    alpha = y'' e_z + p'' a_y + r'' a_x + y' e_z x p' a_y + (y' e_z + p' a_y) x r' a_x.
    """
    roll, pitch, yaw = (float(v) for v in rpy)
    droll, dpitch, dyaw = (float(v) for v in rpy_rate)
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    e_z = np.array([0.0, 0.0, 1.0])
    a_y = np.array([-sy, cy, 0.0])
    a_x = np.array([cy * cp, sy * cp, -sp])
    w_yaw, w_pitch, w_roll = dyaw * e_z, dpitch * a_y, droll * a_x
    omega = w_yaw + w_pitch + w_roll
    alpha = (
        rpy_acc[2] * e_z
        + rpy_acc[1] * a_y
        + rpy_acc[0] * a_x
        + _linalg.cross(w_yaw, w_pitch)
        + _linalg.cross(w_yaw + w_pitch, w_roll)
    )
    return pin.rpy.rpyToMatrix(roll, pitch, yaw), omega, alpha


def pose_motion(
    x: np.ndarray, xd: np.ndarray, xdd: np.ndarray
) -> tuple[pin.SE3, np.ndarray, np.ndarray]:
    """Placement, world twist [v; omega] and its rate from (position, rpy) coordinates."""
    rotation, omega, alpha = rpy_motion(x[3:], xd[3:], xdd[3:])
    return (
        pin.SE3(rotation, np.array(x[:3], dtype=float)),
        np.concatenate([xd[:3], omega]),
        np.concatenate([xdd[:3], alpha]),
    )


def rigid_point_motion(
    placement: pin.SE3, twist: np.ndarray, acceleration: np.ndarray, offset: pin.SE3
) -> tuple[pin.SE3, np.ndarray, np.ndarray]:
    """Motion of a frame fixed at ``offset`` in a moving body (all twists in world axes).

    With r = R offset.p: v' = v + omega x r, a' = a + alpha x r + omega x (omega x r); the
    angular velocity and acceleration are the body's.
    """
    r = placement.rotation.dot(offset.translation)
    omega, alpha = twist[3:], acceleration[3:]
    spin = _linalg.cross(omega, r)
    return (
        placement * offset,
        np.concatenate([twist[:3] + spin, omega]),
        np.concatenate(
            [acceleration[:3] + _linalg.cross(alpha, r) + _linalg.cross(omega, spin), alpha]
        ),
    )


@dataclass
class SpatialLeaderReference:
    """q_db, qd_db, qdd_db for a spatial leader from the object's desired pose.

    ``object_path`` gives (x, y, z, roll, pitch, yaw) of the object's frame; the tool
    follows as a point of the rigid object (:func:`rigid_point_motion`). A redundant
    leader is resolved by holding the joints named in ``held_joints`` at their values in
    ``q_guess`` (the reference of eq 7 must be unique): the free joints form a square arm,
    and q_db, qd_db, qdd_db stay exact.
    """

    system: TwoArmSystem
    object_path: TaskReference
    q_guess: np.ndarray
    held_joints: tuple[str, ...] = ()
    _tool_in_object: pin.SE3 = field(init=False)
    _free: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._tool_in_object = tool_in_object(self.system)
        self.q_guess = np.array(self.q_guess, dtype=float)
        self._free = free_joints(self.system.leader, self.held_joints, self.system.task.dim)

    @property
    def free(self) -> np.ndarray:
        """Indices (in v) of the joints that move to follow the path."""
        return self._free.copy()

    def warm_start(self) -> tuple[None, list]:
        """What the IK starts from besides ``q_guess``: nothing (the last solution is
        ``q_guess`` itself)."""
        return None, []

    def resume(self, q_guess: np.ndarray, solution: object = None, recent: list = ()) -> None:
        """Continue from ``q_guess`` (the last solution another loop found)."""
        self.q_guess = np.array(q_guess, dtype=float)

    def tool_motion(self, t: float) -> tuple[pin.SE3, np.ndarray, np.ndarray]:
        """Desired placement, twist and acceleration of the leader's tool at ``t``."""
        placement, twist, acceleration = pose_motion(*self.object_path.evaluate(t))
        return rigid_point_motion(placement, twist, acceleration, self._tool_in_object)

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_db, qd_db, qdd_db at time ``t``."""
        target, twist, acceleration = self.tool_motion(t)
        leader = self.system.leader
        what = f"leader at t = {t:.3f} s"
        solution = newton_ik_spatial(
            leader, leader.tool_frame_id, target, self.q_guess, free=self._free, what=lambda: what
        )
        q = self.q_guess = solution.q
        qd, qdd = spatial_frame_rates(
            leader,
            leader.tool_frame_id,
            q,
            solution.jacobian,
            twist,
            acceleration,
            what,
            self._free,
        )
        return q, qd, qdd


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
