"""The inverse kinematics (coopctrl.kinematics, computed by the core: core/reference.hpp
``newton_ik``) against its Python statement (tests/oracle_kinematics.py).

Seeded random targets, reached from a perturbed configuration, for a planar arm (fig2),
a square spatial one (ur5_box), a redundant one with some joints held (panda_box's
leader, as its reference holds them) and a redundant one clamped into its limits (the
start pose's second try): the core and the oracle take the same iterations, so their
solutions agree to 1e-12, a redundant arm's too (its steps are solved in J's row space,
where round-off is not amplified along the null space: 6e-15 apart over 20 targets;
1e-10 with the normal equations).
Then each iterate, clamped ones too, and the binding's refusals. A target out of reach
fails in both.
"""

from __future__ import annotations

import numpy as np
import oracle_kinematics as oracle
import pinocchio as pin
import pytest

from coopctrl.build import build_run
from coopctrl.errors import ReachabilityError
from coopctrl.kinematics import newton_ik, newton_ik_spatial
from coopctrl.scenario import load_scenario

SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def runs():
    return {
        case: build_run(load_scenario(case), "adaptive-robust")
        for case in ("fig2", "ur5_box", "panda_box")
    }


def _target(arm, q, rng, spatial):
    """The tool's pose at ``q`` moved a little: reachable from nearby."""
    q_goal = q + rng.normal(0.0, 0.1, len(q))
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q_goal)
    placement = data.oMf[arm.tool_frame_id]
    if spatial:
        return placement.copy()
    R = placement.rotation
    return np.array(
        [placement.translation[0], placement.translation[1], np.arctan2(R[1, 0], R[0, 0])]
    )


@pytest.mark.parametrize("seed", SEEDS)
def test_planar_ik_is_the_oracles(runs, seed):
    rng = np.random.default_rng(seed)
    arm = runs["fig2"].controller.system.leader
    q0 = runs["fig2"].plant.q_leader
    target = _target(arm, q0, rng, spatial=False)
    mine = newton_ik(
        arm, runs["fig2"].controller.system.task, arm.tool_frame_id, target, q0, what=str
    )
    solved, q, error = oracle.newton_ik(arm, arm.tool_frame_id, target, q0, spatial=False)
    assert solved
    np.testing.assert_allclose(mine.q, q, rtol=0, atol=1e-9, err_msg="planar IK: q")
    assert np.linalg.norm(mine.error) < 1e-12 and np.linalg.norm(error) < 1e-12


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize(
    ("case", "role", "held"),
    [("ur5_box", "leader", False), ("panda_box", "leader", True), ("panda_box", "follower", False)],
    ids=["ur5-square", "panda-held-joints", "panda-redundant-clamped"],
)
def test_spatial_ik_is_the_oracles(runs, case, role, held, seed):
    rng = np.random.default_rng(seed)
    run = runs[case]
    arm = run.controller.system.arm(role)
    q0 = getattr(run.plant, f"q_{role}")
    free = run.controller.leader_reference.free if held else None
    clamped = case == "panda_box" and role == "follower"
    if free is None:
        target = _target(arm, q0, rng, spatial=True)
    else:  # a target the free joints alone reach: move only those
        moved = q0.copy()
        moved[free] += rng.normal(0.0, 0.1, len(free))
        data = arm.model.createData()
        pin.framesForwardKinematics(arm.model, data, moved)
        target = data.oMf[arm.tool_frame_id].copy()
    mine = newton_ik_spatial(
        arm, arm.tool_frame_id, target, q0, free=free, clamped=clamped, what=str
    )
    theirs = oracle.newton_ik(
        arm, arm.tool_frame_id, target, q0, spatial=True, free=free, clamped=clamped
    )
    assert theirs[0], "the oracle did not reach the target"
    q = theirs[1]
    np.testing.assert_allclose(mine.q, q, rtol=0, atol=1e-12, err_msg=f"{case} {role}: q")
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, mine.q)
    reached = oracle.pose_error(data.oMf[arm.tool_frame_id], target, spatial=True)
    assert np.linalg.norm(reached) < 1e-12
    if clamped:
        assert np.all(mine.q >= arm.model.lowerPositionLimit) and np.all(
            mine.q <= arm.model.upperPositionLimit
        )


def test_a_target_out_of_reach_fails_in_both(runs):
    run = runs["ur5_box"]
    arm = run.controller.system.leader
    q0 = run.plant.q_leader
    far = pin.SE3(np.eye(3), np.array([5.0, 0.0, 0.0]))
    with pytest.raises(ReachabilityError, match="did not reach the placement"):
        newton_ik_spatial(arm, arm.tool_frame_id, far, q0, what=lambda: "test")
    assert not oracle.newton_ik(arm, arm.tool_frame_id, far, q0, spatial=True)[0]


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("case", ["fig2", "ur5_box", "panda_box"])
def test_each_iterate_is_the_oracles(runs, case, seed):
    # Three iterations from a start far from the target: the core's iterate and error
    # (through the binding coopctrl.kinematics calls) are the oracle's, step by step.
    from coopctrl import twins

    rng = np.random.default_rng(seed)
    run = runs[case]
    arm = run.controller.system.leader
    spatial = case != "fig2"
    q0 = run.plant.q_leader
    target = _target(arm, q0, rng, spatial)
    start = q0 + rng.normal(0.0, 0.3, len(q0))
    for iterations in (1, 2, 3):
        solved, q, error = oracle.newton_ik(
            arm, arm.tool_frame_id, target, start, spatial=spatial, max_iterations=iterations
        )
        core = twins.core.newton_ik(
            twins.ArmTwin.of(arm), arm.tool_frame_id, spatial,
            None if spatial else target, target.homogeneous if spatial else np.eye(4),
            start, None, 1e-12, iterations, None, None,
        )  # fmt: skip
        assert not solved and not core[0]
        np.testing.assert_allclose(core[1], q, rtol=0, atol=1e-9, err_msg=f"iterate {iterations}")
        np.testing.assert_allclose(core[5], error, rtol=0, atol=1e-9, err_msg=f"error {iterations}")


