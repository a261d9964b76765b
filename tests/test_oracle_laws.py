"""The package's single laws (computed by the core) against their Python statement.

``LeaderPositionControl.torque`` (eq 7), ``FollowerForceControl.joint_acceleration`` and
``torque`` (eq 18, square and redundant), ``robust_term`` and ``robust_bound`` (eq 31-33)
and ``AdaptiveLaw.advance`` (eq 29) call the core's laws (core/leader_law.hpp,
core/follower_law.cpp, core/robust.hpp, core/adaptive.hpp); tests/oracle_laws.py states
them in Python. Each is compared on seeded random states of the planar (fig2), spatial
(ur5_box) and redundant-follower (panda_box) controllers' nominal arms; a failure names
the equation. Then: what a subclass reaches through ``super()``, the nominal arm's new
inertias reaching the core, and inputs of the wrong size refused with the argument named.
"""

from __future__ import annotations

import numpy as np
import oracle_laws as laws
import pinocchio as pin
import pytest

from coopctrl.build import build_run
from coopctrl.control.adaptive import AdaptiveLaw
from coopctrl.control.gains import ForceGains, PositionGains, PostureGains, RobustGains
from coopctrl.control.leader import LeaderPositionControl
from coopctrl.control.robust import robust_bound, robust_control, robust_term
from coopctrl.errors import DimensionError, GainError
from coopctrl.scenario import load_scenario

RTOL = 1e-9  # relative, of each entry
ATOL = 1e-9  # absolute, for entries near zero [the output's units]
SEEDS = (0, 1, 2)
CASES = ("fig2", "ur5_box", "panda_box")


@pytest.fixture(scope="module", params=CASES)
def controller(request):
    """The case's controller with gains of its own, every one distinct (a law that read
    one gain for another would not be caught with the shipped ones, several equal 10)."""
    controller = build_run(load_scenario(request.param), "adaptive-robust").controller
    rng = np.random.default_rng(len(request.param))
    K = rng.uniform(1.0, 20.0, 6)
    controller.leader.gains = PositionGains(K_db=K[0], K_pb=K[1])
    controller.follower.gains = ForceGains(K_df=K[2], K_pf=K[3])
    controller.follower.posture = PostureGains(K_p=K[4], K_d=K[5])
    follower = controller.follower
    follower.stiffness = follower.stiffness * rng.uniform(0.5, 2.0, len(follower.stiffness))
    return controller


def _close(actual, expected, equation: str) -> None:
    message = f"{equation}: the core and the oracle differ"
    np.testing.assert_allclose(actual, expected, rtol=RTOL, atol=ATOL, err_msg=message)


def _state(arm, rng) -> tuple[np.ndarray, np.ndarray]:
    """A random configuration within the arm's limits (finite ones) and a velocity."""
    model = arm.model
    low = np.where(np.isfinite(model.lowerPositionLimit), model.lowerPositionLimit, -np.pi)
    high = np.where(np.isfinite(model.upperPositionLimit), model.upperPositionLimit, np.pi)
    return rng.uniform(low, high), rng.normal(0.0, 0.5, model.nv)


@pytest.mark.parametrize("seed", SEEDS)
def test_eq7_leader_torque(controller, seed: int) -> None:
    rng = np.random.default_rng(seed)
    leader = controller.leader
    q, v = _state(leader.arm, rng)
    qdd_d, E, E_dot, U = (rng.normal(size=leader.arm.nv) for _ in range(4))
    _close(
        leader.torque(q, v, qdd_d, E, E_dot, U),
        laws.leader_torque(leader, q, v, qdd_d, E, E_dot, U),
        "eq 7 (tau_b)",
    )


@pytest.mark.parametrize("seed", SEEDS)
def test_eq18_follower_acceleration_and_torque(controller, seed: int) -> None:
    rng = np.random.default_rng(seed)
    follower = controller.follower
    q, v = _state(follower.arm, rng)
    J, J_inv, J_dot = follower.kinematics(q, v)
    m = len(follower.stiffness)
    force_acc, wrench, wrench_rate, F_dd, E_f, E_f_dot, U = (
        rng.normal(0.0, 10.0, m) for _ in range(7)
    )
    _close(
        follower.joint_acceleration(J_inv, J_dot, force_acc, wrench_rate, v),
        laws.joint_acceleration(follower, q, J, J_inv, J_dot, force_acc, wrench_rate, v),
        "eq 18 (beta" + (", with the null-space posture)" if follower.redundant else ")"),
    )
    arguments = (q, v, wrench, wrench_rate, F_dd, E_f, E_f_dot, U, J, J_inv, J_dot)
    _close(
        follower.torque(*arguments),
        laws.follower_torque(follower, *arguments),
        "eq 18 (tau_a)",
    )


