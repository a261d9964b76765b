"""Any arm (issue 15): per-arm defaults, joint accelerations as pulses, start poses within
the joint limits, two arms of one robot, portable run records, eq 34 before the run.

Facts are checked against Pinocchio (forward kinematics, ABA) and the registry, not
against the code under test. The 10 s acceptance runs are marked slow.
"""

from __future__ import annotations

import json
import math
import shutil
import warnings

import numpy as np
import pinocchio as pin
import pytest

from coopctrl import build_system
from coopctrl.arms import ARMS
from coopctrl.build import build_run, held_joints, system_from_scenario
from coopctrl.control.bounds import eq34_along_path
from coopctrl.errors import (
    ModelError,
    PlacementError,
    ReachabilityError,
    ScenarioError,
    ScenarioValueError,
    UrdfError,
)
from coopctrl.experiment import execute
from coopctrl.kinematics import solve_within_limits, within_limits, wrapped_into_limits
from coopctrl.model import Arm, SystemSpec
from coopctrl.objects import box_urdf
from coopctrl.robots import dual_arm, example_robot_data_dir, load_model, resolve
from coopctrl.scenario import SCENARIO_DIR, load_scenario

#: Issue 15's acceptance cases (coopctrl/scenarios/arms/).
ARM_SCENARIOS = sorted(f"arms/{path.stem}" for path in (SCENARIO_DIR / "arms").glob("*.toml"))
MASS_TOLERANCE = 0.05  # the acceptance: final mass estimate within 5 %
POSE_TOL = 1e-9  # [m, rad] an IK solution's residual
SPEC_TOL = 1e-12
BOX = ([0.3, 0.2, 0.2], 4.0)
SPATIAL = {"task": "spatial", "gravity": [0.0, 0.0, -9.81]}


def _frame_rotation(system, name: str) -> np.ndarray:
    """Rotation of the object's frame ``name`` relative to its body frame."""
    frames = system.leader.model.frames
    body = frames[system.object_frame_id].placement
    return body.rotation.T @ frames[system.leader.model.getFrameId(name)].placement.rotation


def test_the_arms_scenarios_state_only_arms_and_bases():
    """Each differs from ur5_box in its arms, bases and comments only, and names no seed,
    held joint, box frame or torque."""
    for name in ARM_SCENARIOS:
        text = (SCENARIO_DIR / f"{name}.toml").read_text()
        for key in ("leader_guess", "follower_guess", "held_joints", "grasp_rpy", "torque"):
            assert f"{key} =" not in text, (name, key)
        scenario = load_scenario(name)
        reference = load_scenario("ur5_box")
        for table in ("sensor", "reference", "force_reference", "object", "estimate", "gains"):
            assert getattr(scenario, table) == getattr(reference, table), (name, table)
        assert scenario.robust == reference.robust and scenario.duration == reference.duration


def test_omitted_box_frames_come_from_each_arm():
    """A UR10 leader meets the box as the UR10's grasp_rpy says, an xArm7 follower as its
    contact_rpy says."""
    system = system_from_scenario(load_scenario("arms/ur10_xarm7_box"))
    np.testing.assert_allclose(
        _frame_rotation(system, "grasp"), pin.rpy.rpyToMatrix(*ARMS["ur10"].grasp_rpy), atol=1e-12
    )
    np.testing.assert_allclose(
        _frame_rotation(system, "contact"),
        pin.rpy.rpyToMatrix(*ARMS["xarm7"].contact_rpy),
        atol=1e-12,
    )


@pytest.fixture(scope="module")
def xarm7_run():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_run(load_scenario("arms/xarm7_box"))


def test_a_redundant_leader_holds_the_arm_s_joints_and_starts_within_limits(xarm7_run):
    run = xarm7_run
    assert held_joints(run.scenario, run.controller.system) == ARMS["xarm7"].held_joints
    leader = run.controller.system.leader
    held = leader.model.joints[leader.model.getJointId("joint3")].idx_v
    assert held not in run.controller.leader_reference.free
    for arm, q in ((leader, run.plant.q_leader), (run.plant.system.follower, run.plant.q_follower)):
        assert within_limits(arm.model, q)


def test_a_pulse_given_as_acceleration_accelerates_the_arm_at_rest_by_it(xarm7_run):
    """tau = H(q0) qdd: ABA with and without the pulse's peak torque differ by qdd."""
    run = xarm7_run
    starts = {"leader": run.plant.q_leader, "follower": run.plant.q_follower}
    given = {pulse.arm: pulse.acceleration for pulse in run.scenario.disturbance}
    for arm_name, _, _, torque in run.pulses:
        arm = run.plant.system.arm(arm_name)
        q, zero = starts[arm_name], np.zeros(arm.nv)
        gravity = pin.rnea(arm.model, arm.data, q, zero, zero).copy()
        qdd = pin.aba(arm.model, arm.data, q, zero, gravity + torque).copy()
        np.testing.assert_allclose(qdd, np.broadcast_to(given[arm_name], arm.nv), atol=1e-9)


