"""The leader's joint reference in Python: the oracle the core's (core/reference.cpp
``LeaderReference``, which coopctrl.reference's classes run) is held to.

As coopctrl.reference computed it before the core took it over. The object's desired
motion gives the tool's, the tool being welded to the object:

    plane:  p_t = p_o + R(phi) r,  pd_t = pd_o + phid S r_w,
            pdd_t = pdd_o + phidd S r_w - phid^2 r_w   (S = rot(90 deg), r_w = R(phi) r)
    space:  R = Rz(y) Ry(p) Rx(r), omega = y' e_z + p' a_y + r' a_x and its rate
            (:func:`rpy_motion`); v_t = v + omega x r, a_t = a + alpha x r + omega x (omega x r)

then damped Newton IK (coopctrl.kinematics, the core's iterations, which
oracle_kinematics.py checks) puts the tool there, and qd = J_F^-1 xd,
qdd = J_F^-1 (xdd - Jdot qd) on the free joints F (a redundant leader holds the others).
A planar reference starts its IK, after four calls on an even time grid, from q predicted
by the four-point Stormer formula. :func:`evaluate` runs the oracle on a package
reference's state and leaves the package reference where the oracle ended.
"""

from __future__ import annotations

import math
import weakref

import numpy as np
import pinocchio as pin
from oracle_linalg import cross, invert_jacobian

from coopctrl.kinematics import newton_ik, newton_ik_spatial
from coopctrl.model import TwoArmSystem
from coopctrl.reference import (
    LeaderReference,
    SampleTable,
    SpatialLeaderReference,
    TaskReference,
    tool_in_object,
)

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: Weights of qdd at t1, t1 - h, t1 - 2h, t1 - 3h in q(t1 + h) - q1 - h qd1, over h^2.
_STORMER = (323 / 360, -11 / 15, 53 / 120, -19 / 180)
#: How even (relative to the step) the last times must be for the prediction.
_EVEN_GRID = 1e-9


