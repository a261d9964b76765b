"""The regressors W_b (eq 11) and W_f (eq 19): W times the true parameters is inverse dynamics.

Inverse dynamics come from Pinocchio's RNEA on a separate data object, so the regressor's
assembly (body regressors, Jacobians, the B matrices of each description) is checked
against an independent computation.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import make_system

from coopctrl.model import Arm, TwoArmSystem
from coopctrl.parameters import ParameterSet, set_parameters

SEEDS = range(4)
REGRESSOR_TOL = 1e-9  # [N m] same torque computed two ways, up to round-off
CENTRAL = ("mass", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
STANDARD = ("mass", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
LINKS = ("link1", "link2", "link3")


def _names(role: str, kinds: tuple[str, ...], with_object: bool) -> list[str]:
    names = [f"{role}.{link}.{kind}" for link in LINKS for kind in kinds]
    if with_object:
        names += [f"object.{kind}" for kind in kinds]
    return names


def _random_state(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return rng.uniform(-np.pi, np.pi, 3), rng.normal(0.0, 1.5, 3), rng.normal(0.0, 3.0, 3)


def _rnea(arm: Arm, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Inverse dynamics (with gravity) on a data object the regressor never touches."""
    return pin.rnea(arm.model, arm.model.createData(), q, v, a).copy()


@pytest.mark.parametrize(
    ("role", "kinds"),
    [
        ("leader", CENTRAL),
        ("follower", CENTRAL),
        ("leader", STANDARD),
        ("follower", STANDARD),
    ],
    ids=["leader-central", "follower-central", "leader-standard", "follower-standard"],
)
@pytest.mark.parametrize("seed", SEEDS)
def test_full_regressor_times_parameters_is_inverse_dynamics(
    role: str, kinds: tuple[str, ...], seed: int
) -> None:
    """Every body selected: W p = tau, with no rest (the tool frames are massless)."""
    rng = np.random.default_rng(seed)
    system = make_system()
    parameters = ParameterSet(system, _names(role, kinds, with_object=role == "leader"))
    arm = system.arm(role)
    q, v, a = _random_state(rng)
    W = parameters.regressor(role, arm, q, v, a)
    p = parameters.values(system)[parameters.role_indices[role]]
    np.testing.assert_allclose(W @ p, _rnea(arm, q, v, a), atol=REGRESSOR_TOL)


def _changed(system: TwoArmSystem, values: dict[str, float]) -> TwoArmSystem:
    true = system.copy()
    set_parameters(true, values)
    return true


@pytest.mark.parametrize(
    "change",
    [
        {"object.mass": 27.5, "object.Izz": 4.2},
        # Standard description: the first moments are chosen with the mass.
        {"object.mass": 23.0, "object.mx": 0.4, "object.my": -0.3},
        {"leader.link3.mass": 1.6, "leader.link3.mx": 0.5, "object.Izz": 2.1},
    ],
    ids=["object-central", "object-standard", "mixed"],
)
@pytest.mark.parametrize("seed", SEEDS)
def test_subset_regressor_predicts_the_torque_change(change: dict[str, float], seed: int) -> None:
    """rnea(true) - rnea(nominal) = W (p_true - p_nominal) for the selected parameters."""
    rng = np.random.default_rng(seed)
    nominal = make_system()
    true = _changed(nominal, change)
    parameters = ParameterSet(nominal, list(change))
    role = "leader"
    q, v, a = _random_state(rng)
    difference = _rnea(true.leader, q, v, a) - _rnea(nominal.leader, q, v, a)
    assert np.abs(difference).max() > 1e-3  # the change is visible in the torques
    W = parameters.regressor(role, nominal.leader, q, v, a)
    p_true, p_nominal = parameters.values(true), parameters.values(nominal)
    np.testing.assert_allclose(p_true, list(change.values()), rtol=1e-12)
    np.testing.assert_allclose(W @ (p_true - p_nominal), difference, atol=REGRESSOR_TOL)


def test_values_read_the_urdf_parameters() -> None:
    system = make_system()
    parameters = ParameterSet(system, ["object.mass", "object.Izz", "follower.link1.mass"])
    np.testing.assert_allclose(parameters.values(system), [20.0, 3.0, 2.0], rtol=1e-12)
    assert parameters.size("leader") == 2
    assert parameters.size("follower") == 1


def test_apply_sets_values_and_leaves_other_systems_alone() -> None:
    nominal = make_system()
    true = nominal.copy()
    parameters = ParameterSet(nominal, ["object.mass", "object.Izz"])
    parameters.apply(true, np.array([31.0, 5.5]))
    np.testing.assert_allclose(parameters.values(true), [31.0, 5.5], rtol=1e-12)
    np.testing.assert_allclose(parameters.values(nominal), [20.0, 3.0], rtol=1e-12)
    # Mass change with the centre of mass held: the leader's last joint carries 1 + 31 kg.
    assert true.leader.model.inertias[3].mass == pytest.approx(32.0, rel=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_follower_regressor_is_inertia_times_alpha_plus_coriolis(seed: int) -> None:
    """W_f P = H_a alpha + C_a at any acceleration alpha (README "Conventions", eq 19)."""
    rng = np.random.default_rng(seed)
    system = make_system()
    parameters = ParameterSet(system, _names("follower", CENTRAL, with_object=False))
    q, v, alpha = _random_state(rng)
    W_f = parameters.regressor("follower", system.follower, q, v, alpha)
    p = parameters.values(system)[parameters.role_indices["follower"]]
    H_a, C_a = system.follower_dynamics(q, v)
    np.testing.assert_allclose(W_f @ p, H_a @ alpha + C_a, atol=REGRESSOR_TOL)


def test_regressor_of_a_role_without_parameters_is_empty() -> None:
    system = make_system()
    parameters = ParameterSet(system, ["object.mass"])
    W = parameters.regressor("follower", system.follower, np.zeros(3), np.zeros(3), np.zeros(3))
    assert W.shape == (3, 0)


@pytest.mark.parametrize("robot", ["planar_3dof", "ur5", "panda"])
def test_joint_regressor_with_the_placement_map_is_the_body_regressor(robot: str) -> None:
    # W = Y_joint A B (coopctrl.parameters) against J_body^T Y_body B, body by body, on the
    # paper's arm and on spatial 6- and 7-joint arms (B = identity: all ten parameters).
    from coopctrl.model import model_bodies
    from coopctrl.parameters import placement_map
    from coopctrl.robots import load_model, resolve

    model = load_model(resolve(robot))
    data, other = model.createData(), model.createData()
    rng = np.random.default_rng(9)
    for _ in range(3):
        q = rng.uniform(-np.pi, np.pi, model.nv)
        v, a = rng.normal(0.0, 1.5, model.nv), rng.normal(0.0, 3.0, model.nv)
        Y = pin.computeJointTorqueRegressor(model, data, q, v, a)
        pin.rnea(model, other, q, v, a)
        pin.computeJointJacobians(model, other, q)
        for body in model_bodies(model).values():
            joint, placement = body.joint_id, model.frames[body.frame_id].placement
            expected = pin.getFrameJacobian(
                model, other, body.frame_id, pin.ReferenceFrame.LOCAL
            ).T.dot(pin.frameBodyRegressor(model, other, body.frame_id))
            got = Y[:, 10 * (joint - 1) : 10 * joint].dot(placement_map(placement))
            np.testing.assert_allclose(got, expected, rtol=0, atol=REGRESSOR_TOL, err_msg=body.name)
