"""Inverse kinematics on Pinocchio: joint positions for task-space poses, and rates.

Used to turn the object's desired motion into q_db, qd_db, qdd_db of the leader (section
6) and to place the follower's tool on the contact point. Velocity and acceleration are
mapped exactly through the task Jacobian: qd = J^-1 xd, qdd = J^-1 (xdd - Jdot qd).

The Newton iterations themselves are the core's (core/reference.hpp ``newton_ik``, which
the leader's reference in a run iterates too), on the core's twin of the arm
(:class:`~coopctrl.twins.ArmTwin`); their Python statement is the oracle
(tests/oracle_kinematics.py).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from . import twins
from .errors import (
    CoopCtrlError,
    DimensionError,
    GainError,
    ModelError,
    ReachabilityError,
    StateError,
    require_positive,
)
from .model import Arm, TwoArmSystem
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
    ``target`` is task coordinates in the plane and an SE3 placement in space (see
    :meth:`~coopctrl.taskspace.TaskSpace.displaced`).
    """
    arm, task = system.arm(role), system.task
    # In space the target is a placement and the error the SO(3) log (newton_ik_spatial).
    solve = newton_ik_spatial if task.nonlinear_rate else functools.partial(newton_ik, task=task)
    return solve(
        arm,
        frame=frame,
        target=target,
        q=np.array(q0, dtype=float),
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
    jacobian: bool = False,
    tolerance: float = 1e-12,
    max_iterations: int = 100,
    what: Callable[[], str] | str = "inverse kinematics",
) -> FrameState:
    """The iterations of :func:`solve_ik` from ``q`` for a planar ``task``, returning the
    pose found: the core's damped Newton iterations on e = pose - target, the angle
    wrapped to [-pi, pi).

    With ``jacobian`` the returned state carries the Jacobian at the solution (for
    the joint rates), else ``None``; it always carries the residual ``error`` (below
    ``tolerance`` in norm).
    """
    if task.nonlinear_rate or task.dim != 3:
        raise CoopCtrlError(
            f"newton_ik solves the planar task (x, y, phi); a {task.dim}-D task's placements"
            " are solved by newton_ik_spatial"
        )
    goal, start = np.asarray(target, dtype=float), q
    solved, q, _, pose, J, error = _iterate(
        arm, frame, False, goal, _NO_PLACEMENT, q, None, tolerance, max_iterations, None
    )
    if not solved:
        raise _unreached(
            what,
            start,
            goal,
            f"{_named(what)}: inverse kinematics did not reach pose {np.round(goal, 6).tolist()}"
            f" (residual {np.linalg.norm(error):.3g} after {max_iterations} iterations)",
        )
    return FrameState(q, pose, J if jacobian else None, error)


_NO_PLACEMENT = np.eye(4)


def _iterate(arm: Arm, frame, spatial, goal, target, q, free, tolerance, max_iterations, limits):
    """The core's newton_ik on ``arm``'s twin: (solved, q, placement, pose, J, error),
    after the arguments are checked (typed errors naming the value)."""
    q = _checked_ik_arguments(arm, frame, q)
    require_positive("tolerance", tolerance, owner="inverse kinematics")
    whole = isinstance(max_iterations, (int, np.integer)) and not isinstance(max_iterations, bool)
    if not whole or not 1 <= max_iterations <= MAX_ITERATIONS:
        raise GainError(
            f"inverse kinematics: max_iterations must be a whole number from 1 to"
            f" {MAX_ITERATIONS}, got {max_iterations!r}"
        )
    free = None if free is None else _free_joints(arm, free)
    lower, upper = limits if limits is not None else (None, None)
    return twins.require_core().newton_ik(
        twins.ArmTwin.of(arm),
        frame,
        spatial,
        goal,
        target,
        q,
        free,
        tolerance,
        max_iterations,
        lower,
        upper,
    )


#: The most Newton iterations one solve may be asked for.
MAX_ITERATIONS = 1_000_000


def _free_joints(arm: Arm, free) -> list[int]:
    """``free`` as distinct joint indices of ``arm``, at least one, or DimensionError."""
    joints = np.asarray(free)
    valid = joints.ndim == 1 and joints.size > 0 and np.issubdtype(joints.dtype, np.integer)
    if valid:
        joints = joints.tolist()
        valid = len(set(joints)) == len(joints) and all(0 <= j < arm.nv for j in joints)
    if not valid:
        raise DimensionError(
            f"inverse kinematics of {arm.name}: free joints {np.asarray(free).tolist()} must be"
            f" distinct indices from 0 to {arm.nv - 1}, at least one"
        )
    return joints


def _named(what: Callable[[], str] | str) -> str:
    """The caller's name of the solve: ``what`` itself, or what it returns."""
    return what if isinstance(what, str) else what()


