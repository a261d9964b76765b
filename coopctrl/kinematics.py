"""Inverse kinematics on Pinocchio: joint positions for task-space poses, and rates.

Used to turn the object's desired motion into q_db, qd_db, qdd_db of the leader (section
6) and to place the follower's tool on the contact point. Velocity and acceleration are
mapped exactly through the task Jacobian: qd = J^-1 xd, qdd = J^-1 (xdd - Jdot qd).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .errors import ReachabilityError
from .model import TwoArmSystem, invert_jacobian


def _pose_error(system: TwoArmSystem, placement: pin.SE3, target: np.ndarray) -> np.ndarray:
    error = system.task.pose(placement) - target
    # The last task coordinate of the planar space is an angle: wrap it.
    error[-1] = (error[-1] + np.pi) % (2 * np.pi) - np.pi
    return error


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
    q = np.array(q0, dtype=float)
    for _ in range(max_iterations):
        pin.computeJointJacobians(arm.model, arm.data, q)
        pin.updateFramePlacement(arm.model, arm.data, frame)
        error = _pose_error(system, arm.data.oMf[frame], target)
        if np.linalg.norm(error) < tolerance:
            return q
        J = system.task.jacobian(arm.model, arm.data, frame)
        damping = 1e-10 + 1e-3 * min(1.0, float(error @ error))
        step = np.linalg.solve(J.T @ J + damping * np.eye(arm.nv), J.T @ error)
        q = q - step
    raise ReachabilityError(
        f"{what or role}: inverse kinematics did not reach pose {np.round(target, 6).tolist()}"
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
    J_inv = invert_jacobian(J, what or role)
    qd = J_inv @ xd
    _, _, Jdot = system.frame_kinematics(role, frame, q, qd)
    qdd = J_inv @ (xdd - Jdot @ qd)
    return qd, qdd