@pytest.mark.parametrize(
    ("change", "error", "needle"),
    [
        ({"disturbance[0].acceleration": [1.0, 2.0]}, ScenarioValueError, "acceleration"),
        ({"disturbance[0].torque": [1.0] * 7}, ScenarioError, "one of torque"),
    ],
)
def test_a_pulse_needs_one_acceleration_per_joint_or_one_for_all_and_not_both(
    change, error, needle
):
    scenario = load_scenario("arms/xarm7_box")
    with pytest.raises(error, match=needle):
        build_run(scenario.override(change))


def test_wrapping_moves_only_joints_outside_their_limits_by_whole_turns():
    model = load_model(resolve("ur3"))  # elbow_joint in [-pi, pi], the others +-2 pi
    inside = np.array([0.1, -1.0, 3.0, -6.0, 1.0, 6.2])
    np.testing.assert_array_equal(wrapped_into_limits(model, inside), inside)
    outside = inside.copy()
    outside[2] += 2 * math.pi
    np.testing.assert_allclose(wrapped_into_limits(model, outside), inside, atol=1e-12)


def test_a_start_pose_is_found_within_the_limits_from_a_seed_that_leads_outside():
    description = resolve("z1")
    arm = Arm("leader", load_model(description), 0, {})
    arm.tool_frame_id = arm.model.getFrameId(description.tool_frame)
    q_true = np.array([0.3, 1.2, -1.0, 0.5, 0.2, 0.4])
    pin.framesForwardKinematics(arm.model, arm.data, q_true)
    target = arm.data.oMf[arm.tool_frame_id].copy()
    seed = np.array([0.3, 1.2, -1.0, 0.5, 0.2, 0.4 + 2 * math.pi])  # joint6 beyond its limit
    assert not within_limits(arm.model, seed)
    pose = solve_within_limits(arm, arm.tool_frame_id, target, [seed], what="z1")
    assert within_limits(arm.model, pose.q)
    pin.framesForwardKinematics(arm.model, arm.data, pose.q)
    reached = arm.data.oMf[arm.tool_frame_id]
    assert np.linalg.norm(pin.log6(reached.actInv(target)).vector) < POSE_TOL


def test_an_unreachable_pose_says_which_contact_orientation_would_reach_it():
    """The UR3's tool cannot point along +x this close to its base, but rolled it can: the
    error names the grasp frame that reaches it, and that frame does."""
    near = load_scenario("arms/ur3_box", ["system.leader_base=[0.25, 0.1, 0.15]"])
    with pytest.raises(ReachabilityError, match="leader start pose") as caught:
        build_run(near)
    assert caught.value.key == "system.box.grasp_rpy"
    suggested = str(caught.value).split("system.box.grasp_rpy = ")[1].split(" (now")[0]
    try:
        build_run(near.override({"system.box.grasp_rpy": json.loads(suggested)}))
    except ReachabilityError as error:  # the path may still fail later; the start may not
        assert "start pose" not in str(error)


@pytest.mark.parametrize("robot", ["baxter", "tiago_dual"])
def test_arms_named_by_tool_frame_move_their_own_chain(robot):
    """The joints from the root to each tool, less those both chains pass (TIAGo's torso),
    are the registry's arms; the rest of the URDF is locked."""
    left, right = (ARMS[f"{robot}_{side}"] for side in ("left", "right"))
    leader, follower = dual_arm(robot, left.tool_frame, right.tool_frame)
    for description, spec in ((leader, left), (follower, right)):
        assert load_model(description).names[1:].tolist() == list(spec.joints)
        assert description.name == spec.name
    assert leader.urdf_path == follower.urdf_path


def test_two_arms_of_one_robot_share_its_base_and_rebuild_from_their_record():
    box = box_urdf(*BOX)
    system = build_system(
        "baxter_right", "baxter_left", box, robot="baxter", leader_base=[0.5, 0, 0], **SPATIAL
    )
    assert system.base_placements["leader"] == system.base_placements["follower"]
    data = json.loads(json.dumps(system.spec.as_dict()))  # as run.json holds it
    assert data["robot"] == "baxter" and data["leader_joints"] == list(ARMS["baxter_right"].joints)
    again = SystemSpec.from_dict(data).build()
    q = np.array(ARMS["baxter_right"].ik_seed)
    np.testing.assert_allclose(
        again.leader_dynamics(q, q)[0], system.leader_dynamics(q, q)[0], atol=SPEC_TOL
    )
    with pytest.raises(PlacementError, match="share its base"):
        build_system("baxter_right", "baxter_left", box, robot="baxter", follower_base=[1, 0, 0])


