"""The two-arm model against independent computations.

H_b* of eq 6 is rebuilt from the bare arm and the object's spatial inertia, the classical
properties of Lagrangian dynamics are checked (H symmetric positive definite, Hdot - 2C
skew-symmetric), and every task Jacobian, its time derivative and the joint rates of the
inverse kinematics are compared with finite differences.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import oracle_reference
import pinocchio as pin
import pytest
from conftest import FOLLOWER_BASE, HALF_LENGTH, LEADER_BASE, URDF_DIR, make_system

from coopctrl.kinematics import solve_ik
from coopctrl.model import TwoArmSystem, build_system

SEEDS = range(4)
ROLES = ("leader", "follower")
MODEL_TOL = 1e-10  # two exact computations of the same matrix, up to round-off
FD_STEP = 1e-6  # central differences of poses and Jacobians
FD_TOL = 1e-7  # central differences: O(step^2) truncation + O(eps/step) round-off
IK_STEP = 1e-3  # [s] step of the task path sampled by inverse kinematics
IK_TOL = 1e-5  # second differences of IK solutions: O(step^2) truncation

_LOCAL = pin.ReferenceFrame.LOCAL


def _random_state(rng: np.random.Generator, nv: int = 3) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(-np.pi, np.pi, nv), rng.normal(0.0, 1.5, nv)


def _object_inertia_from_xml() -> pin.Inertia:
    """The object's spatial inertia about its body frame, read from its URDF."""
    inertial = ET.parse(URDF_DIR / "object.urdf").getroot().find("link[@name='object']/inertial")
    mass = float(inertial.find("mass").get("value"))
    lever = np.array([float(x) for x in inertial.find("origin").get("xyz").split()])
    i = {key: float(value) for key, value in inertial.find("inertia").attrib.items()}
    tensor = np.array(
        [
            [i["ixx"], i["ixy"], i["ixz"]],
            [i["ixy"], i["iyy"], i["iyz"]],
            [i["ixz"], i["iyz"], i["izz"]],
        ]
    )
    return pin.Inertia(mass, lever, tensor)


def _tool_to_object() -> pin.SE3:
    """Placement of the object's frame in the leader's tool frame (the grasp is welded)."""
    model = pin.buildModelFromUrdf(str(URDF_DIR / "object.urdf"))
    return model.frames[model.getFrameId("grasp")].placement.inverse()


class BareLeader:
    """The leader arm without the object, straight from the URDF, and the object's frame."""

    def __init__(self) -> None:
        self.model = pin.buildModelFromUrdf(str(URDF_DIR / "planar_3dof.urdf"))
        self.data = self.model.createData()
        self.tool = self.model.getFrameId("tool")
        self.tool_to_object = _tool_to_object()
        self.inertia = _object_inertia_from_xml()

    def object_jacobian(self, q: np.ndarray) -> np.ndarray:
        """J_o: LOCAL 6 x n Jacobian of the object's frame, from the tool's."""
        J_tool = pin.computeFrameJacobian(self.model, self.data, q, self.tool, _LOCAL)
        return self.tool_to_object.inverse().action @ J_tool


def test_object_frame_sits_on_the_leader_tool() -> None:
    system = make_system()
    bare = BareLeader()
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, 3)
    leader = system.leader
    pin.framesForwardKinematics(leader.model, leader.data, q)
    pin.framesForwardKinematics(bare.model, bare.data, q)
    tool = bare.data.oMf[bare.tool]
    expected_object = (tool * bare.tool_to_object).homogeneous
    np.testing.assert_allclose(
        leader.data.oMf[system.object_frame_id].homogeneous, expected_object, atol=MODEL_TOL
    )
    grasp = leader.data.oMf[leader.model.getFrameId("grasp")]
    np.testing.assert_allclose(grasp.homogeneous, tool.homogeneous, atol=MODEL_TOL)
    np.testing.assert_allclose(
        system.object_pose(q), system.task.pose(pin.SE3(expected_object)), atol=MODEL_TOL
    )
    contact = leader.data.oMf[system.contact_frame_id]
    # The contact point is the object's far end, 2 * HALF_LENGTH along the tool's x axis.
    np.testing.assert_allclose(
        contact.translation,
        tool.translation + 2 * HALF_LENGTH * tool.rotation[:, 0],
        atol=MODEL_TOL,
    )


def test_bases_stand_where_asked() -> None:
    system = make_system()
    for role, base in (("leader", LEADER_BASE), ("follower", FOLLOWER_BASE)):
        arm = system.arm(role)
        pin.framesForwardKinematics(arm.model, arm.data, np.zeros(3))
        # Stretched along x the tool is 2.5 m (Table 1: 1 + 1 + 0.5) from the base.
        np.testing.assert_allclose(
            arm.data.oMf[arm.tool_frame_id].translation,
            np.asarray(base) + np.array([2.5, 0.0, 0.0]),
            atol=MODEL_TOL,
        )