def _checked_ik_arguments(arm: Arm, frame, q) -> np.ndarray:
    """q as nq numbers and ``frame`` one of the model's (a NaN is found by the iterations:
    :func:`_unreached`)."""
    q = np.asarray(q, dtype=float)
    if q.shape != (arm.model.nq,):
        raise DimensionError(
            f"inverse kinematics of {arm.name}: q has shape {q.shape}; expected"
            f" {arm.model.nq} joint positions"
        )
    if isinstance(frame, bool) or not isinstance(frame, (int, np.integer)):
        raise ModelError(f"inverse kinematics of {arm.name}: frame {frame!r} is no index")
    if not 0 <= frame < arm.model.nframes:
        raise ModelError(
            f"inverse kinematics of {arm.name}: frame {frame} is not one of the model's"
            f" {arm.model.nframes}"
        )
    return q


def _unreached(what, q0, target, message: str) -> CoopCtrlError:
    """The error of iterations that did not converge: StateError when the start or the
    target is not finite (checked only then), else ReachabilityError(message)."""
    target = np.asarray(target, dtype=float)
    if np.all(np.isfinite(q0)) and np.all(np.isfinite(target)):
        return ReachabilityError(message)
    return StateError(
        f"{_named(what)}: inverse kinematics from q {np.round(q0, 6).tolist()} to"
        f" {np.round(target, 6).tolist()}: the start and the target must be finite"
    )


class SpatialFrameState(NamedTuple):
    """A frame's placement and 6-D Jacobian (LOCAL_WORLD_ALIGNED) at joint positions ``q``."""

    q: np.ndarray
    placement: pin.SE3
    jacobian: np.ndarray


def pose_error(placement: pin.SE3, target: pin.SE3) -> np.ndarray:
    """[p - p_t; log3(R R_t^T)]: the 6-D error whose rate is the world twist [v; omega]."""
    return np.concatenate(
        [
            placement.translation - target.translation,
            pin.log3(placement.rotation.dot(target.rotation.T)),
        ]
    )


def newton_ik_spatial(
    arm: Arm,
    frame: int,
    target: pin.SE3,
    q: np.ndarray,
    *,
    free: np.ndarray | None = None,
    tolerance: float = 1e-12,
    max_iterations: int = 100,
    what: Callable[[], str] | str = "inverse kinematics",
    clamped: bool = False,
) -> SpatialFrameState:
    """Damped Newton iterations (the core's) that put ``frame`` at the placement ``target``.

    The error is :func:`pose_error` (the SO(3) log, no angle wrapping). Only the joints
    in ``free`` move (all by default): a redundant arm with some joints held is solved as
    the square arm of its free joints. With ``clamped`` each iterate is projected onto the
    joint limits, so a solution found lies within them. Returns the frame state there.
    """
    model = arm.model
    limits = (model.lowerPositionLimit, model.upperPositionLimit) if clamped else None
    start = q
    solved, q, placement, _, J, error = _iterate(
        arm, frame, True, None, target.homogeneous, q, free, tolerance, max_iterations, limits
    )
    if not solved:
        raise _unreached(
            what,
            start,
            target.homogeneous,
            f"{_named(what)}: inverse kinematics did not reach the placement p ="
            f" {np.round(target.translation, 4).tolist()}, R ="
            f" {np.round(target.rotation, 3).tolist()}"
            f" (residual {np.linalg.norm(error):.3g} after {max_iterations} iterations);"
            f" {reach_hint(arm, frame, target.translation)}",
        )
    return SpatialFrameState(q, pin.SE3(placement), J)


def reach_hint(arm: Arm, frame: int, point: np.ndarray) -> str:
    """How far ``point`` is from the arm's first joint, against the arm's length.

    The length is the sum of the distances between successive joint origins and from the
    last to ``frame``, an upper bound of the reach: a point beyond it cannot be reached.
    """
    model = arm.model
    placements = [model.jointPlacements[j].translation for j in range(2, model.njoints)]
    length = sum(float(np.linalg.norm(p)) for p in placements)
    length += float(np.linalg.norm(model.frames[frame].placement.translation))
    pin.forwardKinematics(model, arm.data, pin.neutral(model))
    base = arm.data.oMi[1].translation
    distance = float(np.linalg.norm(np.asarray(point) - base))
    verdict = "out of reach" if distance > length else "within its length: check the orientation"
    return (
        f"the point is {distance:.3g} m from the arm's first joint, whose links add up to"
        f" {length:.3g} m ({verdict}, or move the base or the path)"
    )


#: Random configurations within the limits tried after the given seeds (fixed RNG seed).
RANDOM_SEEDS = 24
_ROLLS = np.deg2rad(np.arange(15, 181, 15))  # [rad] tool rolls tried when no seed reaches


