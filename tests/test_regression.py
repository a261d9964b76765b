"""Both loops reproduce what the code did before any speed work (tests/data/, recorded by
tests/data/record_regression.py: fig2 and fig3 at fd47fec, before the speed work started;
ur5_box and panda_box at 39c9432, before the compiled loop took the spatial cases): the
Python loop of the oracle (tests/oracle.py) and the core's (core/loop.cpp, ``simulate``).

The closed loop amplifies last-bit differences tenfold every 0.13 s or so: moving one start
joint position by one ulp (tests/data/measure_horizon.py, 12 such changes per case) makes
some logged signal differ by more than 1e-9 from 0.905 s on in fig2 and from 0.879 s on
in fig3. A faster step that merely orders its floating-point operations differently does
the same (the fast path passes 1e-9 at 0.904 s and 0.879 s against the old code's every
period), so the result is held to the old code in three ways:

- the whole trajectory, to 1e-9, up to the case's horizon (well inside those 0.88 s; the
  spatial cases pass 1e-9 from 0.38 s on under a one-ulp change, so 0.2 s for them);
- one period from each of 503 recorded states per case (every 20th period of the full
  10 s, and the periods around fig3's parameter step): from the complete state going in
  (time, q and v of both arms, Phat, the leader reference's IK warm start, the true
  parameters), one step of the loop must give the recorded torques, controller outputs,
  estimate update and plant state, and the mean rates of state and estimate over the
  period, to 1e-9, both cold and with the reference warmed up as in the loop. Nothing is
  amplified over one period, so this holds every term of the step to the old code over
  the whole run;
- the metrics of the 10 s runs, within what a one-ulp change of the start or of the true
  mass or Izz already does to them (measured by measure_horizon.py --metrics; see
  :data:`METRIC_SPREAD`).

A relative change of 1e-7 in one term (K_pb of eq 7, the plant's J^T F_a, the adaptive
rates) fails the one-period test; 1e-2 of K_pb also fails the metrics of fig2.

panda_box's follower is redundant (7 joints, a 6-D task): its start pose, an IK solution,
is unique only up to the Jacobian's null space. The recording's came from iterations on
the normal matrix J^T J + lambda 1, whose eigenvalue lambda = 1e-10 along the null space
amplified their round-off there; the iterations now solve in J's row space (the same
steps, J^T (J J^T + lambda 1)^-1 e, round-off no longer amplified: the core and numpy
agree to 6e-15) and end 5.9e-11 rad from the recorded start, with J dq at 3e-16. Its whole
trajectory therefore starts from the recorded start pose (the IK seed, which the IK
returns as it is: already a solution); that the IK's own start pose is the recorded one
up to the null space is a test of its own.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from oracle import run_loop
from oracle_control import oracle_step
from oracle_plant import OraclePlant

from coopctrl.build import build_run
from coopctrl.experiment import execute
from coopctrl.plant import SimulatedPlant
from coopctrl.scenario import load_scenario

DATA = Path(__file__).parent / "data"
SPATIAL = ("ur5_box", "panda_box")
#: Cases with a redundant follower (the module docstring): started from the recording.
REDUNDANT = ("panda_box",)
NULL_SPACE_DRIFT = 1e-8  # [rad] allowed between the IK's start pose and the recorded one
#: Relative, on a redundant follower's path-check metrics: the check's IK solutions along
#: the path drift in the null space as the start pose does (panda_box, measured: 1.2e-9 on
#: the smallest joint margin, 1.4e-11 on the smallest manipulability).
PATH_CHECK_DRIFT = 1e-8
#: The spatial cases' checks take most of this file's time: marked slow.
CASES = ("fig2", "fig3", *(pytest.param(case, marks=pytest.mark.slow) for case in SPATIAL))
CONTROLLER = "adaptive-robust"
#: Both loops are held to the recording: the Python one and the compiled one (core/).
ENGINES = ("python", "compiled")
TOLERANCE = 1e-9  # absolute, on every recorded signal
HORIZON = 0.5  # [s] of the whole-trajectory check (a one-ulp change passes 1e-9 at 0.88 s)
SPATIAL_HORIZON = 0.2  # [s] for ur5_box and panda_box (a one-ulp change: 0.38 s)
TIME_TOLERANCE = 1e-12  # [s] on the plant's clock after one period

#: Largest relative change of each metric of the 10 s runs, over both cases, under the 16
#: one-ulp changes of measure_horizon.py --metrics (12 start positions, true mass and Izz
#: up and down). The check allows :data:`SPREAD_FACTOR` times that; metrics not named
#: here did not move and must match to :data:`EXACT`.
METRIC_SPREAD = {
    "rms_position_error_m": 4.8e-3,
    "max_position_error_m": 4.5e-3,
    "rms_orientation_error_rad": 8.8e-3,
    "rms_force_error": 4.9e-2,  # T_z of fig3; F_x, F_y up to 1.3e-2
    "max_force_error": 2.0e-3,
    "rms_force_error_norm": 6.2e-3,
    "rms_torque_leader": 1.5e-4,
    "rms_torque_follower": 1.3e-3,
    "eq34_max": 2.9e-6,
    "estimate_final": 1.6e-3,
    "time_within_5_percent_s": 3.5e-3,
    "lyapunov": 9.7e-3,
    # A share of the 10^4 samples: none moved under those changes, but a faster step that
    # rounds differently may move a sample across the boundary (one is 1.1e-4 of it).
    "fraction_of_time_inside": 1.1e-4,
}
#: The same for ur5_box and panda_box (measure_horizon.py --metrics --cases ur5_box
#: panda_box: 24 and 28 start positions, the true mass up and down), over both cases.
#: These runs are chaotic where a robust term switches, so the metrics move more.
SPATIAL_METRIC_SPREAD = {
    "rms_position_error_m": 2.7e-2,  # ur5_box; panda_box 3.3e-3
    "max_position_error_m": 4.6e-2,
    "rms_orientation_error_rad": 2.6e-2,
    "rms_force_error": 1.9e-2,  # T_y of ur5_box
    "max_force_error": 3.7e-2,
    "rms_force_error_norm": 7.4e-3,
    "rms_torque_leader": 7.3e-5,
    "rms_torque_follower": 2.0e-4,
    # The follower's eq 34 peaks near a wrist pose where J_a is poorly conditioned: one
    # ulp moves its maximum by 46 % (ur5_box) and 28 % (panda_box); the leader's 6.6e-5.
    "eq34_max": 0.46,
    "estimate_final": 2.0e-3,
    "time_within_5_percent_s": 2.2e-3,
    "lyapunov": 1.3e-2,
    "fraction_of_time_inside": 5.9e-2,
}
SPREAD_FACTOR = 3.0
EXACT = 1e-12  # relative, and absolute for the values that are rounding noise around 0
#: Derived from estimate_final and actual_final, which are checked.
DERIVED = ("relative_error_final",)


def _data(case: str, part: str) -> Path:
    """The recorded file of ``case``: samples.npz, steps.npz or metrics.json."""
    return DATA / f"regression{'_spatial' if case in SPATIAL else ''}_{part}"


def _recorded_start(case: str) -> np.ndarray:
    """The follower's start pose of the recording (its first sample)."""
    return np.load(_data(case, "samples.npz"))[f"{case}/q_follower"][0]


