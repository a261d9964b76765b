"""The simulated plant is physical: it conserves energy, obeys action = reaction, and its
sensor reads F_a = K_pp (x_a - x_c) and dF_a/dt consistently.

Sign convention under test (coopctrl.plant): F_a is the wrench the follower's tool applies
to the object; the leader receives +J_c^T F_a and the follower -J_a^T F_a.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import PRESS, STIFFNESS, Contact, make_system

from coopctrl.model import TwoArmSystem
from coopctrl.parameters import ParameterSet
from coopctrl.plant import ParameterChange, SimulatedPlant

DURATION = 2.0  # [s] of passive motion
SAMPLE = 0.1  # [s] between energy samples
DT = 1e-3  # [s] RK4 step of the energy test
DRIFT_TOL = 1e-6  # relative energy drift allowed at DT
#: RK4 is 4th order: halving the step should shrink the drift by about 2^4 = 16.
MIN_CONVERGENCE = 10.0
FD_STEP = 1e-6  # [rad] central differences of the spring energy
GRADIENT_TOL = 1e-6  # [N m]
DYNAMICS_TOL = 1e-9  # [N m] generalized forces recomputed by RNEA
RATE_STEP = 1e-4  # [s] step of the trajectory along which the wrench is differentiated
RATE_TOL = 1e-5  # relative to the largest wrench rate seen
ZERO = np.zeros(3)


def _plant(system: TwoArmSystem, contact: Contact, seed: int, **options) -> SimulatedPlant:
    """A plant in contact, with random initial joint velocities."""
    rng = np.random.default_rng(seed)
    return SimulatedPlant(
        system,
        STIFFNESS,
        contact.q_leader,
        contact.q_follower,
        rng.normal(0.0, 0.3, 3),
        rng.normal(0.0, 0.3, 3),
        max_deflection=10.0,
        **options,
    )


def _kinetic_energy(plant: SimulatedPlant) -> float:
    leader, follower = plant.system.leader, plant.system.follower
    return pin.computeKineticEnergy(
        leader.model, leader.model.createData(), plant.q_leader, plant.v_leader
    ) + pin.computeKineticEnergy(
        follower.model, follower.model.createData(), plant.q_follower, plant.v_follower
    )


def _energy_drift(gravity: tuple[float, float, float], contact: Contact, dt: float) -> float:
    """Largest |E(t) - E(0)| over the run, relative to the largest kinetic energy seen."""
    plant = _plant(make_system(gravity), contact, seed=1, substeps=round(SAMPLE / dt))
    initial = plant.energy()
    drift, kinetic = 0.0, _kinetic_energy(plant)
    for _ in range(round(DURATION / SAMPLE)):
        plant.step(ZERO, ZERO, SAMPLE)
        drift = max(drift, abs(plant.energy() - initial))
        kinetic = max(kinetic, _kinetic_energy(plant))
    assert plant.time == pytest.approx(DURATION)
    return drift / kinetic


@pytest.mark.parametrize(
    "gravity", [(0.0, 0.0, 0.0), (0.0, -9.81, 0.0)], ids=["no-gravity", "gravity"]
)
def test_passive_plant_conserves_energy(
    gravity: tuple[float, float, float], contact: Contact
) -> None:
    coarse = _energy_drift(gravity, contact, 2 * DT)
    fine = _energy_drift(gravity, contact, DT)
    assert fine < DRIFT_TOL
    assert coarse / fine > MIN_CONVERGENCE


def test_energy_adds_kinetic_potential_and_spring(contact: Contact) -> None:
    system = make_system()
    plant = _plant(system, contact, seed=2)
    potential = sum(
        pin.computePotentialEnergy(arm.model, arm.model.createData(), q)
        for arm, q in ((system.leader, plant.q_leader), (system.follower, plant.q_follower))
    )
    spring = 0.5 * np.sum(STIFFNESS * PRESS**2)
    assert plant.energy() == pytest.approx(_kinetic_energy(plant) + potential + spring, rel=1e-9)


def test_sensor_reads_the_deflection_and_a_squeeze_is_negative(contact: Contact) -> None:
    """F_a = K_pp (x_a - x_c); the follower on the right pushing in -x reads F_x < 0."""
    plant = _plant(make_system(), contact, seed=0)
    wrench = plant.measure().wrench
    np.testing.assert_allclose(wrench, STIFFNESS * PRESS, atol=1e-8)
    assert wrench[0] < 0.0


def _spring_energy(plant: SimulatedPlant, q_b: np.ndarray, q_a: np.ndarray) -> float:
    state = np.concatenate([q_b, q_a, ZERO, ZERO])
    wrench, _, _, _ = plant.sensor(state)
    return 0.5 * float(np.sum(wrench**2 / STIFFNESS))


def _gradient(function, q: np.ndarray) -> np.ndarray:
    gradient = np.zeros(q.size)
    for i in range(q.size):
        step = np.zeros(q.size)
        step[i] = FD_STEP
        gradient[i] = (function(q + step) - function(q - step)) / (2 * FD_STEP)
    return gradient


@pytest.mark.parametrize("seed", range(3))
def test_contact_wrench_is_minus_the_spring_energy_gradient(contact: Contact, seed: int) -> None:
    """Action = reaction: J_a^T F_a = dV/dq_a and -J_c^T F_a = dV/dq_b, V = F K^-1 F / 2."""
    rng = np.random.default_rng(seed)
    plant = _plant(make_system(), contact, seed=seed)
    # Move off the IK solution so that every wrench component is exercised.
    q_b = contact.q_leader + rng.normal(0.0, 2e-3, 3)
    q_a = contact.q_follower + rng.normal(0.0, 2e-3, 3)
    wrench, _, J_c, J_a = plant.sensor(np.concatenate([q_b, q_a, ZERO, ZERO]))
    grad_a = _gradient(lambda q: _spring_energy(plant, q_b, q), q_a)
    grad_b = _gradient(lambda q: _spring_energy(plant, q, q_a), q_b)
    np.testing.assert_allclose(J_a.T @ wrench, grad_a, atol=GRADIENT_TOL)
    np.testing.assert_allclose(-J_c.T @ wrench, grad_b, atol=GRADIENT_TOL)


@pytest.mark.parametrize("seed", range(3))
def test_plant_applies_minus_the_spring_gradient(contact: Contact, seed: int) -> None:
    """With zero torques, H qdd + n = -dV/dq for both arms (read back through RNEA)."""
    plant = _plant(make_system(), contact, seed=seed)
    state = plant.state
    derivative = plant.derivative(0.0, state, ZERO, ZERO)
    q_b, q_a, v_b, v_a = np.split(state, 4)
    a_b, a_a = derivative[6:9], derivative[9:]
    leader, follower = plant.system.leader, plant.system.follower
    applied_b = pin.rnea(leader.model, leader.model.createData(), q_b, v_b, a_b)
    applied_a = pin.rnea(follower.model, follower.model.createData(), q_a, v_a, a_a)
    grad_b = _gradient(lambda q: _spring_energy(plant, q, q_a), q_b)
    grad_a = _gradient(lambda q: _spring_energy(plant, q_b, q), q_a)
    np.testing.assert_allclose(applied_b, -grad_b, atol=GRADIENT_TOL)
    np.testing.assert_allclose(applied_a, -grad_a, atol=GRADIENT_TOL)
    np.testing.assert_allclose(derivative[:6], np.concatenate([v_b, v_a]), atol=DYNAMICS_TOL)


def test_held_torques_enter_the_dynamics(contact: Contact) -> None:
    plant = _plant(make_system(), contact, seed=0)
    tau_b, tau_a = np.array([3.0, -1.0, 0.5]), np.array([-2.0, 0.7, 1.1])
    state = plant.state
    change = plant.derivative(0.0, state, tau_b, tau_a) - plant.derivative(0.0, state, ZERO, ZERO)
    q_b, q_a, _, _ = np.split(state, 4)
    leader, follower = plant.system.leader, plant.system.follower
    H_b = pin.crba(leader.model, leader.model.createData(), q_b)
    H_a = pin.crba(follower.model, follower.model.createData(), q_a)
    np.testing.assert_allclose(H_b @ change[6:9], tau_b, atol=DYNAMICS_TOL)
    np.testing.assert_allclose(H_a @ change[9:], tau_a, atol=DYNAMICS_TOL)


def test_wrench_rate_is_the_derivative_of_the_wrench(contact: Contact) -> None:
    plant = _plant(make_system(), contact, seed=3)
    torques = (np.array([2.0, -1.0, 0.3]), np.array([-1.0, 0.5, 0.2]))
    wrenches, rates = [], []
    for _ in range(40):
        measurement = plant.measure()
        wrenches.append(measurement.wrench)
        rates.append(measurement.wrench_rate)
        plant.step(*torques, RATE_STEP)
    wrenches, rates = np.array(wrenches), np.array(rates)
    central = (wrenches[2:] - wrenches[:-2]) / (2 * RATE_STEP)
    scale = np.abs(rates).max()
    assert scale > 1.0  # the wrench does move
    np.testing.assert_allclose(rates[1:-1], central, atol=RATE_TOL * scale)


def test_parameter_change_takes_effect_at_its_time(contact: Contact) -> None:
    change_time, mass = 0.05, 26.0  # [s], [kg]
    system = make_system()
    parameters = ParameterSet(system, ["object.mass"])
    plant = _plant(
        system, contact, seed=0, changes=[ParameterChange(change_time, {"object.mass": mass})]
    )
    reference = make_system()
    parameters.apply(reference, [mass])
    masses, times = [], []
    while plant.time < 0.1 - 1e-12:
        masses.append(parameters.values(plant.system)[0])
        times.append(plant.time)
        plant.step(ZERO, ZERO, 0.01)
    times = np.array(times)
    np.testing.assert_allclose(np.array(masses)[times < change_time - 1e-9], 20.0)
    np.testing.assert_allclose(np.array(masses)[times > change_time - 1e-9], mass)
    # After the change the plant moves like a plant built with the new mass.
    changed = _plant(reference, contact, seed=0)
    state = plant.state
    np.testing.assert_allclose(
        plant.derivative(plant.time, state, ZERO, ZERO),
        changed.derivative(plant.time, state, ZERO, ZERO),
        atol=DYNAMICS_TOL,
    )


def test_parameter_change_at_time_zero_applies_at_once(contact: Contact) -> None:
    plant = _plant(
        make_system(), contact, seed=0, changes=[ParameterChange(0.0, {"object.Izz": 4.5})]
    )
    parameters = ParameterSet(plant.system, ["object.Izz"])
    np.testing.assert_allclose(parameters.values(plant.system), [4.5])


def test_disturbance_adds_to_the_joint_torques(contact: Contact) -> None:
    d_b, d_a = np.array([1.0, -2.0, 0.5]), np.array([0.3, 0.0, -0.7])
    disturbed = _plant(make_system(), contact, seed=0, disturbance=lambda t: (d_b, d_a))
    plain = _plant(make_system(), contact, seed=0)
    state = plain.state
    np.testing.assert_allclose(
        disturbed.derivative(0.0, state, ZERO, ZERO),
        plain.derivative(0.0, state, d_b, d_a),
        atol=DYNAMICS_TOL,
    )
