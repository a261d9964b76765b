"""Scenarios: TOML files that fix every value of a run, and what they build.

A scenario names the arms and object, the sensor, the reference, the true parameters of
the plant, the controller's initial estimates and gains, disturbances and parameter
steps. Shipped scenarios live in ``coopctrl/scenarios``; ``--set key=value`` overrides
any value by its dotted key (``object.mass=35``, ``robust.leader.eps=0.05``).
"""

from __future__ import annotations

import copy
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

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
from .errors import CoopCtrlError, ScenarioError
from .kinematics import solve_ik
from .model import TwoArmSystem, build_system
from .parameters import ParameterSet, set_parameters
from .pathcheck import MIN_MANIPULABILITY, PathReport, check_path
from .plant import ParameterChange, SimulatedPlant, sensor_stiffness
from .reference import (
    LeaderReference,
    Sinusoid,
    SpatialLeaderReference,
    TaskReference,
    task_reference,
)

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped with coopctrl."""
    return sorted(path.stem for path in SCENARIO_DIR.glob("*.toml"))


def load_config(spec: str | Path) -> dict[str, Any]:
    """The scenario dict for a shipped name (``fig2``) or a path to a TOML file."""
    path = Path(spec)
    if not path.suffix and (SCENARIO_DIR / f"{spec}.toml").is_file():
        path = SCENARIO_DIR / f"{spec}.toml"
    if not path.is_file():
        raise ScenarioError(
            f"scenario '{spec}' is neither a shipped name ({', '.join(shipped_scenarios())})"
            " nor an existing TOML file"
        )
    try:
        config = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(f"scenario file '{path}' is not valid TOML: {error}") from error
    try:
        check_keys(config)
    except ScenarioError as error:
        raise ScenarioError(f"{path}: {error}") from None
    _resolve_paths(config, path.parent)
    return config


def _resolve_paths(config: dict[str, Any], folder: Path) -> None:
    """URDF paths of ``[system]`` relative to the scenario file's folder, when they exist."""
    system = config.get("system", {})
    for key in ("leader", "follower", "object"):
        value = system.get(key)
        if isinstance(value, str) and not Path(value).is_absolute():
            candidate = folder / value
            if candidate.is_file():
                system[key] = str(candidate.resolve())


