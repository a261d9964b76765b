"""Estimates of the robust bound rho = b1 + b2 |X| + b3 |Y| (eq 32-33) and condition eq 34.

For each arm, along the desired motion (perfect tracking) and at every corner of a box of
true parameter values, the terms of eq 30 are evaluated with the closed loop of eq 7 / 18:

    leader:   Omega_2 = H*^-1 Hbar* - I,
              a_1 = Omega_2 qdd_db + H*^-1 (nbar* - n* + J_c^T F_da + D_b),
    follower: Omega_2 = K_pp J_a (H_a^-1 Hbar_a - I) J_a^-1 K_pp^-1,
              a_1 = K_pp J_a H_a^-1 ((Hbar_a - H_a) beta_d + nbar_a - n_a + D_a)
                    - K_pp (xdd_c - Jdot_a J_a^-1 xd_c),

with a_2 = -K_p Omega_2, a_3 = -K_d Omega_2, and eq 33 gives b_i = |a_i| / (1 - |Omega_2|).
|Omega_2| < 1 is condition eq 34. These are worst cases of the sampled points, not proofs.
In space the same formulas hold with 6-D twists; a redundant follower uses J^+ for J^-1
(its null-space posture term is left out of beta_d).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .. import budget as sizes
from ..budget import Budget
from ..errors import ScenarioError
from ..keys import HUGE, TINY
from ..kinematics import solve_ik
from ..model import invert_jacobian
from ..parameters import set_parameters
from ..scenario import Scenario
from .gains import RobustGains

if TYPE_CHECKING:
    from ..build import Run


@dataclass(frozen=True)
class RobustBounds:
    """b1, b2, b3 of eq 33 for one arm and the largest |Omega_2| met (eq 34)."""

    b1: float
    b2: float
    b3: float
    eq34_max: float


def estimate_bounds(
    scenario: Scenario,
    parameter_bounds: dict[str, tuple[float, float]],
    *,
    samples: int = 40,
    disturbance_bound: tuple[np.ndarray, np.ndarray] | None = None,
    budget: Budget | None = None,
) -> dict[str, RobustBounds]:
    """b1..b3 for the leader and the follower of a scenario, over a box of true parameters.

    ``parameter_bounds`` maps parameter names (``object.mass``) to (low, high) true values;
    ``disturbance_bound`` is the largest |D_b|, |D_a| per joint (default: the scenario's
    pulses added up). ``budget`` limits the samples' memory and work (:mod:`coopctrl.budget`).
    """
    from ..build import build_run

    for name, (low, high) in parameter_bounds.items():
        if not (TINY <= low <= high <= HUGE):
            raise ScenarioError(
                f"bounds of '{name}' must satisfy {TINY:g} <= low <= high <= {HUGE:g},"
                f" got {low}, {high}",
                key=name,
                value=(low, high),
            )
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 2:
        raise ScenarioError(f"samples must be a whole number >= 2, got {samples!r}", value=samples)
    budget = budget or Budget()
    run = build_run(scenario, "inverse-dynamics", budget=budget)
    controller, truth = run.controller, run.plant.system
    nominal = controller.system
    K_pp = run.plant.stiffness
    corners = list(itertools.product(*parameter_bounds.values())) or [()]
    times = np.linspace(0.0, run.duration, samples)
    seeds = sum(_seed_count(a, b) for a, b in itertools.pairwise(times))
    budget.check(
        sizes.bounds(
            samples, len(corners), truth.leader.nv, truth.follower.nv, truth.task.dim, seeds
        )
    )
    names = list(parameter_bounds)
    if disturbance_bound is None:
        d_b = np.zeros(truth.leader.nv)
        d_a = np.zeros(truth.follower.nv)
        for arm, _, _, torque in run.pulses:
            target = d_b if arm == "leader" else d_a
            target += np.abs(torque)
        disturbance_bound = (d_b, d_a)
    d_b, d_a = disturbance_bound
    position, force = controller.position_gains, controller.force_gains
    states = path_states(run, times)
    worst = {"leader": np.zeros(4), "follower": np.zeros(4)}
    for corner in corners:
        plant = truth.copy()
        set_parameters(plant, dict(zip(names, corner, strict=True)))
        for state in states:
            omega2, a1_norm = _leader_terms(plant, nominal, state, d_b)
            _worst(worst["leader"], omega2, a1_norm, position.K_pb, position.K_db)
            omega2_f, a1_norm_f = _follower_terms(plant, nominal, state, K_pp, d_a)
            _worst(worst["follower"], omega2_f, a1_norm_f, force.K_pf, force.K_df)
    return {arm: RobustBounds(*values[:3], values[3]) for arm, values in worst.items()}


class PathState(NamedTuple):
    """The desired motion at one time: the leader's reference, F_da, the follower's pose."""

    t: float
    q_b: np.ndarray
    qd_b: np.ndarray
    qdd_b: np.ndarray
    F_d: np.ndarray
    Fd_d: np.ndarray
    Fdd_d: np.ndarray
    q_a: np.ndarray
    qd_a: np.ndarray
    xd_c: np.ndarray
    xdd_c: np.ndarray
    J_c: np.ndarray


#: Longest time [s] between two IK solves of one chain: each solve starts from the last
#: pose, and one that starts too far from the next may not converge (fig2 stretched to
#: 100 s and sampled 101 times failed at 73 s). Samples further apart are joined by
#: solves in between, whose poses only seed the next. 0.1 s is the spacing of eq 34's
#: 101 samples over a shipped 10 s run, which therefore solve nothing in between.
MAX_IK_GAP = 0.1


def path_states(run: Run, times: np.ndarray, reference=None) -> list[PathState]:
    """The desired motion of ``run`` at ``times`` under perfect tracking (eq 7, 18).

    The leader follows q_db of ``reference`` (default the controller's, whose warm start
    this moves); the follower's tool sits at the contact point displaced by F_da / K_pp
    (IK from the previous sample) and moves with it. Samples more than
    :data:`MAX_IK_GAP` apart are joined by IK solves in between.
    """
    controller, truth = run.controller, run.plant.system
    reference = controller.leader_reference if reference is None else reference
    K_pp = run.plant.stiffness
    tool = truth.follower.tool_frame_id

    def solve(t: float, q_a: np.ndarray) -> tuple:
        q_b, qd_b, qdd_b = reference.evaluate(t)
        forces = controller.force_reference.evaluate(t)
        contact, J_c, J_c_dot = truth.contact_kinematics(q_b, qd_b)
        target = truth.task.displaced(contact, forces[0] / K_pp)
        q_a = solve_ik(truth, "follower", tool, target, q_a, what=f"follower at t = {t:.2f} s")
        return q_b, qd_b, qdd_b, forces, J_c, J_c_dot, q_a

    states = []
    q_a = run.plant.q_follower.copy()
    previous = None
    for t in map(float, times):
        for between in _seed_times(previous, t):
            q_a = solve(between, q_a)[-1]
        previous = t
        q_b, qd_b, qdd_b, (F_d, Fd_d, Fdd_d), J_c, J_c_dot, q_a = solve(t, q_a)
        xd_c = J_c @ qd_b
        xdd_c = J_c @ qdd_b + J_c_dot @ qd_b
        _, J_a, _ = truth.tool_kinematics(q_a, np.zeros_like(q_a))
        qd_a = invert_jacobian(J_a, "follower tool") @ (xd_c + Fd_d / K_pp)
        states.append(PathState(t, q_b, qd_b, qdd_b, F_d, Fd_d, Fdd_d, q_a, qd_a, xd_c, xdd_c, J_c))
    return states


def _seed_times(previous: float | None, t: float) -> np.ndarray:
    """The times strictly between ``previous`` and ``t`` at which :func:`path_states`
    solves only to seed the next solve: none when they are within MAX_IK_GAP."""
    if previous is None:
        return np.empty(0)
    return np.linspace(previous, t, _seed_count(previous, t) + 2)[1:-1]


def _seed_count(previous: float, t: float) -> int:
    """How many seeding solves :func:`_seed_times` puts between ``previous`` and ``t``."""
    return max(math.ceil((t - previous) / MAX_IK_GAP * (1 - 1e-9)), 1) - 1


def _leader_terms(plant, nominal, s: PathState, d_b: np.ndarray) -> tuple[np.ndarray, float]:
    """Omega_2 of the leader and |a_1| (with the disturbance bound) of eq 30."""
    H, n = plant.leader_dynamics(s.q_b, s.qd_b)
    H_bar, n_bar = nominal.leader_dynamics(s.q_b, s.qd_b)
    omega2 = np.linalg.solve(H, H_bar) - np.eye(len(s.q_b))
    a1 = omega2 @ s.qdd_b + np.linalg.solve(H, n_bar - n + s.J_c.T @ s.F_d)
    return omega2, float(np.linalg.norm(a1) + np.linalg.norm(np.linalg.solve(H, d_b)))


def _follower_terms(plant, nominal, s: PathState, K_pp, d_a) -> tuple[np.ndarray, float]:
    """Omega_2 of the follower and |a_1| (with the disturbance bound) of eq 30."""
    H_a, n_a = plant.follower_dynamics(s.q_a, s.qd_a)
    H_a_bar, n_a_bar = nominal.follower_dynamics(s.q_a, s.qd_a)
    _, J_a, J_a_dot = plant.tool_kinematics(s.q_a, s.qd_a)
    J_inv = invert_jacobian(J_a, "follower tool")  # J^+ for a redundant arm
    beta = J_inv @ (s.Fdd_d / K_pp - J_a_dot @ (J_inv @ (s.Fd_d / K_pp)))
    inner = np.linalg.solve(H_a, H_a_bar) - np.eye(len(s.q_a))
    omega2 = (K_pp[:, None] * (J_a @ inner @ J_inv)) / K_pp[None, :]
    map_ = K_pp[:, None] * (J_a @ np.linalg.inv(H_a))
    a1 = map_ @ ((H_a_bar - H_a) @ beta + n_a_bar - n_a)
    a1 -= K_pp * (s.xdd_c - J_a_dot @ (J_inv @ s.xd_c))
    return omega2, float(np.linalg.norm(a1) + np.linalg.norm(map_ @ d_a))


#: Samples of the pre-run check of eq 34 (:func:`eq34_along_path`) over the run.
EQ34_SAMPLES = 101
_EQ34_CACHED = 256  # scenarios whose check is kept
_EQ34_CACHE: dict[str, dict[str, Eq34Arm]] = {}
_PATH_CACHE: dict[str, list[PathState]] = {}  # per desired motion (build.motion_digest)


class Eq34Arm(NamedTuple):
    """Condition eq 34 for one arm along the path: its largest |Omega_2|, and when."""

    worst: float  # max over the samples of the spectral norm of Omega_2
    worst_time_s: float
    first_failure_s: float | None  # the first sample with |Omega_2| >= 1, if any


def eq34_along_path(run: Run, samples: int = EQ34_SAMPLES) -> dict[str, Eq34Arm]:
    """|Omega_2| of eq 30 per arm at ``samples`` times of the run's desired motion.

    As ``coopctrl bounds`` computes it (:func:`estimate_bounds`), with the plant's true
    parameters in effect at each time (a parameter step counts from its time) against
    the controller's model, Pbar. Eq 34 asks |Omega_2| < 1: where it fails, no robust
    bound rho of eq 32 exists. Cached per scenario (its digest): a sweep pays once; the
    joint states along the path (IK, no inertia in them) are cached per desired motion,
    so a sweep over the object's parameters computes them once.
    """
    from ..build import leader_reference, motion_digest
    from ..compiled import eq34_norms

    digest = run.scenario.digest()
    if digest in _EQ34_CACHE:
        return _EQ34_CACHE[digest]
    nominal, truth = run.controller.system, run.plant.system
    stepped, step = truth.copy(), run.scenario.object.step
    if step is not None:
        set_parameters(stepped, step.values())
    motion = f"{motion_digest(run.scenario)}:{samples}"
    if motion not in _PATH_CACHE:
        reference = leader_reference(run.scenario, nominal, run.object_path)
        states = path_states(run, np.linspace(0.0, run.duration, samples), reference)
        _remember(_PATH_CACHE, motion, states)
    states = _PATH_CACHE[motion]
    times = np.array([state.t for state in states])
    q_b = np.array([state.q_b for state in states])
    q_a = np.array([state.q_a for state in states])
    after = times >= step.t if step is not None else np.zeros(len(times), dtype=bool)
    omega = np.empty((len(times), 2))
    for rows, plant in ((~after, truth), (after, stepped)):
        if rows.any():
            omega[rows] = eq34_norms(plant, nominal, run.plant.stiffness, q_b[rows], q_a[rows])
    norms = {
        arm: [(float(value), float(t)) for value, t in zip(omega[:, column], times, strict=True)]
        for column, arm in enumerate(("leader", "follower"))
    }
    result = {}
    for arm, values in norms.items():
        worst, when = max(values)
        failing = [t for value, t in values if value >= 1.0]
        result[arm] = Eq34Arm(worst, when, failing[0] if failing else None)
    _remember(_EQ34_CACHE, digest, result)
    return result


_EQ33_CACHE: dict[str, dict[str, RobustBounds]] = {}


def box_bounds(scenario: Scenario) -> dict[str, RobustBounds] | None:
    """b1..b3 that eq 33 asks over the scenario's ``[parameter_box]`` (None: no box).

    :func:`estimate_bounds` over the box's corners and ``samples`` points of the motion.
    Cached per scenario with the box's own parameters left out of ``[object]``: the
    truth inside the box does not change the bounds, so the runs of a sweep over the
    object's parameters within one box pay once.
    """
    box = scenario.parameter_box
    if not box.parameters:
        return None
    data = scenario.as_dict()
    covered = {name.removeprefix("object.") for name in box.parameters}
    thing = dict(data.get("object") or {})
    if isinstance(thing.get("step"), dict):
        thing["step"] = {k: v for k, v in thing["step"].items() if k not in covered}
    data["object"] = {k: v for k, v in thing.items() if k not in covered}
    for label in ("name", "description", "uncertainty", "path_check"):
        data.pop(label, None)
    digest = hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()
    if digest not in _EQ33_CACHE:
        found = estimate_bounds(scenario, box.ranges(), samples=box.samples)
        _remember(_EQ33_CACHE, digest, found)
    return _EQ33_CACHE[digest]


def eq33_report(scenario: Scenario, robust: dict[str, RobustGains]) -> dict:
    """Whether the robust gains in use (by arm) meet eq 33 over the scenario's box: per
    arm the required and the used b1..b3, the largest |Omega_2| met (eq 34) and
    ``satisfied`` (every b at least the required one and eq 34 holding). Without a box,
    ``box`` is None and ``reason`` says so."""
    found = box_bounds(scenario)
    if found is None:
        return {
            "box": None,
            "reason": "the scenario states no [parameter_box]: the robust gains are not"
            " checked against eq 33, and eq 37's region is not a guarantee",
        }
    report: dict = {
        "box": {name: list(span) for name, span in scenario.parameter_box.ranges().items()},
        "samples": scenario.parameter_box.samples,
    }
    for arm, gains in robust.items():
        need = found[arm]
        used = {"b1": gains.b1, "b2": gains.b2, "b3": gains.b3}
        holds = need.eq34_max < 1.0  # else no finite b1..b3 exist (eq 32)
        required = {"b1": need.b1, "b2": need.b2, "b3": need.b3} if holds else None
        report[arm] = {
            "required": required,
            "in_use": used,
            "eq34_max": need.eq34_max,
            "satisfied": bool(holds and all(used[b] >= required[b] for b in used)),
        }
        if not holds:
            report[arm]["reason"] = "eq 34 fails in the box: no finite b1..b3 exist"
    return report


def _remember(cache: dict, key: str, value) -> None:
    """Keep ``value`` under ``key``, dropping the oldest entry beyond _EQ34_CACHED."""
    if len(cache) >= _EQ34_CACHED:
        cache.pop(next(iter(cache)))
    cache[key] = value


def eq34_warning(check: dict[str, Eq34Arm]) -> str:
    """A one-line warning naming the arms and times where eq 34 fails, or ''."""
    failing = [
        f"the {arm} from t = {value.first_failure_s:.2f} s (|Omega_2| up to"
        f" {value.worst:.3f} at t = {value.worst_time_s:.2f} s)"
        for arm, value in check.items()
        if value.first_failure_s is not None
    ]
    if not failing:
        return ""
    return (
        "before the run: condition eq 34 (|Omega_2| < 1) fails along the path for"
        f" {'; '.join(failing)}; the robust bound rho of eq 32 does not exist there"
        " (estimate.initial nearer the truth, heavier arms or a lighter object help)"
    )


def _worst(store: np.ndarray, omega2: np.ndarray, a1: float, K_p: float, K_d: float) -> None:
    """Fold one sample into the running maxima [b1, b2, b3, |Omega_2|] (eq 33)."""
    size = float(np.linalg.norm(omega2, 2))
    store[3] = max(store[3], size)
    if size >= 1.0:
        store[:3] = np.inf
        return
    scale = 1.0 / (1.0 - size)
    store[:3] = np.maximum(store[:3], scale * np.array([a1, K_p * size, K_d * size]))


__all__ = [
    "EQ34_SAMPLES",
    "Eq34Arm",
    "RobustBounds",
    "eq34_along_path",
    "eq34_warning",
    "estimate_bounds",
    "path_states",
]
