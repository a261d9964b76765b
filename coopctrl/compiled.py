"""The closed loop, in the core: plant, leader reference and controller in C++ on Pinocchio.

:func:`coopctrl.simulate.simulate` runs every case here: planar or spatial task, square or
redundant arms. ``core/*.cpp`` holds one unit per concept (plant, task space, reference,
leader law, follower law, adaptive law, robust term, uncertainty, loop); the Python
statements of the same equations (``tests/oracle_plant.py`` for the plant,
``tests/oracle_control.py`` for the controller's period, :mod:`coopctrl.reference` for
the leader reference's warm start) are checked against it to 1e-9 by the oracle loop of
``tests/oracle.py``; the single steps' (``tests/oracle_laws.py``, ``oracle_extended.py``,
``oracle_kinematics.py``) by their own tests.
:class:`CoreController` runs the core's controller one period at a time for
:meth:`CooperativeController.step` (a user's own loop). Pinocchio supplies every model
quantity: the models are rebuilt in C++ from the Python models' joints, placements and
inertias (:func:`~coopctrl.twins.arm_model`).

The core calls back into Python for what it cannot run itself:

- a method a Python subclass overrides (:data:`OVERRIDABLE`, core/hooks.hpp);
- the whole controller, when the core cannot mirror it (a subclass overriding its
  ``step``, or a reference, path or parameter set of another class):
  :func:`controller_in_python` says why;
- ``extended``'s projection onto the consistent estimates (core/extended.hpp tests each
  estimate, Python projects the rare one that left the set).
- the whole plant, when it is not coopctrl's own (any PlantInterface) or overrides more
  than its disturbance: :func:`plant_in_python` says why.

What is computed ahead, on the plant's own clock, in Python: the object's desired path and
F_da (batched) and the disturbance at the start and the middle of each RK4 step
(:meth:`SimulatedPlant.disturbances`). A
parameter change ends a stretch of the loop; the truth is changed in Python and the new
inertias are handed to the core's plant.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .control.adaptive import AdaptiveLaw
from .control.consistency import ConsistentSet
from .control.cooperative import ControlOutput, CooperativeController
from .control.extended import ExtendedController, MomentumPrediction, ProjectedCompositeLaw
from .control.follower import FollowerForceControl
from .control.leader import LeaderPositionControl
from .errors import (
    CoopCtrlError,
    DivergenceError,
    SingularityError,
)
from .parameters import ParameterSet
from .plant import Measurement, SimulatedPlant, clock
from .reference import LeaderReference, SpatialLeaderReference, TaskReference, tool_in_object
from .twins import FAILURES, arm_model, failure_error, model_unsupported
from .twins import IMPORT_ERROR as _IMPORT_ERROR
from .twins import core as _loop

#: The vectors the loop logs each period besides t, in row order: the core's one layout
#: (``LogColumn`` in core/loop.hpp), empty when the core is not built.
LOGGED: tuple[str, ...] = tuple(_loop.LOG_COLUMNS) if _loop is not None else ()
#: The failures of ``_loop.Loop.run`` that raise (a bad measurement, an unreachable path);
#: the others end the run as diverged (``Failure`` in core/common.hpp: twins.FAILURES).
_RAISED = frozenset(FAILURES.get(name, -1) for name in ("state", "reachability"))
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


def refusal(plant: object, controller: object) -> str | None:
    """Why the core cannot run this plant and controller at all, or None if it can (it
    needs its extension, twins of the controller's models and of the plant's, and, unless
    the controller's class has its own ``step``, parts that :func:`step_refusal` takes)."""
    if _loop is None:
        return _IMPORT_ERROR
    systems = [(controller.system, "controller")]
    if plant_in_python(plant) is None:
        systems.append((plant.system, "plant"))
        if plant.system.task.name != controller.system.task.name:
            return "the plant's task space differs from the controller's"
    for system, whose in systems:
        for arm in (system.leader, system.follower):
            reason = model_unsupported(arm.model)
            if reason:
                return f"the {whose}'s {arm.name}: {reason}"
    if isinstance(controller, CooperativeController) and "step" not in overridden(
        controller, CooperativeController
    ):
        return step_refusal(controller)  # its step is the core's: the parts must be too
    return None


def plant_in_python(plant: object) -> str | None:
    """Why the core drives ``plant`` through its Python ``measure`` and ``step`` (not
    coopctrl's plant, or one that overrides more than its disturbance), or None."""
    if not isinstance(plant, SimulatedPlant):
        return f"the plant is a {type(plant).__name__}, not coopctrl's SimulatedPlant"
    return _subclass(plant, SimulatedPlant, "the plant")


def controller_in_python(controller: object) -> str | None:
    """Why the core calls ``controller.step`` in Python each period instead of running
    the controller itself (with hooks for the overridable methods), or None."""
    if isinstance(controller, ExtendedController):
        reason = _extended_in_python(controller)
    else:
        reason = _subclass(controller, CooperativeController, "the controller") or _parts(
            controller
        )
    if reason:
        return reason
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
    if reference.system is not controller.system:
        return "the leader reference solves its IK on another model than the controller's"
    return None


def step_refusal(controller: CooperativeController) -> str | None:
    """Why the core cannot compute one period of ``controller``'s own laws (what
    :meth:`CooperativeController.step` runs on :class:`CoreController`), or None.

    Unlike :func:`controller_in_python` it looks past the controller's own class (a
    subclass's ``step`` reaches this one through ``super().step``) and past its path and
    force references (evaluated in Python at the measurement's time): it refuses a part the
    core would not see (a law overriding more than :data:`OVERRIDABLE`, a parameter set
    overriding its methods, a leader reference of another class or on another model).
    """
    if isinstance(controller, ExtendedController):
        reason = _extended_parts(controller)
        if not reason and "robust_term" in overridden(controller, CooperativeController):
            reason = "the controller overrides robust_term, which extended's core step never calls"
    else:
        reason = _parts(controller)
    if reason:
        return reason
    reference, parameters = controller.leader_reference, controller.parameters
    if type(reference) not in _REFERENCES:
        return (
            f"the leader reference is a {type(reference).__name__}, not coopctrl's"
            " LeaderReference or SpatialLeaderReference"
        )
    if not isinstance(parameters, ParameterSet) or overridden(parameters, ParameterSet):
        return f"the parameters are a {type(parameters).__name__} that overrides ParameterSet"
    if reference.system is not controller.system:
        return "the leader reference solves its IK on another model than the controller's"
    return None


def _parts(controller: CooperativeController) -> str | None:
    """Why the core cannot mirror the laws of a paper's controller (a subclass overriding
    more than :data:`OVERRIDABLE` allows), or None."""
    parts = [
        (controller.leader, LeaderPositionControl, "the leader's control"),
        (controller.follower, FollowerForceControl, "the follower's control"),
    ]
    if controller.law is not None:
        parts.append((controller.law, AdaptiveLaw, "the adaptive law"))
    return _first_reason(parts, _subclass)


def _extended_in_python(controller: ExtendedController) -> str | None:
    """Why the core cannot mirror an ``extended`` controller, or None: it mirrors
    coopctrl's own classes exactly (no override of any of its parts)."""
    return _foreign(controller, ExtendedController, "the controller is") or _extended_parts(
        controller
    )


def _extended_parts(controller: ExtendedController) -> str | None:
    """Why the core cannot mirror the parts of an ``extended`` controller, or None."""
    parts = [
        (controller.leader, LeaderPositionControl, "the leader's control is"),
        (controller.follower, FollowerForceControl, "the follower's control is"),
        *((p, MomentumPrediction, "a prediction is") for p in controller.predictions.values()),
    ]
    law = controller.law
    if law is not None:
        parts.append((law, ProjectedCompositeLaw, "the adaptive law is"))
        if law.consistent is not None:
            parts.append((law.consistent, ConsistentSet, "the consistent set is"))
    return _first_reason(parts, _foreign)


def _first_reason(parts: list, check: Callable[[object, type, str], str | None]) -> str | None:
    """The first reason ``check`` gives for (value, kind, subject) in ``parts``, or None."""
    return next((reason for part in parts if (reason := check(*part))), None)


def overridden(value: object, kind: type) -> list[str]:
    """The methods of ``kind`` that ``value``'s class (a subclass of ``kind``) redefines,
    or that ``value`` itself shadows with an attribute (``plant.measure = my_measure``)."""
    names: list[str] = [
        name
        for name, attribute in getattr(value, "__dict__", {}).items()
        if not name.startswith("__") and callable(getattr(kind, name, None)) and callable(attribute)
    ]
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
            f"{subject} ({type(value).__name__}) overrides {', '.join(extra)}; the core"
            f" calls back into Python for {allowed} alone"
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
    (core/hooks.hpp): by hook name, each taking the core's arguments. For a controller the
    core cannot mirror, the one hook ``control`` (its whole step)."""
    if controller_in_python(controller) is not None:

        def control(t, q_b, v_b, q_a, v_a, wrench, wrench_rate):
            out = controller.step(Measurement(t, q_b, v_b, q_a, v_a, wrench, wrench_rate))
            return (
                out.tau_leader,
                out.tau_follower,
                out.q_desired,
                out.wrench_desired,
                out.X,
                out.Y,
                out.U,
                out.estimate,
            )

        return {"control": control}
    return part_hooks(controller)


def part_hooks(controller: CooperativeController) -> dict[str, Callable]:
    """The hooks of the single steps ``controller``'s parts override (:data:`OVERRIDABLE`),
    never ``control``: what the core's controller calls back within its own step (the
    loop's, and :class:`CoreController`'s, which a subclass's ``step`` reaches through
    ``super().step``)."""
    out: dict[str, Callable] = {}
    if isinstance(controller, ExtendedController):
        return out  # all of it in the core (the projection's hook: _set_extended)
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
        follower = controller.follower

        def follower_torque(q, v, F, F_dot, Fdd_d, E_f, E_f_dot, U, J, J_inv, J_dot):
            follower.take_kinematics(q, J, J_inv)  # what joint_acceleration then works at
            return follower.torque(q, v, F, F_dot, Fdd_d, E_f, E_f_dot, U, J, J_inv, J_dot)

        out["follower_torque"] = follower_torque
    return out


def _blocks(controller: CooperativeController, role: str) -> list:
    """The ParameterSet's regressor blocks of ``role``: (joint, A B, columns)."""
    return [
        (joint, np.ascontiguousarray(AB), columns)
        for joint, AB, columns in controller.parameters.regressor_blocks(role)
    ]