def _scenario(case: str):
    """The shipped case; a redundant follower's started from the recorded start pose (its
    IK seed, which the IK returns as it is: the module docstring)."""
    scenario = load_scenario(case)
    if case not in REDUNDANT:
        return scenario
    return scenario.override({"system.follower_guess": _recorded_start(case).tolist()})


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("case", CASES)
def test_trajectory_matches_recorded_samples_up_to_the_horizon(case, engine):
    recorded = np.load(_data(case, "samples.npz"))
    t = recorded[f"{case}/t"]
    kept = t <= (SPATIAL_HORIZON if case in SPATIAL else HORIZON) + 1e-9
    run = build_run(_scenario(case), CONTROLLER)
    every = round((t[1] - t[0]) / run.controller.period)
    log = run_loop(engine, run.plant, run.controller, float(t[kept][-1]) + run.controller.period)
    assert log.engine == engine
    log = log.arrays()
    np.testing.assert_allclose(log["t"][::every], t[kept], atol=TIME_TOLERANCE)
    # Every signal the recorder kept (tests/data/record_regression.py names them).
    signals = [key.split("/", 1)[1] for key in recorded.files if key.startswith(f"{case}/")]
    assert len(signals) > 5
    for name in (s for s in signals if s != "t"):
        np.testing.assert_allclose(
            log[name][::every],
            recorded[f"{case}/{name}"][kept],
            rtol=0,
            atol=TOLERANCE,
            err_msg=f"{case}: {name}",
        )


