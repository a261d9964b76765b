"""Inverse kinematics on Pinocchio: joint positions for task-space poses, and rates.

Used to turn the object's desired motion into q_db, qd_db, qdd_db of the leader (section
6) and to place the follower's tool on the contact point. Velocity and acceleration are
mapped exactly through the task Jacobian: qd = J^-1 xd, qdd = J^-1 (xdd - Jdot qd).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from . import _linalg
from .errors import ReachabilityError
from .model import Arm, TwoArmSystem, invert_jacobian
from .taskspace import TaskSpace

_TWO_PI = 2 * math.pi


class FrameState(NamedTuple):
    """A frame's task pose and task Jacobian at joint positions ``q``."""

    q: np.ndarray
    pose: np.ndarray
    jacobian: np.ndarray
    #: pose - target (wrapped) when the state is an IK solution (:func:`newton_ik`).
    error: np.ndarray | None = None


def solve_ik(
    system: TwoArmSystem,
    role: str,
    frame: int,
    target: np.ndarray,
    q0: np.ndarray,
    *,
    tolerance: float = 1e-12,
    max_iterations: int = 100,
    what: str = "",
) -> np.ndarray:
    """Joint positions that put ``frame`` of arm ``role`` at task pose ``target``.

    Damped Newton iterations from ``q0``; raises :class:`ReachabilityError` if they fail.
    """
    arm = system.arm(role)
    return newton_ik(
        arm,
        system.task,
        frame,
        target,
        np.array(q0, dtype=float),
        tolerance=tolerance,
        max_iterations=max_iterations,
        what=lambda: what or role,
    ).q


def newton_ik(
    arm: Arm,
    task: TaskSpace,
    frame: int,
    target: np.ndarray,
    q: np.ndarray,
    *,
    start: FrameState | None = None,
    jacobian: bool = False,
    tolerance: float = 1e-12,
    max_iterations: int = 100,
    what: Callable[[], str],
) -> FrameState:
    """The iterations of :func:`solve_ik` from ``q``, returning the pose found.

    ``start``, the frame state at ``q`` if the caller knows it (the previous solution of a
    path), saves the first kinematics pass. With ``jacobian`` the returned state carries
    the Jacobian at the solution (for :func:`frame_rates`), else ``None``; it always
    carries the residual ``error`` (below ``tolerance`` in norm).
    """
    model, data = arm.model, arm.data
    goal = (target if isinstance(target, np.ndarray) else np.asarray(target, dtype=float)).tolist()
    pose, J = (start.pose, start.jacobian) if start is not None else (None, None)
    for _ in range(max_iterations):
        if pose is None:
            pin.computeJointJacobians(model, data, q)
            pose, J = task.pose(pin.updateFramePlacement(model, data, frame)), None
        offsets = [value - aim for value, aim in zip(pose.tolist(), goal, strict=True)]
        # The last task coordinate of the planar space is an angle: wrap it.
        offsets[-1] = (offsets[-1] + math.pi) % _TWO_PI - math.pi
        error = np.array(offsets)
        squared = error.dot(error)
        if math.sqrt(squared) < tolerance:
            if jacobian and J is None:
                J = task.jacobian(model, data, frame)
            return FrameState(q, pose, J, error)
        if J is None:
            J = task.jacobian(model, data, frame)
        damping = 1e-10 + 1e-3 * min(1.0, float(squared))
        normal = J.T.dot(J) + damping * _linalg.identity(arm.nv)
        q = q - _linalg.solve(normal, J.T.dot(error))
        pose = None
    raise ReachabilityError(
        f"{what()}: inverse kinematics did not reach pose {np.round(target, 6).tolist()}"
        f" (residual {np.linalg.norm(error):.3g} after {max_iterations} iterations)"
    )


def joint_rates(
    system: TwoArmSystem,
    role: str,
    frame: int,
    q: np.ndarray,
    xd: np.ndarray,
    xdd: np.ndarray,
    what: str = "",
) -> tuple[np.ndarray, np.ndarray]:
    """qd = J^-1 xd and qdd = J^-1 (xdd - Jdot qd) for a frame of arm ``role`` at ``q``."""
    arm = system.arm(role)
    pin.computeJointJacobians(arm.model, arm.data, q)
    J = system.task.jacobian(arm.model, arm.data, frame)
    return frame_rates(arm, system.task, frame, q, J, xd, xdd, what or role)


def frame_rates(
    arm: Arm,
    task: TaskSpace,
    frame: int,
    q: np.ndarray,
    J: np.ndarray,
    xd: np.ndarray,
    xdd: np.ndarray,
    what: str,
    *,
    inverse: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`joint_rates` for a known task Jacobian ``J`` of ``frame`` at ``q``.

    ``inverse``, J^-1 from :func:`~coopctrl.model.invert_jacobian` if the caller has it.
    """
    J_inv = invert_jacobian(J, what) if inverse is None else inverse
    qd = J_inv.dot(xd)
    pin.computeJointJacobiansTimeVariation(arm.model, arm.data, q, qd)
    J_dot = task.jacobian_dot(arm.model, arm.data, frame)
    return qd, J_inv.dot(xdd - J_dot.dot(qd))
