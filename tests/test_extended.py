"""The controller ``extended`` (issue 14): the physics each added term claims.

- term 1 cancels the coupling in the leader's closed loop (eq 8) exactly with an exact
  model, whatever the sensor wrench;
- term 2 cancels R in the follower's force dynamics (eq 20) when the leader moves at the
  acceleration it is given;
- term 3's projection keeps every estimate physically consistent and never moves it
  farther from any consistent truth in Gamma's metric (what eq 27 needs);
- term 4's regressors are exact, and its prediction error vanishes (to the integration
  error) at the true parameters with no disturbance;
- with its added gains zero, ``extended`` is ``adaptive-robust``;
- the core's ``extended`` (core/extended.hpp) is this Python statement, term by term.
"""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest
from oracle import run_loop
from oracle_extended import contact_acceleration, coupling_torque, prediction_error

from coopctrl import compiled
from coopctrl.build import build_run
from coopctrl.control.consistency import (
    ConsistentSet,
    consistency_violations,
    pseudo_inertia,
)
from coopctrl.control.extended import ExtendedController, ExtendedGains
from coopctrl.errors import GainError, ParameterError, ScenarioError
from coopctrl.parameters import ParameterSet
from coopctrl.scenario import load_scenario
from coopctrl.simulate import simulate

