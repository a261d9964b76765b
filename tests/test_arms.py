"""The named arms: each resolves to its URDF, moves the joints it names, and builds a system.

Facts are read back from the URDF files (an XML parser) and from Pinocchio's full models,
never from coopctrl's registry alone.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ElementTree

import numpy as np
import pinocchio as pin
import pytest

from coopctrl import build_system
from coopctrl.arms import ARMS, DUAL_ARM_ROBOTS, SIDE_APPROACH
from coopctrl.cli import main
from coopctrl.errors import DimensionError
from coopctrl.objects import box_urdf
from coopctrl.robots import (
    arm_summary,
    configuration,
    continuous_as_angles,
    example_robot_data_dir,
    load_model,
    resolve,
)

NAMES = sorted(ARMS)
AXES = {"x": 0, "y": 1, "z": 2}
MIN_SEED_SIGMA = 0.1  # smallest singular value of the 6-D tool Jacobian at an IK seed
MIN_HELD_SIGMA = 0.05  # ... of the square arm left when a redundant leader holds its joints
MIN_TOOL_OFFSET = 0.01  # [m] below this the tool sits on the last joint's axis
#: Names the issue asks for.
REQUIRED = {"ur3", "ur5", "ur10", "panda", "kinova", "xarm7", "z1"} | {
    f"{robot}_{side}" for robot in ("baxter", "tiago_dual") for side in ("left", "right")
}


def urdf_tree(name: str) -> ElementTree.Element:
    return ElementTree.parse(example_robot_data_dir() / ARMS[name].urdf).getroot()


def full_model(name: str) -> pin.Model:
    return pin.buildModelFromUrdf(str(example_robot_data_dir() / ARMS[name].urdf))


def joint_angles(model: pin.Model, angles: tuple[float, ...]) -> np.ndarray:
    """A configuration from one angle per joint (continuous joints as cos, sin)."""
    q = []
    for joint, angle in zip(model.joints[1:], angles, strict=True):
        q += [math.cos(angle), math.sin(angle)] if joint.nq == 2 else [angle]
    return np.array(q)


def tool_jacobian(name: str, angles: tuple[float, ...]) -> np.ndarray:
    description = resolve(name)
    model = load_model(description)
    data = model.createData()
    frame = model.getFrameId(description.tool_frame)
    q = joint_angles(model, angles)
    return pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)


def test_the_issue_names_are_all_there():
    assert set(ARMS) >= REQUIRED
    for robot, sides in DUAL_ARM_ROBOTS.items():
        assert all(ARMS[side].robot == robot for side in sides)
        assert len({ARMS[side].urdf for side in sides}) == 1  # one URDF, one base


@pytest.mark.parametrize("name", NAMES)
def test_an_arm_moves_the_joints_it_names_and_locks_the_rest(name):
    spec = ARMS[name]
    model = load_model(resolve(name))
    assert tuple(model.names[1:]) == spec.joints
    assert model.nv == spec.dof
    full = full_model(name)
    movable = {full.names[index] for index in range(1, full.njoints)}
    assert set(resolve(name).locked_joints) == movable - set(spec.joints)


@pytest.mark.parametrize("name", NAMES)
def test_locked_joints_sit_within_their_limits(name):
    full = full_model(name)
    description = resolve(name)
    q = pin.neutral(full)
    for joint, value in description.posture:
        q[full.joints[full.getJointId(joint)].idx_q] = value
    for joint in description.locked_joints:
        model_joint = full.joints[full.getJointId(joint)]
        if model_joint.nq != 1:
            continue  # a continuous joint (TIAGo's wheels) has no limits
        index = model_joint.idx_q
        assert full.lowerPositionLimit[index] <= q[index] <= full.upperPositionLimit[index], joint


@pytest.mark.parametrize("name", NAMES)
def test_base_and_mount_links_are_the_urdfs(name):
    spec = ARMS[name]
    root = urdf_tree(name)
    children = {joint.find("child").get("link") for joint in root.findall("joint")}
    (base,) = {link.get("name") for link in root.findall("link")} - children
    assert spec.base_link == base
    first = next(joint for joint in root.findall("joint") if joint.get("name") == spec.joints[0])
    assert first.find("parent").get("link") == spec.mount_link


@pytest.mark.parametrize("name", NAMES)
def test_the_tool_frame_is_unique_and_its_approach_axis_points_out_of_the_wrist(name):
    spec = ARMS[name]
    model = load_model(resolve(name))
    assert sum(frame.name == spec.tool_frame for frame in model.frames) == 1
    data = model.createData()
    q = pin.neutral(model)
    pin.framesForwardKinematics(model, data, q)
    tool = data.oMf[model.getFrameId(spec.tool_frame)]
    wrist = data.oMi[model.njoints - 1]
    offset = tool.rotation.T @ (tool.translation - wrist.translation)  # in the tool frame
    axis = AXES[spec.approach_axis]
    if np.linalg.norm(offset) > MIN_TOOL_OFFSET:
        assert np.argmax(np.abs(offset)) == axis and offset[axis] > 0
    else:  # the tool sits on the last joint: the joint turns it about its approach axis
        J = pin.computeFrameJacobian(model, data, q, model.getFrameId(spec.tool_frame))
        np.testing.assert_allclose(np.abs(J[3:, -1]), np.eye(3)[axis], atol=1e-9)


@pytest.mark.parametrize("name", [name for name in NAMES if ARMS[name].ik_seed is not None])
def test_ik_seeds_are_within_limits_and_away_from_singularities(name):
    spec = ARMS[name]
    model = load_model(resolve(name))
    q = joint_angles(model, spec.ik_seed)
    for joint in model.joints[1:]:
        if joint.nq == 1:
            low, high = model.lowerPositionLimit[joint.idx_q], model.upperPositionLimit[joint.idx_q]
            assert low <= q[joint.idx_q] <= high, model.names[joint.id]
    J = tool_jacobian(name, spec.ik_seed)
    assert np.linalg.svd(J, compute_uv=False)[-1] > MIN_SEED_SIGMA
    if spec.held_joints:
        free = [index for index, joint in enumerate(spec.joints) if joint not in spec.held_joints]
        square = J[:, free]
        assert square.shape == (6, 6)
        assert np.linalg.svd(square, compute_uv=False)[-1] > MIN_HELD_SIGMA


@pytest.mark.parametrize("name", NAMES)
def test_a_redundant_arm_names_joints_to_hold_and_a_square_one_none(name):
    spec = ARMS[name]
    assert set(spec.held_joints) <= set(spec.joints)
    assert len(spec.held_joints) == spec.dof - 6


@pytest.mark.parametrize("axis", sorted(SIDE_APPROACH))
def test_side_approach_points_the_tools_into_the_box(axis):
    grasp, contact = (pin.rpy.rpyToMatrix(*rpy) for rpy in SIDE_APPROACH[axis])
    np.testing.assert_allclose(grasp[:, AXES[axis]], [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(contact[:, AXES[axis]], [-1.0, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_build_system_accepts_every_name(name):
    spec = ARMS[name]
    box = box_urdf([0.3, 0.2, 0.2], 4.0, grasp_rpy=spec.grasp_rpy, contact_rpy=spec.contact_rpy)
    options = {"follower_base": [1.5, 0, 0, 0, 0, math.pi], "task": "spatial"}
    system = build_system(name, name, box, **options)
    assert system.leader.nv == system.follower.nv == spec.dof
    frames = system.leader.model.frames
    assert frames[system.leader.tool_frame_id].name == spec.tool_frame
    assert system.combined().model.nv == 2 * spec.dof


@pytest.mark.parametrize("name", NAMES)
def test_reach_lies_between_a_sampled_pose_and_the_sum_of_link_offsets(name):
    """The reach is a maximum: no pose reaches beyond the chain's summed offsets."""
    description = resolve(name)
    model = load_model(description)
    data = model.createData()
    tool = model.getFrameId(description.tool_frame)
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    links = [model.jointPlacements[j].translation for j in range(2, model.njoints)]
    links.append(model.frames[tool].placement.translation)
    upper = sum(map(np.linalg.norm, links))
    at_neutral = np.linalg.norm(data.oMf[tool].translation - data.oMi[1].translation)
    reach = arm_summary(name).reach
    assert at_neutral - 1e-9 <= reach <= upper + 1e-9
    assert reach > 0.9 * at_neutral and reach > 0.5 * upper


