"""The two-arm system of section 2: a leader carrying the object, and a follower.

The object is attached rigidly to the leader's tool, so Pinocchio's joint-space inertia
and nonlinear effects of the leader already contain it: they are H_b* and n_b* of eq 6.
The follower touches the object at a contact frame through the force sensor of eq 16.
Nothing of the arms' dynamics is written by hand; every quantity comes from Pinocchio.
"""

from __future__ import annotations

import copy
import hashlib
import math
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin

from . import twins
from .errors import (
    DimensionError,
    FrameNotFoundError,
    GainError,
    InertiaError,
    ModelError,
    PlacementError,
    SingularityError,
    StateError,
)
from .robots import RobotDescription, dual_arm, load_model, portable_spec, resolve
from .runio import write_text
from .taskspace import TaskSpace, task_space


@dataclass
class Body:
    """A rigid body (URDF link) of an arm: where it sits and what its inertia is.

    ``placement`` is the body frame in the frame of its parent joint; ``inertia`` is
    expressed in the body frame. Several bodies can share a joint (fixed links, the object).
    """

    name: str
    joint_id: int
    frame_id: int
    placement: pin.SE3
    inertia: pin.Inertia


@dataclass
class Arm:
    """A Pinocchio model of one arm (the leader's includes the object) and its bodies."""

    name: str
    model: pin.Model
    tool_frame_id: int
    bodies: dict[str, Body]
    data: pin.Data = field(init=False)
    #: Bumped by every change of the model's inertias or gravity (set_inertia,
    #: TwoArmSystem.set_gravity), so that copies of the model (the plant's
    #: :class:`CombinedArms`, the core's twins: :class:`coopctrl.twins.ArmTwin`) know when
    #: to refresh. Code that edits ``model`` in place (inertias, armature, gravity, joint
    #: placements) must bump it too.
    revision: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.data = self.model.createData()

    def __repr__(self) -> str:
        tool = self.model.frames[self.tool_frame_id].name
        return (
            f"Arm({self.name}: model '{self.model.name}', {self.nv} joints, tool '{tool}',"
            f" {len(self.bodies)} bodies)"
        )

    @property
    def nv(self) -> int:
        """Number of joints (velocity dimension)."""
        return self.model.nv

    def frame_id(self, name: str) -> int:
        """Index of frame ``name``, or :class:`FrameNotFoundError` listing the frames."""
        return frame_id(self.model, name, self.name)

    def set_inertia(self, body: str, inertia: pin.Inertia) -> None:
        """Give ``body`` a new inertia and rebuild the inertia of the joint that carries it."""
        self.bodies[body].inertia = inertia
        joint = self.bodies[body].joint_id
        total = pin.Inertia.Zero()
        for other in self.bodies.values():
            if other.joint_id == joint:
                total += other.placement.act(other.inertia)
        self.model.inertias[joint] = total
        self.revision += 1

    def copy(self) -> Arm:
        """An independent copy (own model, data and bodies)."""
        return Arm(
            self.name,
            self.model.copy(),
            self.tool_frame_id,
            {name: copy.deepcopy(body) for name, body in self.bodies.items()},
        )

    def mass_matrices(self, q: np.ndarray) -> np.ndarray:
        """The joint-space inertia H(q) at each row of ``q`` (N x nv), as N x nv x nv."""
        rows = np.asarray(q, dtype=float).reshape(-1, self.nv)
        return np.array([pin.crba(self.model, self.data, row) for row in rows])

    def check_state(self, q: np.ndarray, v: np.ndarray) -> None:
        """Raise :class:`StateError` unless q and v have size nv and are finite."""
        for label, vector in (("q", q), ("v", v)):
            if np.shape(vector) != (self.nv,):
                raise StateError(
                    f"{self.name}: {label} must have shape ({self.nv},), got {np.shape(vector)}"
                )
            if not np.all(np.isfinite(vector)):
                raise StateError(f"{self.name}: {label} contains NaN or inf: {vector}")


def frame_id(model: pin.Model, name: str, model_name: str, hint: str = "") -> int:
    """Index of frame ``name`` in ``model``; :class:`FrameNotFoundError` (its message with
    ``hint``) if it is missing."""
    if not model.existFrame(name):
        raise FrameNotFoundError(name, model_name, (frame.name for frame in model.frames), hint)
    return model.getFrameId(name)


