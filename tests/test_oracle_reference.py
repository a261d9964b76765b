"""The leader's reference (coopctrl.reference, computed by the core: core/reference.cpp
and core/task_space.cpp ``tool_motion``) against its Python statement
(tests/oracle_reference.py).

Seeded random object motions and tool offsets for the tool's motion (plane and space);
then q_db, qd_db, qdd_db along each shipped case's path from a perturbed start, on the
control period's grid (where the core starts its IK from the Stormer prediction) and off
it, for a planar leader (fig2), a square spatial one (ur5_box) and a redundant one with
held joints (panda_box). The IK's solutions meet a tolerance of 1e-12 on the tool's
error, so the two agree to REFERENCE_ATOL, not to the last bit. Then the warm start
handed from one reference to another, and the refusals.
"""

from __future__ import annotations

import numpy as np
import oracle_reference as oracle
import pinocchio as pin
import pytest

from coopctrl.build import build_run
from coopctrl.errors import DimensionError, ReachabilityError
from coopctrl.reference import LeaderReference, SpatialLeaderReference
from coopctrl.scenario import load_scenario
from coopctrl.twins import ArmTwin, require_core

SEEDS = (0, 1, 2)
#: The tool's motion: the same formulas in another order of operations.
MOTION_RTOL = 1e-13
#: q_db, qd_db, qdd_db: two IK solutions within 1e-12 of one target, and their rates.
REFERENCE_ATOL = 1e-9
CASES = ("fig2", "ur5_box", "panda_box")


@pytest.fixture(scope="module")
def runs():
    return {case: build_run(load_scenario(case), "adaptive-robust") for case in CASES}


def _random_placement(rng) -> pin.SE3:
    return pin.SE3(pin.rpy.rpyToMatrix(*rng.uniform(-np.pi, np.pi, 3)), rng.normal(0, 0.3, 3))


@pytest.mark.parametrize("seed", SEEDS)
def test_planar_tool_motion_is_the_oracles(seed):
    rng = np.random.default_rng(seed)
    tool = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, rng.uniform(-np.pi, np.pi)), rng.normal(0, 0.3, 3))
    x, xd, xdd = (rng.normal(0.0, 1.0, 3) for _ in range(3))
    placement, pose, rate, acceleration = require_core().tool_motion(
        False, tool.homogeneous, x, xd, xdd
    )
    assert placement is None
    expected = oracle.planar_tool_motion(tool, x.tolist(), xd.tolist(), xdd.tolist())
    for name, got, want in zip(("pose", "rate", "acceleration"), (pose, rate, acceleration),
                               expected, strict=True):  # fmt: skip
        np.testing.assert_allclose(got, want, rtol=MOTION_RTOL, atol=MOTION_RTOL, err_msg=name)


@pytest.mark.parametrize("seed", SEEDS)
def test_spatial_tool_motion_is_the_oracles(seed):
    rng = np.random.default_rng(seed)
    tool = _random_placement(rng)
    x = np.concatenate([rng.normal(0.0, 0.5, 3), rng.uniform(-1.5, 1.5, 3)])
    xd, xdd = rng.normal(0.0, 1.0, 6), rng.normal(0.0, 2.0, 6)
    placement, pose, twist, acceleration = require_core().tool_motion(
        True, tool.homogeneous, x, xd, xdd
    )
    assert pose is None
    body, body_twist, body_acceleration = oracle.pose_motion(x, xd, xdd)
    want = oracle.rigid_point_motion(body, body_twist, body_acceleration, tool)
    np.testing.assert_allclose(placement, want[0].homogeneous, rtol=0, atol=MOTION_RTOL)
    np.testing.assert_allclose(twist, want[1], rtol=MOTION_RTOL, atol=MOTION_RTOL)
    np.testing.assert_allclose(acceleration, want[2], rtol=MOTION_RTOL, atol=MOTION_RTOL)


def _fresh(run, q_guess):
    """A new reference of ``run``'s kind, from ``q_guess``."""
    reference = run.controller.leader_reference
    if isinstance(reference, SpatialLeaderReference):
        return SpatialLeaderReference(
            reference.system, reference.object_path, q_guess, reference.held_joints
        )
    return LeaderReference(reference.system, reference.object_path, q_guess)