def test_two_arms_of_one_robot_refuse_shared_joints_and_a_posture_of_a_moved_joint():
    joints = list(ARMS["baxter_left"].joints)
    with pytest.raises(ModelError, match="belong to both arms"):
        dual_arm("baxter", "left_gripper", "right_gripper", follower_joints=joints)
    with pytest.raises(UrdfError, match="left_s0"):
        dual_arm("baxter", "left_gripper", "right_gripper", posture={"left_s0": 0.3})
    with pytest.raises(ScenarioValueError, match="follower_base"):
        load_scenario("arms/baxter_box", ["system.follower_base=[1.0, 0.0, 0.0]"])


def test_the_locked_posture_places_the_rest_of_the_robot():
    """TIAGo's torso lift, locked at 0.2 m, raises both shoulders by 0.2 m."""
    tools = (ARMS["tiago_dual_left"].tool_frame, ARMS["tiago_dual_right"].tool_frame)
    low, _ = dual_arm("tiago_dual", *tools)
    high, _ = dual_arm("tiago_dual", *tools, posture={"torso_lift_joint": 0.2})
    heights = []
    for description in (low, high):
        model = load_model(description)
        data = model.createData()
        pin.forwardKinematics(model, data, pin.neutral(model))
        heights.append(data.oMi[1].translation[2])
    assert heights[1] - heights[0] == pytest.approx(0.2, abs=1e-12)


def test_a_urdf_given_by_path_is_recorded_portably(tmp_path):
    """An example-robot-data file by its name below the package; any other file with its
    text, so that it rebuilds when the file is gone."""
    installed = example_robot_data_dir() / "ur_description/urdf/ur5_joint_limited_robot.urdf"
    own = tmp_path / "my_ur5.urdf"
    shutil.copy(installed, own)
    box = box_urdf(*BOX)
    system = build_system(
        installed, own, box, leader_tool="tool0", follower_tool="tool0", **SPATIAL
    )
    data = json.loads(json.dumps(system.spec.as_dict()))
    assert data["leader"] == "example-robot-data:ur_description/urdf/ur5_joint_limited_robot.urdf"
    assert [role for role, _ in data["urdfs"]] == ["follower", "object"]
    own.unlink()
    again = SystemSpec.from_dict(data).build()
    q = np.linspace(-1.0, 1.0, 6)
    np.testing.assert_allclose(
        again.follower_dynamics(q, q)[0], system.follower_dynamics(q, q)[0], atol=SPEC_TOL
    )


def test_eq34_is_checked_before_the_run_naming_the_arm_and_time(tmp_path):
    """A controller model far too heavy breaks eq 34 from the start; a mass step that
    makes the truth far heavier breaks it from the step's time on."""
    heavy = load_scenario("fig2", ["estimate.initial=[60.0, 6.0]"])
    with pytest.warns(UserWarning, match=r"eq 34 .* the leader from t = 0\.00 s"):
        result = execute(heavy, "adaptive-robust", duration=0.01)
    assert "before the run" in result.metrics["eq34_prerun_warning"]
    stepped = load_scenario("fig2", ["object.step.t=3.0", "object.step.mass=400.0"])
    check = eq34_along_path(build_run(stepped))
    assert check["leader"].first_failure_s == pytest.approx(3.0)
    assert check["follower"].first_failure_s is None
    assert eq34_along_path(build_run(stepped)) is check  # cached per scenario


def test_every_arms_scenario_passes_its_path_check():
    """Every 50 ms here (the slow runs below check every 10 ms, as a run does)."""
    for name in ARM_SCENARIOS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            report = build_run(load_scenario(name, ["path_check.spacing=0.05"])).path_report
        assert min(report.min_joint_margin_rad.values()) >= 0, name


@pytest.mark.slow
@pytest.mark.parametrize("name", ARM_SCENARIOS)
def test_acceptance_any_arm_carries_the_box_and_estimates_its_mass(name):
    """Issue 15: 10 s with the adaptive-robust controller, mass estimate within 5 %."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = execute(load_scenario(name), "adaptive-robust")
    assert not result.diverged, result.message
    error = result.metrics["parameters"]["object.mass"]["relative_error_final"]
    assert error <= MASS_TOLERANCE


def test_two_arms_of_one_robot_draw_each_link_once():
    """The follower draws its own links, the leader everything else: together every link
    of the URDF's visual geometry, none twice."""
    import meshcat

    from coopctrl import viz

    leader, follower = dual_arm("baxter", "right_gripper", "left_gripper")
    vis = meshcat.Visualizer(window=viz.SharedMeshes(viz.RecordedScene().store))
    drawn_follower = viz.UrdfVisual(vis, follower, "/follower", moving_only=True)
    drawn_leader = viz.UrdfVisual(vis, leader, "/leader", omit=drawn_follower.moving_names)
    names = [
        [item.name for item in drawn.viewer.visual_model.geometryObjects]
        for drawn in (drawn_leader, drawn_follower)
    ]
    whole = viz.UrdfVisual(vis, leader, "/whole").viewer.visual_model.geometryObjects
    assert sorted(names[0] + names[1]) == sorted(item.name for item in whole)
    assert set(drawn_follower.moving_names) == set(names[1])