@pytest.mark.parametrize("seed", SEEDS)
def test_leader_inertia_is_arm_plus_object(seed: int) -> None:
    """H_b* = H_b + J_o^T M_o J_o (eq 6 with L_b^-1 J_b = J_o)."""
    rng = np.random.default_rng(seed)
    # A turned and shifted base must not change the joint-space inertia.
    system = build_system(leader_base=[0.3, -0.2, 0.0, 0.0, 0.0, 0.7])
    bare = BareLeader()
    q, v = _random_state(rng)
    H_star, _ = system.leader_dynamics(q, v)
    H_b = pin.crba(bare.model, bare.data, q)
    J_o = bare.object_jacobian(q)
    expected = H_b + J_o.T @ bare.inertia.matrix() @ J_o
    np.testing.assert_allclose(H_star, expected, atol=MODEL_TOL)


@pytest.mark.parametrize("seed", SEEDS)
def test_leader_nonlinear_effects_are_arm_plus_object(seed: int) -> None:
    """n_b* = n_b + J_o^T (M_o (a_o - g_o) + v_o x* M_o v_o), with a_o = Jdot_o v."""
    rng = np.random.default_rng(seed)
    system = make_system()
    bare = BareLeader()
    bare.model.gravity = pin.Motion(system.gravity, np.zeros(3))
    q, v = _random_state(rng)
    _, n_star = system.leader_dynamics(q, v)
    n_b = pin.nonLinearEffects(bare.model, bare.data, q, v)
    J_o = bare.object_jacobian(q)
    pin.computeJointJacobiansTimeVariation(bare.model, bare.data, q, v)
    pin.updateFramePlacements(bare.model, bare.data)
    J_tool_dot = pin.getFrameJacobianTimeVariation(bare.model, bare.data, bare.tool, _LOCAL)
    world_to_object = bare.data.oMf[bare.tool] * bare.tool_to_object
    # The object's frame is rigidly fixed in the tool's, so X maps the tool's Jdot too.
    J_o_dot = bare.tool_to_object.inverse().action @ J_tool_dot
    v_o = pin.Motion(J_o @ v)
    gravity_o = world_to_object.rotation.T @ system.gravity
    a_o = pin.Motion(J_o_dot @ v) - pin.Motion(gravity_o, np.zeros(3))
    wrench = bare.inertia * a_o + v_o.cross(bare.inertia * v_o)
    np.testing.assert_allclose(n_star, n_b + J_o.T @ wrench.vector, atol=MODEL_TOL)