def _times(rng, period):
    """Twelve calls on the control period's grid, then six off it."""
    start = rng.uniform(0.0, 8.0)
    grid = [start + k * period for k in range(12)]
    return grid + sorted(rng.uniform(grid[-1], grid[-1] + 0.5, 6).tolist())


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("case", CASES)
def test_reference_is_the_oracles(runs, case, seed):
    rng = np.random.default_rng(seed)
    run = runs[case]
    start = run.controller.leader_reference.q_guess
    mine = _fresh(run, start)
    theirs = _fresh(run, start)  # the oracle runs on this one's state
    period = run.controller.period
    for t in _times(rng, period):
        got = mine.evaluate(t)
        expected = oracle.evaluate(theirs, t, period)
        for name, a, b in zip(("q_db", "qd_db", "qdd_db"), got, expected, strict=True):
            np.testing.assert_allclose(
                a, b, rtol=0, atol=REFERENCE_ATOL, err_msg=f"{name} at t = {t}"
            )
    if case == "panda_box":  # the held joints stay where they started, at rest
        free = mine.free
        held = np.setdiff1d(np.arange(len(start)), free)
        q, qd, qdd = mine.evaluate(9.0)
        np.testing.assert_array_equal(q[held], start[held])
        np.testing.assert_array_equal(qd[held], 0.0)
        np.testing.assert_array_equal(qdd[held], 0.0)


@pytest.mark.parametrize("case", CASES)
def test_warm_start_carries_a_reference_on(runs, case):
    # A reference continued from another's warm start computes what the other computes
    # next, bit for bit (the Stormer start included).
    run = runs[case]
    period = run.controller.period
    first = _fresh(run, run.controller.leader_reference.q_guess)
    for k in range(6):
        first.evaluate(k * period)
    known, recent = first.warm_start()
    assert known and len(recent) == 4
    second = _fresh(run, np.zeros_like(first.q_guess))
    second.resume(first.q_guess, known, recent)
    for got, expected in zip(second.evaluate(6 * period), first.evaluate(6 * period), strict=True):
        np.testing.assert_array_equal(got, expected)


def test_a_new_guess_forgets_the_last_solution(runs):
    run = runs["fig2"]
    reference = _fresh(run, run.controller.leader_reference.q_guess)
    for k in range(5):
        reference.evaluate(k * 1e-3)
    reference.q_guess = reference.q_guess + 0.01
    assert reference.warm_start() == (False, [])


def test_unreachable_path_is_a_reachability_error_naming_the_time(runs):
    run = runs["fig2"]
    reference = run.controller.leader_reference
    far = type(reference.object_path)(
        tuple(
            type(c)(c.start + 50.0, c.end + 50.0, c.duration, c.terms) if i == 0 else c
            for i, c in enumerate(reference.object_path.coordinates)
        )
    )
    lost = LeaderReference(reference.system, far, reference.q_guess)
    with pytest.raises(ReachabilityError, match=r"leader at t = 0\.250 s: inverse kinematics"):
        lost.evaluate(0.25)


def test_bad_guess_and_history_are_refused(runs):
    run = runs["ur5_box"]
    reference = run.controller.leader_reference
    with pytest.raises(DimensionError, match="q_guess must be 6 finite numbers"):
        _fresh(run, np.zeros(5))
    with pytest.raises(DimensionError, match="q_guess must be 6 finite numbers"):
        reference.q_guess = np.full(6, np.nan)
    bound = require_core().LeaderReference(
        ArmTwin.of(reference.system.leader),
        reference.system.leader.tool_frame_id,
        True,
        pin.SE3.Identity().homogeneous,
        None,
    )
    with pytest.raises(ValueError, match="history: expected at most 4 rows of 19 numbers"):
        bound.restore(np.zeros(6), np.zeros((2, 5)))
    with pytest.raises(ValueError, match="q_guess: expected a vector of 6 numbers"):
        bound.restart(np.zeros(7))
    with pytest.raises(ValueError, match="x: expected a vector of 6 numbers"):
        bound.evaluate(0.0, np.zeros(3), np.zeros(6), np.zeros(6))


def test_a_loop_takes_the_warm_start_of_its_own_reference_only(runs):
    # The loop and the Python reference hand the warm start core to core
    # (Loop.take_reference, give_reference): only between references of one arm and task.
    fig2, ur5 = runs["fig2"].controller, runs["ur5_box"].controller
    fig2.step(runs["fig2"].plant.measure())  # builds its CoreController
    loop = fig2.core.loop
    with pytest.raises(ValueError, match="differ in their arm, grasp, task or free joints"):
        loop.take_reference(ur5.leader_reference.core())
    with pytest.raises(ValueError, match="differ in their arm, grasp, task or free joints"):
        loop.give_reference(ur5.leader_reference.core())
    reference = _fresh(runs["fig2"], fig2.leader_reference.q_guess)
    for k in range(5):
        reference.evaluate(k * 1e-3)
    loop.take_reference(reference.core())
    other = _fresh(runs["fig2"], np.zeros(3))
    loop.give_reference(other.core())
    assert other.warm_start()[0] and len(other.warm_start()[1]) == 4
    np.testing.assert_array_equal(other.q_guess, reference.q_guess)