KINDS = ("mass", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


def _quiet(case: str = "fig2", *overrides: str):
    """A shipped case without disturbances, with exact estimates (the truth)."""
    config = load_scenario(case).override([*overrides, "disturbance=[]"])
    if case.startswith("fig"):
        truth = {"mass": config.object.mass, "Izz": config.object.Izz}
        return config.override({"object": truth, "estimate.initial": [20.0, 3.0]})
    # The URDF's box is the truth, and the mass estimate is its mass.
    mass = config.system.box.mass
    return config.override({"object": {"mass": mass}, "estimate.initial": [mass]})


def _random_state(plant, rng, speed=0.3):
    plant.v_leader = rng.normal(size=plant.v_leader.size) * speed
    plant.v_follower = rng.normal(size=plant.v_follower.size) * speed
    return plant.state


# ------------------------------------------------------------------------------ term 1


@pytest.mark.parametrize("case", ["fig2", "ur5_box"])
def test_coupling_compensation_cancels_the_coupling_in_the_leaders_closed_loop(case):
    # Exact model: tau_b = eq 7 - J_c^T F_a gives qdd_b = qdd_db - K_db Edot - K_pb E + U
    # for any wrench, so moving the follower (another F_a) changes nothing; without the
    # term the leader's acceleration moves by Hbar^-1 J_c^T F_a.
    run = build_run(_quiet(case), "extended")
    plant, controller = run.plant, run.controller
    nb, na = plant.system.leader.nv, plant.system.follower.nv
    rng = np.random.default_rng(7)
    gains = controller.position_gains
    for trial in range(4):
        state = _random_state(plant, rng)
        q_b, v_b = state[:nb], state[nb + na : 2 * nb + na]
        E, E_dot, U, qdd_d = (rng.normal(size=nb) * 0.1 for _ in range(4))
        wanted = qdd_d - gains.K_db * E_dot - gains.K_pb * E + U
        for push in (0.0, 0.004 * (trial + 1)):
            moved = state.copy()
            moved[nb] += push  # the follower's first joint: another deflection, another F_a
            wrench, _, _, _ = plant.sensor(moved)
            assert np.linalg.norm(wrench) > 0.1
            _, J_c, _ = controller.system.contact_kinematics(q_b, v_b)
            tau_b = controller.leader.torque(q_b, v_b, qdd_d, E, E_dot, U)
            tau_a = np.zeros(na)
            compensated = tau_b + coupling_torque(J_c, wrench)
            qdd_b = plant.derivative(0.0, moved, compensated, tau_a)[nb + na : 2 * nb + na]
            np.testing.assert_allclose(qdd_b, wanted, rtol=1e-9, atol=1e-9)
            uncompensated = plant.derivative(0.0, moved, tau_b, tau_a)[nb + na : 2 * nb + na]
            H = pin.crba(controller.system.leader.model, controller.system.leader.data, q_b)
            H = np.triu(H) + np.triu(H, 1).T
            np.testing.assert_allclose(
                uncompensated - wanted, np.linalg.solve(H, J_c.T @ wrench), rtol=1e-7, atol=1e-9
            )


# ------------------------------------------------------------------------------ term 2


def test_contact_feedforward_cancels_R_when_the_leader_moves_as_told():
    # Exact model: with term 2 fed the leader's actual acceleration, eq 18 makes the
    # force's second derivative Fdd_a = M + U_f: the contact point's own motion (R of
    # eq 17) no longer enters the force loop. (The controller feeds the desired
    # acceleration; what is left is K_pp J_c (qdd_b - qdd_db).)
    run = build_run(_quiet(), "extended")
    plant, controller = run.plant, run.controller
    follower, gains = controller.follower, controller.force_gains
    rng = np.random.default_rng(3)
    for _ in range(5):
        state = _random_state(plant, rng)
        m = plant.measure()
        tau_b = rng.normal(size=3) * 50.0 + controller.leader.torque(
            m.q_leader, m.v_leader, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
        )
        qdd_b = plant.derivative(m.t, state, tau_b, np.zeros(3))[6:9]
        J, J_inv, J_dot = follower.kinematics(m.q_follower, m.v_follower)
        _, J_c, J_c_dot = controller.system.contact_kinematics(m.q_leader, m.v_leader)
        F_d, Fd_d, Fdd_d = controller.force_reference.evaluate(m.t)
        U_f = rng.normal(size=3)
        M = Fdd_d - gains.K_df * (m.wrench_rate - Fd_d) - gains.K_pf * (m.wrench - F_d)
        beta = follower.joint_acceleration(J_inv, J_dot, M + U_f, m.wrench_rate, m.v_follower)
        beta = beta + contact_acceleration(J_inv, J_dot, J_c, J_c_dot, m.v_leader, qdd_b)
        arm = follower.arm
        tau_a = pin.rnea(arm.model, arm.data, m.q_follower, m.v_follower, beta) + J.T @ m.wrench
        derivative = plant.derivative(m.t, state, tau_b, tau_a)
        h = 1e-6
        _, rate_plus, _, _ = plant.sensor(state + h * derivative)
        _, rate_minus, _, _ = plant.sensor(state - h * derivative)
        force_acc = (rate_plus - rate_minus) / (2 * h)
        np.testing.assert_allclose(force_acc, M + U_f, rtol=1e-6, atol=1e-4)


# ------------------------------------------------------------------------------ term 3


def _consistent_set(case: str, names: list[str]):
    run = build_run(load_scenario(case), "adaptive-robust")
    nominal = run.controller.system
    parameters = ParameterSet(nominal, names)
    values = parameters.values(nominal)
    return parameters, nominal, values, ConsistentSet(parameters, nominal, values, 0.01)


CASES = [
    ("fig2", ["object.mass", "object.Izz"]),
    ("ur5_box", ["object.mass", "object.Ixx", "object.Iyy", "object.Izz"]),
    ("ur5_box", [f"object.{kind}" for kind in KINDS]),
    ("fig2", ["object.mass", "object.mx", "object.my", "object.Izz"]),
]


@pytest.mark.parametrize(("case", "names"), CASES)
def test_projection_keeps_every_estimate_consistent_and_never_moves_away(case, names):
    parameters, nominal, values, consistent = _consistent_set(case, names)
    rng = np.random.default_rng(11)
    metric = 1.0 / rng.uniform(0.1, 100.0, size=len(values))  # Gamma, one weight each
    scale = np.abs(values) + 0.02 * np.abs(values).max()
    trials = 12 if len(values) == 10 else 40
    for _ in range(trials):
        previous = values + 0.3 * scale * rng.uniform(-1, 1, size=len(values))
        if not consistent.contains(previous):
            previous = values
        target = previous + 2.0 * scale * rng.normal(size=len(values))
        projected = consistent.project(target, previous, metric)
        assert consistent.contains(projected), (target, projected)
        # Nonexpansive towards every consistent point P: |Proj x - P|_G <= |x - P|_G.
        for _ in range(5):
            truth = values + 0.3 * scale * rng.uniform(-1, 1, size=len(values))
            if not consistent.contains(truth):
                continue
            before = np.sqrt(metric @ (target - truth) ** 2)
            after = np.sqrt(metric @ (projected - truth) ** 2)
            assert after <= before * (1 + 1e-6) + 1e-9
        inside = consistent.project(previous, previous, metric)
        np.testing.assert_array_equal(inside, previous)
    assert consistency_violations(parameters, nominal, values) == 0


def test_a_negative_inertia_or_a_non_physical_body_is_counted():
    parameters, nominal, values, _ = _consistent_set("fig2", ["object.mass", "object.Izz"])
    rows = np.array([values, [values[0], -0.1], [-1.0, values[1]], values])
    assert consistency_violations(parameters, nominal, rows) == 2
    names = ["object.mass", "object.Ixx", "object.Iyy", "object.Izz"]
    parameters, nominal, values, _ = _consistent_set("ur5_box", names)
    triangle = values.copy()
    triangle[1] = values[2] + values[3] + 0.01  # Ixx > Iyy + Izz: positive, yet no body
    assert np.all(np.linalg.eigvalsh(np.diag(triangle[1:])) > 0)
    assert consistency_violations(parameters, nominal, np.array([values, triangle])) == 1


def test_pseudo_inertia_of_a_real_body_is_positive_definite():
    inertia = pin.Inertia.FromBox(3.0, 0.3, 0.2, 0.1)
    placed = pin.SE3(pin.rpy.rpyToMatrix(0.3, -0.2, 0.5), np.array([0.1, -0.2, 0.3]))
    J = pseudo_inertia(placed.act(inertia).toDynamicParameters())
    assert np.linalg.eigvalsh(J)[0] > 0
    # Its corner is the mass, its off-diagonal column the first moment.
    assert J[3, 3] == pytest.approx(3.0)
    np.testing.assert_allclose(J[:3, 3], 3.0 * placed.translation, atol=1e-12)


def test_an_initial_estimate_below_the_floor_is_refused():
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    parameters = ParameterSet(run.controller.system, ["object.mass", "object.Izz"])
    values = parameters.values(run.controller.system)
    ConsistentSet(parameters, run.controller.system, values, 0.5)
    with pytest.raises(GainError):
        ConsistentSet(parameters, run.controller.system, values, 1.0)
    # The barrier projection (an LMI body) needs a strictly consistent start.
    names = [f"object.{kind}" for kind in KINDS]
    _, _, values, consistent = _consistent_set("ur5_box", names)
    outside = values.copy()
    outside[0] = -1.0
    with pytest.raises(ParameterError):
        consistent.project(outside, outside, np.ones(len(values)))


# ------------------------------------------------------------------------------ term 4


@pytest.mark.parametrize("case", ["fig2", "ur5_box", "panda_box"])
def test_momentum_regressors_are_exact(case):
    run = build_run(load_scenario(case), "adaptive-robust")
    nominal = run.controller.system
    arm = nominal.leader
    links = [name for name in arm.bodies if name != "object"][:2]
    names = [f"object.{kind}" for kind in KINDS] + [f"leader.{link}.mass" for link in links]
    parameters = ParameterSet(nominal, names)
    rng = np.random.default_rng(5)
    q, v = rng.normal(size=arm.nv), rng.normal(size=arm.nv)
    Y_p, Y_c = parameters.momentum_regressors("leader", arm, q, v)
    change = rng.normal(size=len(names)) * 0.01
    change[0] = 0.5
    other = nominal.copy()
    parameters.apply(other, parameters.values(nominal) + change)

    def momentum_and_coriolis(model):
        data = model.createData()
        H = pin.crba(model, data, q)
        H = np.triu(H) + np.triu(H, 1).T
        return H @ v, pin.computeCoriolisMatrix(model, data, q, v).T @ v

    p0, c0 = momentum_and_coriolis(arm.model)
    p1, c1 = momentum_and_coriolis(other.leader.model)
    np.testing.assert_allclose(Y_p @ change, p1 - p0, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(Y_c @ change, c1 - c0, rtol=1e-10, atol=1e-12)


def test_prediction_error_vanishes_with_exact_parameters_and_no_disturbance():
    # The controller's estimate is the truth and nothing disturbs the arms: the filtered
    # momentum balance holds to the trapezoid rule's error, three orders below what a
    # 1 % error of the mass already shows.
    run = build_run(_quiet("fig2", "duration=1.0"), "extended")
    plant, controller = run.plant, run.controller
    prediction = controller.predictions["leader"]
    truth = controller.parameters.values(plant.system)
    worst, signal = 0.0, 0.0
    for k in range(400):
        out = controller.step(plant.measure())
        plant.step(out.tau_leader, out.tau_follower, controller.period)
        if k >= 100:  # after the filter's start (1/lambda = 10 ms) and the first steps
            worst = max(worst, np.abs(prediction_error(prediction, truth)).max())
            wrong = truth * np.array([1.01, 1.0])
            signal = max(signal, np.abs(prediction_error(prediction, wrong)).max())
    assert signal > 0.05  # [N m] a 1 % mass error is visible
    assert worst < 1e-3 * signal


# ----------------------------------------------------------------------- composition


def _same_run(extended: ExtendedGains):
    config = load_scenario("fig2")
    reference = build_run(config, "adaptive-robust")
    mine = build_run(config, "adaptive-robust")
    mine.controller = ExtendedController(
        nominal=mine.controller.system,
        parameters=mine.controller.parameters,
        leader_reference=mine.controller.leader_reference,
        force_reference=mine.controller.force_reference,
        stiffness=mine.plant.stiffness,
        period=mine.controller.period,
        position_gains=mine.controller.position_gains,
        force_gains=mine.controller.force_gains,
        robust_leader=mine.controller.robust_leader,
        robust_follower=mine.controller.robust_follower,
        rates=mine.rates,
        gains=extended,
    )
    a = run_loop("python", reference.plant, reference.controller, 2.5).arrays()
    b = run_loop("python", mine.plant, mine.controller, 2.5).arrays()
    return a, b


def test_extended_with_its_added_gains_zero_is_adaptive_robust():
    # 2.5 s: through the start of the disturbance pulse; same round-off, same numbers.
    a, b = _same_run(ExtendedGains.off())
    for key in ("tau_leader", "tau_follower", "estimate", "q_leader", "wrench"):
        np.testing.assert_allclose(b[key], a[key], rtol=1e-12, atol=1e-12, err_msg=key)


def test_extended_with_its_terms_holds_the_squeeze_better():
    a, b = _same_run(ExtendedGains())
    error_a = np.abs(a["wrench"] - a["wrench_desired"])[500:2000, 0].max()
    error_b = np.abs(b["wrench"] - b["wrench_desired"])[500:2000, 0].max()
    assert error_b < 0.2 * error_a


# The core's ``extended`` (core/extended.hpp) against the Python statement of each term
# (tests/oracle_extended.py), run by the oracle loop; each case names the term that differs.
ONLY = {
    "term 1 (coupling)": ["extended.contact_feedforward=0.0", "extended.composite=0.0"],
    "term 2 (contact feed-forward)": ["extended.coupling=0.0", "extended.composite=0.0"],
    "term 4 (composite, gated)": ["extended.coupling=0.0", "extended.contact_feedforward=0.0"],
    "term 4 (gate on eq 29 too)": ["extended.gate_adaptive=true"],
    "term 3 (projection, from the first periods)": [
        "object.mass=1.5",
        "object.Izz=0.225",
        "extended.floor=0.9",
    ],
    "all four": [],
}
ORACLE_COLUMNS = ("tau_leader", "tau_follower", "estimate", "q_leader", "wrench", "U")
#: Within 80 periods a one-ulp change of the start keeps every column of every case here
#: within 1e-9 of the unchanged run (term 2 alone on fig2, without term 1's coupling
#: compensation, is the most sensitive: its robust term U departs after 91 periods; the
#: core departs from the oracle later and by less). Measured as tests/data/measure_horizon.py
#: does for the paper's controllers.
EXTENDED_HORIZON = 0.08


def _core_and_oracle(case: str, overrides: list[str], duration: float):
    config = load_scenario(case).override(overrides)
    core, oracle = build_run(config, "extended"), build_run(config, "extended")
    assert compiled.controller_in_python(core.controller) is None
    log = simulate(core.plant, core.controller, duration)
    expected = run_loop("python", oracle.plant, oracle.controller, duration)
    return log, expected, core.controller, oracle.controller


@pytest.mark.parametrize("case", ["fig2", "ur5_box", "panda_box"])
@pytest.mark.parametrize("term", ONLY)
def test_the_cores_extended_terms_are_the_python_statement(case, term):
    if term.startswith("term 3") and case != "fig2":
        pytest.skip("the light planar object is the case whose estimate leaves the set at once")
    log, expected, core, oracle = _core_and_oracle(case, ONLY[term], EXTENDED_HORIZON)
    assert not any("controller's step" in part for part in log.python), log.python
    for name in ORACLE_COLUMNS:
        np.testing.assert_allclose(
            log.arrays()[name],
            expected.arrays()[name],
            rtol=1e-9,
            atol=1e-9,
            err_msg=f"{term} on {case}: {name}",
        )
    assert core.law.projections == oracle.law.projections, term
    if term.startswith("term 3"):
        assert core.law.projections > 50  # the projection acted in most periods
    assert core.gate_weights == pytest.approx(oracle.gate_weights, rel=1e-9), term


def test_extended_continues_where_the_core_left_it():
    # Two runs in the core, then periods in Python, equal one run of the oracle: the
    # predictions' filters, their last sample and the held torques are handed back and on.
    config = load_scenario("fig2")
    run, oracle = build_run(config, "extended"), build_run(config, "extended")
    first = simulate(run.plant, run.controller, 0.1).arrays()
    second = simulate(run.plant, run.controller, 0.1).arrays()
    third = run_loop("python", run.plant, run.controller, 0.1).arrays()
    expected = run_loop("python", oracle.plant, oracle.controller, 0.3).arrays()
    for name in ("tau_follower", "estimate", "wrench"):
        joined = np.concatenate([first[name], second[name], third[name]])
        np.testing.assert_allclose(joined, expected[name], rtol=1e-9, atol=1e-9, err_msg=name)


@pytest.mark.parametrize(("case", "names"), CASES)
def test_the_cores_consistency_test_is_the_python_one(case, names):
    # Term 3's test in the core (the projection is called only when it fails) agrees with
    # ConsistentSet.project's own test on estimates in and out of the set.
    _, _, values, consistent = _consistent_set(case, names)
    rng = np.random.default_rng(5)
    scale = np.abs(values) + 0.02 * np.abs(values).max()
    seen = set()
    for _ in range(200):
        estimate = values + 1.5 * scale * rng.normal(size=len(values))
        inside = consistent.project(estimate, values, np.ones(len(values))) is estimate
        assert compiled.passes_consistency_test(consistent, estimate) == inside, estimate
        seen.add(inside)
    assert seen == {True, False}


# ------------------------------------------------------------------------------ scenario


def test_extended_reads_its_own_table_and_robust_gains():
    config = load_scenario("fig2").override(
        ["extended.composite=10.0", "extended.robust.leader.b1=3.0", "extended.gate=0.0"]
    )
    run = build_run(config, "extended")
    assert run.controller.gains.composite == 10.0 and run.controller.gains.gate == 0.0
    assert run.controller.robust_leader.b1 == 3.0
    assert run.controller.robust_follower.b2 == config.extended.robust.follower.b2
    other = build_run(config, "adaptive-robust").controller
    assert other.robust_leader.b1 == config.robust.leader.b1
    assert other.robust_follower.b2 == config.robust.follower.b2


@pytest.mark.parametrize(
    ("override", "error"),
    [
        ("extended.composite=-1.0", ScenarioError),
        ("extended.floor=1.0", ScenarioError),
        ("extended.projection=1", ScenarioError),
        ("extended.kappa=1.0", ScenarioError),
    ],
)
def test_bad_extended_gains_are_refused(override, error):
    with pytest.raises(error):
        build_run(load_scenario("fig2").override([override]), "extended")


def test_the_command_line_runs_extended_in_the_core(tmp_path):
    from coopctrl.cli import main

    argv = ["run", "fig2", "--controller", "extended", "--until", "0.05"]
    assert main([*argv, "--out", str(tmp_path), "--quiet"]) == 0
    metrics = json.loads((tmp_path / "fig2" / "extended" / "metrics.json").read_text())
    assert metrics["consistency_violations"] == 0
    assert not any("controller's step" in part for part in metrics["python_callbacks"])
    assert any("projection" in part for part in metrics["python_callbacks"])
