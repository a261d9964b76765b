"""Before a run: is the desired motion feasible for both arms?

The leader's joint reference q_db(t) and the follower's pose along the contact point
(the tool at the desired deflection F_da / K_pp from the contact, solved by IK from the
previous sample) are sampled over the whole run. Each sample must be reachable, within
the joint limits of the URDF, and away from singularities: Yoshikawa's manipulability
w = sqrt(det(J J^T)) of the tool's task Jacobian (the product of its singular values)
must stay above a minimum. The first failure is a one-line error naming the arm and the
time; otherwise :class:`PathReport` says how close the path came.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from .errors import GainError, JointLimitError, ReachabilityError, SingularityError
from .kinematics import solve_ik, solve_within_limits
from .model import Arm, TwoArmSystem, manipulabilities
from .reference import TaskReference

#: Default minimum manipulability [m^k rad^l, by task]; scenarios set ``path_check``.
MIN_MANIPULABILITY = 1e-4


@dataclass(frozen=True)
class PathReport:
    """How close the desired motion comes to singularities and joint limits."""

    samples: int
    spacing_s: float
    min_manipulability: dict[str, float]
    min_manipulability_time_s: dict[str, float]
    min_joint_margin_rad: dict[str, float]  # smallest distance to a position limit

    def as_dict(self) -> dict[str, Any]:
        """The report as plain JSON-ready data."""
        return asdict(self)


def check_joint_limits(arm: Arm, q: np.ndarray, where: str, hint: str = "") -> float:
    """Smallest distance of ``q`` to the arm's position limits [rad or m]; raise if outside
    (the message ends with ``hint``)."""
    model = arm.model
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    margins = np.minimum(q - lower, upper - q)
    worst = int(np.argmin(margins))
    if margins[worst] < 0:
        joint = next(j for j in range(1, model.njoints) if model.joints[j].idx_q == worst)
        raise JointLimitError(
            f"{where}: joint '{model.names[joint]}' at {q[worst]:.4f} is outside its limits"
            f" [{lower[worst]:.4f}, {upper[worst]:.4f}]{hint}"
        )
    return float(margins[worst])


def check_path(
    system: TwoArmSystem,
    leader_reference: Callable[[float], np.ndarray],
    force_reference: TaskReference,
    stiffness: np.ndarray,
    q_follower: np.ndarray,
    duration: float,
    *,
    spacing: float = 0.01,
    min_manipulability: float = MIN_MANIPULABILITY,
) -> PathReport:
    """Sample the desired motion every ``spacing`` seconds; raise at the first problem.

    ``leader_reference(t)`` gives q_db(t) (a fresh reference, so that the run's own
    warm start is untouched); ``q_follower`` is the follower's start posture, the seed of
    its first IK. ``system`` is only used for kinematics.

    The postures are solved one sample after the other (each IK starts from the last);
    their joint limits and manipulability are then checked a chunk of samples at a time,
    in the same order, so that the first problem raised is the one met first in time.
    """
    if not spacing > 0:
        raise GainError(f"path_check.spacing must be > 0 s, got {spacing!r}")
    if not min_manipulability >= 0:
        raise GainError(f"path_check.min_manipulability must be >= 0, got {min_manipulability!r}")
    count = max(1, math.ceil(duration / spacing - 1e-9))
    times = np.linspace(0.0, duration, count + 1).tolist()
    report = _Lowest()
    q_a = np.array(q_follower, dtype=float)
    for first in range(0, len(times), _CHUNK):
        chunk = times[first : first + _CHUNK]
        postures, failure = _solve_postures(
            system, leader_reference, force_reference, stiffness, q_a, chunk
        )
        _check_postures(system, chunk, postures, min_manipulability, report)
        if failure is not None:
            raise failure
        q_a = postures["follower"][0][-1]
    return PathReport(len(times), float(spacing), report.value, report.time, report.margin)


#: Samples whose postures are held at once before they are checked (bounds the memory).
_CHUNK = 64
_ROLES = ("leader", "follower")


@dataclass
class _Lowest:
    """The path report's minima so far: manipulability (and when), joint-limit margin."""

    value: dict[str, float] = field(default_factory=lambda: dict.fromkeys(_ROLES, math.inf))
    time: dict[str, float] = field(default_factory=lambda: dict.fromkeys(_ROLES, 0.0))
    margin: dict[str, float] = field(default_factory=lambda: dict.fromkeys(_ROLES, math.inf))