def model_bodies(model: pin.Model) -> dict[str, Body]:
    """Split the joint inertias of a freshly parsed model back into its URDF links."""
    bodies: dict[str, Body] = {}
    fixed_on_joint: dict[int, list[Body]] = {}
    for index, frame in enumerate(model.frames):
        if frame.type != pin.FrameType.BODY:
            continue
        previous = model.frames[frame.parentFrame] if frame.parentFrame < index else None
        own_link = previous is not None and previous.type == pin.FrameType.JOINT
        body = Body(frame.name, frame.parentJoint, index, frame.placement, frame.inertia)
        if own_link:
            bodies[frame.name] = body
        elif frame.parentJoint > 0:
            fixed_on_joint.setdefault(frame.parentJoint, []).append(body)
            bodies[frame.name] = body
    for body in bodies.values():
        if body.joint_id == 0:
            continue
        previous = model.frames[model.frames[body.frame_id].parentFrame]
        if previous.type != pin.FrameType.JOINT:
            continue
        inertia = model.inertias[body.joint_id]
        for fixed in fixed_on_joint.get(body.joint_id, []):
            inertia = inertia - fixed.placement.act(fixed.inertia)
        body.inertia = body.placement.actInv(inertia)
    return {name: body for name, body in bodies.items() if body.joint_id > 0}


def _placed(model: pin.Model, base: pin.SE3, name: str) -> pin.Model:
    """``model`` with its root moved to ``base`` in the world."""
    placed = pin.appendModel(pin.Model(), model, 0, base)
    placed.name = name
    return placed


def as_se3(
    placement: pin.SE3 | np.ndarray | list[float] | None, what: str = "a placement"
) -> pin.SE3:
    """An SE3 from an SE3, a 4x4 matrix, a [x, y, z] or a [x, y, z, roll, pitch, yaw] list.

    A placement must be finite, rigid and right-handed: a 4x4 matrix (or an SE3) whose
    rotation is not orthonormal with determinant +1, or whose last row is not
    [0, 0, 0, 1], is refused with :class:`PlacementError` (a reflection is not a pose).
    """
    if placement is None:
        return pin.SE3.Identity()
    if isinstance(placement, pin.SE3):
        array = placement.homogeneous
    else:
        try:
            array = np.asarray(placement, dtype=float)
        except (TypeError, ValueError):
            raise PlacementError(
                f"{what} must be an SE3, a 4x4 matrix, [x, y, z] or [x, y, z, roll, pitch,"
                f" yaw] of numbers; got {placement!r}",
                value=placement,
            ) from None
    if not np.all(np.isfinite(array)):
        raise PlacementError(
            f"{what} must hold finite numbers, got {array.tolist()}", value=array.tolist()
        )
    if array.shape == (3,):
        return pin.SE3(np.eye(3), array)
    if array.shape == (6,):
        return pin.SE3(pin.rpy.rpyToMatrix(*array[3:]), array[:3])
    if array.shape != (4, 4):
        raise DimensionError(
            f"{what} must be an SE3, a 4x4 matrix, [x, y, z] or [x, y, z, roll, pitch, yaw];"
            f" got shape {array.shape}",
            value=array.tolist(),
        )
    rotation = array[:3, :3]
    rigid = np.allclose(rotation.T @ rotation, np.eye(3), atol=RIGID_TOLERANCE)
    if not rigid or not np.array_equal(array[3], [0.0, 0.0, 0.0, 1.0]):
        raise PlacementError(
            f"{what} must be a rigid motion (orthonormal rotation, last row [0, 0, 0, 1]),"
            f" got {array.tolist()}",
            value=array.tolist(),
        )
    if np.linalg.det(rotation) <= 0:
        raise PlacementError(
            f"{what} must be right-handed (rotation determinant +1), got a reflection:"
            f" {array.tolist()}",
            value=array.tolist(),
        )
    return pin.SE3(array) if not isinstance(placement, pin.SE3) else placement.copy()


def as_gravity(gravity: np.ndarray | Sequence[float]) -> np.ndarray:
    """Gravity as 3 finite numbers [m/s^2], or :class:`PlacementError`."""
    try:
        vector = np.asarray(gravity, dtype=float)
    except (TypeError, ValueError):
        vector = None
    if vector is None or vector.shape != (3,) or not np.all(np.isfinite(vector)):
        raise PlacementError(
            f"gravity must be 3 finite numbers [m/s^2] in the world frame, got {gravity!r}",
            key="gravity",
            value=gravity,
        )
    return vector


class CombinedArms(NamedTuple):
    """Both arms in one Pinocchio model, leader joints first: q = [q_b, q_a], v = [v_b, v_a].

    The two kinematic chains share nothing, so one call of an algorithm (ABA, Jacobians)
    does the work of one call per arm. The follower's joints and frames are renamed
    ``follower:NAME``; ``leader_nv`` splits the vectors.
    """

    model: pin.Model
    leader_nv: int
    contact_frame_id: int
    tool_frame_id: int


