"""The inverse kinematics' damped Newton iterations in Python: the oracle the core's
(core/reference.hpp ``newton_ik``, which coopctrl.kinematics calls) is held to.

As coopctrl.kinematics computed them before the core took them over:

    e = pose(q) - target (the planar angle wrapped to [-pi, pi)), or
    e = [p - p_t; log3(R R_t^T)] in space,
    q_F -= (J_F^T J_F + (1e-10 + 1e-3 min(1, |e|^2)) 1)^-1 J_F^T e,
           (= J_F^T (J_F J_F^T + lambda 1)^-1 e, computed so when J_F is wide)

on the free joints F, each iterate clamped into the limits when asked; until |e| < the
tolerance. Returns (solved, q, e): at the solution, or at the last iterate after
``max_iterations`` (e there is the error of the iterate before it).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def pose_error(placement: pin.SE3, target, spatial: bool) -> np.ndarray:
    if spatial:
        return np.concatenate(
            [
                placement.translation - target.translation,
                pin.log3(placement.rotation.dot(target.rotation.T)),
            ]
        )
    R = placement.rotation
    pose = np.array(
        [placement.translation[0], placement.translation[1], math.atan2(R[1, 0], R[0, 0])]
    )
    error = pose - np.asarray(target, dtype=float)
    error[-1] = (error[-1] + math.pi) % (2 * math.pi) - math.pi
    return error


def newton_ik(arm, frame, target, q, *, spatial, free=None, clamped=False, tolerance=1e-12,
              max_iterations=100):  # fmt: skip
    """The iterations from ``q``: (solved, q, error) (the module docstring)."""
    model, data = arm.model, arm.data
    rows = slice(None) if spatial else [0, 1, 5]
    columns = np.arange(model.nv) if free is None else np.asarray(free, dtype=np.intp)
    q = np.array(q, dtype=float)
    error = np.full(6 if spatial else 3, np.inf)
    for _ in range(max_iterations):
        pin.computeJointJacobians(model, data, q)
        placement = pin.updateFramePlacement(model, data, frame)
        J = pin.getFrameJacobian(model, data, frame, _LWA)[rows]
        error = pose_error(placement, target, spatial)
        squared = error.dot(error)
        if math.sqrt(squared) < tolerance:
            return True, q, error
        Jf = J[:, columns]
        damping = 1e-10 + 1e-3 * min(1.0, float(squared))
        if Jf.shape[0] < Jf.shape[1]:  # wide: the same step, in J's row space
            step = Jf.T @ np.linalg.solve(Jf @ Jf.T + damping * np.eye(len(Jf)), error)
        else:
            step = np.linalg.solve(Jf.T @ Jf + damping * np.eye(len(columns)), Jf.T @ error)
        q = q.copy()
        q[columns] -= step
        if clamped:
            np.clip(q, model.lowerPositionLimit, model.upperPositionLimit, out=q)
    return False, q, error
