"""The core's controller (core/controller.cpp, run by CooperativeController.step) against
its Python statement.

Each controller (the paper's four and ``extended``) of the planar (fig2), the spatial
(ur5_box) and the redundant-follower (panda_box) case is stepped period by period on
seeded random measurements by the core (``controller.step``) and by the oracle
(tests/oracle_control.py) on a twin built from the same scenario; every output and the
state each leaves (Phat after eq 29, ``extended``'s predictions, the IK's warm start)
must agree to 1e-9, and a failure names the equation or term that differs. Further tests:
the settings a user changes between steps reach the core, a Phat set by hand is the one
stepped, a subclass's ``step`` reaches the core through ``super().step``, and a part the
core cannot see is refused.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from oracle import python_loop
from oracle_control import oracle_step
from oracle_plant import OraclePlant

from coopctrl import compiled
from coopctrl.build import build_run
from coopctrl.control import CooperativeController
from coopctrl.control.gains import RobustGains
from coopctrl.errors import CoopCtrlError
from coopctrl.plant import Measurement
from coopctrl.scenario import load_scenario
from coopctrl.simulate import simulate

RTOL = 1e-9  # relative, of each entry
ATOL = 1e-9  # absolute, for entries near zero [the output's units]
SEEDS = (0, 1)
CASES = ("fig2", "ur5_box", "panda_box")
CONTROLLERS = ("inverse-dynamics", "adaptive", "robust", "adaptive-robust", "extended")
PERIODS = 6  # consecutive periods (the Stormer start, the prediction's filter)
#: What each output is, named by its equation, for the failure message.
OUTPUTS = {
    "q_desired": "q_db: the leader reference's IK of the object's path",
    "wrench_desired": "F_da: the force reference",
    "X": "X = [E; E_f] (eq 25)",
    "Y": "Y = [Edot; Edot_f] (eq 25)",
    "U": "U = [U_b2; U_f2]: the robust terms (eq 31-33)",
    "tau_leader": "tau_b: eq 7 + W_b (Phat - Pbar) (eq 11-12) + extended's term 1",
    "tau_follower": "tau_a: eq 18 + W_f (Phat - Pbar) (eq 19-20) + extended's term 2",
    "estimate": "Phat before the update",
}


def _measurements(run, seed: int) -> list[Measurement]:
    """``PERIODS`` measurements on the controller's clock: the plant's start, its joints
    and sensor moved at random (seeded)."""
    rng = np.random.default_rng(seed)
    m = run.plant.measure()
    period = run.controller.period
    out = []
    for k in range(PERIODS):

        def moved(x: np.ndarray, scale: float) -> np.ndarray:
            return x + scale * rng.standard_normal(x.shape)

        out.append(
            Measurement(
                m.t + k * period,
                moved(m.q_leader, 1e-3),
                moved(m.v_leader, 0.05),
                moved(m.q_follower, 1e-3),
                moved(m.v_follower, 0.05),
                moved(m.wrench, 0.5),
                moved(m.wrench_rate, 5.0),
            )
        )
    return out


def _close(core, oracle, what: str) -> None:
    np.testing.assert_allclose(core, oracle, rtol=RTOL, atol=ATOL, err_msg=what)


def _compare_state(core, oracle, where: str) -> None:
    """What a step leaves: Phat (eq 29), the IK's start, ``extended``'s predictions
    (term 4's filter), its held torques and gate weights."""
    _close(core.estimate, oracle.estimate, f"{where}: Phat after the update (eq 29)")
    _close(
        core.leader_reference.q_guess, oracle.leader_reference.q_guess, f"{where}: IK warm start"
    )
    for role, prediction in getattr(core, "predictions", {}).items():
        other = oracle.predictions[role]
        _close(prediction.Phi, other.Phi, f"{where}: term 4's filtered regressor Phi ({role})")
        _close(prediction.offset, other.offset, f"{where}: term 4's offset c_f ({role})")
        _close(
            core.gate_weights[role], oracle.gate_weights[role], f"{where}: term 4's gate ({role})"
        )
    if getattr(core, "held_torques", None) is not None:
        for mine, theirs in zip(core.held_torques, oracle.held_torques, strict=True):
            _close(mine, theirs, f"{where}: extended's held torques (term 4's tau_k-1)")


def _twins(case: str, controller: str):
    config = load_scenario(case)
    return build_run(config, controller), build_run(config, controller)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("case", CASES)
def test_the_cores_step_is_the_python_statement(case, controller, seed):
    core, oracle = _twins(case, controller)
    assert compiled.step_refusal(core.controller) is None
    for k, m in enumerate(_measurements(core, seed)):
        mine = core.controller.step(m)
        theirs = oracle_step(oracle.controller, m)
        where = f"{case} {controller} seed {seed} period {k}"
        for name, what in OUTPUTS.items():
            _close(getattr(mine, name), getattr(theirs, name), f"{where}: {what}")
        _compare_state(core.controller, oracle.controller, where)


def test_settings_changed_between_steps_reach_the_core():
    # Gains, rates and robust gains set after construction: the core's twin is rebuilt.
    core, oracle = _twins("fig2", "adaptive-robust")
    measurements = _measurements(core, 3)
    for k, m in enumerate(measurements):
        if k == 2:
            for run in (core, oracle):
                c = run.controller
                c.robust_leader = RobustGains(0.05, 2.0, 50.0, 5.0)
                c.law.rates = 2.0 * c.law.rates
                c.force_gains = dataclasses.replace(c.force_gains, K_df=0.9)
                c.follower.gains = c.force_gains
        mine, theirs = core.controller.step(m), oracle_step(oracle.controller, m)
        for name, what in OUTPUTS.items():
            _close(getattr(mine, name), getattr(theirs, name), f"period {k}: {what}")
        _compare_state(core.controller, oracle.controller, f"period {k}")


def test_a_phat_set_by_hand_is_the_one_stepped():
    core, oracle = _twins("fig2", "adaptive-robust")
    m = _measurements(core, 4)[0]
    core.controller.step(m)
    oracle_step(oracle.controller, m)
    for run in (core, oracle):
        run.controller.law.estimate = np.array([25.0, 3.5])
    later = dataclasses.replace(m, t=m.t + core.controller.period)
    mine, theirs = core.controller.step(later), oracle_step(oracle.controller, later)
    np.testing.assert_array_equal(mine.estimate, [25.0, 3.5])
    _close(mine.tau_leader, theirs.tau_leader, "tau_b at the Phat set")
    _close(core.controller.estimate, oracle.controller.estimate, "Phat after eq 29")


class _Scaled(CooperativeController):
    """A subclass whose ``step`` calls the core's through ``super().step``."""

    def step(self, m):
        out = super().step(m)
        return dataclasses.replace(out, tau_leader=2.0 * out.tau_leader)


def test_a_subclass_step_reaches_the_cores_step_through_super():
    core, oracle = _twins("fig2", "adaptive-robust")
    scaled = object.__new__(_Scaled)
    scaled.__dict__.update(core.controller.__dict__)
    m = _measurements(core, 5)[0]
    mine, theirs = scaled.step(m), oracle_step(oracle.controller, m)
    _close(mine.tau_leader, 2.0 * theirs.tau_leader, "tau_b of the subclass")
    assert "control" not in compiled.part_hooks(scaled)


def test_a_leader_reference_on_another_model_is_refused():
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    run.controller.leader_reference.system = run.controller.system.copy()
    with pytest.raises(CoopCtrlError, match="another model than the controller's"):
        run.controller.step(run.plant.measure())


@pytest.mark.parametrize("controller", ["adaptive-robust", "extended"])
def test_a_run_continues_where_the_cores_steps_left_the_controller(controller):
    # Periods stepped from Python (a user's loop), then a run: the warm start, Phat and
    # extended's state the core's steps handed back are where the run starts.
    core, oracle = _twins("fig2", controller)
    period = core.controller.period
    for _ in range(20):
        out = core.controller.step(core.plant.measure())
        core.plant.step(out.tau_leader, out.tau_follower, period)
    stepped = OraclePlant(oracle.plant)
    for _ in range(20):
        out = oracle_step(oracle.controller, stepped.measure())
        stepped.step(out.tau_leader, out.tau_follower, period)
    log = simulate(core.plant, core.controller, 0.03).arrays()
    expected = python_loop(oracle.plant, oracle.controller, 0.03).arrays()
    for name in ("q_desired", "tau_leader", "tau_follower", "estimate", "wrench"):
        _close(log[name], expected[name], f"the run after the steps: {name}")
