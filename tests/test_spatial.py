"""Physics of the spatial (6-D) task space and of redundant arms.

Two UR5s carry a box in space; the shipped scenarios ``ur5_box`` and ``panda_box`` add
7-DOF Pandas. The sensor spring K_pp [p_a - p_c; log3(R_a R_c^T)] must conserve energy,
every rate (sensor, rpy, rigid point, Jdot, joint reference) must match finite
differences of the quantity it claims to differentiate, the null-space posture of a
redundant follower must not disturb its task, the object regressor must predict inverse
dynamics, and a bad path must fail before the run with a one-line error.

Expected values come from forward kinematics, Pinocchio's RNEA and finite differences on
fresh ``pin.Data`` objects, never from the code path under test.
"""

from __future__ import annotations

import math
import re

import numpy as np
import oracle_reference
import pinocchio as pin
import pytest

from coopctrl.build import Run, build_run, held_joints, system_from_scenario
from coopctrl.control.gains import PostureGains
from coopctrl.errors import GainError, JointLimitError, ReachabilityError, SingularityError
from coopctrl.kinematics import solve_ik
from coopctrl.model import (
    DAMPING_SIGMA,
    MAX_DAMPING,
    Arm,
    TwoArmSystem,
    build_system,
    manipulabilities,
    manipulability,
    pseudo_inverse,
)
from coopctrl.objects import box_urdf
from coopctrl.parameters import ParameterSet, set_parameters
from coopctrl.pathcheck import check_joint_limits
from coopctrl.plant import SimulatedPlant, sensor_stiffness
from coopctrl.scenario import Scenario, load_scenario
from coopctrl.simulate import simulate
from coopctrl.taskspace import PlanarTaskSpace, SpatialTaskSpace
from coopctrl.twins import require_core

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
SEEDS = range(3)
ZERO6 = np.zeros(6)

# --- The two-UR5 system (the layout of ur5_box, with a 3 kg box) ----------------------------
BOX_SIZE = (0.3, 0.2, 0.2)  # [m]
BOX_MASS = 3.0  # [kg]
GRASP_RPY = (0.0, math.pi / 2, 0.0)  # [rad] tool0's z axis into the box (+x)
CONTACT_RPY = (0.0, -math.pi / 2, 0.0)  # [rad] the follower's tool0 z axis into the box (-x)
FOLLOWER_BASE = (1.1, 0.0, 0.0, 0.0, 0.0, math.pi)  # [m, rad] facing the leader
GRAVITY = (0.0, 0.0, -9.81)  # [m/s^2]
UR5_GUESS = np.array([0.0, -1.2, 1.8, -2.2, -1.57, 0.0])  # [rad] elbow up, wrist down
#: The box's centre, turned about all three axes so every rotational row is exercised.
OBJECT_POSITION = np.array([0.55, 0.1, 0.45])  # [m]
OBJECT_RPY = (0.1, -0.2, 0.3)  # [rad]
#: Follower tool minus contact, [p_a - p_c; log3(R_a R_c^T)]: pressed in and turned.
DEFLECTION = np.array([-0.004, 0.002, 0.003, 0.03, -0.05, 0.04])  # [m, rad]
#: K_pp of the shipped scenarios: one rotational stiffness about every axis.
STIFFNESS = np.array([2000.0, 2000.0, 2000.0, 100.0, 100.0, 100.0])  # [N/m, N m/rad]
SPEED = 0.3  # [rad/s] standard deviation of the random joint velocities

# --- Tolerances ---------------------------------------------------------------------------
IK_TOL = 1e-9  # [N, N m] K_pp (2000) times the IK residual (< 1e-12) and round-off
ENERGY_DURATION = 1.0  # [s] of passive motion
ENERGY_SAMPLE = 0.05  # [s] between energy samples
ENERGY_DT = 1e-3  # [s] RK4 step of the fine run (the coarse one takes twice that)
#: Largest |E(t) - E(0)| at ENERGY_DT relative to the largest kinetic energy: measured
#: 5.5e-7 without gravity (the stiff spring dominates) and 1.5e-9 with it; 10x margin.
DRIFT_TOL = 5e-6
#: RK4 energy error shrinks like h^4 (or faster): halving the step gives about 16x
#: (measured 32x without gravity, 53x with it).
MIN_CONVERGENCE = 10.0
#: Step along the state velocity for the wrench rate. Round-off K_pp eps |p| / h ~ 2e-8
#: N/s and truncation h^2 |F'''| / 6 ~ 1e-9 N/s, both far below 1e-6 of a rate ~ 10-100.
RATE_STEP = 1e-5  # [s]
RATE_TOL = 1e-6  # relative to the largest entry of each block (forces, torques)
GRADIENT_STEP = 1e-6  # [rad] central differences of the spring energy (~0.05 J)
GRADIENT_TOL = 1e-6  # [N m] truncation ~ h^2 V''' and round-off ~ eps V / h, both < 1e-9
#: Central differences of a rotation or position along a smooth path, step h: the error
#: is O(h^2) |third derivative| ~ 1e-9 at h = 1e-4 for rates ~ 1, plus round-off ~ eps/h.
PATH_STEP = 1e-4  # [s]
PATH_TOL = 1e-7
#: Angular acceleration from differences of differences: inner step 1e-5 (error ~ 1e-10
#: + eps / 1e-5 ~ 1e-11), outer step 1e-4 amplifies that to ~ 1e-7.
INNER_STEP = 1e-5  # [s]
ALPHA_TOL = 1e-6
#: Second differences of a position with h = 1e-4: round-off eps |p| / h^2 ~ 2e-8.
POINT_ACC_TOL = 1e-6
JDOT_STEP = 1e-5  # [s] d/dt (J qd): truncation ~ 1e-10, round-off ~ 1e-11
JDOT_TOL = 1e-8  # relative to the largest acceleration entry
POSE_TOL = 1e-10  # [m, rad] the reference's IK stops at a residual below 1e-12
#: q_db(t +- h) come from IK stopped at a residual below 1e-12 (measured ~1e-16: Newton
#: converges quadratically), so the O(h^2) truncation dominates the difference quotients:
#: measured 5e-9 rad/s (qd) and 1.4e-8 rad/s^2 (qdd) at h = 1e-4.
REFERENCE_STEP = 1e-4  # [s]
REFERENCE_TOL = 1e-7  # [rad/s, rad/s^2]
TWIST_TOL = 1e-10  # [m/s, rad/s] J (J^-1 xd) - xd with cond(J) ~ 10: round-off ~ 1e-14
EXACT_TOL = 1e-12  # identities that hold up to round-off of 6 x 7 products
NULL_TOL = 1e-10  # J N xi with |J| ~ 2, |J^+| ~ 5, |xi| ~ 10: round-off ~ 1e-13
REGRESSOR_TOL = 1e-9  # [N m] the same torque computed two ways, up to round-off

