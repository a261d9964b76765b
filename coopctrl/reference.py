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

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .errors import GainError, ScenarioError
from .kinematics import joint_rates, solve_ik
from .model import TwoArmSystem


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

    def __post_init__(self) -> None:
        if not self.duration > 0:
            raise GainError(f"reference duration must be > 0 s, got {self.duration!r}")

    def evaluate(self, t: float) -> tuple[float, float, float]:
        """Value, first and second time derivative at time ``t`` [s] (held after the end)."""
        T = self.duration
        tau = min(max(t, 0.0), T)
        w = 2 * np.pi / T
        delta = self.end - self.start
        value = self.start + delta * (tau / T - np.sin(w * tau) / (2 * np.pi))
        rate = delta * (1 - np.cos(w * tau)) / T
        acceleration = delta * w * np.sin(w * tau) / T
        if t > T:
            rate = acceleration = 0.0
        for term in self.terms:
            wk = 2 * np.pi * term.frequency
            value += term.amplitude * (1 - np.cos(wk * t))
            rate += term.amplitude * wk * np.sin(wk * t)
            acceleration += term.amplitude * wk**2 * np.cos(wk * t)
        return value, rate, acceleration


@dataclass(frozen=True)
class TaskReference:
    """A vector signal, one :class:`CompositeSinusoid` per task coordinate."""

    coordinates: tuple[CompositeSinusoid, ...]

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """x(t), xd(t), xdd(t)."""
        values = np.array([c.evaluate(t) for c in self.coordinates])
        return values[:, 0].copy(), values[:, 1].copy(), values[:, 2].copy()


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


@dataclass
class LeaderReference:
    """q_db(t), qd_db(t), qdd_db(t) for the leader from the object's desired pose.

    The object's frame follows ``object_path``; the leader's tool (welded to the grasp) is
    placed accordingly. IK is warm-started from the previous call.
    """

    system: TwoArmSystem
    object_path: TaskReference
    q_guess: np.ndarray
    _tool_in_object: pin.SE3 = field(init=False)

    def __post_init__(self) -> None:
        leader = self.system.leader
        pin.forwardKinematics(leader.model, leader.data, pin.neutral(leader.model))
        pin.updateFramePlacements(leader.model, leader.data)
        world_object = leader.data.oMf[self.system.object_frame_id]
        world_tool = leader.data.oMf[leader.tool_frame_id]
        self._tool_in_object = world_object.actInv(world_tool)
        self.q_guess = np.array(self.q_guess, dtype=float)

    def object_to_tool(
        self, x: np.ndarray, xd: np.ndarray, xdd: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Tool pose, rate and acceleration (task coordinates) for an object motion.

        Planar rigid-body kinematics: p_t = p_o + R(phi) r, so
        pd_t = pd_o + phid S r_w and pdd_t = pdd_o + phidd S r_w - phid^2 r_w, S = rot(90 deg).
        """
        offset = self._tool_in_object.translation[:2]
        angle = np.arctan2(self._tool_in_object.rotation[1, 0], self._tool_in_object.rotation[0, 0])
        c, s = np.cos(x[2]), np.sin(x[2])
        r = np.array([c * offset[0] - s * offset[1], s * offset[0] + c * offset[1]])
        perp = np.array([-r[1], r[0]])
        pose = np.array([x[0] + r[0], x[1] + r[1], x[2] + angle])
        rate = np.array([xd[0] + xd[2] * perp[0], xd[1] + xd[2] * perp[1], xd[2]])
        acc = np.array(
            [
                xdd[0] + xdd[2] * perp[0] - xd[2] ** 2 * r[0],
                xdd[1] + xdd[2] * perp[1] - xd[2] ** 2 * r[1],
                xdd[2],
            ]
        )
        return pose, rate, acc

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_db, qd_db, qdd_db at time ``t``."""
        x, xd, xdd = self.object_path.evaluate(t)
        pose, rate, acc = self.object_to_tool(x, xd, xdd)
        tool = self.system.leader.tool_frame_id
        q = solve_ik(
            self.system, "leader", tool, pose, self.q_guess, what=f"leader at t = {t:.3f} s"
        )
        self.q_guess = q
        qd, qdd = joint_rates(
            self.system, "leader", tool, q, rate, acc, what=f"leader at t = {t:.3f} s"
        )
        return q, qd, qdd