@pytest.mark.slow
@pytest.mark.parametrize("case", REDUNDANT)
def test_a_redundant_followers_start_pose_is_the_recorded_one_up_to_its_null_space(case):
    recorded = _recorded_start(case)
    # _scenario's seed is returned as it is, so the other tests start from the recording.
    np.testing.assert_array_equal(build_run(_scenario(case), CONTROLLER).plant.q_follower, recorded)
    run = build_run(load_scenario(case), CONTROLLER)  # the shipped case: the IK's own start
    drift = run.plant.q_follower - recorded
    assert np.abs(drift).max() < NULL_SPACE_DRIFT
    arm = run.controller.system.follower
    pin.computeJointJacobians(arm.model, arm.data, recorded)
    pin.updateFramePlacements(arm.model, arm.data)
    J = pin.getFrameJacobian(arm.model, arm.data, arm.tool_frame_id, pin.LOCAL_WORLD_ALIGNED)
    # Along the null space: the tool's pose moves by no more than the IK's tolerance.
    assert np.abs(J @ drift).max() < 2e-12


def _replay_plant(template: SimulatedPlant, truth, steps, index: int) -> SimulatedPlant:
    """A new plant on a copy of the untouched truth, at recorded transition ``index``.

    Constructed at the recorded time, it applies the parameter changes already due.
    """
    return SimulatedPlant(
        truth.copy(),
        template.stiffness,
        steps["in/q_leader"][index],
        steps["in/q_follower"][index],
        steps["in/v_leader"][index],
        steps["in/v_follower"][index],
        disturbance=template.disturbance,
        changes=template.changes,
        substeps=template.substeps,
        time=float(steps["in/t"][index]),
    )


def _period_python(plant: SimulatedPlant, controller) -> dict:
    """One period of the Python loop (the oracle plant, tests/oracle_plant.py, and the
    oracle controller, tests/oracle_control.py): what it logs, and the state it leaves in
    ``plant``."""
    plant = OraclePlant(plant)
    m = plant.measure()
    out = oracle_step(controller, m)
    logged = {
        "wrench": m.wrench,
        "wrench_rate": m.wrench_rate,
        **{name: getattr(out, name) for name in _OUTPUTS},
        "estimate_before": out.estimate,
    }
    plant.step(out.tau_leader, out.tau_follower, controller.period)
    return logged


def _period_compiled(plant: SimulatedPlant, controller) -> dict:
    """One period of the compiled loop, through simulate (which hands its state back)."""
    log = run_loop("compiled", plant, controller, controller.period)
    assert log.size == 1 and not log.diverged
    row = {name: column[0] for name, column in log.columns.items()}
    logged = {name: row[name] for name in ("wrench", "wrench_rate", *_OUTPUTS)}
    logged["estimate_before"] = row["estimate"]
    return logged


_PERIOD = {"python": _period_python, "compiled": _period_compiled}


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("warmed", [False, True], ids=["cold", "warmed"])
@pytest.mark.parametrize("case", CASES)
def test_one_period_from_every_recorded_state_matches(case, warmed, engine):
    """One loop period from each recorded state gives the recorded outputs to 1e-9.

    ``cold``: the controller starts from the recorded state alone. The leader reference
    then solves its IK by Newton steps from the recorded warm start. ``warmed``: it is
    first asked for the three periods before (on the plant's clock, from the recorded
    warm start), as the loop asks it, so that the period under test takes the loop's own
    path: the IK started from the predicted q_db, the path taken from the batch computed
    ahead.
    """
    recorded = np.load(_data(case, "steps.npz"))
    steps = {
        key.split("/", 1)[1]: recorded[key] for key in recorded.files if key.startswith(f"{case}/")
    }
    count = len(steps["k"])
    assert count > 500
    assert steps["in/t"][-1] > 9.9  # the whole 10 s run
    run = build_run(_scenario(case), CONTROLLER)
    truth = run.plant.system.copy()  # before any parameter change
    controller, period = run.controller, run.controller.period
    parameters = controller.parameters
    clock = [0.0]  # the plant's clock: t += period, once per period
    for _ in range(int(steps["k"][-1])):
        clock.append(clock[-1] + period)
    worst: dict[str, float] = {}
    for index in range(count):
        k = int(steps["k"][index])
        assert clock[k] == steps["in/t"][index]
        plant = _replay_plant(run.plant, truth, steps, index)
        np.testing.assert_array_equal(
            parameters.values(plant.system), steps["in/true_parameters"][index]
        )
        controller.law.estimate = steps["in/estimate"][index].copy()
        controller.leader_reference.q_guess = steps["in/q_guess"][index].copy()
        if warmed and k >= 3:
            for before in clock[k - 3 : k]:
                controller.leader_reference.evaluate(before)
        got = _PERIOD[engine](plant, controller)
        np.testing.assert_array_equal(got.pop("estimate_before"), steps["in/estimate"][index])
        got["estimate"] = controller.estimate
        got["q_guess"] = controller.leader_reference.q_guess
        after = (OraclePlant(plant) if engine == "python" else plant).measure()
        got.update(
            {
                "q_leader": plant.q_leader,
                "v_leader": plant.v_leader,
                "q_follower": plant.q_follower,
                "v_follower": plant.v_follower,
                "true_parameters": parameters.values(plant.system),
                "wrench_next": after.wrench,
                "wrench_rate_next": after.wrench_rate,
            }
        )
        assert abs(plant.time - steps["out/t"][index]) <= TIME_TOLERANCE
        for name, value in got.items():
            difference = np.abs(value - steps[f"out/{name}"][index])
            if name == "U" and engine == "compiled":
                difference = difference / _robust_gains(controller, steps, index)
            worst[name] = max(worst.get(name, 0.0), float(np.max(difference)))
        # One period moves the state and Phat by only period x their rates: compare the
        # mean rates too, so that a change of a force in the plant or of the adaptive law
        # shows at the same 1e-9.
        for name in (*_STATE, "estimate"):
            rate = (got[name] - steps[f"in/{name}"][index]) / period
            expected = (steps[f"out/{name}"][index] - steps[f"in/{name}"][index]) / period
            difference = float(np.max(np.abs(rate - expected)))
            worst[f"{name} rate"] = max(worst.get(f"{name} rate", 0.0), difference)
    recorded_outputs = {key[4:] for key in steps if key.startswith("out/")} - {"t"}
    assert set(worst) == recorded_outputs | {f"{name} rate" for name in (*_STATE, "estimate")}
    failing = {name: value for name, value in worst.items() if not value <= TOLERANCE}
    assert not failing, f"{case}: largest one-period differences beyond {TOLERANCE:g}: {failing}"