# --- Closed loop ----------------------------------------------------------------------------
SMOKE_DURATION = 0.3  # [s] of each shipped scenario
#: The desired squeeze |F_da| = 2 N: a larger force error in F_x would let go of the box.
#: Measured peaks of |F_a - F_da| over 0.3 s: 1.07 N (UR5) and 0.84 N (Panda) with the
#: adaptive-robust controller, 9.0 N and 3.7 N with inverse dynamics alone (which the
#: bound therefore tells apart).
FORCE_ERROR_BOUND = 2.0  # [N, N m]
#: The adaptive-robust peak is at least this many times smaller than inverse dynamics'
#: (measured 8.4x for the UR5s, 4.4x for the Pandas).
IMPROVEMENT = 2.0
#: Leader joint error: measured peaks 0.006 rad (UR5) and 0.019 rad (Panda), against
#: 0.053 and 0.048 rad with inverse dynamics alone.
LEADER_ERROR_BOUND = 0.04  # [rad]


# --- Helpers ------------------------------------------------------------------------------


def _placement(arm: Arm, frame: int, q: np.ndarray) -> pin.SE3:
    """Placement of ``frame`` at ``q``, on data the code under test never touches."""
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q)
    return data.oMf[frame].copy()


def _deflection(system: TwoArmSystem, q_b: np.ndarray, q_a: np.ndarray) -> np.ndarray:
    """The spring's deflection [p_a - p_c; log3(R_a R_c^T)] from forward kinematics."""
    contact = _placement(system.leader, system.contact_frame_id, q_b)
    tool = _placement(system.follower, system.follower.tool_frame_id, q_a)
    return np.concatenate(
        [
            tool.translation - contact.translation,
            pin.log3(tool.rotation @ contact.rotation.T),
        ]
    )


def _spring_energy(system: TwoArmSystem, q_b: np.ndarray, q_a: np.ndarray) -> float:
    """k_t |p_a - p_c|^2 / 2 + k_r |theta|^2 / 2."""
    return 0.5 * float(np.sum(STIFFNESS * _deflection(system, q_b, q_a) ** 2))


def _kinetic_energy(plant: SimulatedPlant) -> float:
    leader, follower = plant.system.leader, plant.system.follower
    return pin.computeKineticEnergy(
        leader.model, leader.model.createData(), plant.q_leader, plant.v_leader
    ) + pin.computeKineticEnergy(
        follower.model, follower.model.createData(), plant.q_follower, plant.v_follower
    )


def _total_energy(plant: SimulatedPlant) -> float:
    """Kinetic + gravity potential of both arms and the box + the sensor spring."""
    system = plant.system
    potential = sum(
        pin.computePotentialEnergy(arm.model, arm.model.createData(), q)
        for arm, q in ((system.leader, plant.q_leader), (system.follower, plant.q_follower))
    )
    spring = _spring_energy(system, plant.q_leader, plant.q_follower)
    return _kinetic_energy(plant) + potential + spring


def _gradient(function, q: np.ndarray, step: float) -> np.ndarray:
    gradient = np.zeros(q.size)
    for i in range(q.size):
        delta = np.zeros(q.size)
        delta[i] = step
        gradient[i] = (function(q + delta) - function(q - delta)) / (2 * step)
    return gradient


def _first_line_only(error: pytest.ExceptionInfo) -> str:
    message = str(error.value)
    assert "\n" not in message, message
    return message


# --- Fixtures -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ur5_system() -> TwoArmSystem:
    box = box_urdf(BOX_SIZE, BOX_MASS, grasp_rpy=GRASP_RPY, contact_rpy=CONTACT_RPY)
    return build_system(
        "ur5",
        "ur5",
        str(box),
        leader_base=[0.0, 0.0, 0.0],
        follower_base=list(FOLLOWER_BASE),
        task="spatial",
        gravity=list(GRAVITY),
    )


@pytest.fixture(scope="module")
def ur5_contact(ur5_system: TwoArmSystem) -> tuple[np.ndarray, np.ndarray]:
    """Leader holding the box at OBJECT_POSITION, follower tool at DEFLECTION from the contact.

    Placed by coopctrl's IK; the tests check the deflection by forward kinematics.
    """
    system = ur5_system
    leader, follower = system.leader, system.follower
    # Tool in the box's frame, from box_urdf's geometry: the grasp sits on the -x face.
    tool_in_object = pin.SE3(pin.rpy.rpyToMatrix(*GRASP_RPY), np.array([-BOX_SIZE[0] / 2, 0, 0]))
    target = pin.SE3(pin.rpy.rpyToMatrix(*OBJECT_RPY), OBJECT_POSITION) * tool_in_object
    q_b = solve_ik(system, "leader", leader.tool_frame_id, target, UR5_GUESS)
    contact = _placement(leader, system.contact_frame_id, q_b)
    tool = system.task.displaced(contact, DEFLECTION)
    q_a = solve_ik(system, "follower", follower.tool_frame_id, tool, UR5_GUESS)
    return q_b, q_a


def _plant(
    system: TwoArmSystem, contact: tuple[np.ndarray, np.ndarray], seed: int, **options
) -> SimulatedPlant:
    rng = np.random.default_rng(seed)
    q_b, q_a = contact
    return SimulatedPlant(
        system,
        STIFFNESS,
        q_b,
        q_a,
        rng.normal(0.0, SPEED, 6),
        rng.normal(0.0, SPEED, 6),
        max_deflection=10.0,
        **options,
    )


@pytest.fixture(scope="module")
def ur5_run() -> Run:
    """The shipped ur5_box scenario (its reference is warm-started by the tests that use it)."""
    return build_run(load_scenario("ur5_box"))


@pytest.fixture(scope="module")
def panda_run() -> Run:
    return build_run(load_scenario("panda_box"))


# --- 1. The spatial sensor spring -------------------------------------------------------------


def test_sensor_reads_the_stiffness_times_the_so3_deflection(
    ur5_system: TwoArmSystem, ur5_contact: tuple[np.ndarray, np.ndarray]
) -> None:
    plant = _plant(ur5_system.copy(), ur5_contact, seed=0)
    np.testing.assert_allclose(_deflection(ur5_system, *ur5_contact), DEFLECTION, atol=1e-12)
    np.testing.assert_allclose(plant.measure().wrench, STIFFNESS * DEFLECTION, atol=IK_TOL)
    assert plant.energy() == pytest.approx(_total_energy(plant), rel=1e-12)