def rpy_motion(rpy, rpy_rate, rpy_acc):
    """Rotation, world angular velocity and angular acceleration of R = Rz(y) Ry(p) Rx(r).

    With a_y = Rz(y) e_y and a_x = Rz(y) Ry(p) e_x, omega = y' e_z + p' a_y + r' a_x, and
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
        + cross(w_yaw, w_pitch)
        + cross(w_yaw + w_pitch, w_roll)
    )
    return pin.rpy.rpyToMatrix(roll, pitch, yaw), omega, alpha


def pose_motion(x, xd, xdd):
    """Placement, world twist [v; omega] and its rate from (position, rpy) coordinates."""
    rotation, omega, alpha = rpy_motion(x[3:], xd[3:], xdd[3:])
    return (
        pin.SE3(rotation, np.array(x[:3], dtype=float)),
        np.concatenate([xd[:3], omega]),
        np.concatenate([xdd[:3], alpha]),
    )


def rigid_point_motion(placement, twist, acceleration, offset):
    """Motion of a frame fixed at ``offset`` in a moving body (all twists in world axes):
    v' = v + omega x r, a' = a + alpha x r + omega x (omega x r), r = R offset.p."""
    r = placement.rotation.dot(offset.translation)
    omega, alpha = twist[3:], acceleration[3:]
    spin = cross(omega, r)
    return (
        placement * offset,
        np.concatenate([twist[:3] + spin, omega]),
        np.concatenate([acceleration[:3] + cross(alpha, r) + cross(omega, spin), alpha]),
    )


def planar_tool_motion(tool: pin.SE3, x, xd, xdd, functions=math):
    """The planar tool's pose, rate and acceleration for the object's (three floats each
    with ``math``, three arrays each with numpy)."""
    o0, o1 = tool.translation[:2].tolist()
    angle = float(np.arctan2(tool.rotation[1, 0], tool.rotation[0, 0]))
    (x0, x1, x2), (xd0, xd1, xd2), (xdd0, xdd1, xdd2) = x, xd, xdd
    c, s = functions.cos(x2), functions.sin(x2)
    r0, r1 = c * o0 - s * o1, s * o0 + c * o1  # r_w; S r_w = (-r1, r0)
    spin = xd2**2
    pose = [x0 + r0, x1 + r1, x2 + angle]
    rate = [xd0 + xd2 * -r1, xd1 + xd2 * r0, xd2]
    acc = [xdd0 + xdd2 * -r1 - spin * r0, xdd1 + xdd2 * r0 - spin * r1, xdd2]
    return pose, rate, acc


def joint_rates(system, role: str, frame: int, q, xd, xdd, what: str = ""):
    """qd = J^-1 xd and qdd = J^-1 (xdd - Jdot qd) for a frame of arm ``role`` at ``q``."""
    arm = system.arm(role)
    pin.computeJointJacobians(arm.model, arm.data, q)
    J = system.task.jacobian(arm.model, arm.data, frame)
    return frame_rates(arm, system.task, frame, q, J, xd, xdd, what or role)


def frame_rates(arm, task, frame: int, q, J, xd, xdd, what: str, *, inverse=None):
    """:func:`joint_rates` for a known task Jacobian ``J`` of ``frame`` at ``q`` (and
    J^-1 if the caller has it)."""
    J_inv = invert_jacobian(J, what) if inverse is None else inverse
    qd = J_inv.dot(xd)
    pin.computeJointJacobiansTimeVariation(arm.model, arm.data, q, qd)
    J_dot = task.jacobian_dot(arm.model, arm.data, frame)
    return qd, J_inv.dot(xdd - J_dot.dot(qd))


def spatial_frame_rates(arm, frame, q, J, twist, acceleration, what, free=None):
    """qd_F = J_F^-1 xd and qdd_F = J_F^-1 (xdd - Jdot qd), the held joints at rest."""
    columns = np.arange(arm.nv) if free is None else np.asarray(free, dtype=np.intp)
    J_inv = invert_jacobian(J[:, columns], what)
    qd = np.zeros(arm.nv)
    qd[columns] = J_inv.dot(twist)
    pin.computeJointJacobiansTimeVariation(arm.model, arm.data, q, qd)
    J_dot = pin.getFrameJacobianTimeVariation(arm.model, arm.data, frame, _LWA)
    qdd = np.zeros(arm.nv)
    qdd[columns] = J_inv.dot(acceleration - J_dot.dot(qd))
    return qd, qdd


class OraclePlanarReference:
    """q_db, qd_db, qdd_db of a planar leader (the tool's motion computed ahead on the
    caller's grid, as the Python loop did), with the Stormer start."""

    def __init__(self, system: TwoArmSystem, object_path: TaskReference, q_guess) -> None:
        self.system, self.object_path = system, object_path
        self.q_guess = np.array(q_guess, dtype=float)
        self.tool = tool_in_object(system)
        self.known = False  # q_guess is the last solution
        self.recent: list = []
        self.motions = SampleTable(self._tool_rows)

    def _tool_rows(self, times):
        x, xd, xdd = self.object_path.evaluate_many(times)
        motion = planar_tool_motion(self.tool, x.T, xd.T, xdd.T, np)
        return np.array(motion).transpose(2, 0, 1).copy()

    def evaluate(self, t: float):
        motion = self.motions.get(t, self.object_path)
        if motion is None:
            x, xd, xdd = self.object_path.evaluate(t)
            motion = [
                np.array(v)
                for v in planar_tool_motion(self.tool, x.tolist(), xd.tolist(), xdd.tolist())
            ]
        pose, rate, acc = motion
        leader, task = self.system.leader, self.system.task
        guess = self.q_guess
        if not self.known:
            self.recent.clear()
        else:
            predicted = self.predict(t)
            guess = guess if predicted is None else predicted
        what = f"leader at t = {t:.3f} s"
        solution = newton_ik(
            leader, task, leader.tool_frame_id, pose, guess, jacobian=True, what=what
        )
        q = self.q_guess = solution.q
        self.known = True
        J_inv = invert_jacobian(solution.jacobian, what)
        qd, qdd = frame_rates(
            leader, task, leader.tool_frame_id, q, solution.jacobian, rate, acc, what,
            inverse=J_inv,
        )  # fmt: skip
        # The next prediction starts from q refined by one Newton step of its residual.
        self.recent.append((t, q - J_inv.dot(solution.error), qd, qdd))
        if len(self.recent) > len(_STORMER):
            del self.recent[0]
        return q, qd, qdd

    def predict(self, t: float):
        """q(t1 + h) = q1 + h qd1 + h^2 (w1 qdd1 + ... + w4 qdd4) on an even grid, else None."""
        if len(self.recent) < len(_STORMER):
            return None
        (t4, _, _, qdd4), (t3, _, _, qdd3), (t2, _, _, qdd2), (t1, q1, qd1, qdd1) = self.recent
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


class OracleSpatialReference:
    """q_db, qd_db, qdd_db of a spatial leader, its held joints at rest."""

    def __init__(self, system, object_path, q_guess, free) -> None:
        self.system, self.object_path = system, object_path
        self.q_guess = np.array(q_guess, dtype=float)
        self.tool = tool_in_object(system)
        self.free = np.asarray(free, dtype=np.intp)

    def tool_motion(self, t: float):
        placement, twist, acceleration = pose_motion(*self.object_path.evaluate(t))
        return rigid_point_motion(placement, twist, acceleration, self.tool)

    def evaluate(self, t: float):
        target, twist, acceleration = self.tool_motion(t)
        leader = self.system.leader
        what = f"leader at t = {t:.3f} s"
        solution = newton_ik_spatial(
            leader, leader.tool_frame_id, target, self.q_guess, free=self.free, what=what
        )
        q = self.q_guess = solution.q
        qd, qdd = spatial_frame_rates(
            leader, leader.tool_frame_id, q, solution.jacobian, twist, acceleration, what,
            self.free,
        )  # fmt: skip
        return q, qd, qdd


#: The oracle of each package reference, by its id (an entry goes with its reference).
_ORACLES: dict[int, tuple[weakref.ref, object]] = {}


def oracle_of(reference: LeaderReference | SpatialLeaderReference, period: float | None = None):
    """The oracle reference that stands for ``reference`` (one per package reference)."""
    key = id(reference)
    kept = _ORACLES.get(key)
    if kept is None or kept[0]() is not reference:
        if isinstance(reference, SpatialLeaderReference):
            oracle = OracleSpatialReference(
                reference.system, reference.object_path, reference.q_guess, reference.free
            )
        else:
            oracle = OraclePlanarReference(
                reference.system, reference.object_path, reference.q_guess
            )
        kept = (weakref.ref(reference, lambda _, key=key: _ORACLES.pop(key, None)), oracle)
        _ORACLES[key] = kept
    oracle = kept[1]
    if period is not None and isinstance(oracle, OraclePlanarReference):
        oracle.motions.period = period
    return oracle


def evaluate(reference, t: float, period: float | None = None):
    """q_db, qd_db, qdd_db at ``t`` from the oracle, started where ``reference`` (a
    package reference) stands; ``reference`` is left where the oracle ends."""
    oracle = oracle_of(reference, period)
    if isinstance(oracle, OracleSpatialReference):
        oracle.q_guess = np.array(reference.q_guess, dtype=float)
        out = oracle.evaluate(t)
        reference.resume(oracle.q_guess, False, [])
        return out
    known, recent = reference.warm_start()
    oracle.q_guess = np.array(reference.q_guess, dtype=float)
    oracle.known = known
    oracle.recent = [(t_, q.copy(), qd.copy(), qdd.copy()) for t_, q, qd, qdd in recent]
    out = oracle.evaluate(t)
    reference.resume(oracle.q_guess, True, list(oracle.recent))
    return out
