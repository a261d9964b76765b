"""The shortcuts of the fast loop give exactly what the plain computation gives.

The plant keeps the sensor kinematics of its state and integrates both arms as one model,
and the leader's reference reuses the previous IK solution's kinematics or predicts the
next one. Each shortcut must be invisible: the same numbers (bit for bit, within the IK
tolerance for the predicted IK start), and no stale value after the state, the
parameters or the gravity change behind its back. (The Jacobian inverses' shortcuts are
test_oracle_linalg.py's.)
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import STIFFNESS, Contact, make_system

from coopctrl import twins
from coopctrl.build import build_run
from coopctrl.model import invert_jacobian
from coopctrl.plant import SimulatedPlant
from coopctrl.reference import CompositeSinusoid, LeaderReference, SampleTable, TaskReference
from coopctrl.scenario import load_scenario

ZERO = np.zeros(3)
IK_TOLERANCE = 1e-12  # of newton_ik, on the task-space residual
SAMPLED_RTOL = 1e-15  # a path computed in a batch (numpy) against one time (math)
PREDICTED_ATOL = 1e-11  # two solutions within IK_TOLERANCE of one target, and their rates
COMBINED_RTOL = 1e-12  # the core's combined model against each arm's own, mixed abs/rel


def _plant(contact: Contact, seed: int = 0) -> SimulatedPlant:
    rng = np.random.default_rng(seed)
    return SimulatedPlant(
        make_system(),
        STIFFNESS,
        contact.q_leader,
        contact.q_follower,
        rng.normal(0.0, 0.3, 3),
        rng.normal(0.0, 0.3, 3),
    )


def _fresh_copy(plant: SimulatedPlant) -> SimulatedPlant:
    """A new plant on a copy of the same system and state: nothing cached."""
    return SimulatedPlant(
        plant.system.copy(),
        plant.stiffness,
        plant.q_leader,
        plant.q_follower,
        plant.v_leader,
        plant.v_follower,
    )


def _assert_same_measurement(plant: SimulatedPlant) -> None:
    got, expected = plant.measure(), _fresh_copy(plant).measure()
    for name in ("wrench", "wrench_rate", "q_leader", "v_follower"):
        np.testing.assert_array_equal(getattr(got, name), getattr(expected, name), err_msg=name)


@pytest.mark.parametrize("steps", [0, 2])
def test_measurement_follows_a_state_changed_in_place_or_replaced(
    contact: Contact, steps: int
) -> None:
    # After a step, q and v are views of the plant's stored state: a change in place
    # must show, as must an attribute replaced; the state vector handed out is a copy.
    plant = _plant(contact)
    for _ in range(steps):
        plant.step(ZERO, ZERO, 1e-3)
    plant.measure()
    plant.v_leader[0] += 0.5  # in place: same array object
    _assert_same_measurement(plant)
    plant.q_follower = plant.q_follower + 1e-3  # replaced
    _assert_same_measurement(plant)
    plant.step(ZERO, ZERO, 1e-3)
    plant.state[:] = 0.0
    _assert_same_measurement(plant)
    assert np.any(plant.q_leader != 0.0)


def test_derivative_follows_inertia_and_gravity_changed_after_construction(
    contact: Contact,
) -> None:
    plant = _plant(contact)
    state = plant.state
    before = plant.derivative(0.0, state, ZERO, ZERO)
    plant.system.leader.set_inertia("object", pin.Inertia(35.0, np.zeros(3), 2.0 * np.eye(3)))
    changed = plant.derivative(0.0, state, ZERO, ZERO)
    assert not np.allclose(changed, before)
    np.testing.assert_array_equal(changed, _fresh_copy(plant).derivative(0.0, state, ZERO, ZERO))
    plant.system.set_gravity(np.zeros(3))
    np.testing.assert_array_equal(
        plant.derivative(0.0, state, ZERO, ZERO),
        _fresh_copy(plant).derivative(0.0, state, ZERO, ZERO),
    )


def test_one_model_for_both_arms_is_the_two_arms(contact: Contact) -> None:
    # ABA and the frame Jacobians of the combined model (the core's twin) against each arm
    # on its own in Python: the same to round-off (the core applies F_a as Pinocchio's
    # external forces, not as J^T F_a).
    plant = _plant(contact, seed=3)
    system = plant.system
    rng = np.random.default_rng(4)
    tau_b, tau_a = rng.normal(0.0, 5.0, 3), rng.normal(0.0, 1.0, 3)
    derivative = plant.derivative(0.0, plant.state, tau_b, tau_a)
    wrench, _, J_c, J_a = plant.sensor(plant.state)
    same = {"rtol": COMBINED_RTOL, "atol": COMBINED_RTOL}
    np.testing.assert_allclose(J_c, system.contact_kinematics(plant.q_leader, ZERO)[1], **same)
    np.testing.assert_allclose(J_a, system.tool_kinematics(plant.q_follower, ZERO)[1], **same)
    for arm, q, v, tau, offset in (
        (system.leader, plant.q_leader, plant.v_leader, tau_b + J_c.T @ wrench, 0),
        (system.follower, plant.q_follower, plant.v_follower, tau_a - J_a.T @ wrench, 3),
    ):
        data = arm.model.createData()
        np.testing.assert_allclose(
            derivative[6 + offset : 9 + offset], pin.aba(arm.model, data, q, v, tau), **same
        )


@pytest.mark.parametrize("n", [3, 6])
def test_invert_jacobian_still_refuses_a_singular_pose(n: int) -> None:
    from coopctrl.errors import SingularityError

    with pytest.raises(SingularityError, match="singular"):
        invert_jacobian(np.diag([1.0] * (n - 1) + [1e-9]), "test")
    with pytest.raises(SingularityError, match="singular"):
        invert_jacobian(np.zeros((n, n)), "test")


def test_leader_reference_reuses_nothing_after_its_guess_is_replaced() -> None:
    run = build_run(load_scenario("fig2"), "inverse-dynamics")
    reference = run.controller.leader_reference
    for t in (0.0, 0.001, 0.002):
        reference.evaluate(t)
    guess = reference.q_guess + 0.01
    reference.q_guess = guess
    fresh = LeaderReference(reference.system, reference.object_path, guess.copy())
    for got, expected in zip(reference.evaluate(0.003), fresh.evaluate(0.003), strict=True):
        np.testing.assert_array_equal(got, expected)


def test_after_run_helpers_are_the_per_state_calls(contact: Contact) -> None:
    system = make_system()
    rng = np.random.default_rng(7)
    q_b = contact.q_leader + rng.normal(0.0, 0.05, (5, 3))
    q_a = contact.q_follower + rng.normal(0.0, 0.05, (5, 3))
    poses = system.object_poses(q_b)
    masses = system.leader.mass_matrices(q_b)
    jacobians = system.tool_jacobians(q_a)
    for index in range(5):
        np.testing.assert_array_equal(poses[index], system.object_pose(q_b[index]))
        H, _ = system.leader_dynamics(q_b[index], ZERO)
        np.testing.assert_array_equal(masses[index], H)
        np.testing.assert_array_equal(jacobians[index], system.tool_kinematics(q_a[index], ZERO)[1])


def test_leader_reference_prediction_meets_the_ik_tolerance_in_one_pass() -> None:
    # Along fig2's path: each q_db from the predicted start (the core's reference) puts the
    # tool on its target to the IK tolerance, agrees with a plain warm-started solve, and
    # took one kinematics pass.
    run = build_run(load_scenario("fig2"), "inverse-dynamics")
    reference = run.controller.leader_reference
    arm, task = reference.system.leader, reference.system.task
    twin = twins.ArmTwin.of(arm)
    samples, passes = 400, 0
    for k in range(samples):
        guess = reference.q_guess
        before = twin.calls()["computeJointJacobians"]
        q, qd, qdd = reference.evaluate(k * 1e-3)
        passes += twin.calls()["computeJointJacobians"] - before
        target = reference.tool_pose(k * 1e-3)[0]
        pin.forwardKinematics(arm.model, arm.data, q)
        pose = task.pose(pin.updateFramePlacement(arm.model, arm.data, arm.tool_frame_id))
        assert np.linalg.norm(pose - target) < IK_TOLERANCE
        plain = LeaderReference(reference.system, reference.object_path, guess)
        for got, expected in zip((q, qd, qdd), plain.evaluate(k * 1e-3), strict=True):
            np.testing.assert_allclose(got, expected, rtol=0, atol=PREDICTED_ATOL)
    assert passes <= 1.05 * samples + 10


def test_references_sampled_on_the_grid_give_what_single_calls_give() -> None:
    # The controller's period makes the force reference compute F_da ahead on the plant's
    # clock; a time off that clock, or after a jump, is computed on its own.
    run = build_run(load_scenario("fig3"), "inverse-dynamics")
    period = run.controller.period
    path = run.controller.leader_reference.object_path
    times, t = [], 0.0
    for _ in range(600):
        times.append(t)
        t += period
    times += [0.6005, 0.6005 + period, 0.7]
    sampled = TaskReference(path.coordinates)
    sampled.sample_every(period)
    many = path.evaluate_many(np.array(times))
    for index, t in enumerate(times):
        x_single = path.evaluate(t)
        for rows, value in zip(many, x_single, strict=True):
            np.testing.assert_allclose(rows[index], value, rtol=SAMPLED_RTOL, atol=SAMPLED_RTOL)
        for got, expected in zip(sampled.evaluate(t), x_single, strict=True):
            np.testing.assert_allclose(got, expected, rtol=SAMPLED_RTOL, atol=SAMPLED_RTOL)
    # A table computed from one path is not read for another (ask for times it holds):
    # it is emptied, and the grid's next time is computed from the new one.
    current = [path]
    table = SampleTable(lambda times: np.stack(current[0].evaluate_many(times), axis=1))
    table.period = period
    for t in times[:3]:
        table.get(t, path)
    held = table.held_times()[5:8]
    assert len(held) == 3
    current[0] = moved = TaskReference(
        tuple(
            CompositeSinusoid(c.start, c.end + 0.01, c.duration, c.terms) for c in path.coordinates
        )
    )
    assert table.get(held[0], moved) is None
    for got, expected in zip(table.get(held[1], moved), moved.evaluate(held[1]), strict=True):
        np.testing.assert_allclose(got, expected, rtol=SAMPLED_RTOL, atol=SAMPLED_RTOL)