@pytest.mark.parametrize("case", CASES)
def test_on_the_grid_each_call_takes_one_jacobian_pass(runs, case):
    # The Stormer start (spatial references have it too) lands within the IK's tolerance:
    # the IK only checks it, so a call on the period's grid makes one Jacobian pass.
    run = runs[case]
    reference = _fresh(run, run.controller.leader_reference.q_guess)
    twin = ArmTwin.of(reference.system.leader)
    for k in range(4):
        reference.evaluate(k * run.controller.period)
    before, calls = twin.calls()["computeJointJacobians"], 200
    for k in range(4, 4 + calls):
        reference.evaluate(k * run.controller.period)
    passes = twin.calls()["computeJointJacobians"] - before
    assert calls <= passes <= 1.05 * calls + 2


@pytest.mark.parametrize("rows", [0, 2])
def test_a_resumed_solution_computes_its_kinematics_once_when_needed(runs, rows):
    # resume(q, known=True, rows) with too few rows to predict: the next IK starts at q
    # with q's kinematics, computed then (one pass), as a fresh reference at q would.
    run = runs["ur5_box"]
    period = run.controller.period
    first = _fresh(run, run.controller.leader_reference.q_guess)
    for k in range(6):
        first.evaluate(k * period)
    _, recent = first.warm_start()
    resumed = _fresh(run, np.zeros(6))
    resumed.resume(first.q_guess, True, recent[len(recent) - rows :])
    fresh = _fresh(run, first.q_guess)
    twin = ArmTwin.of(resumed.system.leader)

    def passes(reference):
        before = twin.calls()["computeJointJacobians"]
        out = reference.evaluate(6 * period + 0.3)  # off the grid: no prediction
        return out, twin.calls()["computeJointJacobians"] - before

    (got, mine), (expected, theirs) = passes(resumed), passes(fresh)
    for a, b in zip(got, expected, strict=True):
        np.testing.assert_array_equal(a, b)
    assert mine == theirs >= 2  # the start's kinematics once, then the iterations'
    assert resumed.warm_start()[0]


def test_a_changed_model_rebuilds_the_core_reference_with_its_state(runs):
    # An in-place edit bumps Arm.revision: the next call builds a new core reference on
    # the new twin, from where the old one stood (its warm start carried over).
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    reference = run.controller.leader_reference
    period = run.controller.period
    for k in range(6):
        reference.evaluate(k * period)
    before, state = reference.core(), reference.warm_start()
    control = _fresh(run, reference.q_guess)
    control.resume(reference.q_guess, *state)
    reference.system.leader.revision += 1
    assert reference.core() is not before
    known, recent = reference.warm_start()
    assert known == state[0] and len(recent) == len(state[1])
    for a, b in zip(reference.evaluate(6 * period), control.evaluate(6 * period), strict=True):
        np.testing.assert_array_equal(a, b)


def test_the_cores_failure_codes_are_the_errors_python_raises():
    from coopctrl import errors, twins

    assert set(twins.FAILURES) == {"divergence", "singularity", "state", "reachability"}
    assert len(set(twins.FAILURES.values())) == 4 and 0 not in twins.FAILURES.values()
    expected = {
        "divergence": errors.DivergenceError,
        "singularity": errors.SingularityError,
        "state": errors.StateError,
        "reachability": errors.ReachabilityError,
    }
    for name, code in twins.FAILURES.items():
        assert twins.failure_error(code) is expected[name]
    assert twins.failure_error(99) is errors.CoopCtrlError


def test_a_warm_start_of_the_wrong_shape_is_refused(runs):
    run = runs["fig2"]
    reference = _fresh(run, run.controller.leader_reference.q_guess)
    q = reference.q_guess
    with pytest.raises(DimensionError, match=r"each row of recent must be \(t, q, qd, qdd\)"):
        reference.resume(q, True, [(0.0, q, np.zeros(2), np.zeros(3))])