def _robust_gains(controller, steps, index: int) -> np.ndarray:
    """Per entry of U, max(1, rho / max(|mu|, eps)) of its arm at recorded ``index``.

    U = -rho mu / max(|mu|, eps) (eq 31) turns a difference in mu into one that many times
    larger. The compiled loop rounds differently from numpy (whose small products use FMA
    kernels), so its U is held to 1e-9 times this gain: what a Y within 1e-9 allows.
    """
    X, Y = steps["out/X"][index], steps["out/Y"][index]
    nb = controller.system.leader.nv
    arms = (
        (slice(0, nb), controller.robust_leader, controller.position_gains.K_db),
        (slice(nb, None), controller.robust_follower, controller.force_gains.K_df),
    )
    gains = np.ones(len(X))
    for rows, robust, damping in arms:
        mu = 2 * Y[rows] + damping * X[rows]
        rho = robust.b1 + robust.b2 * np.linalg.norm(X[rows]) + robust.b3 * np.linalg.norm(Y[rows])
        gains[rows] = max(1.0, rho / max(float(np.linalg.norm(mu)), robust.eps))
    return gains


_OUTPUTS = ("tau_leader", "tau_follower", "q_desired", "wrench_desired", "X", "Y", "U")
_STATE = ("q_leader", "v_leader", "q_follower", "v_follower")


def _flatten(metrics: dict, prefix: str = "") -> dict[str, float]:
    flat = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{name}."))
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            flat[name] = float(value)
    return flat


def _tolerance(case: str, name: str) -> float:
    """Relative tolerance of metric ``name`` (see :data:`METRIC_SPREAD`)."""
    parts = name.split(".")
    if case in REDUNDANT and parts[0] == "path_check" and parts[-1] == "follower":
        return PATH_CHECK_DRIFT
    spreads = SPATIAL_METRIC_SPREAD if case in SPATIAL else METRIC_SPREAD
    for key, spread in spreads.items():
        if key in parts or name == key:
            return SPREAD_FACTOR * spread
    return EXACT


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
def test_ten_second_metrics_match_the_recorded_ones(case):
    # The core's metrics (the oracle is held to the recording by the two tests above).
    recorded = _flatten(json.loads(_data(case, "metrics.json").read_text())[case])
    metrics = execute(_scenario(case), CONTROLLER, figures=False).metrics
    assert metrics["engine"] == "compiled"
    got = _flatten(metrics)
    # Metrics added since the recording are not compared (the path check's are compared).
    assert set(recorded) <= set(got)
    for name, expected in recorded.items():
        if name.split(".")[-1] in DERIVED:
            continue
        # eq 34 of the follower (exact model) and fig3's initial V are rounding noise.
        assert got[name] == pytest.approx(expected, rel=_tolerance(case, name), abs=EXACT), name