@pytest.mark.parametrize("seed", SEEDS)
def test_a_clamped_iterate_is_the_oracles(runs, seed):
    # panda_box's follower from a start beyond its upper limits: each clamped iterate (the
    # start pose's second try) is the oracle's, and lies within the limits.
    from coopctrl import twins

    rng = np.random.default_rng(seed)
    run = runs["panda_box"]
    arm = run.controller.system.follower
    low, high = arm.model.lowerPositionLimit, arm.model.upperPositionLimit
    q0 = run.plant.q_follower
    target = _target(arm, q0, rng, spatial=True)
    start = q0 + rng.normal(0.0, 0.1, 7)
    beyond = rng.choice(7, 2, replace=False)
    start[beyond] = high[beyond] + 0.2
    for iterations in (1, 2, 3):
        _, q, _ = oracle.newton_ik(
            arm, arm.tool_frame_id, target, start, spatial=True, clamped=True,
            max_iterations=iterations,
        )  # fmt: skip
        core = twins.core.newton_ik(
            twins.ArmTwin.of(arm), arm.tool_frame_id, True, None, target.homogeneous, start,
            None, 1e-12, iterations, low, high,
        )  # fmt: skip
        np.testing.assert_allclose(core[1], q, rtol=0, atol=1e-9, err_msg=f"iterate {iterations}")
        assert np.all(core[1] >= low) and np.all(core[1] <= high)
    assert np.any(np.isclose(core[1], high, rtol=0, atol=1e-15))  # a joint held at its limit


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"max_iterations": 0}, "max_iterations: expected at least 1"),
        ({"free": []}, "free: no joint to move"),
        ({"free": [0, 0]}, "free: joint 0 is not one of the 6 joints, or named twice"),
        ({"free": [9]}, "free: joint 9 is not one of the 6 joints"),
        ({"lower": np.zeros(6)}, "lower, upper: give both limits or neither"),
        ({"q": np.zeros(5)}, "q: expected a vector of 6 numbers, got an array of shape"),
    ],
)
def test_the_ik_binding_refuses_bad_arguments(runs, change, message):
    from coopctrl import twins

    arm = runs["ur5_box"].controller.system.leader
    arguments = {
        "arm": twins.ArmTwin.of(arm), "k": arm.tool_frame_id, "spatial": True, "goal": None,
        "target": np.eye(4), "q": np.zeros(6), "free": None, "tolerance": 1e-12,
        "max_iterations": 10, "lower": None, "upper": None,
    }  # fmt: skip
    with pytest.raises(ValueError, match=f"^{message}"):
        twins.core.newton_ik(**(arguments | change))


def test_the_planar_ik_refuses_a_spatial_task(runs):
    from coopctrl.errors import CoopCtrlError

    run = runs["ur5_box"]
    arm = run.controller.system.leader
    with pytest.raises(CoopCtrlError, match="newton_ik solves the planar task"):
        newton_ik(
            arm, run.controller.system.task, arm.tool_frame_id, np.zeros(6), np.zeros(6), what=str
        )


@pytest.mark.parametrize(
    ("change", "error", "message"),
    [
        ({"q": np.zeros(5)}, "DimensionError", r"q has shape \(5,\); expected 6 joint positions"),
        ({"q": np.full(6, np.nan)}, "StateError", "the start and the target must be finite"),
        ({"free": [0.5, 1.2]}, "DimensionError", "free joints .* must be distinct indices"),
        ({"free": [1, 1]}, "DimensionError", "free joints .1, 1. must be distinct indices"),
        ({"frame": 10**6}, "ModelError", "frame 1000000 is not one of the model's"),
        ({"tolerance": -1.0}, "GainError", "tolerance must be a finite number > 0"),
        ({"max_iterations": 2.5}, "GainError", "max_iterations must be a whole number from 1"),
        ({"max_iterations": 0}, "GainError", "max_iterations must be a whole number from 1"),
        ({"max_iterations": 2**40}, "GainError", "max_iterations must be a whole number from 1"),
    ],
)
def test_the_ik_refuses_bad_input_with_typed_errors(runs, change, error, message):
    from coopctrl import errors

    run = runs["ur5_box"]
    arm = run.controller.system.leader
    target = _target(arm, run.plant.q_leader, np.random.default_rng(0), spatial=True)
    arguments = {"frame": arm.tool_frame_id, "q": run.plant.q_leader} | change
    with pytest.raises(getattr(errors, error), match=message):
        newton_ik_spatial(arm, arguments.pop("frame"), target, arguments.pop("q"), **arguments)