def _settings(plant, controller: CooperativeController) -> dict:
    """What the core's loop is configured with (``configure`` in core/bindings.cpp): the
    :func:`_tunable` settings, Phat, and the parameter set's regressor blocks."""
    law = controller.law
    return {
        **_tunable(plant, controller),
        "estimate": law.estimate if law is not None else np.zeros(0),
        "blocks_leader": _blocks(controller, "leader"),
        "blocks_follower": _blocks(controller, "follower"),
        "leader_columns": controller.parameters.role_indices["leader"].tolist(),
        "follower_columns": controller.parameters.role_indices["follower"].tolist(),
    }


def _tunable(plant, controller: CooperativeController) -> dict:
    """The settings a user may change on a built controller (gains, rates, robust gains,
    the period, ...), and the plant's: those :class:`CoreController` compares each step."""
    robust = controller.robust
    law = controller.law
    follower = controller.follower
    # A plant driven through Python keeps its own settings: the core's plant stands idle.
    own = plant if plant_in_python(plant) is None else None
    settings = {
        "sensor_stiffness": own.stiffness if own else follower.stiffness,
        "substeps": int(own.substeps) if own else 1,
        "max_speed": float(own.max_speed) if own else 100.0,
        "max_deflection": float(own.max_deflection) if own else 1.0,
        "stiffness": follower.stiffness,
        "K_db": controller.position_gains.K_db,
        "K_pb": controller.position_gains.K_pb,
        "K_df": controller.force_gains.K_df,
        "K_pf": controller.force_gains.K_pf,
        "posture_K_p": follower.posture.K_p,
        "posture_K_d": follower.posture.K_d,
        "posture_rest": follower.rest if follower.rest is not None else np.zeros(0),
        "free": _free_joints(controller.leader_reference)
        or list(range(controller.system.leader.nv)),
        "adaptive": bool(controller.adaptive),
        "robust": bool(robust),
        "period": controller.period,
        "nominal": controller.nominal_values,
        "law": law is not None,
        "rates": law.rates if law is not None else np.zeros(0),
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
    system = getattr(reference, "system", None)
    return list(range(system.leader.nv)) if system is not None else []


def _reference_state(loop, reference) -> None:
    """Continue the compiled reference from the Python one's warm start (its q_guess, last
    solution and the Stormer start's rows), copied from core to core."""
    loop.take_reference(reference.core())


@dataclass
class Prepared:
    """A compiled loop set up for a run (:func:`prepare`): what :func:`run` drives."""

    loop: object  # _loop.Loop
    combined: object  # _loop.ArmModel of the plant (both arms): the plant's own twin
    packed: np.ndarray  # the log's rows (Trajectory.pack)
    times: np.ndarray  # start of each period on the plant's clock
    ends: np.ndarray  # end of each period
    leader: object  # _loop.ArmModel of the nominal leader: frames tool, object
    follower: object  # _loop.ArmModel of the nominal follower: frame tool
    spatial: bool
    #: What the core calls back in Python, and why (empty: all of it ran in the core).
    python: list[str]
    own_plant: bool  # the core's plant runs (else the plant is driven through Python)
    own_controller: bool  # the core's controller runs (else controller.step is called)


class _Driven:
    """A plant the core drives through Python, the truth of each period logged when its
    measurement is taken (as the loop logs it for the core's plant)."""

    def __init__(self, plant, monitor, truth: np.ndarray) -> None:
        self.plant, self.monitor, self.truth, self.row = plant, monitor, truth, 0

    def measure(self) -> Measurement:
        m = self.plant.measure()
        if self.monitor is not None:
            self.truth[self.row] = self.monitor.true_parameters(self.row)
        self.row += 1
        return m

    def step(self, tau_leader, tau_follower, duration) -> None:
        self.plant.step(tau_leader, tau_follower, duration)


def _callbacks(plant, controller: CooperativeController) -> list[str]:
    """What of ``plant`` and ``controller`` runs in Python, each with why."""
    out = []
    reason = plant_in_python(plant)
    if reason:
        out.append(f"the plant's measure and step ({reason})")
    elif "external_torque" in overridden(plant, SimulatedPlant):
        out.append("the plant's external_torque (evaluated ahead)")
    reason = controller_in_python(controller)
    if reason:
        out.append(f"the controller's step ({reason})")
    else:
        out += [f"the {name} hook" for name in hooks(controller)]
        law = controller.law if isinstance(controller, ExtendedController) else None
        if law is not None and law.consistent is not None:
            out.append("the consistency projection (in the periods an estimate leaves the set)")
    return out


def _build_loop(plant, controller: CooperativeController):
    """The core's loop of ``plant`` and ``controller`` (:func:`_core_loop`), with its
    hooks and the state it continues from."""
    own = plant_in_python(plant) is None
    loop, combined, leader, follower = _core_loop(plant, controller)
    loop.set_hooks(hooks(controller), (DivergenceError, SingularityError))
    if own:
        loop.set_state(np.ascontiguousarray(plant.state), plant.time)
    if controller_in_python(controller) is None:
        _reference_state(loop, controller.leader_reference)
        if isinstance(controller, ExtendedController):
            _set_extended(loop, controller)
    return loop, combined, leader, follower


def _core_loop(plant, controller: CooperativeController):
    """The core's loop of ``plant`` and ``controller`` on the plant's own twin of its
    combined model (for a plant driven through Python, or none, a twin of the
    controller's: the core's plant then stands idle), and the three twins."""
    own = plant_in_python(plant) is None
    nominal = controller.system
    if own:
        combined = plant.core_model()
    else:
        both = nominal.combined()
        combined = arm_model(both.model, [both.tool_frame_id, both.contact_frame_id])
    leader = arm_model(
        nominal.leader.model,
        [nominal.leader.tool_frame_id, nominal.object_frame_id, nominal.contact_frame_id],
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
    return loop, combined, leader, follower


def _set_extended(loop, controller: ExtendedController) -> None:
    """Make the core's controller ``extended`` (core/extended.hpp), continuing from the
    Python controller's state (its predictions' filters, the torques it last held)."""
    gains, law = controller.gains, controller.law
    predictions = [
        {"role": 0 if role == "leader" else 1, "nominal": prediction.nominal, **state}
        for (role, prediction), state in zip(
            controller.predictions.items(), _prediction_states(controller), strict=True
        )
    ]
    coefficients = {p.coefficient for p in controller.predictions.values()}
    settings = {
        "coupling": float(gains.coupling),
        "contact": float(gains.contact_feedforward),
        "composite": float(gains.composite),
        "coefficient": coefficients.pop() if coefficients else 0.0,
        "regularization": float(gains.regularization),
        "gate": float(gains.gate),
        "gate_adaptive": bool(gains.gate_adaptive),
        "contact_frame": 2,  # the leader twin's frames: tool, object, contact
        "predictions": predictions,
        "held": controller.held_torques,
    }
    consistent = law.consistent if law is not None else None
    project = None
    if consistent is not None:
        metric = 1.0 / law.rates

        def project(target, previous):
            return consistent.project(target, previous, metric)

    bodies = consistent.inequalities() if consistent is not None else []
    loop.set_extended(settings, bodies, project)


def _prediction_states(controller: ExtendedController) -> list[dict]:
    """Each prediction's filter and last sample, as the core takes them."""
    return [
        {"Phi": p.Phi, "offset": p.offset, "previous": p.previous}
        for p in controller.predictions.values()
    ]


def _resume_extended(loop, controller: ExtendedController) -> None:
    """Hand ``extended``'s state (not its terms, which the loop keeps) to the core's
    controller: what :meth:`CoreController.step` does before each period."""
    loop.resume_extended(_prediction_states(controller), controller.held_torques)


def passes_consistency_test(consistent: ConsistentSet, estimate: np.ndarray) -> bool:
    """Whether the core's test (core/extended.hpp) finds ``estimate`` in ``consistent``:
    the periods it fails are the ones the core calls :meth:`ConsistentSet.project` in."""
    return bool(_loop.consistent(consistent.inequalities(), np.asarray(estimate, dtype=float)))


def _extended_back(loop, controller: ExtendedController) -> None:
    """Leave ``extended``'s Python state where the core's run ended."""
    state = loop.extended_state()
    if controller.law is not None:
        controller.law.projections += int(state["projections"])
    controller.held_torques = state["held"]
    for (role, prediction), ended in zip(
        controller.predictions.items(), state["predictions"], strict=True
    ):
        prediction.Phi[:] = ended["Phi"]
        prediction.offset[:] = ended["offset"]
        prediction.previous = ended["previous"]
        if state["held"] is not None:
            controller.gate_weights[role] = state["weights"][0 if role == "leader" else 1]


def prepare(
    plant, controller: CooperativeController, steps: int, log, uncertainty=None
) -> Prepared:
    """Build the core's twins of the models and its loop, and the inputs for ``steps``
    periods.

    ``log`` (a :class:`~coopctrl.simulate.Trajectory`) gets its columns; the loop starts
    from the plant's state and time, Phat and the leader reference's state. ``uncertainty``
    (:class:`~coopctrl.uncertainty.Uncertainty`) is applied between plant and controller.
    """
    reason = refusal(plant, controller)
    if reason:
        raise CoopCtrlError(f"the loop cannot run this case: {reason}")
    loop, combined, leader, follower = _build_loop(plant, controller)
    nominal = controller.system
    if uncertainty is not None and uncertainty.active:
        joints = nominal.leader.nv + nominal.follower.nv
        loop.set_uncertainty(uncertainty.settings(nominal.task, steps, joints))

    # The inputs, on the plant's clock: substep starts, then the periods' starts and ends.
    own = plant_in_python(plant) is None
    mirrored = controller_in_python(controller) is None
    substeps, period = (plant.substeps if own else 1), controller.period
    h = period / substeps
    starts = clock(float(plant.time), h, steps * substeps + 1)
    times, ends = starts[:-1:substeps], starts[substeps::substeps]
    if mirrored:
        path = np.hstack(controller.leader_reference.object_path.evaluate_many(times))
        force = np.hstack(controller.force_reference.evaluate_many(times))
    else:  # the controller computes its own references
        path = force = np.zeros((steps, 3 * nominal.task.dim))
    at, mid = plant.disturbances(starts, h / 2) if own else (np.zeros(0), np.zeros(0))
    loop.set_inputs(np.ascontiguousarray(path), np.ascontiguousarray(force), at, mid)

    # The log's layout is the core's (Loop::columns, in the order of LOGGED).
    columns = loop.columns()
    packed = log.pack({name: np.zeros(size) for name, size in columns})
    log.columns["t"][:steps] = times
    spatial = bool(nominal.task.nonlinear_rate)
    python = _callbacks(plant, controller)
    return Prepared(
        loop, combined, packed, times, ends, leader, follower, spatial, python, own, mirrored
    )


def run(
    plant,
    controller: CooperativeController,
    steps: int,
    log,
    monitor,
    progress: Callable[[float], None] | None = None,
    uncertainty=None,
) -> Prepared:
    """The loop of :func:`coopctrl.simulate.simulate` for ``steps`` periods, in the core.

    Fills ``log`` (a :class:`~coopctrl.simulate.Trajectory`), and leaves the plant, the
    controller's estimate and the leader reference where the run ended. Raises
    :class:`StateError` (a measurement that is not finite) and :class:`ReachabilityError`
    (the leader's IK failed); a divergence is logged. ``monitor`` (a
    :class:`~coopctrl.simulate.TruthMonitor`, or None for a plant that reports no truth)
    gives the true parameters. Returns the prepared loop, whose models serve
    :func:`object_poses` and :func:`eq34_evaluator`.
    """
    prepared = prepare(plant, controller, steps, log, uncertainty)
    if not prepared.own_plant:
        driven = _Driven(plant, monitor, log.columns["true_parameters"])
        prepared.loop.set_plant(driven, DivergenceError)
    run_stretches(prepared, plant, controller, steps, log, monitor, progress)
    return prepared


def run_stretches(prepared, plant, controller, steps, log, monitor, progress) -> None:
    """Drive ``prepared`` over ``steps`` periods in stretches that end at parameter changes
    (and every 500 periods with ``progress``); see :func:`run`."""
    loop, truth = prepared.loop, log.columns["true_parameters"]
    own = prepared.own_plant
    k = 0
    try:
        while k < steps:
            end = _stretch_end(prepared, plant, k, steps, progress is not None)
            done, failure, message = loop.run(k, end, prepared.packed)
            if done and monitor is not None and own:
                truth[k : k + done] = monitor.true_parameters(k)
            k += done
            log.size = k
            if failure in _RAISED:
                raise failure_error(failure)(message)
            if failure:
                log.diverged, log.message = True, message
                return
            if own:
                # What the plant does at the end of each step: apply the changes now due.
                # (The plant hands the new inertias to its twin, the loop's plant's model.)
                plant.time = loop.time
                plant.apply_due_changes()
            if progress is not None:
                progress(float(prepared.times[k - 1]))
    finally:
        _hand_back(prepared, plant, controller)


def _stretch_end(prepared, plant, k: int, steps: int, often: bool) -> int:
    """Where the stretch from period ``k`` ends: after the first period that ends at or
    after the core's plant's next parameter change, and within 500 periods if ``often``."""
    end = steps
    change = plant.next_change() if prepared.own_plant else None
    if change is not None:
        end = min(end, int(np.searchsorted(prepared.ends + 1e-12, change)) + 1)
        end = max(end, k + 1)
    if often:
        end = min(end, (k // 500 + 1) * 500)
    return end


def object_poses(prepared: Prepared, q_leader: np.ndarray) -> np.ndarray:
    """The object's task pose at each row of ``q_leader``, by the core
    (:meth:`coopctrl.model.TwoArmSystem.object_poses` in Python)."""
    return prepared.leader.frame_poses(1, prepared.spatial, np.ascontiguousarray(q_leader))


def eq34_evaluator(prepared: Prepared, stiffness: np.ndarray):
    """eq 34 for rows of joint positions and a true system, by the core: the function that
    :meth:`coopctrl.simulate.TruthMonitor.eq34_rows` takes (its Python statement is the
    oracle's, tests/oracle.py ``eq34_python``)."""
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


_EQ34_TWINS: dict[int, tuple] = {}  # id(system) -> (system, its arms' twins)


def _eq34_twins(system) -> tuple:
    """The leader's and the follower's twins (the follower's tool frame first) of a system,
    kept for the last few systems asked for."""
    key = id(system)
    if key not in _EQ34_TWINS:
        if len(_EQ34_TWINS) >= 16:
            _EQ34_TWINS.pop(next(iter(_EQ34_TWINS)))
        follower = system.follower
        _EQ34_TWINS[key] = (
            system,
            arm_model(system.leader.model, []),
            arm_model(follower.model, [follower.tool_frame_id]),
        )
    return _EQ34_TWINS[key][1:]


def eq34_norms(truth, nominal, stiffness, q_leader: np.ndarray, q_follower: np.ndarray):
    """|Omega_2| of eq 34 (columns leader, follower) at rows of joint positions, the true
    system ``truth`` against the controller's ``nominal``, by the core (``core/monitor``):
    what :func:`eq34_evaluator` computes after a run, for states given ahead of one."""
    true_leader, true_follower = _eq34_twins(truth)
    nominal_leader, nominal_follower = _eq34_twins(nominal)
    return _loop.eq34(
        true_leader,
        nominal_leader,
        true_follower,
        nominal_follower,
        0,
        bool(nominal.task.nonlinear_rate),
        np.asarray(stiffness, dtype=float),
        np.ascontiguousarray(q_leader, dtype=float),
        np.ascontiguousarray(q_follower, dtype=float),
    )


def _hand_back(prepared: Prepared, plant, controller: CooperativeController) -> None:
    """Leave the Python objects where the run ended: the plant's state and time (a plant
    driven through Python is there already), Phat, and the leader reference's warm start
    (a controller run in Python keeps its own)."""
    loop = prepared.loop
    if prepared.own_plant:
        plant.adopt(loop.state(), loop.time)
    else:
        loop.set_plant(None, None)
    if not prepared.own_controller:
        return
    if controller.law is not None:
        controller.law.estimate = loop.estimate()
    if isinstance(controller, ExtendedController):
        _extended_back(loop, controller)
    _reference_back(loop, controller.leader_reference)


def _reference_back(loop, reference) -> None:
    """Leave the Python leader reference's warm start where the core's ended (the
    reverse of :func:`_reference_state`)."""
    loop.give_reference(reference.core())


class CoreController:
    """The core's controller (core/controller.cpp) of one Python controller, stepped one
    period at a time: what :meth:`CooperativeController.step` runs.

    It is a ``_loop.Loop`` whose plant stands idle (a twin of the controller's own arms),
    configured as :func:`prepare` configures a run's, with the hooks of what the
    controller's parts override (:func:`part_hooks`, never ``control``). Each
    :meth:`step` pushes Phat, the leader reference's warm start and ``extended``'s state
    in, and hands them back after, so the Python objects stay where a run (or the user)
    leaves them. :meth:`current` says whether its settings are still the controller's.
    """

    def __init__(self, controller: CooperativeController) -> None:
        reason = refusal(None, controller) or step_refusal(controller)
        if reason:
            raise CoopCtrlError(f"the core cannot step this controller: {reason}")
        self.controller = controller
        self.parts = _parts_of(controller)
        self.fingerprint = _fingerprint(controller)
        self.loop = _core_loop(None, controller)[0]
        self.loop.set_hooks(part_hooks(controller), (DivergenceError, SingularityError))
        if isinstance(controller, ExtendedController):
            _set_extended(self.loop, controller)  # its terms once; its state each step
        self.dim = controller.system.task.dim

    def current(self, controller: CooperativeController) -> bool:
        """Whether this core object still mirrors ``controller``: the same controller and
        parts, and the same settings (gains, rates, robust gains, ...; Phat aside)."""
        parts = _parts_of(controller)
        return (
            self.controller is controller
            and len(parts) == len(self.parts)
            and all(a is b for a, b in zip(parts, self.parts, strict=True))
            and _fingerprint(controller) == self.fingerprint
        )

    def step(self, m: Measurement):
        """One period of eq 7, 18, 29 and 31-33 (``extended``: and its four terms) in the
        core from ``m``, with the object's path and F_da evaluated at ``m.t``: the
        :class:`~coopctrl.control.cooperative.ControlOutput`."""
        controller, loop = self.controller, self.loop
        reference = controller.leader_reference
        path = np.concatenate(reference.object_path.evaluate(m.t))
        force = np.concatenate(controller.force_reference.evaluate(m.t))
        law = controller.law
        if law is not None:
            loop.set_estimate(law.estimate)
        _reference_state(loop, reference)
        if isinstance(controller, ExtendedController):
            _resume_extended(loop, controller)
        failure, message, out = loop.control(
            m.t, m.q_leader, m.v_leader, m.q_follower, m.v_follower, m.wrench,
            m.wrench_rate, path, force,
        )  # fmt: skip
        _reference_back(loop, reference)
        if failure:
            raise failure_error(failure)(message)
        if law is not None:
            law.estimate = loop.estimate()
        if isinstance(controller, ExtendedController):
            _extended_back(loop, controller)
        return ControlOutput(*out)


def _parts_of(controller: CooperativeController) -> tuple:
    """The objects a :class:`CoreController` was built from (compared by identity)."""
    gains = (controller.gains,) if isinstance(controller, ExtendedController) else ()
    law = controller.law
    consistent = (getattr(law, "consistent", None),)
    return (
        type(controller),
        controller.leader,
        controller.follower,
        law,
        controller.leader_reference,
        controller.parameters,
        controller.system,
        *gains,
        *consistent,
    )


def _fingerprint(controller: CooperativeController) -> tuple:
    """:func:`_tunable` of ``controller`` as one tuple that ``==`` compares cheaply (each
    array as its shape and bytes)."""
    return tuple(
        (name, value.shape, value.tobytes())
        if isinstance(value, np.ndarray)
        else (name, tuple(value) if isinstance(value, list) else value)
        for name, value in _tunable(None, controller).items()
    )


def core_controller(controller: CooperativeController, kept: CoreController | None):
    """``kept`` if it still mirrors ``controller`` (:meth:`CoreController.current`), else
    a new :class:`CoreController` of it."""
    if kept is not None and kept.current(controller):
        return kept
    return CoreController(controller)