@pytest.mark.parametrize("seed", SEEDS)
def test_eq31_33_robust_term(controller, seed: int) -> None:
    rng = np.random.default_rng(seed)
    for gains, size in (
        (controller.robust_leader, controller.leader.arm.nv),
        (controller.robust_follower, len(controller.follower.stiffness)),
    ):
        X, Y = rng.normal(size=size), rng.normal(size=size)
        for scale in (1e-3 * gains.eps, 10.0 * gains.eps):  # inside and outside the layer
            mu = scale * rng.normal(size=size)
            _close(robust_term(gains, mu, X, Y), laws.robust_term(gains, mu, X, Y), "eq 31")
        _close(robust_bound(gains, X, Y), laws.robust_bound(gains, X, Y), "eq 33 (rho)")


@pytest.mark.parametrize("seed", SEEDS)
def test_eq29_adaptive_step(controller, seed: int) -> None:
    rng = np.random.default_rng(seed)
    law = AdaptiveLaw(controller.nominal_values, controller.law.rates)
    before = law.estimate
    projected = rng.normal(0.0, 100.0, len(before))
    after = law.advance(projected, controller.period)
    _close(after, laws.adaptive_step(before, law.rates, projected, controller.period), "eq 29")
    assert law.estimate is after and after is not before  # replaced, never changed in place


def test_a_subclass_reaches_the_core_law_through_super() -> None:
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    base = run.controller.leader

    class Damped(LeaderPositionControl):
        def torque(self, q, v, qdd_d, E, E_dot, U):
            return super().torque(q, v, qdd_d, E, E_dot, U) - 2.0 * v

    damped = Damped(base.arm, base.gains)
    rng = np.random.default_rng(5)
    q, v = _state(base.arm, rng)
    qdd_d, E, E_dot, U = (rng.normal(size=3) for _ in range(4))
    expected = laws.leader_torque(base, q, v, qdd_d, E, E_dot, U) - 2.0 * v
    _close(damped.torque(q, v, qdd_d, E, E_dot, U), expected, "eq 7 through super()")


def test_new_nominal_inertias_reach_the_core() -> None:
    # The twin the law hands to the core follows the arm's model (Arm.revision).
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    leader = run.controller.leader
    arm = leader.arm
    q, v, zero = np.full(3, 0.3), np.full(3, 0.2), np.zeros(3)
    before = leader.torque(q, v, np.ones(3), zero, zero, zero)
    body = arm.model.inertias[arm.model.njoints - 1]
    arm.model.inertias[arm.model.njoints - 1] = pin.Inertia(
        2.0 * body.mass, body.lever, 2.0 * body.inertia
    )
    arm.revision += 1
    after = leader.torque(q, v, np.ones(3), zero, zero, zero)
    assert np.linalg.norm(after - before) > 1e-3
    _close(after, laws.leader_torque(leader, q, v, np.ones(3), zero, zero, zero), "eq 7")


@pytest.mark.parametrize(
    ("call", "named"),
    [
        (lambda c: c.leader.torque(np.zeros(3), np.zeros(2), *[np.zeros(3)] * 4), "v"),
        (lambda c: robust_term(RobustGains(0.1, 1.0), np.zeros(3), np.zeros(2), np.zeros(3)), "X"),
        (lambda c: robust_bound(RobustGains(0.1, 1.0), np.zeros((2, 2)), np.zeros(4)), "X"),
    ],
    ids=["eq7-v", "eq31-X", "eq33-X-matrix"],
)
def test_wrong_sizes_are_refused_with_the_argument_named(call, named: str) -> None:
    controller = build_run(load_scenario("fig2"), "adaptive-robust").controller
    with pytest.raises(ValueError, match=rf"^{named}: expected a vector of (\d+ )?numbers, got"):
        call(controller)


def test_a_redundant_joint_acceleration_needs_the_kinematics_first() -> None:
    from coopctrl.errors import CoopCtrlError

    follower = build_run(load_scenario("panda_box"), "adaptive-robust").controller.follower
    J_inv, J_dot = np.zeros((7, 6)), np.zeros((6, 7))
    with pytest.raises(CoopCtrlError, match="call kinematics"):
        follower.joint_acceleration(J_inv, J_dot, np.zeros(6), np.zeros(6), np.zeros(7))


def test_a_square_joint_acceleration_needs_no_kinematics_call() -> None:
    # beta of a square arm reads J^-1 and Jdot only (a torque override may build eq 18
    # from it without kinematics()).
    follower = build_run(load_scenario("fig2"), "adaptive-robust").controller.follower
    rng = np.random.default_rng(9)
    J_inv, J_dot = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    F_dd, F_dot = rng.normal(size=3), rng.normal(size=3)
    expected = laws.joint_acceleration(follower, None, None, J_inv, J_dot, F_dd, F_dot, None)
    _close(follower.joint_acceleration(J_inv, J_dot, F_dd, F_dot), expected, "eq 18 (beta)")


