"""Closed-loop physics of the paper's control laws (eq 7, 17-18, 29, 31)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from coopctrl.build import build_run
from coopctrl.control import RobustGains
from coopctrl.control.robust import robust_bound, robust_term
from coopctrl.errors import CoopCtrlError, GainError
from coopctrl.plant import Measurement
from coopctrl.scenario import Scenario, load_scenario
from coopctrl.simulate import simulate

HELD_TORQUE_ERROR = 5e-3  # [rad] bound on the zero-order-hold error of the paper's motion, 2 ms


def _config(*overrides: str) -> Scenario:
    return load_scenario("fig2", overrides)


def _quiet(*overrides: str) -> Scenario:
    """fig2 without disturbances, with exact estimates."""
    return _config("estimate.initial=[20.0,3.0]", "disturbance=[]", *overrides)


def _decoupled_leader_error(period: float) -> float:
    # A sensor of negligible stiffness decouples the arms; eq 7 then runs on the true model.
    config = _quiet(
        f"control_period={period}",
        "sensor.stiffness=[1e-6,1e-6,1e-7]",
        "force_reference.start=[0.0,0.0,0.0]",
        "force_reference.end=[0.0,0.0,0.0]",
    )
    run = build_run(config, "inverse-dynamics")
    log = simulate(run.plant, run.controller, 1.0).arrays()
    return float(np.abs(log["X"][:, :3]).max())


def test_leader_tracks_exactly_with_exact_model_and_no_coupling():
    # With the exact model the only error left is that of holding the torque over a period
    # (first order in the period): small, and halved when the period is halved.
    coarse, fine = _decoupled_leader_error(2e-3), _decoupled_leader_error(1e-3)
    assert coarse < HELD_TORQUE_ERROR
    assert 1.6 < coarse / fine < 2.4


def test_follower_force_dynamics_follow_eq_17_18():
    # With the exact model, eq 18 makes Fdd_a = M - K_pp rho_1^-1 R exactly, where
    # K_pp rho_1^-1 R = K_pp (xdd_c - Jdot_a J_a^-1 xd_c): the coupling of eq 17, which the
    # follower does not know (it is part of Omega_f).
    run = build_run(_quiet(), "inverse-dynamics")
    plant, controller = run.plant, run.controller
    rng = np.random.default_rng(3)
    for _ in range(5):
        plant.v_leader = rng.normal(size=3) * 0.3
        plant.v_follower = rng.normal(size=3) * 0.3
        m = plant.measure()
        out = controller.step(m)
        state = plant.state
        derivative = plant.derivative(m.t, state, out.tau_leader, out.tau_follower)
        h = 1e-6
        _, rate_plus, _, _ = plant.sensor(state + h * derivative)
        _, rate_minus, _, _ = plant.sensor(state - h * derivative)
        force_acc = (rate_plus - rate_minus) / (2 * h)
        qdd_b = derivative[6:9]
        _, J_c, J_c_dot = plant.system.contact_kinematics(m.q_leader, m.v_leader)
        xd_c = J_c @ m.v_leader
        xdd_c = J_c @ qdd_b + J_c_dot @ m.v_leader
        _, J_a, J_a_dot = plant.system.tool_kinematics(m.q_follower, m.v_follower)
        coupling = plant.stiffness * (xdd_c - J_a_dot @ np.linalg.solve(J_a, xd_c))
        F_d, Fd_d, Fdd_d = run.controller.force_reference.evaluate(m.t)
        gains = controller.force_gains
        M = Fdd_d - gains.K_df * (m.wrench_rate - Fd_d) - gains.K_pf * (m.wrench - F_d)
        np.testing.assert_allclose(force_acc, M - coupling, rtol=1e-6, atol=1e-4)


def test_adaptive_law_does_not_drift_when_errors_are_zero():
    # At rest on a reference that does not move, with the true model and no coupling, the
    # errors stay zero and so must the update of eq 29.
    config = _quiet(
        "duration=1.0",
        "reference.end=[1.38,0.0,0.0]",
        "reference.x=[]",
        "reference.y=[]",
        "reference.phi=[]",
        "sensor.stiffness=[1e-6,1e-6,1e-7]",
        "force_reference.start=[0.0,0.0,0.0]",
        "force_reference.end=[0.0,0.0,0.0]",
    )
    run = build_run(config, "adaptive")
    log = simulate(run.plant, run.controller, run.duration).arrays()
    np.testing.assert_allclose(log["estimate"][-1], [20.0, 3.0], rtol=0, atol=1e-8)


def test_robust_term_is_continuous_at_eps():
    gains = RobustGains(eps=0.05, b1=2.0, b2=1.0, b3=0.5)
    direction = np.array([0.6, -0.8, 0.0])
    X, Y = np.ones(3), np.ones(3)
    rho = robust_bound(gains, X, Y)
    np.testing.assert_allclose(rho, 2.0 + np.sqrt(3.0) * 1.5, rtol=1e-15)  # eq 33
    inside = robust_term(gains, direction * (gains.eps - 1e-12), X, Y)
    outside = robust_term(gains, direction * (gains.eps + 1e-12), X, Y)
    np.testing.assert_allclose(inside, outside, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(outside), rho, rtol=1e-9)
    # Inside the layer the term is linear in mu.
    np.testing.assert_allclose(robust_term(gains, direction * 0.01, X, Y), -rho * direction * 0.2)


@pytest.mark.parametrize("bad", [{"eps": 0.0, "b1": 1.0}, {"eps": 0.1, "b1": -1.0}])
def test_robust_gains_are_validated(bad):
    with pytest.raises(GainError):
        RobustGains(**bad)


def test_estimates_move_toward_the_truth_they_were_not_told():
    run = build_run(_config("duration=3.0"), "adaptive-robust")
    truth = run.controller.parameters.values(run.plant.system)
    log = simulate(run.plant, run.controller, run.duration).arrays()
    start = np.abs(log["estimate"][0] - truth)
    end = np.abs(log["estimate"][-1] - truth)
    assert end[0] < 0.5 * start[0]  # mass: most of the gap closed in 3 s


def test_controller_never_reads_the_plant_truth():
    # The controller owns its own nominal model: changing the plant's true parameters
    # must not change what the controller commands for the same measurement.
    run = build_run(_config(), "adaptive-robust")
    controller, plant = run.controller, run.plant
    assert controller.system.leader.model is not plant.system.leader.model
    m = plant.measure()
    first = controller.step(m)
    controller.reset()
    plant.system.leader.set_inertia(
        "object", pin.Inertia(500.0, np.zeros(3), np.diag([50.0, 50.0, 50.0]))
    )
    second = controller.step(m)
    np.testing.assert_array_equal(first.tau_leader, second.tau_leader)
    np.testing.assert_array_equal(first.tau_follower, second.tau_follower)


def test_nan_measurement_is_refused():
    run = build_run(_config(), "inverse-dynamics")
    m = run.plant.measure()
    bad = Measurement(
        m.t, m.q_leader * np.nan, m.v_leader, m.q_follower, m.v_follower, m.wrench, m.wrench_rate
    )
    with pytest.raises(CoopCtrlError, match="q_leader"):
        run.controller.step(bad)


def test_divergence_is_reported_not_written_as_numbers():
    # Absurd gains make the loop blow up: the run must stop and say so.
    config = _config("duration=2.0", "gains.K_pb=1e7", "gains.K_db=1.0")
    run = build_run(config, "inverse-dynamics")
    log = simulate(run.plant, run.controller, run.duration)
    assert log.diverged
    assert "diverged" in log.message or "NaN" in log.message or "deflection" in log.message
    for values in log.arrays().values():
        assert np.all(np.isfinite(values))


@pytest.mark.parametrize("case", ["fig2", "fig2-follower"])
def test_adaptive_update_is_eq_29_with_the_regressor_of_eq_24(case):
    # The controller never forms W; rebuild W = blockdiag(Hbar_b^-1 W_b, K_pp J_a Hbar_a^-1
    # W_f) from its definition and check one period's update of Phat against eq 29.
    run = build_run(load_scenario(case), "adaptive-robust")
    plant, controller = run.plant, run.controller
    for _ in range(50):
        out = controller.step(plant.measure())
        plant.step(out.tau_leader, out.tau_follower, controller.period)
    m = plant.measure()
    before = controller.estimate
    reference = controller.leader_reference
    guess = reference.q_guess.copy()
    out = controller.step(m)
    reference.q_guess = guess  # the same IK start for the q_db below
    q_d, _, qdd_d = reference.evaluate(m.t)
    F_dd = controller.force_reference.evaluate(m.t)[2]
    nominal, parameters = controller.system, controller.parameters
    follower = controller.follower
    J, J_inv, J_dot = follower.kinematics(m.q_follower, m.v_follower)
    alpha = follower.joint_acceleration(J_inv, J_dot, F_dd, m.wrench_rate)
    blocks = [
        np.linalg.solve(
            pin.crba(nominal.leader.model, nominal.leader.data, m.q_leader),
            parameters.regressor("leader", nominal.leader, m.q_leader, m.v_leader, qdd_d),
        ),
        follower.stiffness[:, None]
        * J.dot(
            np.linalg.solve(
                pin.crba(nominal.follower.model, nominal.follower.data, m.q_follower),
                parameters.regressor(
                    "follower", nominal.follower, m.q_follower, m.v_follower, alpha
                ),
            )
        ),
    ]
    nb = nominal.leader.nv
    W = np.zeros((nb + len(J), len(parameters)))
    W[:nb, parameters.role_indices["leader"]] = blocks[0]
    W[nb:, parameters.role_indices["follower"]] = blocks[1]
    gains = controller.position_gains, controller.force_gains
    mu = np.concatenate(
        [2 * out.Y[:nb] + gains[0].K_db * out.X[:nb], 2 * out.Y[nb:] + gains[1].K_df * out.X[nb:]]
    )
    expected = before - controller.period * controller.law.rates * W.T.dot(mu)
    assert len(parameters.role_indices["follower"]) == (case == "fig2-follower")
    np.testing.assert_allclose(q_d, out.q_desired, rtol=0, atol=1e-12)
    np.testing.assert_allclose(controller.estimate, expected, rtol=1e-12, atol=0)


@pytest.mark.parametrize("law", ["leader", "follower"])
def test_a_laws_gains_are_the_controllers_one_copy(law: str) -> None:
    # controller.position_gains / force_gains are the laws' own gains: a change through
    # either name is the same change, and the loop (the core) runs with it.
    from coopctrl.control.gains import ForceGains, PositionGains

    new = PositionGains(3.0, 4.0) if law == "leader" else ForceGains(2.0, 20.0)
    name = "position_gains" if law == "leader" else "force_gains"
    scenario = load_scenario("fig2")
    through_law, through_controller, plain = (build_run(scenario) for _ in range(3))
    getattr(through_law.controller, law).gains = new
    setattr(through_controller.controller, name, new)
    assert getattr(through_law.controller, name) is new
    assert getattr(through_controller.controller, law).gains is new
    runs = [
        simulate(run.plant, run.controller, 0.3).arrays()
        for run in (through_law, through_controller, plain)
    ]
    for key in ("wrench", "q_leader", "tau_follower"):
        np.testing.assert_array_equal(runs[0][key], runs[1][key])
    assert not np.array_equal(runs[0]["tau_" + law], runs[2]["tau_" + law])