def _solve_postures(system, leader_reference, force_reference, stiffness, q_a, times):
    """Both arms' postures and task Jacobians at ``times``, in order, from the follower's
    posture ``q_a`` before them: ({role: ([q], [J])}, the error that stopped it or None)."""
    task, leader = system.task, system.leader
    postures: dict[str, tuple[list, list]] = {role: ([], []) for role in _ROLES}
    try:
        for t in times:
            try:
                q_b = leader_reference(t)
            except ReachabilityError as error:  # the leader's reference names arm and time
                raise type(error)(f"{error} (path check)") from None
            contact, _, _ = system.contact_kinematics(q_b, np.zeros(leader.nv))
            target = task.displaced(contact, force_reference.evaluate(t)[0] / stiffness)
            q_a = _follower_pose(system, target, q_a, f"follower at t = {t:.3f} s (path check)")
            for role, q in (("leader", q_b), ("follower", q_a)):
                arm = system.arm(role)
                pin.computeJointJacobians(arm.model, arm.data, q)
                postures[role][0].append(q.copy())
                postures[role][1].append(task.jacobian(arm.model, arm.data, arm.tool_frame_id))
    except Exception as error:  # raised once the samples before it are checked
        return postures, error
    return postures, None


def _check_postures(system, times, postures, min_manipulability: float, report: _Lowest):
    """Joint limits and manipulability at the postures solved (the first ones of
    ``times``); raise at the first problem in time (per sample: the leader's limits, its
    manipulability, the follower's limits, its manipulability); else update ``report``."""
    checks, values = [], {}
    for role in _ROLES:
        arm, (qs, jacobians) = system.arm(role), postures[role]
        if not qs:
            return
        q = np.array(qs)
        margins = np.minimum(q - arm.model.lowerPositionLimit, arm.model.upperPositionLimit - q)
        margin = margins.min(axis=1)
        values[role] = manipulabilities(np.array(jacobians))
        checks += [margin < 0, values[role] < min_manipulability]
        report.margin[role] = min(report.margin[role], float(margin.min()))
        lowest = int(np.argmin(values[role]))
        if values[role][lowest] < report.value[role]:
            report.value[role] = float(values[role][lowest])
            report.time[role] = times[lowest]
    bad = np.array(checks).T  # one row per sample, the checks in the order above
    if bad.any():
        sample, check = divmod(int(np.argmax(bad)), len(checks))
        role, t = _ROLES[check // 2], times[sample]
        where = f"{role} at t = {t:.3f} s (path check)"
        if check % 2 == 0:
            hint = (
                " (the desired motion takes it there: change the path, the bases or the"
                " grasp, or use an arm with wider limits)"
            )
            check_joint_limits(system.arm(role), postures[role][0][sample], where, hint)
        w = float(values[role][sample])
        raise SingularityError(
            f"{where}: manipulability {w:.3g} is below the minimum"
            f" {min_manipulability:.3g}; the desired motion passes near a singular pose"
            " (change the path, or set path_check.min_manipulability)"
        )


def _follower_pose(system: TwoArmSystem, target, q_previous: np.ndarray, what: str) -> np.ndarray:
    """The follower's IK from the previous sample; in space one within the joint limits
    (:func:`~coopctrl.kinematics.solve_within_limits`, the previous sample its first seed)."""
    follower = system.follower
    if not system.task.nonlinear_rate:
        return solve_ik(system, "follower", follower.tool_frame_id, target, q_previous, what=what)
    return solve_within_limits(
        follower, follower.tool_frame_id, target, [q_previous], what=what, random_seeds=0
    ).q
