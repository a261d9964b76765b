"""The core's twins of Pinocchio models: what :mod:`coopctrl.compiled` (the loop),
:mod:`coopctrl.plant` (the plant), the laws' methods (:mod:`coopctrl.control`) and the
inverse kinematics (:mod:`coopctrl.kinematics`) hand to the C++ core, ``coopctrl._loop``.

A twin is rebuilt in C++ from a model's joints, placements, inertias, armature and gravity
(:func:`arm_model`); new inertias go in with ``set_inertias(joint_inertias(model))``.
:class:`ArmTwin` keeps one per :class:`~coopctrl.model.Arm`, current with its revision.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from .errors import (
    CoopCtrlError,
    DivergenceError,
    ReachabilityError,
    SingularityError,
    StateError,
)

try:
    from . import _loop as core
except ImportError as error:  # pragma: no cover - an install that failed to build it
    core = None
    IMPORT_ERROR = (
        f"coopctrl's core (coopctrl._loop) is not built ({error}); install coopctrl's"
        " binary wheel, or build it with a C++17 compiler (pip install -e .)"
    )
else:
    IMPORT_ERROR = ""

#: How the core stops a run or a step, by name: its failure codes (``Failure`` in
#: core/common.hpp, exported as ``_loop.FAILURES``; empty without the core) ...
FAILURES: dict[str, int] = dict(core.FAILURES) if core is not None else {}
#: ... and the errors they stand for.
_FAILURE_ERRORS = {
    "divergence": DivergenceError,
    "singularity": SingularityError,
    "state": StateError,
    "reachability": ReachabilityError,
}


def failure_error(code: int) -> type[CoopCtrlError]:
    """The error class of the core's failure ``code`` (:class:`CoopCtrlError` if unknown)."""
    for name, value in FAILURES.items():
        if value == code:
            return _FAILURE_ERRORS[name]
    return CoopCtrlError


#: Joints the compiled models take (Pinocchio's short names).
JOINT_TYPES = frozenset(
    {
        "JointModelRX",
        "JointModelRY",
        "JointModelRZ",
        "JointModelRevoluteUnaligned",
        "JointModelPX",
        "JointModelPY",
        "JointModelPZ",
        "JointModelPrismaticUnaligned",
    }
)
_UNALIGNED = ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned")


def model_unsupported(model: pin.Model) -> str | None:
    """Why the core cannot take ``model`` (a joint other than revolute or prismatic), or None."""
    for index in range(1, model.njoints):
        name = model.joints[index].shortname()
        if name not in JOINT_TYPES:
            return (
                f"joint '{model.names[index]}' is a {name}; coopctrl's core takes revolute"
                " and prismatic joints (a URDF's continuous joints as angles:"
                " coopctrl.robots.load_model)"
            )
    if model.nq != model.nv:  # pragma: no cover - one-DOF joints have nq = nv
        return f"nq = {model.nq} differs from nv = {model.nv}"
    return None


def joint_inertias(model: pin.Model) -> np.ndarray:
    """Each joint's inertia as mass, lever (3), inertia about the COM (xx, xy, yy, xz, yz, zz)."""
    rows = np.empty((model.njoints - 1, 10))
    for index in range(1, model.njoints):
        inertia = model.inertias[index]
        rotational = inertia.inertia
        rows[index - 1, 0] = inertia.mass
        rows[index - 1, 1:4] = inertia.lever
        rows[index - 1, 4:] = rotational[(0, 0, 1, 0, 1, 2), (0, 1, 1, 2, 2, 2)]
    return rows


def require_core():
    """``coopctrl._loop``, or :class:`~coopctrl.errors.CoopCtrlError` saying why it is missing."""
    if core is None:
        raise CoopCtrlError(IMPORT_ERROR)
    return core


def arm_model(model: pin.Model, frames: Sequence[int]):
    """The compiled twin of ``model`` (``_loop.ArmModel``), with ``frames`` in that order.

    Joints, their placements, inertias and armature and the gravity are copied; of the
    frames only those named (their parent joint and placement). ``frame_index(k)`` of the
    result is the twin's index of ``frames[k]``.
    """
    if core is None:
        raise CoopCtrlError(IMPORT_ERROR)
    reason = model_unsupported(model)
    if reason:
        raise CoopCtrlError(f"model '{model.name or 'unnamed'}': {reason}")
    types, parents, axes, placements = [], [], [], []
    for index in range(1, model.njoints):
        joint = model.joints[index]
        name = joint.shortname()
        types.append(name)
        parents.append(int(model.parents[index]))
        axes.append(np.asarray(joint.extract().axis) if name in _UNALIGNED else np.zeros(3))
        placements.append(model.jointPlacements[index].homogeneous)
    described = [
        (int(model.frames[f].parentJoint), model.frames[f].placement.homogeneous) for f in frames
    ]
    return core.ArmModel(
        types,
        parents,
        np.array(axes).reshape(-1, 3),
        np.array(placements).reshape(-1, 4, 4),
        joint_inertias(model),
        np.asarray(model.armature, dtype=float),
        np.asarray(model.gravity.linear, dtype=float),
        described,
    )


class ArmTwin:
    """The core's twin of one :class:`~coopctrl.model.Arm` with every frame of its model
    (``frame_index(k)`` is the twin's index of Pinocchio's frame k), kept current: rebuilt
    when the arm's model is another or :attr:`Arm.revision` moved (new inertias or
    gravity).

    What the laws' default methods (:mod:`coopctrl.control`) and the inverse kinematics
    (:mod:`coopctrl.kinematics`) hand to the core's single steps (``_loop.leader_torque``,
    ``_loop.FollowerLaw``, ``_loop.newton_ik``). :meth:`of` keeps one twin per arm. A
    model edited in place is seen once :attr:`Arm.revision` is bumped (as coopctrl's own
    setters do); until then the twin keeps the model as it was.
    """

    def __init__(self) -> None:
        self._model: pin.Model | None = None
        self._revision = -1
        self._twin = None

    def twin(self, arm):
        """The twin of ``arm``: the one kept, or a new one if ``arm`` changed."""
        if arm.model is not self._model or arm.revision != self._revision:
            self._twin = arm_model(arm.model, range(arm.model.nframes))
            self._model, self._revision = arm.model, arm.revision
        return self._twin

    @staticmethod
    def of(arm):
        """The twin of ``arm``, kept with the arm (one per :class:`~coopctrl.model.Arm`)."""
        key = id(arm)
        kept = _KEPT.get(key)
        if kept is None or kept[0]() is not arm:
            kept = (weakref.ref(arm, lambda ref: _forget(key, ref)), ArmTwin())
            _KEPT[key] = kept
        return kept[1].twin(arm)


#: ArmTwin.of's twins, by the arm's id (an entry goes with its arm).
_KEPT: dict[int, tuple[weakref.ref, ArmTwin]] = {}


def _forget(key: int, ref: weakref.ref) -> None:
    """Drop the twin of an arm that is gone (unless its id was taken again since)."""
    if _KEPT.get(key, (None,))[0] is ref:
        del _KEPT[key]
