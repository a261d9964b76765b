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
from .errors import (
    CoopCtrlError,
    DimensionError,
    DivergenceError,
    ReachabilityError,
    StateError,
)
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


#: What a Python subclass may override, by coopctrl class: the core calls back into
#: Python for these methods only (core/hooks.hpp) and runs the rest compiled.
OVERRIDABLE: dict[type, tuple[str, ...]] = {
    SimulatedPlant: ("external_torque",),
    CooperativeController: ("robust_term",),
    LeaderPositionControl: ("torque",),
    FollowerForceControl: ("torque",),
    AdaptiveLaw: ("advance",),
}


def unsupported(plant: object, controller: object) -> str | None:
    """Why the compiled loop cannot run this plant and controller, or None if it can.

    A plant that is not a :class:`~coopctrl.plant.SimulatedPlant` is a foreign plant, run
    through its ``measure`` and ``step`` (:func:`foreign`).
    """
    if _loop is None:
        return _IMPORT_ERROR
    own_plant = isinstance(plant, SimulatedPlant)
    reason = (_subclass(plant, SimulatedPlant, "the plant") if own_plant else None) or _subclass(
        controller, CooperativeController, "the controller"
    )
    if reason:
        return reason
    systems = [(controller.system, "controller")]
    if own_plant:
        systems.append((plant.system, "plant"))
        if plant.system.task.name != controller.system.task.name:
            return "the plant's task space differs from the controller's"
    reference = controller.leader_reference
    if type(reference) not in _REFERENCES:
        return (
            f"the leader reference is a {type(reference).__name__}, not coopctrl's"
            " LeaderReference or SpatialLeaderReference"
        )
    for value, kind, what in (
        (controller.force_reference, TaskReference, "the force reference is"),
        (controller.parameters, ParameterSet, "the parameters are"),
        (reference.object_path, TaskReference, "the object's path is"),
    ):
        reason = _foreign(value, kind, what)
        if reason:
            return reason
    parts = [
        (controller.leader, LeaderPositionControl, "the leader's control"),
        (controller.follower, FollowerForceControl, "the follower's control"),
    ]
    if controller.law is not None:
        parts.append((controller.law, AdaptiveLaw, "the adaptive law"))
    for value, kind, what in parts:
        reason = _subclass(value, kind, what)
        if reason:
            return reason
    if reference.system is not controller.system:
        return "the leader reference solves its IK on another model than the controller's"
    for system, whose in systems:
        for arm in (system.leader, system.follower):
            reason = _model_unsupported(arm.model)
            if reason:
                return f"the {whose}'s {arm.name}: {reason}"
    return None


def overridden(value: object, kind: type) -> list[str]:
    """The methods of ``kind`` that ``value``'s class (a subclass of ``kind``) redefines."""
    names: list[str] = []
    for cls in type(value).__mro__:
        if cls is kind:
            break
        names += [
            name
            for name, attribute in vars(cls).items()
            if not name.startswith("__")
            and callable(getattr(kind, name, None))
            and (callable(attribute) or isinstance(attribute, (staticmethod, classmethod)))
            and name not in names
        ]
    return names


def _subclass(value: object, kind: type, subject: str) -> str | None:
    """Why the core cannot run ``value`` (``subject`` names it): not a ``kind``, or a
    subclass that overrides more than :data:`OVERRIDABLE` allows."""
    if not isinstance(value, kind):
        return f"{subject} is a {type(value).__name__}, not coopctrl's {kind.__name__}"
    extra = [name for name in overridden(value, kind) if name not in OVERRIDABLE[kind]]
    if extra:
        allowed = ", ".join(OVERRIDABLE[kind])
        return (
            f"{subject} ({type(value).__name__}) overrides {', '.join(extra)}; the compiled"
            f" loop calls back into Python for {allowed} only"
        )
    return None


def _foreign(value: object, kind: type, subject: str) -> str | None:
    """Why ``value`` is not what the compiled twin mirrors: coopctrl's own ``kind`` exactly.

    ``subject`` names it with its verb ("the plant is").
    """
    if type(value) is kind:
        return None
    return f"{subject} a {type(value).__name__}, not coopctrl's {kind.__name__}"