def _energy_drift(
    system: TwoArmSystem, contact: tuple[np.ndarray, np.ndarray], gravity, dt: float
) -> float:
    """Largest |E(t) - E(0)| of the passive plant, relative to the largest kinetic energy."""
    system = system.copy()
    system.set_gravity(np.array(gravity))
    plant = _plant(system, contact, seed=1, substeps=round(ENERGY_SAMPLE / dt))
    initial = _total_energy(plant)
    drift, kinetic = 0.0, _kinetic_energy(plant)
    for _ in range(round(ENERGY_DURATION / ENERGY_SAMPLE)):
        plant.step(ZERO6, ZERO6, ENERGY_SAMPLE)
        energy = _total_energy(plant)
        assert plant.energy() == pytest.approx(energy, rel=1e-12)
        drift = max(drift, abs(energy - initial))
        kinetic = max(kinetic, _kinetic_energy(plant))
    # The spring stays loaded and turned: the rotational rows take part all along.
    assert np.linalg.norm(_deflection(system, plant.q_leader, plant.q_follower)[3:]) > 1e-3
    return drift / kinetic


@pytest.mark.parametrize("gravity", [(0.0, 0.0, 0.0), GRAVITY], ids=["no-gravity", "gravity"])
def test_passive_spatial_plant_conserves_energy(
    ur5_system: TwoArmSystem, ur5_contact: tuple[np.ndarray, np.ndarray], gravity
) -> None:
    """No torques: kinetic + potential + k_t |dp|^2/2 + k_r |theta|^2/2 is constant (RK4)."""
    coarse = _energy_drift(ur5_system, ur5_contact, gravity, 2 * ENERGY_DT)
    fine = _energy_drift(ur5_system, ur5_contact, gravity, ENERGY_DT)
    assert fine < DRIFT_TOL
    assert coarse / fine > MIN_CONVERGENCE


@pytest.mark.parametrize("seed", SEEDS)
def test_spatial_wrench_rate_is_the_derivative_along_the_motion(
    ur5_system: TwoArmSystem, ur5_contact: tuple[np.ndarray, np.ndarray], seed: int
) -> None:
    """dF_a/dt of measure() = (F(q + h qd) - F(q - h qd)) / 2h, F from forward kinematics."""
    plant = _plant(ur5_system.copy(), ur5_contact, seed=seed)
    measurement = plant.measure()
    q_b, q_a, v_b, v_a = ur5_contact[0], ur5_contact[1], plant.v_leader, plant.v_follower

    def wrench(sign: float) -> np.ndarray:
        h = sign * RATE_STEP
        return STIFFNESS * _deflection(ur5_system, q_b + h * v_b, q_a + h * v_a)

    central = (wrench(1.0) - wrench(-1.0)) / (2 * RATE_STEP)
    for block in (slice(0, 3), slice(3, 6)):
        scale = np.abs(central[block]).max()
        assert scale > 0.1  # the block does move
        np.testing.assert_allclose(
            measurement.wrench_rate[block], central[block], rtol=0, atol=RATE_TOL * scale
        )


@pytest.mark.parametrize("seed", SEEDS)
def test_spatial_contact_wrench_is_minus_the_spring_gradient(
    ur5_system: TwoArmSystem, ur5_contact: tuple[np.ndarray, np.ndarray], seed: int
) -> None:
    """J_a^T F_a = dV/dq_a and -J_c^T F_a = dV/dq_b, torques included."""
    rng = np.random.default_rng(seed)
    plant = _plant(ur5_system.copy(), ur5_contact, seed=seed)
    q_b = ur5_contact[0] + rng.normal(0.0, 2e-3, 6)
    q_a = ur5_contact[1] + rng.normal(0.0, 2e-3, 6)
    wrench, _, J_c, J_a = plant.sensor(np.concatenate([q_b, q_a, ZERO6, ZERO6]))
    grad_a = _gradient(lambda q: _spring_energy(ur5_system, q_b, q), q_a, GRADIENT_STEP)
    grad_b = _gradient(lambda q: _spring_energy(ur5_system, q, q_a), q_b, GRADIENT_STEP)
    np.testing.assert_allclose(J_a.T @ wrench, grad_a, atol=GRADIENT_TOL)
    np.testing.assert_allclose(-J_c.T @ wrench, grad_b, atol=GRADIENT_TOL)


# --- 2. Anisotropic rotational stiffness ---------------------------------------------------


ANISOTROPIC = [2000.0, 2000.0, 2000.0, 100.0, 150.0, 100.0]


def test_anisotropic_rotational_stiffness_is_rejected(
    ur5_system: TwoArmSystem, ur5_contact: tuple[np.ndarray, np.ndarray]
) -> None:
    """Only k_r I makes K_pp log3(R_a R_c^T) the gradient of an energy."""
    with pytest.raises(GainError) as error:
        SimulatedPlant(ur5_system.copy(), ANISOTROPIC, *ur5_contact)
    message = _first_line_only(error)
    assert "[100.0, 150.0, 100.0]" in message
    assert "T_x, T_y, T_z" in message
    with pytest.raises(GainError, match=r"\[100\.0, 150\.0, 100\.0\]"):
        sensor_stiffness(ANISOTROPIC, 6, SpatialTaskSpace())
    # Positive diagonals are accepted without a task space, and by the plane's.
    np.testing.assert_array_equal(sensor_stiffness(ANISOTROPIC, 6), ANISOTROPIC)
    np.testing.assert_array_equal(
        sensor_stiffness([2000.0, 1000.0, 50.0], 3, PlanarTaskSpace()), [2000.0, 1000.0, 50.0]
    )
    np.testing.assert_array_equal(sensor_stiffness(STIFFNESS, 6, SpatialTaskSpace()), STIFFNESS)


# --- 3. Rotations and rigid points along a path ---------------------------------------------


# A smooth rpy path, x_i(t) = c_i + A_i sin(w_i t + phi_i), pitch within [-0.9, 0.1] rad
# (far from the gimbal lock at +-pi/2).
RPY_CENTRE = np.array([0.3, -0.4, 0.8])  # [rad]
RPY_AMPLITUDE = np.array([0.6, 0.5, 1.2])  # [rad]
RPY_OMEGA = np.array([1.3, 0.9, 1.7])  # [rad/s]
RPY_PHASE = np.array([0.2, 1.0, -0.5])  # [rad]
POSITION_AMPLITUDE = np.array([0.2, -0.1, 0.15])  # [m]
POSITION_OMEGA = np.array([0.8, 1.4, 2.1])  # [rad/s]
OFFSET = pin.SE3(pin.rpy.rpyToMatrix(0.3, -0.5, 0.9), np.array([0.15, -0.1, 0.25]))
PATH_TIMES = [0.3, 1.1, 2.4]  # [s]


