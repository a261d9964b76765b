"""The core's plant (core/plant.cpp, run by SimulatedPlant) against its Python statement.

One test per piece of eq 1, 6 and 16: the sensor wrench F_a and its rate, the derivative
[v, qdd], one RK4 step, and a few steps with a disturbance, substeps and a parameter
change, each on seeded random states of the planar (fig2) and the spatial (ur5_box)
case. The oracle is tests/oracle_plant.py; a failure names the piece that differs.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from oracle_plant import OraclePlant

from coopctrl.build import build_run
from coopctrl.plant import ParameterChange, SimulatedPlant
from coopctrl.scenario import load_scenario

RTOL = 1e-9  # relative, of each entry
ATOL = 1e-9  # absolute, for entries near zero [the piece's units]
SEEDS = (0, 1, 2)
CASES = ("fig2", "ur5_box")
PERIOD = 1e-3  # [s] of a step
STEPS = 5  # steps of the disturbed run


@pytest.fixture(scope="module", params=CASES)
def shipped(request) -> SimulatedPlant:
    """The case's plant as a run builds it."""
    return build_run(load_scenario(request.param), "inverse-dynamics").plant


def _twins(plant: SimulatedPlant, seed: int, **changes) -> tuple[SimulatedPlant, OraclePlant]:
    """Two plants on copies of ``plant``'s truth at a random state near its start (joints
    moved by ~1 mrad, random speeds): the core's, and the oracle on the other."""
    rng = np.random.default_rng(seed)
    nb, na = plant.system.leader.nv, plant.system.follower.nv
    q_b = plant.q_leader + rng.normal(0.0, 1e-3, nb)
    q_a = plant.q_follower + rng.normal(0.0, 1e-3, na)
    v_b, v_a = rng.normal(0.0, 0.3, nb), rng.normal(0.0, 0.3, na)

    def copy() -> SimulatedPlant:
        return dataclasses.replace(
            plant,
            system=plant.system.copy(),
            q_leader=q_b,
            q_follower=q_a,
            v_leader=v_b,
            v_follower=v_a,
            **changes,
        )

    return copy(), OraclePlant(copy())


def _torques(plant: SimulatedPlant, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(100 + seed)
    return rng.normal(0.0, 5.0, plant.system.leader.nv), rng.normal(
        0.0, 2.0, plant.system.follower.nv
    )


def _same(piece: str, core: np.ndarray, oracle: np.ndarray) -> None:
    np.testing.assert_allclose(
        core, oracle, rtol=RTOL, atol=ATOL, err_msg=f"{piece}: the core differs from the oracle"
    )


@pytest.mark.parametrize("seed", SEEDS)
def test_sensor_wrench_and_its_rate_are_the_oracles(shipped, seed):
    core, oracle = _twins(shipped, seed)
    state = core.state
    expected = oracle.sensor(state)
    got = core.sensor(state)
    for piece, a, b in zip(("F_a (eq 16)", "dF_a/dt", "J_c", "J_a"), got, expected, strict=True):
        _same(f"sensor {piece}", a, b)
    m = core.measure()
    _same("measured F_a", m.wrench, expected[0])
    _same("measured dF_a/dt", m.wrench_rate, expected[1])


@pytest.mark.parametrize("seed", SEEDS)
def test_derivative_accelerations_are_the_oracles(shipped, seed):
    def push(t: float) -> tuple[np.ndarray, np.ndarray]:
        nb, na = shipped.system.leader.nv, shipped.system.follower.nv
        return np.full(nb, 3.0 * np.sin(40.0 * t)), np.full(na, -np.cos(30.0 * t))

    core, oracle = _twins(shipped, seed, disturbance=push)
    tau_b, tau_a = _torques(core, seed)
    state = core.state
    n = len(state) // 2
    got = core.derivative(0.01, state, tau_b, tau_a)
    expected = oracle.derivative(0.01, state, tau_b, tau_a)
    _same("derivative: v", got[:n], expected[:n])
    _same("derivative: qdd (eq 1, 6)", got[n:], expected[n:])


@pytest.mark.parametrize("seed", SEEDS)
def test_one_rk4_step_is_the_oracles(shipped, seed):
    core, oracle = _twins(shipped, seed, disturbance=None, substeps=1, changes=())
    tau_b, tau_a = _torques(core, seed)
    expected = oracle.rk4(oracle.plant.state, 0.0, np.concatenate([tau_b, tau_a]), PERIOD)
    core.step(tau_b, tau_a, PERIOD)
    _same("one RK4 step: state", core.state, expected)
    assert core.time == PERIOD, "one RK4 step: time"


@pytest.mark.parametrize("seed", SEEDS)
def test_steps_with_a_disturbance_substeps_and_a_change_are_the_oracles(shipped, seed):
    def push(t: float) -> tuple[np.ndarray, np.ndarray]:
        nb, na = shipped.system.leader.nv, shipped.system.follower.nv
        return np.full(nb, 4.0 * np.sin(900.0 * t)), np.full(na, 2.0 * np.cos(700.0 * t))

    change = ParameterChange(2 * PERIOD, {"object.mass": 12.0})  # [kg]
    core, oracle = _twins(shipped, seed, disturbance=push, substeps=3, changes=[change])
    tau_b, tau_a = _torques(core, seed)
    for k in range(STEPS):
        core.step(tau_b, tau_a, PERIOD)
        oracle.step(tau_b, tau_a, PERIOD)
        _same(f"step {k} (disturbed, 3 substeps): state", core.state, oracle.plant.state)
        assert core.time == oracle.time, f"step {k}: time"
        got, expected = core.measure(), oracle.measure()
        _same(f"step {k}: measured F_a", got.wrench, expected.wrench)
        _same(f"step {k}: measured dF_a/dt", got.wrench_rate, expected.wrench_rate)
    assert core.next_change() is None and oracle.plant.next_change() is None, "the change"