@dataclass
class TwoArmSystem:
    """The leader (arm b, carrying the object) and the follower (arm a) of the paper.

    Build one with :func:`build_system`. ``leader`` is Pinocchio's model of arm b with the
    object attached (``leader.bodies['object']``); ``follower`` is arm a.
    """

    leader: Arm
    follower: Arm
    task: TaskSpace
    contact_frame_id: int
    object_frame_id: int
    descriptions: dict[str, RobotDescription]
    base_placements: dict[str, pin.SE3]
    #: How :func:`build_system` made it: enough to make it again (a run folder keeps it).
    spec: SystemSpec | None = None

    def __repr__(self) -> str:
        def arm(role: str) -> str:
            description = self.descriptions[role]
            name = description.name or description.urdf_path.stem
            placed = self.base_placements[role].translation
            where = ", ".join(f"{value:g}" for value in placed)
            return f"{name} ({self.arm(role).nv} joints, base at [{where}] m)"

        objects = self.leader.model.frames[self.object_frame_id].name
        gravity = ", ".join(f"{value:g}" for value in self.gravity)
        return (
            f"TwoArmSystem({self.task.name} task; leader {arm('leader')} carrying"
            f" '{objects}'; follower {arm('follower')}; gravity [{gravity}] m/s^2)"
        )

    @property
    def gravity(self) -> np.ndarray:
        """Linear gravity acceleration in the world [m/s^2]."""
        return self.leader.model.gravity.linear.copy()

    def copy(self) -> TwoArmSystem:
        """An independent copy, e.g. the plant's true system next to a controller's nominal one."""
        return TwoArmSystem(
            self.leader.copy(),
            self.follower.copy(),
            self.task,
            self.contact_frame_id,
            self.object_frame_id,
            dict(self.descriptions),
            {key: value.copy() for key, value in self.base_placements.items()},
            self.spec,
        )

    def arm(self, role: str) -> Arm:
        """The arm called ``role``: ``leader`` (with the object) or ``follower``."""
        if role == "leader":
            return self.leader
        if role == "follower":
            return self.follower
        raise ModelError(f"arm role must be 'leader' or 'follower', got '{role}'")

    def set_gravity(self, gravity: np.ndarray) -> None:
        """Set the world gravity of both arms [m/s^2]."""
        for arm in (self.leader, self.follower):
            arm.model.gravity = pin.Motion(np.asarray(gravity, dtype=float), np.zeros(3))
            arm.revision += 1

    @property
    def revision(self) -> tuple[int, int]:
        """Revisions of the two arms' models (see :attr:`Arm.revision`)."""
        return self.leader.revision, self.follower.revision

    def combined(self) -> CombinedArms:
        """Both arms in one model (:class:`CombinedArms`), with the current inertias."""
        follower = self.follower.model.copy()
        for index in range(1, follower.njoints):
            follower.names[index] = f"follower:{follower.names[index]}"
        for index in range(1, len(follower.frames)):
            frame = follower.frames[index]
            frame.name = f"follower:{frame.name}"
            follower.frames[index] = frame
        model = pin.appendModel(self.leader.model, follower, 0, pin.SE3.Identity())
        model.name = "leader+follower"
        combined = CombinedArms(
            model,
            self.leader.nv,
            model.getFrameId(self.leader.model.frames[self.contact_frame_id].name),
            model.getFrameId(follower.frames[self.follower.tool_frame_id].name),
        )
        self.update_combined(combined)
        return combined

    def update_combined(self, combined: CombinedArms) -> None:
        """Copy the arms' current joint inertias and gravity into ``combined``."""
        gravity = self.leader.model.gravity
        if not np.array_equal(gravity.vector, self.follower.model.gravity.vector):
            raise ModelError(
                f"leader and follower have different gravity ({gravity.linear.tolist()} and"
                f" {self.follower.model.gravity.linear.tolist()}); set it with set_gravity"
            )
        model = combined.model
        model.gravity = gravity
        offset = self.leader.model.njoints - 1
        for index in range(1, self.leader.model.njoints):
            model.inertias[index] = self.leader.model.inertias[index]
        for index in range(1, self.follower.model.njoints):
            model.inertias[offset + index] = self.follower.model.inertias[index]

    # Per-state quantities. Each call runs the Pinocchio algorithms it needs on the arm's data.

    def leader_dynamics(self, q_b: np.ndarray, v_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """H_b* and n_b* of eq 6: inertia and nonlinear effects (with gravity) of arm b + object."""
        arm = self.leader
        q_b, v_b = np.asarray(q_b, dtype=float), np.asarray(v_b, dtype=float)
        arm.check_state(q_b, v_b)
        H = pin.crba(arm.model, arm.data, q_b)
        n = pin.nonLinearEffects(arm.model, arm.data, q_b, v_b)
        return H, n.copy()

    def follower_dynamics(self, q_a: np.ndarray, v_a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """H_a and C_a of eq 1 (C_a with Coriolis, centrifugal and gravity terms)."""
        arm = self.follower
        q_a, v_a = np.asarray(q_a, dtype=float), np.asarray(v_a, dtype=float)
        arm.check_state(q_a, v_a)
        H = pin.crba(arm.model, arm.data, q_a)
        n = pin.nonLinearEffects(arm.model, arm.data, q_a, v_a)
        return H, n.copy()

    def frame_kinematics(
        self, role: str, frame: int, q: np.ndarray, v: np.ndarray
    ) -> tuple[pin.SE3, np.ndarray, np.ndarray]:
        """Placement, task Jacobian J and its time derivative Jdot of a frame of one arm."""
        arm = self.arm(role)
        pin.computeJointJacobiansTimeVariation(arm.model, arm.data, q, v)
        pin.updateFramePlacement(arm.model, arm.data, frame)
        J = self.task.jacobian(arm.model, arm.data, frame)
        Jdot = self.task.jacobian_dot(arm.model, arm.data, frame)
        return arm.data.oMf[frame].copy(), J, Jdot

    def contact_kinematics(
        self, q_b: np.ndarray, v_b: np.ndarray
    ) -> tuple[pin.SE3, np.ndarray, np.ndarray]:
        """Contact point on the object: placement, J_c (gamma of eq 6 is J_c^T) and Jdot_c."""
        return self.frame_kinematics("leader", self.contact_frame_id, q_b, v_b)

    def tool_kinematics(
        self, q_a: np.ndarray, v_a: np.ndarray
    ) -> tuple[pin.SE3, np.ndarray, np.ndarray]:
        """Follower's tool: placement, J_a and Jdot_a."""
        return self.frame_kinematics("follower", self.follower.tool_frame_id, q_a, v_a)

    def object_pose(self, q_b: np.ndarray) -> np.ndarray:
        """Task coordinates of the object's body frame (for the paper's object, its CoM)."""
        arm = self.leader
        pin.forwardKinematics(arm.model, arm.data, q_b)
        pin.updateFramePlacement(arm.model, arm.data, self.object_frame_id)
        return self.task.pose(arm.data.oMf[self.object_frame_id])

    def object_poses(self, q_leader: np.ndarray) -> np.ndarray:
        """:meth:`object_pose` at each row of ``q_leader`` (N x nv), as N x dim, after a run."""
        arm, frame = self.leader, self.object_frame_id
        rows = np.asarray(q_leader, dtype=float).reshape(-1, arm.nv)
        poses = np.empty((len(rows), self.task.dim))
        for index, q in enumerate(rows):
            pin.forwardKinematics(arm.model, arm.data, q)
            poses[index] = self.task.pose(pin.updateFramePlacement(arm.model, arm.data, frame))
        return poses

    def tool_jacobians(self, q_follower: np.ndarray) -> np.ndarray:
        """Task Jacobian J_a of the follower's tool at each row of ``q_follower``: N x dim x nv."""
        arm = self.follower
        rows = np.asarray(q_follower, dtype=float).reshape(-1, arm.nv)
        jacobians = np.empty((len(rows), self.task.dim, arm.nv))
        for index, q in enumerate(rows):
            pin.computeJointJacobians(arm.model, arm.data, q)
            jacobians[index] = self.task.jacobian(arm.model, arm.data, arm.tool_frame_id)
        return jacobians

    def force_dynamics_terms(
        self,
        q_a: np.ndarray,
        v_a: np.ndarray,
        xd_c: np.ndarray,
        xdd_c: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """rho_1, rho_2 and R of eq 17 (the corrected reading: README, "Conventions").

        rho_1 = H_a J_a^-1, rho_2 = H_a d(J_a^-1)/dt = -H_a J_a^-1 Jdot_a J_a^-1,
        R = H_a (J_a^-1 xdd_c + d(J_a^-1)/dt xd_c), with x_c the contact point on the object.
        """
        H, _ = self.follower_dynamics(q_a, v_a)
        _, J, Jdot = self.tool_kinematics(q_a, v_a)
        J_inv = invert_jacobian(J, "follower tool")
        J_inv_dot = -J_inv @ Jdot @ J_inv
        return H @ J_inv, H @ J_inv_dot, H @ (J_inv @ xdd_c + J_inv_dot @ xd_c)


def invert_jacobian(J: np.ndarray, what: str, min_sigma: float = 1e-6) -> np.ndarray:
    """J^-1 of a square task Jacobian, the damped J^+ of a wide one (:func:`pseudo_inverse`),
    or :class:`SingularityError` near a singular pose: sigma_min < ``min_sigma``
    max(1, sigma_max).

    The core's (core/linalg.cpp ``task_inverse``, what the loop inverts with): a 2 x 2 or
    3 x 3 J that a cheap bound proves regular is inverted in closed form, a larger one's
    LU inverse bounds sigma_min itself, so that the SVD only decides near the threshold.
    """
    J = _task_jacobian(J, what)
    if not (isinstance(min_sigma, (int, float)) and 0 < min_sigma < math.inf):
        raise GainError(f"{what}: min_sigma must be a finite number > 0, got {min_sigma!r}")
    inverse, message = twins.require_core().task_inverse(J, what, min_sigma)
    if inverse is None:
        raise SingularityError(message)
    return inverse


def _task_jacobian(J, what: str) -> np.ndarray:
    J = np.asarray(J, dtype=float)
    if J.ndim != 2 or J.shape[0] > J.shape[1] or J.shape[0] == 0:
        raise DimensionError(f"{what}: Jacobian must be square or wide, got shape {J.shape}")
    if not np.all(np.isfinite(J)):
        raise StateError(f"{what}: Jacobian is not finite: {np.round(J, 6).tolist()}")
    return J


#: Below this smallest singular value the pseudo-inverse of a redundant arm is damped
#: (core/linalg.hpp kDampingSigma; a test holds the two equal).
DAMPING_SIGMA = 0.05
#: The damping lambda reached at a singular pose (core/linalg.hpp kMaxDamping).
MAX_DAMPING = 0.05


def pseudo_inverse(J: np.ndarray, what: str, min_sigma: float = 1e-6) -> np.ndarray:
    """Damped pseudo-inverse J^+ = J^T (J J^T + lambda^2 I)^-1 of a wide J (the core's),
    which is V diag(sigma / (sigma^2 + lambda^2)) U^T.

    The damping is zero while sigma_min >= :data:`DAMPING_SIGMA`, so that J J^+ = I
    exactly and a null-space term (I - J^+ J) xi does not disturb the task; below it,
    lambda^2 = (1 - (sigma_min / DAMPING_SIGMA)^2) :data:`MAX_DAMPING`^2 keeps J^+ bounded
    (Maciejewski and Klein's variable damping). :class:`SingularityError` as in
    :func:`invert_jacobian` when the pose is singular.
    """
    J = _task_jacobian(J, what)
    if J.shape[0] == J.shape[1]:
        raise DimensionError(
            f"{what}: the pseudo-inverse is of a wide Jacobian, got shape {J.shape}"
        )
    return invert_jacobian(J, what, min_sigma)


def manipulability(J: np.ndarray) -> float:
    """Yoshikawa's manipulability sqrt(det(J J^T)) of a task Jacobian."""
    return float(np.prod(np.linalg.svd(J, compute_uv=False)))


def manipulabilities(J: np.ndarray) -> np.ndarray:
    """:func:`manipulability` of each of a stack of task Jacobians (shape (n, rows, nv)).

    One batched SVD: numpy's LAPACK call runs on each matrix as on a single one, so the
    numbers are those of :func:`manipulability`, bit for bit.
    """
    return np.prod(np.linalg.svd(J, compute_uv=False), axis=-1)


#: How far R^T R of a placement's rotation may be from I: rpy angles written out to 16
#: digits give rotations within about 1e-15 of orthonormal.
RIGID_TOLERANCE = 1e-9
#: Relative slack of the triangle inequalities of principal moments of inertia.
INERTIA_TOLERANCE = 1e-9
_KEPT_URDF_BYTES = 200_000  # a run folder keeps the text of a URDF given by path up to this


@dataclass(frozen=True)
class SystemSpec:
    """The arguments :func:`build_system` was called with, resolved, as plain data.

    Arms and object are the names given, or for a URDF given by its path a portable name
    (a shipped URDF's name, ``example-robot-data:PATH``; :func:`~coopctrl.robots.portable_spec`)
    or else its absolute path, whose text ``urdfs`` keeps (a box object from
    :func:`~coopctrl.objects.box_urdf` lives in a temporary folder); bases are 4x4
    matrices; the tool frames are the ones used (defaults filled in). ``robot`` and the
    joint lists and posture describe two arms of one URDF (:func:`build_system`'s
    ``robot``). :meth:`build` makes the same system again, e.g. to play a run folder, on
    another machine too.
    """

    leader: str
    follower: str
    object: str
    leader_base: tuple[tuple[float, ...], ...]
    follower_base: tuple[tuple[float, ...], ...]
    leader_tool: str
    follower_tool: str
    grasp_frame: str
    contact_frame: str
    object_frame: str
    task: str
    gravity: tuple[float, ...]
    urdfs: tuple[tuple[str, str], ...] = ()  # (role, URDF text)
    robot: str | None = None  # both arms of one URDF (build_system's robot)
    leader_joints: tuple[str, ...] | None = None
    follower_joints: tuple[str, ...] | None = None
    posture: tuple[tuple[str, float], ...] = ()

    def as_dict(self) -> dict[str, Any]:
        """The spec as JSON-ready data."""
        return {key: _plain(value) for key, value in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SystemSpec:
        """The spec of :meth:`as_dict` data; :class:`ModelError` if it is not one."""
        try:
            values = {name: data[name] for name in cls.__dataclass_fields__ if name in data}
            values = {
                name: tuple(map(tuple, value))
                if name.endswith("_base") or name == "urdfs"
                else value
                for name, value in values.items()
            }
            values["gravity"] = tuple(values["gravity"])
            for name in ("leader_joints", "follower_joints"):
                if values.get(name) is not None:
                    values[name] = tuple(values[name])
            values["posture"] = tuple(tuple(pair) for pair in values.get("posture", ()))
            spec = cls(**values)
        except (KeyError, TypeError, ValueError) as error:
            raise ModelError(f"not a system description ({error!r} missing or malformed)") from None
        return spec

    def build(self) -> TwoArmSystem:
        """The system this spec describes (a kept URDF is written back if its file is gone)."""
        kept = dict(self.urdfs)
        specs = [
            _restored(getattr(self, role), kept.get(role))
            for role in ("leader", "follower", "object")
        ]
        return build_system(
            *specs,
            leader_base=np.array(self.leader_base, dtype=float),
            follower_base=np.array(self.follower_base, dtype=float),
            leader_tool=self.leader_tool,
            follower_tool=self.follower_tool,
            grasp_frame=self.grasp_frame,
            contact_frame=self.contact_frame,
            object_frame=self.object_frame,
            task=self.task,
            gravity=self.gravity,
            robot=None if self.robot is None else _restored(self.robot, kept.get("robot")),
            leader_joints=self.leader_joints,
            follower_joints=self.follower_joints,
            posture=dict(self.posture) or None,
        )


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_plain(item) for item in value]
    return value


def _restored(spec: str, text: str | None) -> str:
    """``spec``, or a copy of its kept URDF ``text`` when the file it names is gone."""
    if text is None or Path(spec).is_file():
        return spec
    folder = Path(tempfile.gettempdir()) / "coopctrl-urdf"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{hashlib.sha256(text.encode()).hexdigest()[:16]}-{Path(spec).name}"
    if not path.is_file() or path.read_text() != text:
        write_text(path, text)  # whole: another process may restore the same file
    return str(path)


def _kept_urdfs(specs: dict[str, str]) -> tuple:
    """(role, text) of each URDF recorded by its path (no portable name), up to a size.

    Its meshes are not kept: on another machine they resolve against the folders of
    ``ROS_PACKAGE_PATH`` and example-robot-data (:func:`~coopctrl.robots.resolve`).
    """
    kept = []
    for role, spec in specs.items():
        if Path(spec).is_absolute() and Path(spec).is_file():
            text = Path(spec).read_text()
            if len(text) < _KEPT_URDF_BYTES:
                kept.append((role, text))
    return tuple(kept)


def _spec_text(spec: str | Path) -> str:
    """A robot spec as text that resolves the same from any folder and, where it can, on
    any machine: a URDF path becomes its portable name (:func:`~coopctrl.robots.portable_spec`),
    else absolute; a name stays as it is."""
    path = Path(str(spec)).expanduser()
    if not path.is_file():
        return str(spec)
    return portable_spec(path) or str(path.resolve())


def check_body_inertia(inertia: pin.Inertia, link: str, model_name: str) -> None:
    """Refuse a moving body without a physical inertia, naming the link.

    Its mass must be finite and > 0 and its inertia about the centre of mass symmetric
    positive semi-definite with principal moments that satisfy the triangle inequalities
    (each at most the sum of the other two), as every rigid body's do.
    """
    where = f"link '{link}' of '{model_name}'"
    mass = float(inertia.mass)
    if not (np.isfinite(mass) and mass > 0):
        raise InertiaError(
            f"{where} moves with the joints but has mass {mass!r} kg; expected a mass > 0"
            " (an <inertial> with a positive <mass>)",
            link=link,
            model_name=model_name,
            value=mass,
        )
    central = np.asarray(inertia.inertia, dtype=float)
    finite = np.all(np.isfinite(central)) and np.all(np.isfinite(inertia.lever))
    moments = np.sort(np.linalg.eigvalsh(central)) if finite else np.full(3, np.nan)
    scale = max(float(np.abs(moments).max()), 1e-300) if finite else 1.0
    physical = (
        finite
        and np.allclose(central, central.T, rtol=0, atol=INERTIA_TOLERANCE * scale)
        and moments[0] >= -INERTIA_TOLERANCE * scale
        and moments[0] + moments[1] >= moments[2] * (1 - INERTIA_TOLERANCE)
    )
    if not physical:
        raise InertiaError(
            f"{where} has a non-physical inertia (principal moments {moments.tolist()}"
            f" kg m^2 about its centre of mass); expected moments >= 0, each at most the sum"
            " of the other two",
            link=link,
            model_name=model_name,
            value=moments.tolist(),
        )


def _check_moving_bodies(model: pin.Model, model_name: str) -> None:
    """:func:`check_body_inertia` of each joint's body, as Pinocchio merged the fixed links."""
    for joint in range(1, model.njoints):
        link = next(
            (
                frame.name
                for frame in model.frames
                if frame.type == pin.FrameType.BODY and frame.parentJoint == joint
            ),
            model.names[joint],
        )
        check_body_inertia(model.inertias[joint], link, model_name)


def check_joint_inertia(arm: Arm, q: np.ndarray, where: str) -> None:
    """Refuse an arm whose joint-space inertia H(q) is not positive definite at ``q``."""
    H = np.array(pin.crba(arm.model, arm.data, np.asarray(q, dtype=float)))
    H = np.triu(H) + np.triu(H, 1).T
    try:
        if not np.all(np.isfinite(H)):
            raise np.linalg.LinAlgError
        np.linalg.cholesky(H)
    except np.linalg.LinAlgError:
        smallest = np.linalg.eigvalsh(H).min() if np.all(np.isfinite(H)) else float("nan")
        raise ModelError(
            f"{where}: the {arm.name}'s joint-space inertia H(q) is not positive definite"
            f" (smallest eigenvalue {smallest:.3g}); a URDF link has no or a wrong inertia",
            key=arm.name,
            value=float(smallest),
        ) from None


def build_system(
    leader: str | Path = "planar_3dof",
    follower: str | Path = "planar_3dof",
    object_: str | Path = "object",
    *,
    leader_base: pin.SE3 | np.ndarray | list[float] | None = None,
    follower_base: pin.SE3 | np.ndarray | list[float] | None = None,
    leader_tool: str | None = None,
    follower_tool: str | None = None,
    grasp_frame: str = "grasp",
    contact_frame: str = "contact",
    object_frame: str = "object",
    task: str | TaskSpace = "planar",
    gravity: np.ndarray | list[float] = (0.0, -9.81, 0.0),
    robot: str | Path | None = None,
    leader_joints: Sequence[str] | None = None,
    follower_joints: Sequence[str] | None = None,
    posture: Mapping[str, float] | None = None,
) -> TwoArmSystem:
    """Build the two-arm system from URDFs (paths, shipped names or example-robot-data names).

    The object's ``grasp_frame`` is welded to the leader's tool frame; the follower's tool
    touches the object's ``contact_frame``. ``gravity`` is in the world frame [m/s^2]; the
    default makes the paper's arms move in a vertical x-y plane with y up. Bases must be
    rigid and right-handed (:func:`as_se3`), every moving body physical
    (:func:`check_body_inertia`).

    With ``robot`` (a URDF path, or ``baxter``, ``tiago_dual``) both arms are two arms of
    that one URDF: ``leader`` and ``follower`` name them by registry name or tool frame,
    ``*_joints`` list their joints, the rest is locked at ``posture``
    (:func:`~coopctrl.robots.dual_arm`), and ``leader_base`` places the shared base
    (``follower_base`` must be left out or equal).
    """
    space = task_space(task) if isinstance(task, str) else task
    bases = {
        "leader": as_se3(leader_base, "leader_base"),
        "follower": as_se3(follower_base, "follower_base"),
    }
    dual = {"leader_joints": leader_joints, "follower_joints": follower_joints, "posture": posture}
    arm_descriptions = _arm_descriptions(leader, follower, robot, dual, bases, follower_base)
    descriptions = {
        "leader": arm_descriptions[0],
        "follower": arm_descriptions[1],
        "object": resolve(object_),
    }
    gravity_vector = as_gravity(gravity)
    tools = {"leader": leader_tool, "follower": follower_tool}
    arms: dict[str, pin.Model] = {}
    tool_ids: dict[str, int] = {}
    for role in ("leader", "follower"):
        arms[role], tool_ids[role] = _arm_model(
            role, descriptions[role], bases[role], tools[role], space
        )
    frames = (grasp_frame, contact_frame, object_frame)
    carried = _carried(arms["leader"], tool_ids["leader"], descriptions["object"], frames)
    gravity_motion = pin.Motion(gravity_vector, np.zeros(3))
    leader_bodies = model_bodies(arms["leader"])
    for name in (object_frame,):
        index = carried.getFrameId(name)
        frame = carried.frames[index]
        leader_bodies[name] = Body(name, frame.parentJoint, index, frame.placement, frame.inertia)
    for body in leader_bodies.values():
        body.frame_id = carried.getFrameId(body.name)
    models = {"leader": carried, "follower": arms["follower"]}
    bodies = {"leader": leader_bodies, "follower": model_bodies(arms["follower"])}
    built = {}
    for role, model in models.items():
        model.gravity = gravity_motion
        built[role] = Arm(
            role, model, model.getFrameId(model.frames[tool_ids[role]].name), bodies[role]
        )
    given = {"leader": leader, "follower": follower, "object": object_, "robot": robot}
    tools_used = tuple(arms[role].frames[tool_ids[role]].name for role in ("leader", "follower"))
    spec = _system_spec(given, arms, bases, (*tools_used, *frames), space.name, gravity_vector)
    if robot is not None:
        spec = replace(spec, posture=tuple(sorted(dict(posture or {}).items())))
    return TwoArmSystem(
        built["leader"],
        built["follower"],
        space,
        carried.getFrameId(contact_frame),
        carried.getFrameId(object_frame),
        descriptions,
        bases,
        spec,
    )


def _system_spec(given, arms, bases, frames, task: str, gravity: np.ndarray) -> SystemSpec:
    """The :class:`SystemSpec` of a system :func:`build_system` makes: the arms, object
    and robot by portable names (or paths with their text kept), ``frames`` the tools'
    then the object's grasp, contact and body frames."""
    roles = ("leader", "follower", "object")
    specs = {role: _spec_text(given[role]) for role in roles}
    recorded = {}
    if given["robot"] is not None:
        specs["robot"] = _spec_text(given["robot"])
        recorded = {
            "robot": specs["robot"],
            "leader_joints": tuple(arms["leader"].names[1:]),
            "follower_joints": tuple(arms["follower"].names[1:]),
        }
    return SystemSpec(
        *(specs[role] for role in roles),
        *(_plain_matrix(bases[role]) for role in ("leader", "follower")),
        *frames,
        task,
        tuple(float(g) for g in gravity),
        _kept_urdfs(specs),
        **recorded,
    )


def _arm_descriptions(
    leader, follower, robot, dual: dict[str, Any], bases: dict[str, pin.SE3], follower_base
) -> tuple[RobotDescription, RobotDescription]:
    """The arms' descriptions: each resolved alone, or both of ``robot``, one URDF.

    Two arms of one robot share its base: ``bases["follower"]`` becomes the leader's, and
    a ``follower_base`` given elsewhere is refused with :class:`PlacementError`.
    """
    if robot is None:
        return resolve(leader), resolve(follower)
    if follower_base is not None and not bases["follower"].isApprox(bases["leader"]):
        raise PlacementError(
            f"the arms of robot '{robot}' share its base: leave follower_base out or"
            f" make it leader_base, got {_plain_matrix(bases['follower'])}",
            key="follower_base",
            value=_plain_matrix(bases["follower"]),
        )
    bases["follower"] = bases["leader"].copy()
    return dual_arm(robot, str(leader), str(follower), **dual)


def _carried(
    leader: pin.Model, tool: int, description: RobotDescription, frames: tuple[str, str, str]
) -> pin.Model:
    """The leader's model with the object's model welded to its tool at the grasp frame.

    ``frames`` are the object's grasp, contact and body frames; they must exist, the
    object's frames must not clash with the leader's, and its body must be physical.
    """
    grasp_frame, contact_frame, object_frame = frames
    object_model = load_model(description)
    object_name = f"object:{object_model.name}"

    def hint(what: str, key: bool = True) -> str:
        where = f", scenario key system.{what}_frame" if key else ""
        return f" (the object's {what} frame: pass {what}_frame=...{where})"

    grasp_id = frame_id(object_model, grasp_frame, object_name, hint("grasp"))
    frame_id(object_model, contact_frame, object_name, hint("contact"))
    body_id = frame_id(object_model, object_frame, object_name, hint("object", key=False))
    body = object_model.frames[body_id]
    clashes = {f.name for f in object_model.frames[1:]} & {f.name for f in leader.frames}
    if clashes:
        raise ModelError(
            f"object and leader share frame names {sorted(clashes)}; rename them in a URDF"
        )
    check_body_inertia(body.inertia, object_frame, object_name)
    tool_to_object = object_model.frames[grasp_id].placement.inverse()
    carried = pin.appendModel(leader, object_model, tool, tool_to_object)
    carried.name = leader.name
    _check_moving_bodies(carried, carried.name)
    return carried


def _plain_matrix(placement: pin.SE3) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(x) for x in row) for row in placement.homogeneous)


def _arm_model(
    role: str, description: RobotDescription, base: pin.SE3, tool: str | None, space: TaskSpace
) -> tuple[pin.Model, int]:
    """One arm's model placed at its base, and its tool frame's index (checked)."""
    raw = load_model(description)
    if raw.nq != raw.nv:  # continuous joints are angles by now (robots.load_model)
        joints = [
            f"{raw.names[j]} ({raw.joints[j].shortname()})"
            for j in range(1, raw.njoints)
            if raw.joints[j].nq != raw.joints[j].nv
        ]
        raise DimensionError(
            f"{role} arm '{raw.name}' has nq={raw.nq} != nv={raw.nv} at joints"
            f" {', '.join(joints)}; coopctrl takes one-DOF joints (revolute, continuous,"
            " prismatic)"
        )
    if raw.nv < space.dim:
        raise DimensionError(
            f"{role} arm '{raw.name}' has {raw.nv} DOF but the {space.name} task space has"
            f" {space.dim} coordinates; an arm with at least {space.dim} DOF is expected"
        )
    name = tool or description.tool_frame or "tool"
    model = _placed(raw, base, f"{role}:{raw.name}")
    if role == "follower":
        _check_moving_bodies(model, model.name)
    if not model.existFrame(name):
        raise FrameNotFoundError(
            name,
            model.name,
            (frame.name for frame in model.frames),
            f" (the {role}'s tool frame: pass {role}_tool=..., scenario key"
            f" system.{role}_tool{'' if tool else '; the default is tool'})",
        )
    return model, frame_id(model, name, model.name)