def _rpy_path(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    angle = RPY_OMEGA * t + RPY_PHASE
    return (
        RPY_CENTRE + RPY_AMPLITUDE * np.sin(angle),
        RPY_AMPLITUDE * RPY_OMEGA * np.cos(angle),
        -RPY_AMPLITUDE * RPY_OMEGA**2 * np.sin(angle),
    )


def _rotation(t: float) -> np.ndarray:
    return pin.rpy.rpyToMatrix(*_rpy_path(t)[0])


def _omega_fd(t: float, h: float) -> np.ndarray:
    """World angular velocity log3(R(t + h) R(t - h)^T) / 2h: exact to O(h^2) (BCH)."""
    return pin.log3(_rotation(t + h) @ _rotation(t - h).T) / (2 * h)


def _tool_motion(t: float, offset: pin.SE3) -> tuple[pin.SE3, np.ndarray, np.ndarray]:
    """The core's tool motion (the leader reference's) for a body on the rpy path with the
    position path, the tool at ``offset`` in the body."""
    x, xd, xdd = _body_coordinates(t)
    placement, _, twist, acceleration = require_core().tool_motion(
        True, offset.homogeneous, x, xd, xdd
    )
    return pin.SE3(placement), twist, acceleration


def _body_coordinates(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(position, rpy) of the body, and their first and second derivatives."""
    rpy, rpy_rate, rpy_acc = _rpy_path(t)
    angle = POSITION_OMEGA * t
    position = OBJECT_POSITION + POSITION_AMPLITUDE * np.sin(angle)
    velocity = POSITION_AMPLITUDE * POSITION_OMEGA * np.cos(angle)
    acceleration = -POSITION_AMPLITUDE * POSITION_OMEGA**2 * np.sin(angle)
    return (
        np.concatenate([position, rpy]),
        np.concatenate([velocity, rpy_rate]),
        np.concatenate([acceleration, rpy_acc]),
    )


@pytest.mark.parametrize("t", PATH_TIMES)
def test_rpy_motion_matches_finite_differences_of_the_rotation(t: float) -> None:
    """The world angular velocity and acceleration of R = Rz(y) Ry(p) Rx(r) that the
    core's reference computes (core/task_space.cpp tool_motion) are the rotation's."""
    placement, twist, acceleration = _tool_motion(t, pin.SE3.Identity())
    omega, alpha = twist[3:], acceleration[3:]
    np.testing.assert_allclose(placement.rotation, _rotation(t), atol=EXACT_TOL)
    np.testing.assert_allclose(omega, _omega_fd(t, PATH_STEP), atol=PATH_TOL)
    alpha_fd = (_omega_fd(t + PATH_STEP, INNER_STEP) - _omega_fd(t - PATH_STEP, INNER_STEP)) / (
        2 * PATH_STEP
    )
    np.testing.assert_allclose(alpha, alpha_fd, atol=ALPHA_TOL)
    assert np.linalg.norm(alpha) > 0.5  # the path does accelerate


def _point(t: float) -> np.ndarray:
    """World position of the frame at OFFSET in the body: p + R r."""
    x = _body_coordinates(t)[0]
    return x[:3] + pin.rpy.rpyToMatrix(*x[3:]) @ OFFSET.translation


@pytest.mark.parametrize("t", PATH_TIMES)
def test_rigid_point_motion_matches_finite_differences_of_its_position(t: float) -> None:
    """The tool welded at OFFSET moves as a point of the rigid body (the core's reference)."""
    body, body_twist, body_acceleration = _tool_motion(t, pin.SE3.Identity())
    point, point_twist, point_acceleration = _tool_motion(t, OFFSET)
    h = PATH_STEP
    np.testing.assert_allclose(point.translation, _point(t), atol=EXACT_TOL)
    np.testing.assert_allclose(point.rotation, body.rotation @ OFFSET.rotation, atol=1e-14)
    np.testing.assert_allclose(
        point_twist[:3], (_point(t + h) - _point(t - h)) / (2 * h), atol=PATH_TOL
    )
    np.testing.assert_allclose(
        point_acceleration[:3],
        (_point(t + h) - 2 * _point(t) + _point(t - h)) / h**2,
        atol=POINT_ACC_TOL,
    )
    # A rigid body: every point turns with the body's angular velocity and acceleration.
    np.testing.assert_array_equal(point_twist[3:], body_twist[3:])
    np.testing.assert_array_equal(point_acceleration[3:], body_acceleration[3:])


# --- 4. The LOCAL_WORLD_ALIGNED Jdot convention --------------------------------------------


JOINT_AMPLITUDE = np.array([0.4, 0.3, 0.5, 0.6, 0.4, 0.7])  # [rad]
JOINT_OMEGA = np.array([1.1, 1.7, 0.9, 2.3, 1.3, 1.9])  # [rad/s]


def _twist_of(arm: Arm, frame: int, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    J = pin.computeFrameJacobian(arm.model, arm.model.createData(), q, frame, _LWA)
    return J @ v


@pytest.mark.parametrize("role", ["leader", "follower"])
@pytest.mark.parametrize("seed", SEEDS)
def test_lwa_jacobian_rate_differentiates_the_world_twist(
    ur5_system: TwoArmSystem, role: str, seed: int
) -> None:
    """Jdot_LWA(q, qd) qd + J qdd = d/dt (J(q(t)) qd(t)) along a joint path."""
    rng = np.random.default_rng(seed)
    arm = ur5_system.arm(role)
    frame = ur5_system.contact_frame_id if role == "leader" else arm.tool_frame_id
    q0, phase = UR5_GUESS + rng.normal(0.0, 0.3, 6), rng.uniform(0.0, 2 * np.pi, 6)

    def path(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        angle = JOINT_OMEGA * t + phase
        return (
            q0 + JOINT_AMPLITUDE * np.sin(angle),
            JOINT_AMPLITUDE * JOINT_OMEGA * np.cos(angle),
            -JOINT_AMPLITUDE * JOINT_OMEGA**2 * np.sin(angle),
        )

    t = 0.7  # [s]
    q, v, a = path(t)
    data = arm.model.createData()
    pin.computeJointJacobiansTimeVariation(arm.model, data, q, v)
    J_dot = pin.getFrameJacobianTimeVariation(arm.model, data, frame, _LWA)
    J = pin.getFrameJacobian(arm.model, data, frame, _LWA)

    def twist(time: float) -> np.ndarray:
        q_t, v_t, _ = path(time)
        return _twist_of(arm, frame, q_t, v_t)

    expected = (twist(t + JDOT_STEP) - twist(t - JDOT_STEP)) / (2 * JDOT_STEP)
    np.testing.assert_allclose(J_dot @ v + J @ a, expected, atol=JDOT_TOL * np.abs(expected).max())


def _check_frame_rates(arm: Arm, frame: int, q: np.ndarray, free, rng) -> None:
    """The oracle's spatial_frame_rates (tests/oracle_reference.py, which the core's
    reference is held to) gives a twist J qd and its derivative d/dt (J qd) as asked."""
    twist, acceleration = rng.normal(0.0, 0.5, 6), rng.normal(0.0, 1.0, 6)
    J = pin.computeFrameJacobian(arm.model, arm.model.createData(), q, frame, _LWA)
    qd, qdd = oracle_reference.spatial_frame_rates(
        arm, frame, q, J, twist, acceleration, "test", free
    )
    np.testing.assert_allclose(J @ qd, twist, atol=TWIST_TOL)
    # Along q(t) = q + t qd + t^2/2 qdd the frame's twist J(q(t)) (qd + t qdd) has rate:
    h = JDOT_STEP
    expected = (
        _twist_of(arm, frame, q + h * qd + h**2 / 2 * qdd, qd + h * qdd)
        - _twist_of(arm, frame, q - h * qd + h**2 / 2 * qdd, qd - h * qdd)
    ) / (2 * h)
    np.testing.assert_allclose(expected, acceleration, atol=JDOT_TOL * np.abs(expected).max())
    if free is not None:
        held = np.setdiff1d(np.arange(arm.nv), free)
        np.testing.assert_array_equal(qd[held], 0.0)
        np.testing.assert_array_equal(qdd[held], 0.0)


@pytest.mark.parametrize("seed", SEEDS)
def test_spatial_frame_rates_realise_the_twist_and_its_rate(
    ur5_contact: tuple[np.ndarray, np.ndarray], ur5_system: TwoArmSystem, panda_run: Run, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    leader = ur5_system.leader
    _check_frame_rates(leader, leader.tool_frame_id, ur5_contact[0], None, rng)
    panda = panda_run.controller.system.leader
    free = panda_run.controller.leader_reference.free
    q = panda_run.plant.q_leader + rng.normal(0.0, 0.05, panda.nv)
    _check_frame_rates(panda, panda.tool_frame_id, q, free, rng)


# --- 5. The spatial leader reference --------------------------------------------------------


POSE_LABELS = ("x", "y", "z", "roll", "pitch", "yaw")
REFERENCE_TIMES = [0.35, 2.6, 7.3]  # [s] within the shipped 10 s


def _desired_object(scenario: Scenario, t: float) -> pin.SE3:
    """The box's desired placement from the scenario's numbers (reference.py's formula):
    x(t) = x_i + (x_f - x_i) (t/T - sin(2 pi t/T) / 2 pi) + sum A (1 - cos(2 pi f t))."""
    section, duration = scenario.reference, scenario.duration
    start, end = np.array(section.start), np.array(section.end)
    s = t / duration - math.sin(2 * math.pi * t / duration) / (2 * math.pi)
    pose = start + (end - start) * s
    for i, label in enumerate(POSE_LABELS):
        for amplitude, frequency in getattr(section, label):
            pose[i] += amplitude * (1 - math.cos(2 * math.pi * frequency * t))
    return pin.SE3(pin.rpy.rpyToMatrix(*pose[3:]), pose[:3])


@pytest.mark.parametrize("name", ["ur5_box", "panda_box"])
def test_spatial_leader_reference_is_exact(name: str, ur5_run: Run, panda_run: Run) -> None:
    """q_db puts the box at its desired placement; qd_db, qdd_db differentiate q_db."""
    run = {"ur5_box": ur5_run, "panda_box": panda_run}[name]
    reference = run.controller.leader_reference
    leader = run.controller.system.leader
    object_frame = run.controller.system.object_frame_id
    held = [
        leader.model.joints[leader.model.getJointId(joint)].idx_v
        for joint in held_joints(run.scenario, run.controller.system)
    ]
    assert len(held) == leader.nv - 6
    start = np.array(run.scenario.system.leader_guess)
    h = REFERENCE_STEP
    for t in REFERENCE_TIMES:
        # In time order, so that each IK is warm-started on the same branch.
        (q_m, qd_m, _), (q, qd, qdd), (q_p, qd_p, _) = (
            reference.evaluate(time) for time in (t - h, t, t + h)
        )
        for time, q_k in ((t - h, q_m), (t, q), (t + h, q_p)):
            placement = _placement(leader, object_frame, q_k)
            target = _desired_object(run.scenario, time)
            assert np.linalg.norm(placement.translation - target.translation) < POSE_TOL
            assert np.linalg.norm(pin.log3(placement.rotation @ target.rotation.T)) < POSE_TOL
            # The held joints stay at their start values, exactly.
            np.testing.assert_array_equal(q_k[held], start[held])
        np.testing.assert_allclose(qd, (q_p - q_m) / (2 * h), atol=REFERENCE_TOL)
        np.testing.assert_allclose(qdd, (qd_p - qd_m) / (2 * h), atol=REFERENCE_TOL)
        np.testing.assert_array_equal(qd[held], 0.0)
        np.testing.assert_array_equal(qdd[held], 0.0)
        assert np.abs(qd).max() > 1e-2  # the leader does move


def test_panda_reference_holds_joint_3(panda_run: Run) -> None:
    leader = panda_run.controller.system.leader
    index = leader.model.joints[leader.model.getJointId("panda_joint3")].idx_v
    np.testing.assert_array_equal(
        panda_run.controller.leader_reference.free, np.delete(np.arange(7), index)
    )
    assert panda_run.plant.q_leader[index] == panda_run.scenario.system.leader_guess[index]


# --- 6. Damped pseudo-inverse and the redundant follower -----------------------------------


def _wide_jacobian(sigma: np.ndarray, seed: int) -> np.ndarray:
    """A 6 x 7 matrix U diag(sigma) V^T with random orthonormal U and V."""
    rng = np.random.default_rng(seed)
    U, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    V, _ = np.linalg.qr(rng.normal(size=(7, 6)))
    return (U * sigma) @ V.T


REGULAR_SIGMA = np.array([2.0, 1.5, 1.0, 0.5, 0.2, 0.06])  # sigma_min > DAMPING_SIGMA


@pytest.mark.parametrize("seed", SEEDS)
def test_pseudo_inverse_is_exact_away_from_singularities(seed: int) -> None:
    J = _wide_jacobian(REGULAR_SIGMA, seed)
    J_pinv = pseudo_inverse(J, "test")
    np.testing.assert_allclose(J @ J_pinv, np.eye(6), atol=EXACT_TOL)
    np.testing.assert_allclose(J_pinv, np.linalg.pinv(J), atol=EXACT_TOL / REGULAR_SIGMA[-1])


@pytest.mark.parametrize("seed", SEEDS)
def test_pseudo_inverse_is_damped_and_bounded_near_singularities(seed: int) -> None:
    # With lambda^2 = (1 - (s/DAMPING_SIGMA)^2) MAX_DAMPING^2 and MAX_DAMPING >=
    # DAMPING_SIGMA, sigma_i^2 + lambda^2 >= DAMPING_SIGMA^2 for every singular value, so
    # sigma_i / (sigma_i^2 + lambda^2) <= min(sigma_i / DAMPING_SIGMA^2, 1 / sigma_i)
    # <= 1 / DAMPING_SIGMA: |J^+| stays bounded however small sigma_min gets.
    assert MAX_DAMPING >= DAMPING_SIGMA
    bound = 1.0 / DAMPING_SIGMA
    for smallest in np.geomspace(1e-5, 0.999 * DAMPING_SIGMA, 12):
        J = _wide_jacobian(np.r_[REGULAR_SIGMA[:-1], smallest], seed)
        J_pinv = pseudo_inverse(J, "test")
        assert np.linalg.norm(J_pinv, 2) <= bound * (1 + 1e-12)
        # Damped: J J^+ is no longer the identity (undamped it would be, to 1e-12).
        assert np.linalg.norm(J @ J_pinv - np.eye(6), 2) > 1e-3
    # At the singular limit the damping reaches MAX_DAMPING: J^+ is the damped least
    # squares inverse J^T (J J^T + lambda^2 I)^-1 (lambda^2 is 4e-8 short of it here).
    J = _wide_jacobian(np.r_[REGULAR_SIGMA[:-1], 1e-5], seed)
    damped = J.T @ np.linalg.inv(J @ J.T + MAX_DAMPING**2 * np.eye(6))
    np.testing.assert_allclose(pseudo_inverse(J, "test"), damped, rtol=0, atol=1e-6)
    # The damping switches on continuously at sigma_min = DAMPING_SIGMA.
    below, above = (
        pseudo_inverse(_wide_jacobian(np.r_[REGULAR_SIGMA[:-1], s], seed), "test")
        for s in (DAMPING_SIGMA * (1 - 1e-9), DAMPING_SIGMA * (1 + 1e-9))
    )
    np.testing.assert_allclose(below, above, atol=1e-6)


@pytest.mark.parametrize("smallest", [0.0, 1e-8])
def test_pseudo_inverse_of_a_singular_jacobian_raises(smallest: float) -> None:
    J = _wide_jacobian(np.r_[REGULAR_SIGMA[:-1], smallest], 0)
    with pytest.raises(SingularityError, match="singular") as error:
        pseudo_inverse(J, "test arm")
    assert _first_line_only(error).startswith("test arm: ")


@pytest.mark.parametrize("seed", SEEDS)
def test_redundant_follower_posture_stays_in_the_null_space(panda_run: Run, seed: int) -> None:
    """For the 7-DOF follower: J N xi = 0, and J qdd + Jdot qd = K_pp^-1 Fdd_a (docstring)."""
    rng = np.random.default_rng(seed)
    follower = panda_run.controller.follower
    assert follower.redundant
    q = panda_run.plant.q_follower + rng.normal(0.0, 0.05, 7)
    v = rng.normal(0.0, 0.5, 7)
    J, J_inv, J_dot = follower.kinematics(q, v)
    # The follower's J and Jdot are the LWA ones of its tool (tested above).
    arm = panda_run.controller.system.follower
    data = arm.model.createData()
    pin.computeJointJacobiansTimeVariation(arm.model, data, q, v)
    np.testing.assert_allclose(
        J, pin.getFrameJacobian(arm.model, data, arm.tool_frame_id, _LWA), atol=EXACT_TOL
    )
    np.testing.assert_allclose(
        J_dot,
        pin.getFrameJacobianTimeVariation(arm.model, data, arm.tool_frame_id, _LWA),
        atol=EXACT_TOL,
    )
    # Undamped here, else J J^+ != I and the null space would leak into the task.
    assert np.linalg.svd(J, compute_uv=False)[-1] > DAMPING_SIGMA
    compliance = 1.0 / panda_run.plant.stiffness
    force_acc = rng.normal(0.0, 50.0, 6)  # [N/s^2, N m/s^2]
    # N xi: what the posture gains add to the commanded joint acceleration.
    gains = follower.posture
    rate = 0.1 * force_acc
    with_posture = follower.joint_acceleration(J_inv, J_dot, force_acc, rate, v)
    follower.posture = PostureGains(K_p=0.0, K_d=0.0)
    try:
        posture = with_posture - follower.joint_acceleration(J_inv, J_dot, force_acc, rate, v)
    finally:
        follower.posture = gains
    assert np.linalg.norm(posture) > 0.1  # the posture term is active
    np.testing.assert_allclose(J @ posture, ZERO6, atol=NULL_TOL)
    xi = -gains.K_p * (q - follower.rest) - gains.K_d * v
    np.testing.assert_allclose(posture, follower.null @ xi, rtol=1e-9, atol=1e-12)
    # The contact at rest: Fd_a = K_pp J qd_a. Then the task acceleration is commanded.
    wrench_rate = panda_run.plant.stiffness * (J @ v)
    qdd = follower.joint_acceleration(J_inv, J_dot, force_acc, wrench_rate, v)
    target = compliance * force_acc
    np.testing.assert_allclose(J @ qdd + J_dot @ v, target, atol=NULL_TOL * np.abs(target).max())
    # Any Fd_a: J beta = K^-1 Fdd - Jdot (J^+ K^-1 Fd_a + N qd), the docstring's beta.
    wrench_rate = rng.normal(0.0, 20.0, 6)
    qdd = follower.joint_acceleration(J_inv, J_dot, force_acc, wrench_rate, v)
    null = np.eye(7) - np.linalg.pinv(J) @ J
    expected = target - J_dot @ (np.linalg.pinv(J) @ (compliance * wrench_rate) + null @ v)
    np.testing.assert_allclose(J @ qdd, expected, atol=NULL_TOL * np.abs(expected).max())


# --- 7. The object regressor in space -------------------------------------------------------


TRUE_OBJECT = {
    "object.mass": 3.7,  # [kg]
    "object.mx": 0.05,  # [kg m]
    "object.my": -0.03,
    "object.mz": 0.02,
    "object.Ixx": 0.031,  # [kg m^2] about the body frame's origin (standard description)
    "object.Ixy": 0.002,
    "object.Iyy": 0.045,
    "object.Ixz": -0.001,
    "object.Iyz": 0.0015,
    "object.Izz": 0.043,
}
CENTRAL_OBJECT = {
    name: value for name, value in TRUE_OBJECT.items() if name[-2:] not in ("mx", "my", "mz")
}


def _rnea(arm: Arm, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    return pin.rnea(arm.model, arm.model.createData(), q, v, a).copy()


@pytest.mark.parametrize("change", [TRUE_OBJECT, CENTRAL_OBJECT], ids=["all-ten", "central"])
@pytest.mark.parametrize("seed", range(4))
def test_object_regressor_predicts_inverse_dynamics_in_space(
    ur5_system: TwoArmSystem, change: dict[str, float], seed: int
) -> None:
    """rnea(true) - rnea(nominal) = W (p_true - p_nominal), every object parameter at once."""
    rng = np.random.default_rng(seed)
    nominal = ur5_system.copy()
    true = nominal.copy()
    set_parameters(true, change)
    parameters = ParameterSet(nominal, list(change))
    q, v, a = rng.uniform(-np.pi, np.pi, 6), rng.normal(0.0, 1.5, 6), rng.normal(0.0, 3.0, 6)
    difference = _rnea(true.leader, q, v, a) - _rnea(nominal.leader, q, v, a)
    assert np.abs(difference).max() > 1e-2  # the change is visible in the torques
    W = parameters.regressor("leader", nominal.leader, q, v, a)
    assert W.shape == (6, len(change))
    p_true, p_nominal = parameters.values(true), parameters.values(nominal)
    np.testing.assert_allclose(p_true, list(change.values()), rtol=1e-12)
    np.testing.assert_allclose(W @ (p_true - p_nominal), difference, atol=REGRESSOR_TOL)
    # W does not depend on the values: the true system's regressor predicts the same.
    W_true = ParameterSet(true, list(change)).regressor("leader", true.leader, q, v, a)
    np.testing.assert_allclose(W_true @ (p_true - p_nominal), difference, atol=REGRESSOR_TOL)


# --- 8. Path check before a run ---------------------------------------------------------------


SHORT = "duration=0.3"  # [s] the path check samples 31 points
_WHERE = re.compile(r"^(leader|follower) at t = (\d+\.\d{3}) s")


def _short_config(name: str, overrides: list[str], min_manipulability: float | None) -> Scenario:
    if min_manipulability is not None:
        # ``path_check`` is not in the shipped files: the override makes the table.
        overrides = [*overrides, f"path_check.min_manipulability={min_manipulability!r}"]
    return load_scenario(name, [SHORT, *overrides])


def test_unreachable_reference_names_the_arm_and_the_time() -> None:
    # The box's centre heads 2 m away from the leader's base, beyond a UR5's reach (0.85
    # m). With no manipulability minimum only the inverse kinematics can fail.
    config = _short_config("ur5_box", ["reference.end=[2.0, 0.2, 0.5, 0.0, 0.0, 0.0]"], 0.0)
    with pytest.raises(ReachabilityError) as error:
        build_run(config)
    assert not isinstance(error.value, JointLimitError)
    message = _first_line_only(error)
    where = _WHERE.match(message)
    assert where is not None, message
    assert where.group(1) == "leader"
    t = float(where.group(2))
    assert 0.0 < t <= 0.3
    assert t / 0.01 == pytest.approx(round(t / 0.01), abs=1e-6)  # a path-check sample
    # The placement it names is the tool's desired placement at that time.
    tool_in_object = pin.SE3(pin.rpy.rpyToMatrix(*GRASP_RPY), np.array([-BOX_SIZE[0] / 2, 0, 0]))
    tool = _desired_object(config, t) * tool_in_object
    named = re.search(r"p = \[([^\]]*)\]", message)
    assert named is not None, message
    np.testing.assert_allclose(
        [float(x) for x in named.group(1).split(",")], tool.translation, atol=1e-4
    )
    assert np.linalg.norm(tool.translation) > 0.85


def test_joint_limit_on_the_path_names_the_joint() -> None:
    # Yawing the box by -2.5 rad turns the leader's wrist (panda_joint7) past 2.8973 rad.
    config = _short_config("panda_box", ["reference.end=[0.55, 0.1, 0.45, 0.0, 0.0, -2.5]"], 0.0)
    with pytest.raises(JointLimitError) as error:
        build_run(config)
    message = _first_line_only(error)
    where = _WHERE.match(message)
    assert where is not None, message
    assert 0.0 < float(where.group(2)) <= 0.3
    found = re.search(
        r"joint '(\w+)' at (-?[\d.]+) is outside its limits \[(-?[\d.]+), (-?[\d.]+)\]", message
    )
    assert found is not None, message
    name, value, lower, upper = found.group(1), *map(float, found.groups()[1:])
    arm = system_from_scenario(config).arm(where.group(1))
    index = arm.model.joints[arm.model.getJointId(name)].idx_q
    assert lower == pytest.approx(arm.model.lowerPositionLimit[index], abs=1e-4)
    assert upper == pytest.approx(arm.model.upperPositionLimit[index], abs=1e-4)
    assert not lower <= value <= upper


def test_check_joint_limits_names_the_joint_and_measures_the_margin(ur5_system) -> None:
    arm = ur5_system.follower
    lower, upper = arm.model.lowerPositionLimit, arm.model.upperPositionLimit
    q = 0.5 * (lower + upper)
    q[2] = upper[2] - 0.1  # [rad] the closest joint to a limit
    assert check_joint_limits(arm, q, "here") == pytest.approx(0.1, abs=1e-12)
    q[4] = lower[4] - 0.2
    with pytest.raises(JointLimitError) as error:
        check_joint_limits(arm, q, "here")
    message = _first_line_only(error)
    joint = next(j for j in range(1, arm.model.njoints) if arm.model.joints[j].idx_q == 4)
    assert message.startswith(f"here: joint '{arm.model.names[joint]}' at ")


def _manipulability(arm: Arm, q: np.ndarray) -> float:
    J = pin.computeFrameJacobian(arm.model, arm.model.createData(), q, arm.tool_frame_id, _LWA)
    return math.sqrt(np.linalg.det(J @ J.T))


def test_manipulability_minimum_names_the_arm_and_the_time() -> None:
    run = build_run(_short_config("ur5_box", [], None))
    report = run.path_report
    # The leader's manipulability along q_db(t), recomputed at every sample.
    leader = run.controller.system.leader
    times = np.linspace(0.0, 0.3, report.samples)
    values = [
        _manipulability(leader, run.controller.leader_reference.evaluate(t)[0]) for t in times
    ]
    assert report.min_manipulability["leader"] == pytest.approx(min(values), rel=1e-9)
    assert report.min_manipulability_time_s["leader"] == pytest.approx(
        times[int(np.argmin(values))]
    )
    # A minimum just above the lowest value on the path fails exactly at that sample.
    arm = min(report.min_manipulability, key=report.min_manipulability.get)
    lowest = report.min_manipulability[arm]
    with pytest.raises(SingularityError) as error:
        build_run(_short_config("ur5_box", [], lowest * (1 + 1e-6)))
    message = _first_line_only(error)
    where = _WHERE.match(message)
    assert where is not None, message
    assert where.group(1) == arm
    assert float(where.group(2)) == pytest.approx(report.min_manipulability_time_s[arm], abs=1e-9)
    assert f"manipulability {lowest:.3g} is below the minimum" in message


def test_path_check_raises_the_problem_met_first_in_time() -> None:
    # Heading out of reach, the leader's IK fails at 0.13 s (see the unreachable test); a
    # minimum of 0.01 fails the follower at 0.08 s first, in the same chunk of samples.
    path = ["reference.end=[2.0, 0.2, 0.5, 0.0, 0.0, 0.0]"]
    with pytest.raises(ReachabilityError, match=r"^leader at t = 0\.130 s"):
        build_run(_short_config("ur5_box", path, 0.0))
    with pytest.raises(SingularityError) as error:
        build_run(_short_config("ur5_box", path, 0.01))
    assert _first_line_only(error).startswith("follower at t = 0.080 s (path check)")


def test_batched_manipulabilities_equal_one_at_a_time() -> None:
    jacobians = np.random.default_rng(7).normal(size=(50, 6, 7))
    expected = [manipulability(J) for J in jacobians]
    assert manipulabilities(jacobians).tolist() == expected  # bit for bit


# --- 9. Closed loop ---------------------------------------------------------------------------


def _peaks(name: str, controller: str) -> tuple[np.ndarray, float, np.ndarray, str]:
    """Force error peaks per component, leader joint error peak, F_x, eq 34 warning."""
    run = build_run(load_scenario(name), controller)
    log = simulate(run.plant, run.controller, SMOKE_DURATION)
    assert not log.diverged, log.message
    assert log.size == round(SMOKE_DURATION / run.controller.period)
    signals = log.arrays()
    for key in ("wrench", "tau_leader", "tau_follower", "estimate", "q_follower"):
        assert np.all(np.isfinite(signals[key])), key
    force_error = np.abs(signals["wrench"] - signals["wrench_desired"]).max(axis=0)
    leader_error = float(np.abs(signals["X"][:, : run.plant.system.leader.nv]).max())
    return force_error, leader_error, signals["wrench"][:, 0], log.eq34_warning


@pytest.mark.parametrize("name", ["ur5_box", "panda_box"])
def test_shipped_spatial_scenarios_track_in_closed_loop(name: str) -> None:
    """The first 0.3 s of each shipped run: bounded errors, the squeeze kept, better than
    inverse dynamics alone (the paper's panels a vs b)."""
    force_error, leader_error, squeeze, eq34 = _peaks(name, "adaptive-robust")
    assert not eq34, eq34
    assert force_error.max() < FORCE_ERROR_BOUND, force_error
    assert np.all(squeeze < 0.0)  # the follower keeps pushing on the box
    assert leader_error < LEADER_ERROR_BOUND
    plain_force, plain_leader, _, _ = _peaks(name, "inverse-dynamics")
    assert force_error.max() * IMPROVEMENT < plain_force.max()
    assert leader_error < plain_leader


# --- Arms of different sizes: a UR5 leader (6 joints) with a Panda follower (7) -----------
MIXED_FOLLOWER_GUESS = [0.0, -0.47, 0.0, -2.49, 0.0, 2.02, 0.785]  # [rad] Panda near "ready"


@pytest.fixture(scope="module")
def mixed_run() -> Run:
    """ur5_box with a Panda follower (hand pointing down onto the box's far end)."""
    box = box_urdf(BOX_SIZE, BOX_MASS, grasp_rpy=GRASP_RPY, contact_rpy=(math.pi, 0.0, 0.0))
    system = build_system(
        "ur5", "panda", box, follower_base=FOLLOWER_BASE, task="spatial", gravity=GRAVITY
    )
    config = load_scenario(
        "ur5_box",
        {
            "system.follower_guess": MIXED_FOLLOWER_GUESS,
            "reference.yaw": [[0.05, 0.4]],  # the Panda's wrist 7 reaches its limit at 0.15
            "disturbance[1].torque": [0.1] * 7,
        },
    )
    return build_run(config, "adaptive-robust", system=system)


def test_arms_of_different_sizes_conserve_energy(mixed_run: Run) -> None:
    """The sensor's generalised forces split at the leader's 6 joints, not in halves."""
    run = mixed_run
    plant = SimulatedPlant(
        run.plant.system.copy(),
        STIFFNESS,
        run.plant.q_leader,
        run.plant.q_follower,
        np.random.default_rng(0).normal(scale=0.2, size=6),
        np.random.default_rng(1).normal(scale=0.2, size=7),
        substeps=4,
    )
    initial, worst = plant.energy(), 0.0
    for _ in range(100):
        plant.step(np.zeros(6), np.zeros(7), 2e-3)
        worst = max(worst, abs(plant.energy() - initial))
    # RK4 at 0.5 ms over 0.2 s: the UR5 pair drifts ~1e-9 of its energy; a wrong split of
    # J^T F between the arms is not conservative and drifts by orders of magnitude more.
    assert worst < 1e-6 * abs(initial)


def test_arms_of_different_sizes_run_in_closed_loop(mixed_run: Run) -> None:
    run = mixed_run
    log = simulate(run.plant, run.controller, 0.3).arrays()
    assert log["tau_leader"].shape[1] == 6 and log["tau_follower"].shape[1] == 7
    error = log["wrench"][:, :3] - log["wrench_desired"][:, :3]
    # The UR5 pair's force error stays under 2 N in its first 0.3 s (measured 1.07 N).
    assert np.abs(error).max() < 2.0