def test_coopctrl_arms_lists_every_arm(capsys):
    assert main(["arms"]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: line.split() for line in lines[1:] if line.split()[0] in ARMS}
    assert set(rows) == set(ARMS)
    for name, row in rows.items():
        assert int(row[1]) == ARMS[name].dof
        assert float(row[2]) == pytest.approx(arm_summary(name).reach, abs=0.005)
        assert row[3] == ARMS[name].tool_frame
    assert "continuous joints j2s6s200_joint_1, j2s6s200_joint_4, j2s6s200_joint_6 (as angles)" in (
        " ".join(rows["kinova"])
    )


def test_continuous_joints_become_angles_of_the_same_mechanism():
    """Kinova as Pinocchio parses it (q = cos, sin at joints 1, 4, 6) against the model
    coopctrl loads (q = angles): the same RNEA, mass matrix, frame placements, Jacobians
    and joint torque regressor at random states."""
    raw = full_model("kinova")
    model = continuous_as_angles(raw)
    assert (raw.nq, raw.nv, model.nq, model.nv) == (9, 6, 6, 6)
    assert [model.frames[i].name for i in range(model.nframes)] == [f.name for f in raw.frames]
    assert np.isinf(model.lowerPositionLimit[[0, 3, 5]]).all()
    np.testing.assert_array_equal(model.upperEffortLimit, raw.upperEffortLimit)
    rng = np.random.default_rng(4)
    data, raw_data = model.createData(), raw.createData()
    tool = model.getFrameId("j2s6s200_end_effector")
    for _ in range(5):
        angles, v, a = rng.uniform(-4, 4, 6), rng.normal(size=6), rng.normal(size=6)
        q_raw = configuration(raw, angles)
        np.testing.assert_allclose(
            pin.rnea(model, data, angles, v, a), pin.rnea(raw, raw_data, q_raw, v, a), atol=1e-12
        )
        np.testing.assert_allclose(
            pin.crba(model, data, angles), pin.crba(raw, raw_data, q_raw), atol=1e-12
        )
        np.testing.assert_allclose(
            pin.computeJointTorqueRegressor(model, data, angles, v, a),
            pin.computeJointTorqueRegressor(raw, raw_data, q_raw, v, a),
            atol=1e-12,
        )
        pin.framesForwardKinematics(model, data, angles)
        pin.framesForwardKinematics(raw, raw_data, q_raw)
        for i in range(model.nframes):
            np.testing.assert_allclose(
                data.oMf[i].homogeneous, raw_data.oMf[i].homogeneous, atol=1e-12
            )
        np.testing.assert_allclose(
            pin.computeFrameJacobian(model, data, angles, tool, pin.WORLD),
            pin.computeFrameJacobian(raw, raw_data, q_raw, tool, pin.WORLD),
            atol=1e-12,
        )
    assert load_model(resolve("kinova")).nq == 6


def test_configuration_takes_one_value_per_joint_and_circles_continuous_ones():
    model = full_model("kinova")
    angles = np.linspace(0.1, 0.6, model.nv)
    q = configuration(model, angles)
    assert q.shape == (model.nq,)
    data, expected = model.createData(), model.createData()
    pin.forwardKinematics(model, data, q)
    pin.forwardKinematics(model, expected, pin.integrate(model, pin.neutral(model), angles))
    for joint in range(1, model.njoints):  # the same pose as turning each joint by its angle
        np.testing.assert_allclose(data.oMi[joint].homogeneous, expected.oMi[joint].homogeneous)
    with pytest.raises(DimensionError, match=r"takes 6 joint values, got shape \(7,\)"):
        configuration(model, np.zeros(7))