_ROBUST = {"eps": None, "b1": None, "b2": None, "b3": None}
_POSE_LABELS = ("x", "y", "z", "phi", "roll", "pitch", "yaw")
_WRENCH_LABELS = ("F_x", "F_y", "F_z", "T_x", "T_y", "T_z")
_KINDS = ("mass", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
#: Every key a scenario may hold: a dict is a table, None a value, a list a list of tables.
SCHEMA: dict[str, Any] = {
    "name": None,
    "description": None,
    "duration": None,
    "control_period": None,
    "plant_substeps": None,
    "system": {
        **dict.fromkeys(
            (
                "task",
                "leader",
                "follower",
                "object",
                "leader_base",
                "follower_base",
                "leader_tool",
                "follower_tool",
                "grasp_frame",
                "contact_frame",
                "gravity",
                "leader_guess",
                "follower_guess",
                "leader_held_joints",
            )
        ),
        "box": dict.fromkeys(("size", "mass", "inertia", "grasp_rpy", "contact_rpy")),
    },
    "sensor": {"stiffness": None},
    "reference": dict.fromkeys(("start", "end", *_POSE_LABELS)),
    "force_reference": dict.fromkeys(("start", "end", *_WRENCH_LABELS)),
    "object": {**dict.fromkeys(_KINDS), "step": dict.fromkeys(("t", *_KINDS))},
    "estimate": dict.fromkeys(("parameters", "initial", "rates")),
    "gains": dict.fromkeys(("K_db", "K_pb", "K_df", "K_pf")),
    "robust": {"leader": _ROBUST, "follower": _ROBUST},
    "posture": dict.fromkeys(("K_p", "K_d")),
    "path_check": dict.fromkeys(("spacing", "min_manipulability")),
    "extended": dict.fromkeys(
        (
            "coupling",
            "contact_feedforward",
            "projection",
            "floor",
            "composite",
            "filter",
            "regularization",
            "gate",
            "gate_adaptive",
        )
    )
    | {"robust": {"leader": _ROBUST, "follower": _ROBUST}},
    "disturbance": [dict.fromkeys(("arm", "start", "end", "torque"))],
}


def check_keys(config: dict[str, Any], schema: dict[str, Any] = SCHEMA, where: str = "") -> None:
    """Raise :class:`ScenarioError` for a key that :data:`SCHEMA` does not know (a typo)."""
    for key, value in config.items():
        dotted = f"{where}{key}"
        if key not in schema:
            table = f"[{where[:-1]}]" if where else "the scenario's top level"
            raise ScenarioError(
                f"unknown scenario key '{dotted}': {table} takes {', '.join(schema)}"
            )
        expected = schema[key]
        if isinstance(expected, dict):
            if not isinstance(value, dict):
                raise ScenarioError(f"scenario key '{dotted}' must be a table, got {value!r}")
            check_keys(value, expected, f"{dotted}.")
        elif isinstance(expected, list):
            if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
                raise ScenarioError(f"scenario key '{dotted}' must be a list of tables")
            for index, item in enumerate(value):
                check_keys(item, expected[0], f"{dotted}[{index}].")


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(config: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """A copy of ``config`` with ``key=value`` overrides; a key must already exist."""
    result = copy.deepcopy(config)
    for override in overrides:
        key, sep, text = override.partition("=")
        if not sep or not key:
            raise ScenarioError(f"override '{override}' must read key=value")
        node, schema = result, SCHEMA
        parts = key.strip().split(".")
        for depth, part in enumerate(parts):
            known = isinstance(schema, dict) and part in schema
            if not isinstance(node, dict) or (part not in node and not known):
                where = ".".join(parts[:depth]) or "the scenario"
                keys = sorted(set(node) | set(schema or {})) if isinstance(node, dict) else []
                raise ScenarioError(
                    f"unknown scenario key '{key}': {where} has keys {', '.join(keys) or 'none'}"
                )
            schema = schema.get(part) if isinstance(schema, dict) else None
            if depth < len(parts) - 1:
                # A documented table the file leaves out (e.g. path_check) is made.
                node = node.setdefault(part, {})
        new = _parse_value(text.strip())
        old = node.get(parts[-1], new)
        if isinstance(old, dict) or isinstance(schema, dict):
            raise ScenarioError(f"scenario key '{key}' is a table; set one of its keys")
        if isinstance(old, list) != isinstance(new, list):
            raise ScenarioError(f"scenario key '{key}' holds {type(old).__name__}; got '{text}'")
        node[parts[-1]] = new
    return result


def _get(config: dict[str, Any], key: str, default: Any = ...) -> Any:
    node: Any = config
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            if default is ...:
                raise ScenarioError(f"scenario key '{key}' is missing")
            return default
        node = node[part]
    return node


def _number(config: dict[str, Any], key: str, default: Any = ...) -> float:
    value = _get(config, key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(f"scenario key '{key}' must be a finite number, got {value!r}")
    return float(value)


def _vector(
    config: dict[str, Any], key: str, size: int | None = None, default: Any = ...
) -> np.ndarray:
    value = _get(config, key, default)
    try:
        array = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ScenarioError(
            f"scenario key '{key}' must be a list of numbers, got {value!r}"
        ) from None
    if size is not None and array.shape != (size,):
        raise ScenarioError(f"scenario key '{key}' must have {size} numbers, got {len(array)}")
    if not np.all(np.isfinite(array)):
        raise ScenarioError(f"scenario key '{key}' must hold finite numbers, got {value!r}")
    return array


def _finite(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(f"scenario key '{key}' must hold finite numbers, got {value!r}")
    return float(value)


def _terms(config: dict[str, Any], key: str) -> tuple[Sinusoid, ...]:
    raw = _get(config, key, [])
    terms = []
    for item in raw:
        if not (isinstance(item, list) and len(item) == 2):
            raise ScenarioError(f"scenario key '{key}' must list [amplitude, frequency] pairs")
        amplitude, frequency = (_finite(value, key) for value in item)
        terms.append(Sinusoid(amplitude, frequency))
    return tuple(terms)


def _extended_gains(config: dict[str, Any]) -> ExtendedGains:
    """The ``[extended]`` table (the gains of ``extended``'s added terms), defaults filled."""
    defaults = ExtendedGains()
    values: dict[str, Any] = {}
    for key in SCHEMA["extended"]:
        if key == "robust":
            continue
        if key in ("projection", "gate_adaptive"):
            value = _get(config, f"extended.{key}", getattr(defaults, key))
            if not isinstance(value, bool):
                raise ScenarioError(
                    f"scenario key 'extended.{key}' must be true or false, got {value!r}"
                )
            values[key] = value
        else:
            values[key] = _number(config, f"extended.{key}", getattr(defaults, key))
    return ExtendedGains(**values)


@dataclass
class Run:
    """Everything one run needs: plant (with the truth), controller (with estimates), duration."""

    name: str
    controller_name: str
    config: dict[str, Any]
    plant: SimulatedPlant
    controller: CooperativeController
    duration: float
    object_path: TaskReference
    disturbance_windows: list[tuple[float, float, str]]
    change_times: list[float]
    rates: np.ndarray
    path_report: PathReport


def system_from_config(config: dict[str, Any]) -> TwoArmSystem:
    """The two-arm system named by a scenario's ``[system]`` table (URDF parameters)."""
    section = _get(config, "system")
    return build_system(
        section.get("leader", "planar_3dof"),
        section.get("follower", "planar_3dof"),
        _object_description(config),
        leader_base=section.get("leader_base"),
        follower_base=section.get("follower_base"),
        leader_tool=section.get("leader_tool"),
        follower_tool=section.get("follower_tool"),
        grasp_frame=section.get("grasp_frame", "grasp"),
        contact_frame=section.get("contact_frame", "contact"),
        task=section.get("task", "planar"),
        gravity=_vector(config, "system.gravity", 3, [0.0, -9.81, 0.0]),
    )


def _object_description(config: dict[str, Any]) -> str:
    """The object's URDF: ``system.object`` (a name or path) or a box from ``system.box``."""
    box = _get(config, "system.box", None)
    if box is None:
        return _get(config, "system.object", "object")
    from .objects import box_urdf

    inertia = _get(config, "system.box.inertia", None)
    return str(
        box_urdf(
            _vector(config, "system.box.size", 3),
            _number(config, "system.box.mass"),
            None if inertia is None else _vector(config, "system.box.inertia", 3),
            grasp_rpy=_vector(config, "system.box.grasp_rpy", 3, [0.0, 0.0, 0.0]),
            contact_rpy=_vector(config, "system.box.contact_rpy", 3, [0.0, 0.0, math.pi]),
        )
    )


def _object_values(config: dict[str, Any], table: str) -> dict[str, float]:
    values = {}
    for kind, value in _get(config, table, {}).items():
        if isinstance(value, dict):
            continue
        if kind == "t":
            continue
        values[f"object.{kind}"] = _number(config, f"{table}.{kind}")
    return values


def _disturbance(config: dict[str, Any], nb: int, na: int):
    pulses = []
    for index, pulse in enumerate(_get(config, "disturbance", [])):
        key = f"disturbance[{index}]"
        arm = pulse.get("arm")
        if arm not in ("leader", "follower"):
            raise ScenarioError(f"{key}.arm must be 'leader' or 'follower', got {arm!r}")
        start, end = float(pulse.get("start", 0.0)), float(pulse.get("end", 0.0))
        if not end > start:
            raise ScenarioError(f"{key}: end ({end}) must be after start ({start})")
        torque = np.asarray(pulse.get("torque", []), dtype=float)
        size = nb if arm == "leader" else na
        if torque.shape != (size,):
            raise ScenarioError(f"{key}.torque must have {size} entries, got {torque.shape}")
        pulses.append((arm, start, end, torque))

    windows = [(start, end, arm) for arm, start, end, _ in pulses]
    return (PulseDisturbance(tuple(pulses), nb, na) if pulses else None), windows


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
    config: dict[str, Any],
    controller_name: str = "adaptive-robust",
    *,
    system: TwoArmSystem | None = None,
) -> Run:
    """Build plant and controller for ``config``; every bad value is a :class:`ScenarioError`.

    ``system`` (from :func:`~coopctrl.model.build_system`) replaces the arms and object
    that the scenario's ``[system]`` table names; it is copied, never changed. The
    scenario's other values (reference, sensor, gains, ...) must fit it.
    """
    if controller_name not in CONTROLLERS:
        raise CoopCtrlError(
            f"unknown controller '{controller_name}'; choose one of {', '.join(CONTROLLERS)}"
        )
    check_keys(config)
    try:
        return _build_run(config, controller_name, system)
    except CoopCtrlError:
        raise
    except (TypeError, ValueError, KeyError, AttributeError) as error:
        raise ScenarioError(
            f"scenario '{config.get('name', '?')}' is malformed: {error}"
        ) from error


def _build_run(config: dict[str, Any], controller_name: str, system: TwoArmSystem | None) -> Run:
    duration = _number(config, "duration")
    period = _number(config, "control_period", 1e-3)
    if not duration > 0 or not period > 0 or period > duration:
        raise ScenarioError(
            f"need 0 < control_period <= duration, got control_period={period}, duration={duration}"
        )
    substeps = int(_number(config, "plant_substeps", 1))
    truth = system_from_config(config) if system is None else system.copy()
    nominal = truth.copy()
    dim = truth.task.dim
    stiffness = sensor_stiffness(_vector(config, "sensor.stiffness"), dim, truth.task)

    true_values = _object_values(config, "object")
    set_parameters(truth, true_values)
    names = list(_get(config, "estimate.parameters", []))
    parameters = ParameterSet(nominal, names)
    initial = _get(config, "estimate.initial", [])
    if initial == "known":
        initial = [
            true_values.get(n, v) for n, v in zip(names, parameters.values(nominal), strict=True)
        ]
    initial = np.asarray(initial, dtype=float).reshape(-1)
    if not np.all(np.isfinite(initial)):
        raise ScenarioError(f"estimate.initial must hold finite numbers, got {initial.tolist()}")
    if initial.shape != (len(names),):
        raise ScenarioError(
            f"estimate.initial needs one value per parameter ({len(names)}), got {initial.shape}"
        )
    set_parameters(nominal, dict(zip(names, initial, strict=True)))
    rates = _vector(config, "estimate.rates", len(names), [])
    parameters = ParameterSet(nominal, names)

    path = task_reference(
        _vector(config, "reference.start", dim),
        _vector(config, "reference.end", dim),
        duration,
        [_terms(config, f"reference.{label}") for label in truth.task.pose_labels],
    )
    force_path = task_reference(
        _vector(config, "force_reference.start", dim),
        _vector(config, "force_reference.end", dim),
        duration,
        [_terms(config, f"force_reference.{label}") for label in truth.task.wrench_labels],
    )
    leader_guess = _vector(
        config, "system.leader_guess", truth.leader.nv, pin.neutral(truth.leader.model)
    )
    follower_guess = _vector(
        config, "system.follower_guess", truth.follower.nv, pin.neutral(truth.follower.model)
    )
    held = tuple(_get(config, "system.leader_held_joints", []))

    def leader_reference() -> LeaderReference | SpatialLeaderReference:
        if truth.task.nonlinear_rate:
            return SpatialLeaderReference(nominal, path, leader_guess, held)
        if held:
            raise ScenarioError("system.leader_held_joints needs the spatial task space")
        return LeaderReference(nominal, path, leader_guess)

    reference = leader_reference()
    q_b, qd_b, _ = reference.evaluate(0.0)
    reference.q_guess = q_b.copy()
    # The follower starts in contact, its sensor already reading F_da(0).
    contact, _, _ = truth.contact_kinematics(q_b, qd_b)
    F_0 = force_path.evaluate(0.0)[0]
    target = truth.task.displaced(contact, F_0 / stiffness)
    q_a = solve_ik(
        truth,
        "follower",
        truth.follower.tool_frame_id,
        target,
        follower_guess,
        what="follower start",
    )

    check = leader_reference()
    report = check_path(
        truth.copy(),
        lambda t: check.evaluate(t)[0],
        force_path,
        stiffness,
        q_a,
        duration,
        spacing=_number(config, "path_check.spacing", 0.01),
        min_manipulability=_number(config, "path_check.min_manipulability", MIN_MANIPULABILITY),
    )

    step_table = _get(config, "object.step", None)
    changes = []
    if step_table is not None:
        t_step = _number(config, "object.step.t")
        changes.append(ParameterChange(t_step, _object_values(config, "object.step")))
    disturbance, windows = _disturbance(config, truth.leader.nv, truth.follower.nv)
    plant = SimulatedPlant(
        truth,
        stiffness,
        q_b,
        q_a,
        qd_b,
        None,
        disturbance=disturbance,
        changes=changes,
        substeps=substeps,
    )
    robust_gains = {}
    for arm in ("leader", "follower"):
        # ``extended`` may state robust gains of its own ([extended.robust.ARM]).
        own = controller_name == "extended"
        robust_gains[arm] = RobustGains(
            *(
                _number(
                    config,
                    f"extended.robust.{arm}.{key}"
                    if own and key in _get(config, f"extended.robust.{arm}", {})
                    else f"robust.{arm}.{key}",
                    default,
                )
                for key, default in (("eps", ...), ("b1", ...), ("b2", 0.0), ("b3", 0.0))
            )
        )
    extras = {"extended": _extended_gains(config)} if controller_name == "extended" else {}
    controller = make_controller(
        controller_name,
        nominal=nominal,
        parameters=parameters,
        leader_reference=reference,
        force_reference=force_path,
        stiffness=stiffness,
        period=period,
        position_gains=PositionGains(_number(config, "gains.K_db"), _number(config, "gains.K_pb")),
        force_gains=ForceGains(_number(config, "gains.K_df"), _number(config, "gains.K_pf")),
        robust_leader=robust_gains["leader"],
        robust_follower=robust_gains["follower"],
        posture=PostureGains(
            _number(config, "posture.K_p", PostureGains.K_p),
            _number(config, "posture.K_d", PostureGains.K_d),
        ),
        posture_rest=q_a,
        rates=rates,
        **extras,
    )
    return Run(
        str(config.get("name", "scenario")),
        controller_name,
        config,
        plant,
        controller,
        duration,
        path,
        windows,
        [change.t for change in changes],
        rates,
        report,
    )