@pytest.mark.parametrize("role", ROLES)
@pytest.mark.parametrize("seed", SEEDS)
def test_inertia_is_symmetric_positive_definite(role: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    system = make_system()
    q, v = _random_state(rng)
    dynamics = system.leader_dynamics if role == "leader" else system.follower_dynamics
    H, _ = dynamics(q, v)
    np.testing.assert_allclose(H, H.T, atol=MODEL_TOL)
    assert np.linalg.eigvalsh(H).min() > 0.0


@pytest.mark.parametrize("role", ROLES)
@pytest.mark.parametrize("seed", SEEDS)
def test_inertia_rate_minus_twice_coriolis_is_skew(role: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    system = make_system()
    arm = system.arm(role)
    dynamics = system.leader_dynamics if role == "leader" else system.follower_dynamics
    q, v = _random_state(rng)
    H_plus, _ = dynamics(q + v * FD_STEP, v)
    H_minus, _ = dynamics(q - v * FD_STEP, v)
    H_dot = (H_plus - H_minus) / (2 * FD_STEP)
    C = pin.computeCoriolisMatrix(arm.model, arm.data, q, v)
    N = H_dot - 2 * C
    scale = max(1.0, np.abs(H_dot).max())
    np.testing.assert_allclose(N + N.T, np.zeros((3, 3)), atol=FD_TOL * scale)
    # C is the Coriolis matrix of the same dynamics: n = C v + g.
    _, n = dynamics(q, v)
    g = pin.computeGeneralizedGravity(arm.model, arm.data, q)
    np.testing.assert_allclose(C @ v + g, n, atol=MODEL_TOL * max(1.0, np.abs(n).max()))


def _pose(system: TwoArmSystem, role: str, frame: int, q: np.ndarray) -> np.ndarray:
    arm = system.arm(role)
    pin.forwardKinematics(arm.model, arm.data, q)
    return system.task.pose(pin.updateFramePlacement(arm.model, arm.data, frame))


def _frames(system: TwoArmSystem) -> list[tuple[str, int]]:
    return [
        ("leader", system.leader.tool_frame_id),
        ("leader", system.contact_frame_id),
        ("leader", system.object_frame_id),
        ("follower", system.follower.tool_frame_id),
    ]


FRAME_IDS = ["leader-tool", "leader-contact", "leader-object", "follower-tool"]


@pytest.mark.parametrize("which", range(4), ids=FRAME_IDS)
@pytest.mark.parametrize("seed", SEEDS)
def test_task_jacobian_matches_finite_differences(which: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    system = make_system()
    role, frame = _frames(system)[which]
    q, v = _random_state(rng)
    placement, J, _ = system.frame_kinematics(role, frame, q, v)
    np.testing.assert_allclose(
        system.task.pose(placement), _pose(system, role, frame, q), atol=MODEL_TOL
    )
    columns = []
    for i in range(3):
        step = np.zeros(3)
        step[i] = FD_STEP
        difference = _pose(system, role, frame, q + step) - _pose(system, role, frame, q - step)
        difference[2] = (difference[2] + np.pi) % (2 * np.pi) - np.pi
        columns.append(difference / (2 * FD_STEP))
    np.testing.assert_allclose(J, np.column_stack(columns), atol=FD_TOL)


@pytest.mark.parametrize("which", range(4), ids=FRAME_IDS)
@pytest.mark.parametrize("seed", SEEDS)
def test_task_jacobian_rate_matches_finite_differences(which: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    system = make_system()
    role, frame = _frames(system)[which]
    q, v = _random_state(rng)
    _, _, J_dot = system.frame_kinematics(role, frame, q, v)
    _, J_plus, _ = system.frame_kinematics(role, frame, q + v * FD_STEP, v)
    _, J_minus, _ = system.frame_kinematics(role, frame, q - v * FD_STEP, v)
    expected = (J_plus - J_minus) / (2 * FD_STEP)
    np.testing.assert_allclose(J_dot, expected, atol=FD_TOL * max(1.0, np.abs(expected).max()))


@pytest.mark.parametrize("seed", SEEDS)
def test_contact_and_tool_kinematics_are_frame_kinematics(seed: int) -> None:
    rng = np.random.default_rng(seed)
    system = make_system()
    q, v = _random_state(rng)
    pairs = (
        (system.contact_kinematics(q, v), ("leader", system.contact_frame_id)),
        (system.tool_kinematics(q, v), ("follower", system.follower.tool_frame_id)),
    )
    for (placement, J, J_dot), (role, frame) in pairs:
        expected_placement, expected_J, expected_J_dot = system.frame_kinematics(role, frame, q, v)
        np.testing.assert_allclose(placement.homogeneous, expected_placement.homogeneous)
        np.testing.assert_allclose(J, expected_J)
        np.testing.assert_allclose(J_dot, expected_J_dot)


# A smooth path of the leader's tool near the object's start: three sinusoids,
# x_i(t) = centre_i + amplitude_i sin(omega_i t + phase_i).
PATH_CENTRE = np.array([1.313, 0.0, 0.0])  # [m, m, rad]
PATH_AMPLITUDE = np.array([0.2, 0.1, 0.3])  # [m, m, rad]
PATH_OMEGA = np.array([1.1, 0.7, 1.9])  # [rad/s]
PATH_PHASE = np.array([0.0, 0.3, 0.0])  # [rad]


def _task_path(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose, velocity and acceleration of the path at time t [s]."""
    angle = PATH_OMEGA * t + PATH_PHASE
    return (
        PATH_CENTRE + PATH_AMPLITUDE * np.sin(angle),
        PATH_AMPLITUDE * PATH_OMEGA * np.cos(angle),
        -PATH_AMPLITUDE * PATH_OMEGA**2 * np.sin(angle),
    )


@pytest.mark.parametrize("t", [0.4, 1.3, 2.2])
def test_joint_rates_match_finite_differences_of_ik(t: float) -> None:
    system = make_system()
    frame = system.leader.tool_frame_id
    q_guess = np.array([-0.5, 1.0, -0.5])
    times = (t - IK_STEP, t, t + IK_STEP)
    q = [solve_ik(system, "leader", frame, _task_path(time)[0], q_guess) for time in times]
    for time, q_k in zip(times, q, strict=True):
        np.testing.assert_allclose(
            _pose(system, "leader", frame, q_k), _task_path(time)[0], atol=MODEL_TOL
        )
    _, xd, xdd = _task_path(t)
    # The oracle's joint rates (tests/oracle_reference.py), which the core's reference is
    # held to (test_oracle_reference.py).
    qd, qdd = oracle_reference.joint_rates(system, "leader", frame, q[1], xd, xdd)
    np.testing.assert_allclose(qd, (q[2] - q[0]) / (2 * IK_STEP), atol=IK_TOL)
    np.testing.assert_allclose(qdd, (q[2] - 2 * q[1] + q[0]) / IK_STEP**2, atol=IK_TOL)


@pytest.mark.parametrize("seed", SEEDS)
def test_force_dynamics_terms_of_eq_17(seed: int) -> None:
    """rho_1 = H_a J_a^-1, rho_2 = H_a d(J_a^-1)/dt, R = rho_1 xdd_c + rho_2 xd_c."""
    rng = np.random.default_rng(seed)
    system = make_system()
    q, v = _random_state(rng)
    xd_c, xdd_c = rng.normal(size=3), rng.normal(size=3)
    rho_1, rho_2, R = system.force_dynamics_terms(q, v, xd_c, xdd_c)
    H_a, _ = system.follower_dynamics(q, v)

    def J_inv(q_: np.ndarray) -> np.ndarray:
        return np.linalg.inv(system.tool_kinematics(q_, v)[1])

    J_inv_dot = (J_inv(q + v * FD_STEP) - J_inv(q - v * FD_STEP)) / (2 * FD_STEP)
    scale = max(1.0, np.abs(H_a @ J_inv_dot).max())
    np.testing.assert_allclose(rho_1, H_a @ J_inv(q), rtol=MODEL_TOL, atol=MODEL_TOL)
    np.testing.assert_allclose(rho_2, H_a @ J_inv_dot, atol=FD_TOL * scale)
    np.testing.assert_allclose(R, rho_1 @ xdd_c + rho_2 @ xd_c, atol=MODEL_TOL * scale)


def test_copies_are_independent() -> None:
    system = make_system()
    other = system.copy()
    other.leader.set_inertia("object", pin.Inertia(35.0, np.zeros(3), 3.0 * np.eye(3)))
    other.set_gravity(np.zeros(3))
    # The last joint of the leader carries link 3 (1 kg) and the object.
    assert system.leader.model.inertias[3].mass == pytest.approx(21.0, rel=1e-12)
    assert other.leader.model.inertias[3].mass == pytest.approx(36.0, rel=1e-12)
    np.testing.assert_allclose(system.gravity, [0.0, -9.81, 0.0])
    np.testing.assert_allclose(other.follower.model.gravity.linear, np.zeros(3))


def test_reprs_are_one_line_and_name_what_matters():
    """print(system) says which arms, where and what they carry, in one short line."""
    from coopctrl.build import build_run
    from coopctrl.scenario import load_scenario

    run = build_run(load_scenario("fig2"), "robust")
    system = run.plant.system
    texts = {
        "system": repr(system),
        "leader": repr(system.leader),
        "run": repr(run),
        "description": repr(system.descriptions["follower"]),
    }
    for name, text in texts.items():
        assert "\n" not in text and len(text) < 250, (name, text)
    assert "leader planar_3dof (3 joints, base at [0, 0, 0] m) carrying 'object'" in texts["system"]
    assert "follower planar_3dof (3 joints, base at [2.76, 0, 0] m)" in texts["system"]
    assert "gravity [0, -9.81, 0]" in texts["system"]
    assert texts["leader"].startswith("Arm(leader:") and "tool 'tool'" in texts["leader"]
    assert (
        texts["run"]
        == "Run('fig2' with robust: 10 s at 1000 Hz, estimating object.mass, object.Izz)"
    )


def test_a_system_spec_builds_the_same_system_again_even_when_a_urdf_file_is_gone(tmp_path):
    """SystemSpec keeps the text of a mesh-free URDF given by a path (a box object), so that
    a run folder can be played after the temporary file is gone."""
    from coopctrl.model import SystemSpec
    from coopctrl.objects import box_urdf

    box = box_urdf([0.134, 0.1, 0.1], 20.0, folder=tmp_path)
    system = build_system(
        object_=box, follower_base=[2.76, 0, 0, 0, 0, 0.1], gravity=[0.0, -9.0, 0.0]
    )
    data = json.loads(json.dumps(system.spec.as_dict()))  # as run.json holds it
    assert [role for role, _ in data["urdfs"]] == ["object"]
    box.unlink()
    again = SystemSpec.from_dict(data).build()
    assert again.spec.as_dict()["urdfs"] == data["urdfs"]
    np.testing.assert_array_equal(again.gravity, system.gravity)
    for role in ("leader", "follower"):
        np.testing.assert_array_equal(
            again.base_placements[role].homogeneous, system.base_placements[role].homogeneous
        )
    q = np.array([-0.5, 1.0, -0.5])
    np.testing.assert_allclose(again.leader_dynamics(q, q)[0], system.leader_dynamics(q, q)[0])
