"""From a scenario to a run: the plant with the true object, the controller with its
estimates and gains, the references, the follower's start in contact, the path check.

:func:`build_run` takes a :class:`~coopctrl.scenario.Scenario` (never a raw dict); the
scenario has checked its values already, so what is checked here is what needs the arms:
vector sizes against their joints, and the physical inertias that the parameters make.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from .arms import ARMS, DUAL_ARM_ROBOTS, ArmSpec
from .budget import Budget
from .budget import path_check as path_check_estimate
from .control import (
    CONTROLLERS,
    ForceGains,
    PositionGains,
    PostureGains,
    RobustGains,
    make_controller,
)
from .control.cooperative import CooperativeController
from .control.extended import ExtendedGains
from .errors import (
    CoopCtrlError,
    PlantError,
    ReachabilityError,
    ScenarioError,
    ScenarioValueError,
)
from .keys import numbers
from .kinematics import solve_ik, solve_within_limits
from .model import TwoArmSystem, build_system, check_joint_inertia
from .parameters import ParameterSet, set_parameters
from .pathcheck import PathReport, check_path
from .pathstore import PathStore
from .plant import ParameterChange, PlantInterface, SimulatedPlant, sensor_stiffness
from .reference import (
    LeaderReference,
    Sinusoid,
    SpatialLeaderReference,
    TaskReference,
    task_reference,
)
from .robots import configuration, registry_arm_by_tool
from .scenario import Scenario
from .simulate import first_measurement, require_loop_plant
from .uncertainty import Uncertainty


@dataclass
class Run:
    """Everything one run needs: plant (with the truth), controller (with estimates), duration.

    ``system`` is the arms and object as built (before the scenario's true parameters),
    whose :attr:`~coopctrl.model.TwoArmSystem.spec` a run folder keeps for playback.
    """

    scenario: Scenario
    controller_name: str
    plant: SimulatedPlant
    controller: CooperativeController
    duration: float
    object_path: TaskReference
    disturbance_windows: list[tuple[float, float, str]]
    change_times: list[float]
    rates: np.ndarray
    path_report: PathReport
    system: TwoArmSystem
    #: What the loop puts between plant and controller (the scenario's ``[uncertainty]``).
    uncertainty: Uncertainty
    #: (arm, start, end, peak torque [N m]) of the scenario's pulses (:func:`disturbance_pulses`).
    pulses: tuple[tuple[str, float, float, np.ndarray], ...] = ()

    @property
    def name(self) -> str:
        """The scenario's name (a label)."""
        return self.scenario.name

    def __repr__(self) -> str:
        estimated = ", ".join(self.controller.parameters.names) or "nothing"
        return (
            f"Run({self.name!r} with {self.controller_name}: {self.duration:g} s at"
            f" {1 / self.controller.period:g} Hz, estimating {estimated})"
        )


def system_from_scenario(scenario: Scenario) -> TwoArmSystem:
    """The two-arm system named by a scenario's ``[system]`` table (URDF parameters)."""
    section = scenario.system
    return build_system(
        section.leader,
        section.follower,
        _object_description(scenario),
        leader_base=section.leader_base,
        follower_base=section.follower_base,
        leader_tool=section.leader_tool,
        follower_tool=section.follower_tool,
        grasp_frame=section.grasp_frame,
        contact_frame=section.contact_frame,
        task=section.task,
        gravity=section.gravity,
        robot=section.robot,
        leader_joints=section.leader_joints,
        follower_joints=section.follower_joints,
        posture=dict(zip(section.posture_joints, section.posture, strict=True)) or None,
    )


#: The box frames of an arm the registry does not know: the leader's tool meets the
#: box's left end along +x, the follower's its right end along -x.
_BOX_GRASP_RPY = (0.0, 0.0, 0.0)
_BOX_CONTACT_RPY = (0.0, 0.0, math.pi)


#: The scenario tables the path check reads: the arms and object's kinematics, the sensor,
#: both references and their duration. The inertial parameters, the gains and the
#: disturbances do not move a single sample of it.
PATH_TABLES = ("system", "sensor", "reference", "force_reference", "duration", "path_check")


@dataclass
class BuildCache:
    """What the runs of one process (a sweep worker) can share: the two-arm system of each
    distinct ``[system]`` table, and the path check of each distinct desired motion
    (:data:`PATH_TABLES`). Each holds at most ``limit`` entries (the oldest go first)."""

    limit: int = 32
    systems: dict[str, TwoArmSystem] = field(default_factory=dict)
    path_reports: dict[str, PathReport] = field(default_factory=dict)
    #: Where passed path checks outlive the process (:mod:`coopctrl.pathstore`), if anywhere.
    store: PathStore | None = None

    def system(self, scenario: Scenario) -> TwoArmSystem:
        """The system the scenario's ``[system]`` table names, built once per table."""
        return self._get(
            self.systems, _digest(scenario, ("system",)), lambda: system_from_scenario(scenario)
        )

    def path_report(
        self, scenario: Scenario, system: TwoArmSystem, compute: Callable[[], PathReport]
    ) -> PathReport:
        """The path check of the scenario's motion on ``system``, computed once per
        distinct motion (and, with a :attr:`store`, once per machine)."""
        motion = motion_digest(scenario)
        if self.store is None:
            return self._get(self.path_reports, motion, compute)
        store = self.store

        def stored() -> PathReport:
            try:
                key = store.key(motion, system)
            except OSError:  # the package's files unreadable: the store only saves time
                return compute()
            report = store.load(key)
            if report is None:
                report = compute()
                store.save(key, report)
            return report

        return self._get(self.path_reports, motion, stored)

    def owns(self, system: TwoArmSystem) -> bool:
        """Whether ``system`` is one this cache built (so its path check can be shared)."""
        return any(system is built for built in self.systems.values())

    def _get(self, store: dict, name: str, compute: Callable):
        if name not in store:
            if len(store) >= self.limit:
                store.pop(next(iter(store)))
            store[name] = compute()
        return store[name]


def motion_digest(scenario: Scenario) -> str:
    """SHA-256 of what the desired motion depends on (:data:`PATH_TABLES`): two scenarios
    with one digest have the same path check and the same joint states along the path."""
    return _digest(scenario, PATH_TABLES)


def _digest(scenario: Scenario, tables: tuple[str, ...]) -> str:
    """SHA-256 of the scenario's ``tables`` in canonical form."""
    data = scenario.as_dict()
    text = json.dumps({name: data.get(name) for name in tables}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _object_description(scenario: Scenario) -> str:
    """The object's URDF: ``system.object`` (a name or path) or a box from ``system.box``.

    A box's frames left out take the leader arm's ``grasp_rpy`` and the follower arm's
    ``contact_rpy`` (:class:`~coopctrl.arms.ArmSpec`) when the registry knows the arm.
    """
    box = scenario.system.box
    if box is None:
        return scenario.system.object or "object"
    from .objects import box_urdf

    leader, follower = (registry_arm(scenario, role) for role in ("leader", "follower"))
    grasp = box.grasp_rpy or (leader.grasp_rpy if leader else _BOX_GRASP_RPY)
    contact = box.contact_rpy or (follower.contact_rpy if follower else _BOX_CONTACT_RPY)
    return str(box_urdf(box.size, box.mass, box.inertia, grasp_rpy=grasp, contact_rpy=contact))


def registry_arm(scenario: Scenario, role: str) -> ArmSpec | None:
    """The :class:`~coopctrl.arms.ArmSpec` a scenario's ``system.ROLE`` names, if any
    (by name, or with ``system.robot`` by its tool frame)."""
    section = scenario.system
    name = getattr(section, role)
    if name in ARMS or section.robot is None:
        return ARMS.get(name)
    robot = section.robot
    urdf = ARMS[DUAL_ARM_ROBOTS[robot][0]].urdf if robot in DUAL_ARM_ROBOTS else robot
    return registry_arm_by_tool(Path(urdf).name, name)


@dataclass(frozen=True)
class PulseDisturbance:
    """Half-sine torque pulses: D(t) = sin(pi (t - start) / (end - start)) torque in [start, end).

    ``pulses`` are (arm, start, end, torque) with arm ``leader`` or ``follower``.
    """

    pulses: tuple[tuple[str, float, float, np.ndarray], ...]
    nb: int
    na: int

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(D_b(t), D_a(t))."""
        d_b, d_a = np.zeros(self.nb), np.zeros(self.na)
        for arm, start, end, torque in self.pulses:
            if start <= t < end:
                shape = math.sin(math.pi * (t - start) / (end - start))
                if arm == "leader":
                    d_b = d_b + shape * torque
                else:
                    d_a = d_a + shape * torque
        return d_b, d_a

    def many(self, times: np.ndarray) -> np.ndarray:
        """[D_b, D_a] at each of ``times``: one row each (the same sums as a call)."""
        times = np.asarray(times, dtype=float)
        rows = np.zeros((len(times), self.nb + self.na))
        for arm, start, end, torque in self.pulses:
            inside = (start <= times) & (times < end)
            shape = np.sin(np.pi * (times[inside] - start) / (end - start))
            columns = slice(0, self.nb) if arm == "leader" else slice(self.nb, None)
            rows[inside, columns] = rows[inside, columns] + shape[:, None] * torque
        return rows


def build_run(
    scenario: Scenario,
    controller_name: str = "adaptive-robust",
    *,
    system: TwoArmSystem | None = None,
    plant: PlantInterface | None = None,
    budget: Budget | None = None,
    cache: BuildCache | None = None,
) -> Run:
    """Build plant and controller for ``scenario``; bad values raise a :class:`CoopCtrlError`.

    ``system`` (from :func:`~coopctrl.model.build_system`) replaces the arms and object
    that the scenario's ``[system]`` table names; it is copied, never changed. The
    scenario's other values (reference, sensor, gains, ...) must fit it. ``plant``
    replaces the scenario's plant (its truth, disturbances and parameter steps); the
    controller's references start where the scenario puts the arms. ``budget`` bounds
    the path check's samples (:mod:`coopctrl.budget`). ``cache`` shares the path check
    between runs of the same motion when ``system`` is one the cache built.
    """
    _check_inputs(scenario, controller_name)
    built = system_from_scenario(scenario) if system is None else system
    _check_system(scenario, built)
    (budget or Budget()).check(path_check_estimate(scenario.duration, scenario.path_check.spacing))
    truth, nominal = built.copy(), built.copy()
    stiffness = sensor_stiffness(scenario.sensor.stiffness, truth.task.dim, truth.task)
    true_values = scenario.object.values()
    _set(truth, true_values, "object")
    parameters, rates = _estimates(scenario, controller_name, nominal, true_values)
    path = _path(scenario.reference, truth.task.pose_labels, scenario.duration)
    force_path = _path(scenario.force_reference, truth.task.wrench_labels, scenario.duration)
    reference = leader_reference(scenario, nominal, path)
    q_b, qd_b, _ = reference.evaluate(0.0)
    reference.q_guess = q_b.copy()
    q_a = _follower_start(scenario, truth, force_path, stiffness, q_b, qd_b)
    for model in (truth, nominal):
        check_joint_inertia(model.leader, q_b, "leader at its start pose")
        check_joint_inertia(model.follower, q_a, "follower at its start pose")

    def check() -> PathReport:
        return _path_report(scenario, truth, nominal, path, force_path, stiffness, q_a)

    shared = cache is not None and cache.owns(built)
    report = cache.path_report(scenario, built, check) if shared else check()
    pulses = disturbance_pulses(scenario, truth, q_b, q_a)
    if plant is None:
        plant, windows, changes = _plant(scenario, truth, stiffness, (q_b, qd_b, q_a), pulses)
    else:
        _check_plant(plant, nominal)
        windows, changes = [], []
    controller = _controller(
        scenario, controller_name, nominal, parameters, reference, force_path, stiffness, q_a, rates
    )
    return Run(
        scenario,
        controller_name,
        plant,
        controller,
        scenario.duration,
        path,
        windows,
        changes,
        rates,
        report,
        built,
        uncertainty_of(scenario),
        pulses,
    )


def _check_inputs(scenario: object, controller_name: str) -> None:
    if controller_name not in CONTROLLERS:
        raise CoopCtrlError(
            f"unknown controller '{controller_name}'; choose one of {', '.join(CONTROLLERS)}",
            key="controller",
            value=controller_name,
        )
    if not isinstance(scenario, Scenario):
        raise ScenarioError(
            f"build_run takes a Scenario (coopctrl.scenario.load_scenario), got"
            f" {type(scenario).__name__}",
            value=type(scenario).__name__,
        )


def _path_report(scenario, truth, nominal, path, force_path, stiffness, q_a) -> PathReport:
    """The path check (:mod:`coopctrl.pathcheck`) with a reference of its own, so that
    the run's reference keeps its warm start."""
    check = leader_reference(scenario, nominal, path)
    return check_path(
        truth.copy(),
        lambda t: check.evaluate(t)[0],
        force_path,
        stiffness,
        q_a,
        scenario.duration,
        spacing=scenario.path_check.spacing,
        min_manipulability=scenario.path_check.min_manipulability,
    )


def _check_system(scenario: Scenario, system: TwoArmSystem) -> None:
    """The vectors that depend on the arms have their sizes; the task spaces agree."""
    if system.task.name != scenario.system.task:
        raise ScenarioValueError(
            "system.task",
            scenario.system.task,
            f"the task space of the system given ('{system.task.name}')",
        )
    sizes = {"leader": system.leader.nv, "follower": system.follower.nv}
    for role, nv in sizes.items():
        guess = getattr(scenario.system, f"{role}_guess")
        if guess is not None and len(guess) != nv:
            raise ScenarioValueError(
                f"system.{role}_guess", list(guess), f"{numbers(nv)} (the {role}'s joints)"
            )
    for index, pulse in enumerate(scenario.disturbance):
        nv = sizes[pulse.arm]
        if pulse.torque is not None and len(pulse.torque) != nv:
            raise ScenarioValueError(
                f"disturbance[{index}].torque",
                list(pulse.torque),
                f"{numbers(nv)} (the {pulse.arm}'s joints)",
            )
        if pulse.acceleration is not None and len(pulse.acceleration) not in (1, nv):
            raise ScenarioValueError(
                f"disturbance[{index}].acceleration",
                list(pulse.acceleration),
                f"{numbers(nv)} (the {pulse.arm}'s joints) or one number for every joint",
            )


def _set(system: TwoArmSystem, values: dict[str, float], table: str) -> None:
    """:func:`set_parameters`, its error naming the scenario table the values came from."""
    try:
        set_parameters(system, values)
    except CoopCtrlError as error:
        raise ScenarioError(f"[{table}]: {error}", key=table, value=dict(values)) from None


def _estimates(
    scenario: Scenario,
    controller_name: str,
    nominal: TwoArmSystem,
    true_values: dict[str, float],
) -> tuple[ParameterSet, np.ndarray]:
    """The adapted parameters with the controller's model set to Pbar, and the rates."""
    names = list(scenario.estimate.parameters)
    parameters = ParameterSet(nominal, names)
    initial = scenario.estimate.initial
    if initial == "known":
        initial = [
            true_values.get(n, v) for n, v in zip(names, parameters.values(nominal), strict=True)
        ]
    _set(nominal, dict(zip(names, np.asarray(initial, dtype=float), strict=True)), "estimate")
    rates = np.asarray(scenario.estimate.rates, dtype=float)
    adaptive, _ = CONTROLLERS[controller_name]
    if adaptive and names and rates.shape != (len(names),):
        raise ScenarioValueError(
            "estimate.rates",
            list(scenario.estimate.rates),
            f"{numbers(len(names))} > 0 for the '{controller_name}' controller",
        )
    return ParameterSet(nominal, names), rates


def _path(section, labels: tuple[str, ...], duration: float) -> TaskReference:
    """A reference (the object's pose or F_da) from a [reference]-like table."""
    terms = [tuple(Sinusoid(a, f) for a, f in getattr(section, label)) for label in labels]
    return task_reference(
        np.asarray(section.start, dtype=float),
        np.asarray(section.end, dtype=float),
        duration,
        terms,
    )


def _registry_spec(system: TwoArmSystem, role: str) -> ArmSpec | None:
    """The registry's :class:`~coopctrl.arms.ArmSpec` of the system's arm ``role``, if any."""
    name = system.descriptions[role].name
    return ARMS.get(name) if name else None


def _guess(scenario: Scenario, role: str, system: TwoArmSystem) -> np.ndarray:
    """``system.ROLE_guess``, else the registry arm's ``ik_seed``, else the neutral posture."""
    guess = getattr(scenario.system, f"{role}_guess")
    model = system.arm(role).model
    if guess is not None:
        return np.asarray(guess, dtype=float)
    spec = _registry_spec(system, role)
    if spec is not None and spec.ik_seed is not None and len(spec.ik_seed) == model.nv:
        return configuration(model, spec.ik_seed)
    return pin.neutral(model)


def held_joints(scenario: Scenario, system: TwoArmSystem) -> tuple[str, ...]:
    """The leader's held joints: ``system.leader_held_joints``, else the registry arm's.

    The registry's apply to a redundant leader in a task space with fewer coordinates.
    """
    given = scenario.system.leader_held_joints
    if given is not None:
        return given
    spec = _registry_spec(system, "leader")
    if spec is None or system.leader.nv <= system.task.dim:
        return ()
    return spec.held_joints


def leader_reference(
    scenario: Scenario, nominal: TwoArmSystem, path: TaskReference
) -> LeaderReference | SpatialLeaderReference:
    """A fresh leader reference of ``scenario`` along ``path`` (its own IK warm start),
    started from a start pose within the joint limits."""
    guess = _guess(scenario, "leader", nominal)
    held = held_joints(scenario, nominal)
    if not nominal.task.nonlinear_rate:
        return LeaderReference(nominal, path, guess)
    reference = SpatialLeaderReference(nominal, path, guess, held)
    leader = nominal.leader
    start = _within_limits(
        scenario,
        "leader",
        leader,
        reference.tool_motion(0.0)[0],
        guess,
        free=reference.free,
    )
    reference.q_guess = start
    return reference


def _within_limits(scenario, role, arm, target, guess, *, free=None) -> np.ndarray:
    """:func:`~coopctrl.kinematics.solve_within_limits` from ``guess``; a failure that a
    roll of the tool would mend names the box frame's rpy that reaches the pose."""
    try:
        return solve_within_limits(
            arm,
            arm.tool_frame_id,
            target,
            [guess],
            free=free,
            what=f"{role} start pose",
        ).q
    except ReachabilityError as error:
        box, roll = scenario.system.box, error.roll
        if box is None or roll is None:
            raise
        key = "grasp_rpy" if role == "leader" else "contact_rpy"
        spec = registry_arm(scenario, role)
        now = getattr(box, key) or getattr(spec, key, None) or (0.0, 0.0, 0.0)
        rolled = pin.rpy.matrixToRpy(pin.rpy.rpyToMatrix(*now) @ pin.exp3(roll))
        raise ReachabilityError(
            f"{error}: system.box.{key} = {np.round(rolled, 4).tolist()} (now"
            f" {np.round(now, 4).tolist()}) would reach it",
            key=f"system.box.{key}",
            value=list(now),
        ) from None


def _follower_start(scenario, truth, force_path, stiffness, q_b, qd_b) -> np.ndarray:
    """The follower in contact at t = 0, its sensor already reading F_da(0)."""
    contact, _, _ = truth.contact_kinematics(q_b, qd_b)
    F_0 = force_path.evaluate(0.0)[0]
    target = truth.task.displaced(contact, F_0 / stiffness)
    guess = _guess(scenario, "follower", truth)
    if truth.task.nonlinear_rate:
        return _within_limits(scenario, "follower", truth.follower, target, guess)
    return solve_ik(
        truth,
        "follower",
        truth.follower.tool_frame_id,
        target,
        guess,
        what="follower start",
    )


def _warn_after_the_end(scenario: Scenario) -> None:
    """Say so when a parameter step or a pulse starts at or after the run's end."""
    late = [
        f"disturbance[{index}] at {pulse.start:g} s"
        for index, pulse in enumerate(scenario.disturbance)
        if pulse.start >= scenario.duration
    ]
    if scenario.object.step is not None and scenario.object.step.t >= scenario.duration:
        late.insert(0, f"object.step at {scenario.object.step.t:g} s")
    if late:
        warnings.warn(
            f"{', '.join(late)} {'never acts' if len(late) == 1 else 'never act'}: the run"
            f" ends at {scenario.duration:g} s",
            UserWarning,
            stacklevel=4,
        )


def _plant(scenario, truth, stiffness, state, pulses):
    """The simulated plant at ``state`` (q_b, qd_b, q_a) with the pulses and parameter step."""
    q_b, qd_b, q_a = state
    _warn_after_the_end(scenario)
    step = scenario.object.step
    changes = [] if step is None else [ParameterChange(step.t, step.values())]
    if changes:
        # The step's values must make a physical body too (checked on a copy now).
        _set(truth.copy(), step.values(), "object.step")
    nb, na = truth.leader.nv, truth.follower.nv
    plant = SimulatedPlant(
        truth,
        stiffness,
        q_b,
        q_a,
        qd_b,
        None,
        disturbance=PulseDisturbance(pulses, nb, na) if pulses else None,
        changes=changes,
        substeps=scenario.plant_substeps,
        uncertainty=uncertainty_of(scenario),
    )
    windows = [(start, end, arm) for arm, start, end, _ in pulses]
    return plant, windows, [change.t for change in changes]


def uncertainty_of(scenario: Scenario) -> Uncertainty:
    """The scenario's ``[uncertainty]`` table as the loop takes it."""
    table = scenario.uncertainty
    return Uncertainty(
        table.force_noise,
        table.torque_noise,
        table.force_bias,
        table.torque_bias,
        table.encoder_resolution,
        table.delay_periods,
        table.torque_limit,
        table.seed,
    )


def disturbance_pulses(
    scenario: Scenario, truth: TwoArmSystem, q_b: np.ndarray, q_a: np.ndarray
) -> tuple[tuple[str, float, float, np.ndarray], ...]:
    """(arm, start, end, peak torque [N m]) of each of the scenario's pulses.

    A pulse given as a joint acceleration qdd [rad/s^2] becomes tau = H(q0) qdd with the
    true joint-space inertia at the start pose: H_b*(q_b0) of eq 6 (object included) for
    the leader, H_a(q_a0) of eq 1 for the follower. So one scenario's pulses shake any arm
    about as hard.
    """
    starts = {"leader": q_b, "follower": q_a}
    pulses = []
    for pulse in scenario.disturbance:
        if pulse.torque is not None:
            torque = np.asarray(pulse.torque, dtype=float)
        else:
            arm = truth.arm(pulse.arm)
            acceleration = np.broadcast_to(np.asarray(pulse.acceleration, dtype=float), arm.nv)
            torque = arm.mass_matrices(starts[pulse.arm])[0] @ acceleration
        pulses.append((pulse.arm, pulse.start, pulse.end, torque))
    return tuple(pulses)


def _check_plant(plant: object, nominal: TwoArmSystem) -> None:
    """A plant given to :func:`build_run`: one the loop can drive, with the scenario's arms
    (its true system's, or for a plant that reports none, its measurement's)."""
    require_loop_plant(plant)
    system = getattr(plant, "system", None)
    measured = None if isinstance(system, TwoArmSystem) else first_measurement(plant)
    for role in ("leader", "follower"):
        nv = system.arm(role).nv if measured is None else len(getattr(measured, f"q_{role}"))
        if nv != nominal.arm(role).nv:
            raise PlantError(
                f"the plant's {role} has {nv} joints, the scenario's {nominal.arm(role).nv}",
                key=role,
                value=nv,
            )


def _controller(
    scenario, name, nominal, parameters, reference, force_path, stiffness, q_a, rates
) -> CooperativeController:
    gains = scenario.gains
    extras = {"extended": _extended_gains(scenario)} if name == "extended" else {}
    return make_controller(
        name,
        nominal=nominal,
        parameters=parameters,
        leader_reference=reference,
        force_reference=force_path,
        stiffness=stiffness,
        period=scenario.control_period,
        position_gains=PositionGains(gains.K_db, gains.K_pb),
        force_gains=ForceGains(gains.K_df, gains.K_pf),
        robust_leader=_robust_gains(scenario, name, "leader"),
        robust_follower=_robust_gains(scenario, name, "follower"),
        posture=PostureGains(scenario.posture.K_p, scenario.posture.K_d),
        posture_rest=q_a,
        rates=rates,
        **extras,
    )


def _robust_gains(scenario, name: str, arm: str) -> RobustGains:
    """[robust.ARM], with ``extended``'s own [extended.robust.ARM] values where it states them."""
    paper = getattr(scenario.robust, arm)
    own = getattr(scenario.extended.robust, arm) if name == "extended" else None
    values = [
        getattr(paper, key) if own is None or getattr(own, key) is None else getattr(own, key)
        for key in ("eps", "b1", "b2", "b3")
    ]
    return RobustGains(*values)


def _extended_gains(scenario) -> ExtendedGains:
    """The gains of ``extended``'s added terms, from [extended]."""
    table = scenario.extended
    return ExtendedGains(
        **{name: getattr(table, name) for name in ExtendedGains.__dataclass_fields__}
    )


__all__ = [
    "PATH_TABLES",
    "BuildCache",
    "PulseDisturbance",
    "Run",
    "build_run",
    "disturbance_pulses",
    "held_joints",
    "leader_reference",
    "motion_digest",
    "registry_arm",
    "system_from_scenario",
]