def hooks(controller: CooperativeController) -> dict[str, Callable]:
    """The Python callables the core calls back for what ``controller``'s classes override
    (core/hooks.hpp): by hook name, each taking the core's arguments."""
    out: dict[str, Callable] = {}
    law = controller.law
    if law is not None and "advance" in overridden(law, AdaptiveLaw):

        def adaptive_update(estimate, projected, dt):
            law.estimate = estimate
            law.advance(projected, dt)
            return law.estimate

        out["adaptive_update"] = adaptive_update
    if "robust_term" in overridden(controller, CooperativeController):
        out["robust_term"] = lambda arm, mu, X, Y: controller.robust_term(
            ("leader", "follower")[arm], mu, X, Y
        )
    if "torque" in overridden(controller.leader, LeaderPositionControl):
        out["leader_torque"] = controller.leader.torque
    if "torque" in overridden(controller.follower, FollowerForceControl):
        out["follower_torque"] = controller.follower.torque
    return out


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
        (joint, np.ascontiguousarray(AB), columns)
        for joint, AB, columns in controller.parameters.regressor_blocks(role)
    ]


def _settings(plant: SimulatedPlant, controller: CooperativeController) -> dict:
    robust = controller.robust
    law = controller.law
    # A foreign plant's own settings are its own: the core's plant then stands idle.
    own = plant if isinstance(plant, SimulatedPlant) else None
    settings = {
        "sensor_stiffness": own.stiffness if own else controller.follower.stiffness,
        "substeps": int(own.substeps) if own else 1,
        "max_speed": float(own.max_speed) if own else 100.0,
        "max_deflection": float(own.max_deflection) if own else 1.0,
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
    """[D_b, D_a] at each RK4 step's start (and the last end) and middle, or empty arrays.

    A plant class that overrides :meth:`~SimulatedPlant.external_torque` is asked at each
    time; else the disturbance's ``many`` (if it has one) gives them all at once.
    """
    custom = "external_torque" in overridden(plant, SimulatedPlant)
    if plant.disturbance is None and not custom:
        return np.zeros(0), np.zeros(0)
    width = plant.system.leader.nv + plant.system.follower.nv

    def rows(times: np.ndarray) -> np.ndarray:
        many = None if custom else getattr(plant.disturbance, "many", None)
        if many is None:
            values = [plant.external_torque(t) for t in times.tolist()]
            values = [np.zeros(width) if value is None else value for value in values]
            values = np.array(values, dtype=float).reshape(len(times), -1)
        else:
            values = np.ascontiguousarray(many(times), dtype=float)
        if values.shape != (len(times), width):
            raise DimensionError(
                f"the disturbance must give one row of {width} torques [D_b, D_a]"
                f" per time, got shape {values.shape} for {len(times)} times"
            )
        return values

    mids = np.array([t + half for t in starts[:-1].tolist()])
    return rows(starts), rows(mids)


def _reference_state(loop, reference) -> None:
    """Continue the compiled reference from the Python one's warm start: a planar
    reference's last solution (reused while ``q_guess`` is that solution) and latest rows
    (the Stormer start); a spatial one's ``q_guess``."""
    solution, recent = reference.warm_start()
    if solution is None:
        loop.set_reference(reference.q_guess)
        return
    history = [np.concatenate(([t], q, qd, qdd)) for t, q, qd, qdd in recent]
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


def _build_loop(plant, controller: CooperativeController):
    """The compiled loop of ``plant`` and ``controller`` and the twin of the plant's
    combined model (for a foreign plant, of the controller's: the core's plant then
    stands idle, and ``plant`` is driven through its measure and step)."""
    own = isinstance(plant, SimulatedPlant)
    nominal = controller.system
    both = plant.combined_model() if own else nominal.combined()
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
    loop.set_hooks(hooks(controller))
    if own:
        loop.set_state(np.ascontiguousarray(plant.state), plant.time)
    else:
        loop.set_plant(plant, DivergenceError)
    _reference_state(loop, controller.leader_reference)
    return loop, combined, leader, follower


def prepare(
    plant, controller: CooperativeController, steps: int, log, uncertainty=None
) -> Prepared:
    """Build the compiled twins of the models and loop, and their inputs for ``steps`` periods.

    ``log`` (a :class:`~coopctrl.simulate.Trajectory`) gets its columns; the loop starts
    from the plant's state and time, Phat and the leader reference's state. ``uncertainty``
    (:class:`~coopctrl.uncertainty.Uncertainty`) is applied between plant and controller.
    """
    reason = unsupported(plant, controller)
    if reason:
        raise CoopCtrlError(f"the compiled loop cannot run this case: {reason}")
    from .simulate import LOGGED

    loop, combined, leader, follower = _build_loop(plant, controller)
    nominal = controller.system
    if uncertainty is not None and uncertainty.active:
        joints = nominal.leader.nv + nominal.follower.nv
        loop.set_uncertainty(uncertainty.settings(nominal.task, steps, joints))

    # The inputs, on the plant's clock: substep starts, then the periods' starts and ends.
    own = isinstance(plant, SimulatedPlant)
    substeps, period = (plant.substeps if own else 1), controller.period
    h = period / substeps
    starts = _clock(float(plant.time), h, steps * substeps + 1)
    times, ends = starts[:-1:substeps], starts[substeps::substeps]
    path = np.hstack(controller.leader_reference.object_path.evaluate_many(times))
    force = np.hstack(controller.force_reference.evaluate_many(times))
    at, mid = _disturbances(plant, starts, h / 2) if own else (np.zeros(0), np.zeros(0))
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
    plant,
    controller: CooperativeController,
    steps: int,
    log,
    monitor,
    progress: Callable[[float], None] | None = None,
    uncertainty=None,
) -> Prepared:
    """The loop of :func:`coopctrl.simulate.simulate` for ``steps`` periods, compiled.

    Fills ``log`` (a :class:`~coopctrl.simulate.Trajectory`) as the Python loop does, and
    leaves the plant, the controller's estimate and the leader reference where the run
    ended. Raises what the Python loop raises (:class:`StateError`,
    :class:`ReachabilityError`); a divergence is logged. ``monitor`` (a
    :class:`~coopctrl.simulate.TruthMonitor`, or None for a plant that reports no truth)
    gives the true parameters. Returns the prepared loop, whose models serve
    :func:`object_poses` and :func:`eq34_evaluator`.
    """
    prepared = prepare(plant, controller, steps, log, uncertainty)
    run_stretches(prepared, plant, controller, steps, log, monitor, progress)
    return prepared