class StartPose(NamedTuple):
    """A start pose found by :func:`solve_within_limits`, and which seed led to it."""

    q: np.ndarray
    seed: int  # index into the seeds given, or len(seeds) + k for the k-th random one


def wrapped_into_limits(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """``q`` with each revolute joint outside its limits turned by whole turns into them."""
    q = np.array(q, dtype=float)
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    for joint in model.joints[1:]:
        if joint.nq != 1 or not joint.shortname().startswith("JointModelR"):
            continue
        i = joint.idx_q
        if lower[i] <= q[i] <= upper[i]:
            continue
        turns = math.ceil((lower[i] - q[i]) / _TWO_PI - 1e-12)
        if q[i] + turns * _TWO_PI <= upper[i]:
            q[i] += turns * _TWO_PI
    return q


def within_limits(model: pin.Model, q: np.ndarray) -> bool:
    """Whether every coordinate of ``q`` lies within the model's position limits."""
    return bool(np.all(q >= model.lowerPositionLimit) and np.all(q <= model.upperPositionLimit))


def solve_within_limits(
    arm: Arm,
    frame: int,
    target: pin.SE3,
    seeds: list[np.ndarray],
    *,
    free: np.ndarray | None = None,
    what: str,
    random_seeds: int = RANDOM_SEEDS,
) -> StartPose:
    """A joint configuration within the limits that puts ``frame`` at ``target``.

    Newton iterations (:func:`newton_ik_spatial`) from each of ``seeds`` in turn (plain,
    then projected onto the limits at each step), then from ``random_seeds``
    configurations drawn within the limits (projected); a solution is wrapped into the
    limits by whole turns (:func:`wrapped_into_limits`). The first valid solution of a
    seed is taken, else the random seeds' solution farthest from the limits (largest
    smallest joint margin).
    :class:`ReachabilityError` when none is valid, saying which roll of the tool about
    its axes would reach the pose.
    """
    model = arm.model
    candidates = []
    for index, seed in enumerate(seeds):
        q = _solved(arm, frame, target, seed, free, clamped=False)
        q = q if q is not None else _solved(arm, frame, target, seed, free, clamped=True)
        if q is not None:
            return StartPose(q, index)
    rng = np.random.default_rng(0)
    low, high = _finite(model.lowerPositionLimit), _finite(model.upperPositionLimit)
    for k in range(random_seeds):
        q = _solved(arm, frame, target, rng.uniform(low, high), free, clamped=True)
        if q is not None:
            candidates.append(StartPose(q, len(seeds) + k))
    if candidates:
        return max(candidates, key=lambda pose: _margin(model, pose.q))
    roll = _reaching_roll(arm, frame, target, seeds, free)
    if roll is None:
        hint = reach_hint(arm, frame, target.translation)
    else:
        axis = "xyz"[int(np.argmax(np.abs(roll)))]
        hint = f"the tool rolled by {math.degrees(np.abs(roll).max()):.0f} deg about its {axis}"
        hint += " axis reaches it"
    raise ReachabilityError(
        f"{what}: no joint configuration within the limits reaches the placement p ="
        f" {np.round(target.translation, 4).tolist()} from {len(seeds)} seed(s) and"
        f" {random_seeds} random ones; {hint}",
        value=np.round(target.translation, 4).tolist(),
        roll=roll,
    )


def _margin(model: pin.Model, q: np.ndarray) -> float:
    """The smallest distance of ``q`` to a position limit [rad or m]."""
    return float(np.min(np.minimum(q - model.lowerPositionLimit, model.upperPositionLimit - q)))


def _finite(limits: np.ndarray) -> np.ndarray:
    return np.clip(limits, -math.pi, math.pi)


def _solved(
    arm: Arm, frame: int, target: pin.SE3, seed, free, *, clamped: bool = True
) -> np.ndarray | None:
    """The IK solution from ``seed`` wrapped into the limits, or None."""
    try:
        state = newton_ik_spatial(
            arm, frame, target, seed, free=free, what=lambda: "", clamped=clamped
        )
    except ReachabilityError:
        return None
    q = wrapped_into_limits(arm.model, state.q)
    return q if within_limits(arm.model, q) else None


def _reaching_roll(arm: Arm, frame: int, target: pin.SE3, seeds, free) -> np.ndarray | None:
    """The smallest tool roll (a rotation vector in the tool frame, about x, y or z) with
    which ``target`` is reached within the limits from one of ``seeds``, or None."""
    for angle in _ROLLS:
        for axis in range(3):
            for sign in (1.0, -1.0):
                turn = np.zeros(3)
                turn[axis] = sign * angle
                rolled = pin.SE3(target.rotation @ pin.exp3(turn), target.translation)
                if any(_solved(arm, frame, rolled, seed, free) is not None for seed in seeds):
                    return turn
    return None