def test_the_follower_binding_refuses_to_run_without_kinematics() -> None:
    # Used directly, the binding raises (it must never read the empty matrices).
    from coopctrl import twins

    follower = build_run(load_scenario("panda_box"), "adaptive-robust").controller.follower
    law = twins.core.FollowerLaw(
        twins.ArmTwin.of(follower.arm), follower.stiffness, 1.0, 1.0, 1.0, 1.0, follower.rest
    )
    with pytest.raises(ValueError, match="call set_kinematics first"):
        law.joint_acceleration(np.zeros(6), np.zeros(6), np.zeros(7))
    with pytest.raises(ValueError, match="call set_kinematics first"):
        law.torque(*[np.zeros(7)] * 2, *[np.zeros(6)] * 6)
    with pytest.raises(ValueError, match=r"^J_inv: expected a 7 x 6 matrix, got an array"):
        law.set_kinematics(np.zeros(7), np.zeros((6, 7)), np.zeros((6, 6)), np.zeros((6, 7)))


@pytest.mark.parametrize(
    ("call", "error", "message"),
    [
        (lambda: AdaptiveLaw([1.0, 2.0], [1.0, 1.0]).advance(np.zeros(3), 1e-3),
         DimensionError, "W.T mu has shape .3,.; expected 2 numbers"),
        (lambda: AdaptiveLaw([1.0, 2.0], [1.0, 1.0]).advance(np.zeros(2), -1e-3),
         GainError, "dt must be a finite number > 0, got -0.001"),
        (lambda: AdaptiveLaw([1.0, 2.0], [1.0, 1.0]).rate(np.zeros((3, 3)), np.zeros(3)),
         DimensionError, "W has shape .3, 3. and mu .3,.; expected W of one column per"),
        (lambda: robust_control(RobustGains(0.1, 1.0), np.ones(3), -1.0),
         GainError, "rho must be a finite number >= 0, got -1.0"),
    ],
    ids=["eq29-size", "eq29-dt", "eq29-W", "eq31-rho"],
)  # fmt: skip
def test_bad_inputs_get_typed_errors(call, error, message) -> None:
    with pytest.raises(error, match=message):
        call()


def test_robust_control_and_the_rate_are_the_oracles() -> None:
    rng = np.random.default_rng(4)
    gains = RobustGains(eps=0.2, b1=3.0, b2=1.5, b3=0.5)
    X, Y = rng.normal(size=3), rng.normal(size=3)
    rho = laws.robust_bound(gains, X, Y)
    for mu in (0.01 * rng.normal(size=3), 5.0 * rng.normal(size=3)):  # inside, outside eps
        _close(robust_control(gains, mu, rho), laws.robust_term(gains, mu, X, Y), "eq 31")
    law = AdaptiveLaw([1.0, 2.0, 3.0], [0.5, 2.0, 7.0])
    W, mu = rng.normal(size=(4, 3)), rng.normal(size=4)
    _close(law.rate(W, mu), -law.rates * (W.T @ mu), "eq 29 (the rate)")


def test_the_stiffness_is_one_positive_number_per_coordinate() -> None:
    follower = build_run(load_scenario("fig2"), "adaptive-robust").controller.follower
    follower.stiffness = 500.0
    np.testing.assert_array_equal(follower.stiffness, [500.0] * 3)
    np.testing.assert_array_equal(follower.compliance, [1 / 500.0] * 3)
    with pytest.raises(DimensionError, match=r"shape \(2,\); expected 3 numbers"):
        follower.stiffness = [1.0, 2.0]
    with pytest.raises(GainError, match="must be finite and > 0"):
        follower.stiffness = [1.0, 0.0, 2.0]


def test_the_follower_binding_needs_J_for_the_torque() -> None:
    from coopctrl import twins

    follower = build_run(load_scenario("fig2"), "adaptive-robust").controller.follower
    law = twins.core.FollowerLaw(
        twins.ArmTwin.of(follower.arm), follower.stiffness, 1, 1, 1, 1, None
    )
    law.set_kinematics(np.zeros(3), None, np.eye(3), np.eye(3))
    law.joint_acceleration(np.zeros(3), np.zeros(3), np.zeros(3))  # beta needs no J
    with pytest.raises(ValueError, match="set_kinematics was given no J"):
        law.torque(*[np.zeros(3)] * 8)


def test_a_pass_through_law_ends_a_non_finite_run_as_the_plain_loop_does() -> None:
    # A NaN W^T mu is stepped as it is: the run stops as diverged, it does not raise.
    class Poisoned(AdaptiveLaw):
        calls = 0

        def advance(self, projected, dt):
            self.calls += 1
            return super().advance(projected * (np.nan if self.calls > 100 else 1.0), dt)

    from coopctrl.simulate import simulate

    run = build_run(load_scenario("fig2"), "adaptive-robust")
    law = run.controller.law
    run.controller.law = Poisoned(law.initial, law.rates)
    trajectory = simulate(run.plant, run.controller, 0.5)
    assert trajectory.diverged and 0.09 < trajectory.arrays()["t"][-1] < 0.12