def run_stretches(prepared, plant, controller, steps, log, monitor, progress) -> None:
    """Drive ``prepared`` over ``steps`` periods in stretches that end at parameter changes
    (and every 500 periods with ``progress``, or with a foreign plant, whose truth may
    change at any step); see :func:`run`."""
    loop, truth = prepared.loop, log.columns["true_parameters"]
    own = isinstance(plant, SimulatedPlant)
    k = 0
    try:
        while k < steps:
            end = _stretch_end(prepared, plant, k, steps, progress is not None or not own)
            done, failure, message = loop.run(k, end, prepared.packed)
            if done and monitor is not None:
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
            if own:
                # What the plant does at the end of each step: apply the changes now due.
                plant.time = loop.time
                if plant.apply_due_changes():
                    prepared.combined.set_inertias(joint_inertias(plant.combined_model().model))
            if progress is not None:
                progress(float(prepared.times[k - 1]))
    finally:
        _hand_back(loop, plant, controller)


def _stretch_end(prepared, plant, k: int, steps: int, often: bool) -> int:
    """Where the stretch from period ``k`` ends: after the first period that ends at or
    after the plant's next parameter change, and within 500 periods if ``often`` (10 for
    a foreign plant, whose truth is read between stretches)."""
    end = steps
    change = plant.next_change() if isinstance(plant, SimulatedPlant) else None
    if change is not None:
        end = min(end, int(np.searchsorted(prepared.ends + 1e-12, change)) + 1)
        end = max(end, k + 1)
    if often:
        every = 500 if isinstance(plant, SimulatedPlant) else 10
        end = min(end, (k // every + 1) * every)
    return end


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


def _hand_back(loop, plant, controller: CooperativeController) -> None:
    """Leave the Python objects where the compiled run ended: the plant's state and time
    (a foreign plant keeps its own), Phat, and the leader reference's warm start."""
    if isinstance(plant, SimulatedPlant):
        plant.adopt(loop.state(), loop.time)
    else:
        loop.set_plant(None, None)
    if controller.law is not None:
        controller.law.estimate = loop.estimate()
    q, known, pose, jacobian, history = loop.reference_state()
    n = len(q)
    recent = [
        (
            float(row[0]),
            row[1 : 1 + n].copy(),
            row[1 + n : 1 + 2 * n].copy(),
            row[1 + 2 * n :].copy(),
        )
        for row in history
    ]
    solution = FrameState(q, pose, jacobian, np.zeros(len(pose))) if known else None
    controller.leader_reference.resume(q, solution, recent)
