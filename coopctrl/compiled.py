"""The closed loop compiled: plant, leader reference and controller in C++ on Pinocchio.

:func:`coopctrl.simulate.simulate` runs a loop here when it can (``engine="auto"``, the
default): every shipped case (planar or spatial task, square or redundant arms) with the
library's own plant, references and controller classes. ``core/*.cpp`` (one unit per
concept: plant, task space, reference, leader law, follower law, adaptive law, robust
term, loop) mirrors the Python modules that specify it (:mod:`coopctrl.plant`,
:mod:`coopctrl.reference`, :mod:`coopctrl.control`): those stay the reference
implementation and the tests hold the two to 1e-9 (``tests/test_compiled.py``,
``tests/test_regression.py``). Pinocchio still supplies every model quantity: the models
are rebuilt in C++ from the Python models' joints, placements and inertias
(:func:`arm_model`).

What is computed ahead, on the plant's own clock, in Python: the object's desired path and
F_da (batched, as the Python loop batches them) and the disturbance at the start and the
middle of each RK4 step. A parameter change ends a stretch of the compiled loop; the
truth is changed in Python and the new inertias are handed to the compiled plant.

Anything else (a subclassed plant, controller or reference, a joint other than revolute
or prismatic) runs in Python; :func:`unsupported` says why.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .control.adaptive import AdaptiveLaw
from .control.cooperative import CooperativeController
from .control.follower import FollowerForceControl
from .control.leader import LeaderPositionControl
from .errors import CoopCtrlError, DimensionError, ReachabilityError, StateError
from .kinematics import FrameState
from .parameters import ParameterSet
from .plant import SimulatedPlant
from .reference import LeaderReference, SpatialLeaderReference, TaskReference, tool_in_object

try:
    from . import _loop
except ImportError as error:  # pragma: no cover - built without a C++ compiler
    _loop = None
    _IMPORT_ERROR = (
        f"the compiled loop is not built ({error}); reinstall coopctrl with a C++17 compiler"
        " (pip install -e .)"
    )
else:
    _IMPORT_ERROR = ""
_warned = False


def warn_not_built() -> None:
    """Warn once per process that the Python loop runs because the extension is missing."""
    global _warned
    if not _warned:
        _warned = True
        warnings.warn(f"{_IMPORT_ERROR}; running the Python loop", RuntimeWarning, stacklevel=3)


#: Engines of :func:`coopctrl.simulate.simulate`.
ENGINES = ("auto", "compiled", "python")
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
#: Failure codes of ``_loop.Loop.run`` (see ``Failure`` in core/common.hpp).
_DIVERGENCE, _SINGULARITY, _STATE, _REACHABILITY = 1, 2, 3, 4
#: The leader references the compiled loop mirrors, by task space.
_REFERENCES = (LeaderReference, SpatialLeaderReference)


def available() -> bool:
    """Whether the compiled loop was built with this installation."""
    return _loop is not None


def unsupported(plant: object, controller: object) -> str | None:
    """Why the compiled loop cannot run this plant and controller, or None if it can."""
    if _loop is None:
        return _IMPORT_ERROR
    reason = _foreign(plant, SimulatedPlant, "the plant is") or _foreign(
        controller, CooperativeController, "the controller is"
    )
    if reason:
        return reason
    for system, whose in ((plant.system, "plant"), (controller.system, "controller")):
        if system.task.name != controller.system.task.name:
            return f"the {whose}'s task space differs from the controller's"
    reference = controller.leader_reference
    if type(reference) not in _REFERENCES:
        return (
            f"the leader reference is a {type(reference).__name__}, not coopctrl's"
            " LeaderReference or SpatialLeaderReference"
        )
    parts = [
        (controller.leader, LeaderPositionControl, "the leader's control is"),
        (controller.follower, FollowerForceControl, "the follower's control is"),
        (controller.force_reference, TaskReference, "the force reference is"),
        (controller.parameters, ParameterSet, "the parameters are"),
        (reference.object_path, TaskReference, "the object's path is"),
    ]
    if controller.law is not None:
        parts.append((controller.law, AdaptiveLaw, "the adaptive law is"))
    for value, kind, what in parts:
        reason = _foreign(value, kind, what)
        if reason:
            return reason
    if reference.system is not controller.system:
        return "the leader reference solves its IK on another model than the controller's"
    for system, whose in ((plant.system, "plant"), (controller.system, "controller")):
        for arm in (system.leader, system.follower):
            reason = _model_unsupported(arm.model)
            if reason:
                return f"the {whose}'s {arm.name}: {reason}"
    return None


def _foreign(value: object, kind: type, subject: str) -> str | None:
    """Why ``value`` is not what the compiled twin mirrors: coopctrl's own ``kind`` exactly.

    ``subject`` names it with its verb ("the plant is").
    """
    if type(value) is kind:
        return None
    return f"{subject} a {type(value).__name__}, not coopctrl's {kind.__name__}"


def _model_unsupported(model: pin.Model) -> str | None:
    for index in range(1, model.njoints):
        name = model.joints[index].shortname()
        if name not in JOINT_TYPES:
            return (
                f"joint '{model.names[index]}' is a {name}; the compiled loop takes revolute"
                " and prismatic joints"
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


def arm_model(model: pin.Model, frames: Sequence[int]):
    """The compiled twin of ``model`` (``_loop.ArmModel``), with ``frames`` in that order.

    Joints, their placements, inertias and armature and the gravity are copied; of the
    frames only those named (their parent joint and placement). ``frame_index(k)`` of the
    result is the twin's index of ``frames[k]``.
    """
    if _loop is None:
        raise CoopCtrlError(_IMPORT_ERROR)
    reason = _model_unsupported(model)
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
    return _loop.ArmModel(
        types,
        parents,
        np.array(axes).reshape(-1, 3),
        np.array(placements).reshape(-1, 4, 4),
        joint_inertias(model),
        np.asarray(model.armature, dtype=float),
        np.asarray(model.gravity.linear, dtype=float),
        described,
    )


def _blocks(controller: CooperativeController, role: str) -> list:
    """The ParameterSet's regressor blocks of ``role``: (joint, A B, columns)."""
    return [
        (joint_columns.start // 10 + 1, np.ascontiguousarray(AB), [int(c) for c in columns])
        for joint_columns, AB, columns in controller.parameters._blocks[role]
    ]


def _settings(plant: SimulatedPlant, controller: CooperativeController) -> dict:
    robust = controller.robust
    law = controller.law
    settings = {
        "sensor_stiffness": plant.stiffness,
        "substeps": int(plant.substeps),
        "max_speed": float(plant.max_speed),
        "max_deflection": float(plant.max_deflection),
        "stiffness": controller.follower.stiffness,
        "K_db": controller.position_gains.K_db,
        "K_pb": controller.position_gains.K_pb,
        "K_df": controller.force_gains.K_df,
        "K_pf": controller.force_gains.K_pf,
        "posture_K_p": controller.follower.posture.K_p,
        "posture_K_d": controller.follower.posture.K_d,
        "posture_rest": (
            controller.follower.rest if controller.follower.rest is not None else np.zeros(0)
        ),
        "free": _free_joints(controller.leader_reference),
        "adaptive": bool(controller.adaptive),
        "robust": bool(robust),
        "period": controller.period,
        "nominal": controller.nominal_values,
        "law": law is not None,
        "rates": law.rates if law is not None else np.zeros(0),
        "estimate": law.estimate if law is not None else np.zeros(0),
        "blocks_leader": _blocks(controller, "leader"),
        "blocks_follower": _blocks(controller, "follower"),
        "leader_columns": controller.parameters.role_indices["leader"].tolist(),
        "follower_columns": controller.parameters.role_indices["follower"].tolist(),
    }
    if robust:
        for key, gains in (
            ("robust_leader", controller.robust_leader),
            ("robust_follower", controller.robust_follower),
        ):
            settings[key] = [gains.eps, gains.b1, gains.b2, gains.b3]
    return settings


def _free_joints(reference) -> list[int]:
    """The leader's joints that follow the path (a redundant leader holds the others)."""
    if isinstance(reference, SpatialLeaderReference):
        return [int(i) for i in reference.free]
    return list(range(reference.system.leader.nv))


def _clock(start: float, step: float, count: int) -> np.ndarray:
    """start, start + step, (start + step) + step, ...: the plant's clock, ``count`` times."""
    times = [start]
    t = start
    for _ in range(count - 1):
        t += step
        times.append(t)
    return np.array(times)


def _disturbances(plant: SimulatedPlant, starts: np.ndarray, half: float):
    """[D_b, D_a] at each RK4 step's start (and the last end) and middle, or empty arrays."""
    if plant.disturbance is None:
        return np.zeros(0), np.zeros(0)
    width = plant.system.leader.nv + plant.system.follower.nv

    def rows(times: np.ndarray) -> np.ndarray:
        many = getattr(plant.disturbance, "many", None)
        if many is None:
            values = [np.concatenate(plant.disturbance(t)) for t in times.tolist()]
            return np.array(values).reshape(len(times), -1)
        values = np.ascontiguousarray(many(times), dtype=float)
        if values.shape != (len(times), width):
            raise DimensionError(
                f"disturbance.many(times) must give one row of {width} torques [D_b, D_a]"
                f" per time, got shape {values.shape} for {len(times)} times"
            )
        return values

    mids = np.array([t + half for t in starts[:-1].tolist()])
    return rows(starts), rows(mids)


def _reference_state(loop, reference) -> None:
    """Continue the compiled reference from the Python one's state.

    A planar reference hands over its last solution (it is reused while ``q_guess`` is
    that solution) and latest rows (the Stormer start); a spatial one only ``q_guess``.
    """
    known = getattr(reference, "_solution", None)
    if known is None or known[0] != reference.q_guess.tobytes():
        loop.set_reference(reference.q_guess)
        return
    history = [np.concatenate(([t], q, qd, qdd)) for t, q, qd, qdd in reference._recent]
    loop.set_reference_history(reference.q_guess, np.array(history).reshape(len(history), -1))


@dataclass
class Prepared:
    """A compiled loop set up for a run (:func:`prepare`): what :func:`run` drives."""

    loop: object  # _loop.Loop
    combined: object  # _loop.ArmModel of the plant (both arms), for new inertias
    packed: np.ndarray  # the log's rows (Trajectory.pack)
    times: np.ndarray  # start of each period on the plant's clock
    ends: np.ndarray  # end of each period
    leader: object  # _loop.ArmModel of the nominal leader: frames tool, object
    follower: object  # _loop.ArmModel of the nominal follower: frame tool
    spatial: bool


def prepare(plant: SimulatedPlant, controller: CooperativeController, steps: int, log) -> Prepared:
    """Build the compiled twins of the models and loop, and their inputs for ``steps`` periods.

    ``log`` (a :class:`~coopctrl.simulate.Trajectory`) gets its columns; the loop starts
    from the plant's state and time, Phat and the leader reference's state.
    """
    reason = unsupported(plant, controller)
    if reason:
        raise CoopCtrlError(f"the compiled loop cannot run this case: {reason}")
    from .simulate import LOGGED

    plant._refresh()
    both, nominal = plant._both, controller.system
    combined = arm_model(both.model, [both.tool_frame_id, both.contact_frame_id])
    leader = arm_model(
        nominal.leader.model, [nominal.leader.tool_frame_id, nominal.object_frame_id]
    )
    follower = arm_model(nominal.follower.model, [nominal.follower.tool_frame_id])
    loop = _loop.Loop(
        combined,
        combined.frame_index(0),
        combined.frame_index(1),
        leader,
        leader.frame_index(0),
        follower,
        follower.frame_index(0),
        bool(nominal.task.nonlinear_rate),
        tool_in_object(nominal).homogeneous,
        _settings(plant, controller),
    )
    loop.set_state(np.ascontiguousarray(plant.state), plant.time)
    _reference_state(loop, controller.leader_reference)

    # The inputs, on the plant's clock: substep starts, then the periods' starts and ends.
    substeps, period = plant.substeps, controller.period
    h = period / substeps
    starts = _clock(plant.time, h, steps * substeps + 1)
    times, ends = starts[:-1:substeps], starts[substeps::substeps]
    path = np.hstack(controller.leader_reference.object_path.evaluate_many(times))
    force = np.hstack(controller.force_reference.evaluate_many(times))
    at, mid = _disturbances(plant, starts, h / 2)
    loop.set_inputs(np.ascontiguousarray(path), np.ascontiguousarray(force), at, mid)

    # The log's layout is the compiled loop's; it must be the Python loop's (LOGGED).
    columns = loop.columns()
    if tuple(name for name, _ in columns) != LOGGED:  # pragma: no cover - LOGGED changed
        raise RuntimeError("simulate.LOGGED no longer matches the compiled loop's rows")
    packed = log.pack({name: np.zeros(size) for name, size in columns})
    log.columns["t"][:steps] = times
    spatial = bool(nominal.task.nonlinear_rate)
    return Prepared(loop, combined, packed, times, ends, leader, follower, spatial)


def run(
    plant: SimulatedPlant,
    controller: CooperativeController,
    steps: int,
    log,
    monitor,
    progress: Callable[[float], None] | None = None,
) -> Prepared:
    """The loop of :func:`coopctrl.simulate.simulate` for ``steps`` periods, compiled.

    Fills ``log`` (a :class:`~coopctrl.simulate.Trajectory`) as the Python loop does, and
    leaves the plant, the controller's estimate and the leader reference where the run
    ended. Raises what the Python loop raises (:class:`StateError`,
    :class:`ReachabilityError`); a divergence is logged. Returns the prepared loop, whose
    models serve :func:`object_poses` and :func:`eq34_evaluator`.
    """
    prepared = prepare(plant, controller, steps, log)
    run_stretches(prepared, plant, controller, steps, log, monitor, progress)
    return prepared


def run_stretches(prepared, plant, controller, steps, log, monitor, progress) -> None:
    """Drive ``prepared`` over ``steps`` periods in stretches that end at parameter changes
    (and every 500 periods with ``progress``); see :func:`run`."""
    loop, truth = prepared.loop, log.columns["true_parameters"]
    k = 0
    try:
        while k < steps:
            end = steps
            pending = plant._pending
            if pending:
                # The change applies after the first period that ends at or after its time.
                end = min(end, int(np.searchsorted(prepared.ends + 1e-12, pending[0].t)) + 1)
                end = max(end, k + 1)
            if progress is not None:
                end = min(end, (k // 500 + 1) * 500)
            done, failure, message = loop.run(k, end, prepared.packed)
            if done:
                truth[k : k + done] = monitor.true_parameters(k)
            k += done
            log.size = k
            if failure == _STATE:
                raise StateError(message)
            if failure == _REACHABILITY:
                raise ReachabilityError(message)
            if failure:
                log.diverged, log.message = True, message
                return
            # What the plant does at the end of each step: apply the changes now due.
            plant.time = loop.time
            _apply_due_changes(plant, prepared.combined)
            if progress is not None:
                progress(float(prepared.times[k - 1]))
    finally:
        _hand_back(loop, plant, controller)


def object_poses(prepared: Prepared, q_leader: np.ndarray) -> np.ndarray:
    """The object's task pose at each row of ``q_leader``, by the core
    (:meth:`coopctrl.model.TwoArmSystem.object_poses` in Python)."""
    return prepared.leader.frame_poses(1, prepared.spatial, np.ascontiguousarray(q_leader))


def eq34_evaluator(prepared: Prepared, stiffness: np.ndarray):
    """eq 34 for rows of joint positions and a true system, by the core: the function that
    :meth:`coopctrl.simulate.TruthMonitor.eq34_rows` takes (its ``_eq34`` in Python)."""
    twins: dict[int, tuple] = {}

    def evaluate(truth, q_leader: np.ndarray, q_follower: np.ndarray) -> np.ndarray:
        key = id(truth)
        if key not in twins:
            twins[key] = (
                truth,
                arm_model(truth.leader.model, []),
                arm_model(truth.follower.model, []),
            )
        _, true_leader, true_follower = twins[key]
        return _loop.eq34(
            true_leader,
            prepared.leader,
            true_follower,
            prepared.follower,
            0,
            prepared.spatial,
            np.asarray(stiffness, dtype=float),
            np.ascontiguousarray(q_leader),
            np.ascontiguousarray(q_follower),
        )

    return evaluate


def _apply_due_changes(plant: SimulatedPlant, combined) -> None:
    """What the plant does after each step: apply the changes that are due, and hand the
    compiled plant the new inertias."""
    revision = plant.system.revision
    plant._apply_changes()
    if plant.system.revision != revision:
        plant._refresh()
        combined.set_inertias(joint_inertias(plant._both.model))


def _hand_back(loop, plant: SimulatedPlant, controller: CooperativeController) -> None:
    """Leave the Python objects where the compiled run ended: the plant's state and time,
    Phat, and the leader reference's warm start (its last solution and latest rows)."""
    plant.adopt(loop.state(), loop.time)
    plant._sensed = None
    if controller.law is not None:
        controller.law.estimate = loop.estimate()
    reference = controller.leader_reference
    q, known, pose, jacobian, history = loop.reference_state()
    reference.q_guess = q
    if not hasattr(reference, "_solution"):
        return  # a spatial reference keeps its warm start only
    reference._solution = (
        (q.tobytes(), FrameState(q, pose, jacobian, np.zeros(len(pose)))) if known else None
    )
    n = len(q)
    reference._recent[:] = [
        (
            float(row[0]),
            row[1 : 1 + n].copy(),
            row[1 + n : 1 + 2 * n].copy(),
            row[1 + 2 * n :].copy(),
        )
        for row in history
    ]
