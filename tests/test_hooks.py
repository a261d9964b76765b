"""A researcher's Python subclass, a foreign plant and the cell's uncertainty in the core.

The core calls back into Python for the one method a subclass overrides (core/hooks.hpp)
and runs the rest compiled; a plant that implements only PlantInterface is driven through
its measure and step (core/callbacks.cpp). Each case is checked against the Python loop
running the same Python objects, to 1e-9, and shown to change the run (so that a hook
that is never called would fail).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pinocchio as pin
import pytest
from oracle import run_loop
from oracle_control import oracle_step

from coopctrl import compiled
from coopctrl.build import build_run
from coopctrl.control import CooperativeController
from coopctrl.control.adaptive import AdaptiveLaw
from coopctrl.control.follower import FollowerForceControl
from coopctrl.control.leader import LeaderPositionControl
from coopctrl.errors import CoopCtrlError, DivergenceError, StateError
from coopctrl.experiment import execute
from coopctrl.plant import Measurement, SimulatedPlant
from coopctrl.scenario import load_scenario
from coopctrl.simulate import simulate
from coopctrl.uncertainty import Uncertainty

TOLERANCE = 1e-9
DURATION = 0.3  # [s] within the horizon where the two loops agree to 1e-9
COMPARED = ("q_leader", "v_follower", "wrench", "tau_leader", "tau_follower", "estimate")


def _as(value, variant: type):
    """``value`` as an instance of ``variant`` (a subclass of its class), same state."""
    copied = object.__new__(variant)
    copied.__dict__.update(value.__dict__)
    return copied


class LeakyLaw(AdaptiveLaw):
    """Eq 29 with sigma-modification: Phat' = -Gamma^-1 W^T mu - sigma (Phat - Phat_0)."""

    sigma = 5.0

    def advance(self, projected, dt):
        leak = self.sigma * (self.estimate - self.initial)
        self.estimate = self.estimate + dt * (-self.rates * projected - leak)
        return self.estimate


class SmoothRobust(CooperativeController):
    """Eq 31 with tanh in place of the boundary layer."""

    def robust_term(self, arm, mu, X, Y):
        gains = self.robust_leader if arm == "leader" else self.robust_follower
        rho = gains.b1 + gains.b2 * np.linalg.norm(X) + gains.b3 * np.linalg.norm(Y)
        size = np.linalg.norm(mu)
        return -rho * np.tanh(size / gains.eps) * mu / max(size, 1e-300)


class DampedLeader(LeaderPositionControl):
    """Eq 7 plus joint damping."""

    def torque(self, q, v, qdd_d, E, E_dot, U):
        return super().torque(q, v, qdd_d, E, E_dot, U) - 2.0 * v


class DampedFollower(FollowerForceControl):
    """Eq 18 plus joint damping (it sees J, J^-1 and Jdot as the core computed them)."""

    def torque(self, q, v, wrench, wrench_rate, force_acc_d, E_f, E_f_dot, U, J, J_inv, J_dot):
        base = super().torque(
            q, v, wrench, wrench_rate, force_acc_d, E_f, E_f_dot, U, J, J_inv, J_dot
        )
        return base - 1.0 * v


class ShakenPlant(SimulatedPlant):
    """The scenario's disturbance plus a small sinusoidal torque on the follower."""

    def external_torque(self, t):
        base = super().external_torque(t)
        shake = np.zeros(len(self.v_leader) + len(self.v_follower))
        shake[-1] = 0.5 * np.sin(40.0 * t)
        return shake if base is None else base + shake


def _variant(what: str):
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    controller = run.controller
    if what == "adaptive_update":
        controller.law = _as(controller.law, LeakyLaw)
    elif what == "robust_term":
        controller = _as(controller, SmoothRobust)
    elif what == "leader_torque":
        controller.leader = _as(controller.leader, DampedLeader)
    elif what == "follower_torque":
        controller.follower = _as(controller.follower, DampedFollower)
    plant = _as(run.plant, ShakenPlant) if what == "external_torque" else run.plant
    return plant, controller


HOOKED = ["adaptive_update", "robust_term", "leader_torque", "follower_torque", "external_torque"]


@pytest.mark.parametrize("what", HOOKED)
def test_an_overridden_step_runs_compiled_and_matches_the_python_loop(what):
    plant, controller = _variant(what)
    assert compiled.refusal(plant, controller) is None
    if what != "external_torque":
        assert what in compiled.hooks(controller)
    fast = simulate(plant, controller, DURATION)
    assert fast.engine == "compiled" and not fast.diverged
    assert not any("controller's step" in part for part in fast.python)
    plant, controller = _variant(what)
    slow = run_loop("python", plant, controller, DURATION)
    base = build_run(load_scenario("fig2"), "adaptive-robust")
    plain = simulate(base.plant, base.controller, DURATION).arrays()
    changed = False
    for name in COMPARED:
        expected = slow.arrays()[name]
        np.testing.assert_allclose(
            fast.arrays()[name], expected, rtol=0, atol=TOLERANCE, err_msg=f"{what}: {name}"
        )
        changed |= bool(np.abs(expected - plain[name]).max() > 1e-6)
    assert changed, f"overriding {what} changed nothing: the hook was not called"


class CountingFollower(FollowerForceControl):
    """Eq 18 as it is (super().torque), counting the calls."""

    calls = 0

    def torque(self, *arguments):
        self.calls += 1
        return super().torque(*arguments)


class ComposedFollower(FollowerForceControl):
    """Eq 18 composed from joint_acceleration (beta at the kinematics the core gave)."""

    def torque(self, q, v, wrench, wrench_rate, force_acc_d, E_f, E_f_dot, U, J, J_inv, J_dot):
        M = force_acc_d - self.gains.K_df * E_f_dot - self.gains.K_pf * E_f
        beta = self.joint_acceleration(J_inv, J_dot, M + U, wrench_rate, v)
        return pin.rnea(self.arm.model, self.arm.data, q, v, beta) + J.T @ wrench


@pytest.mark.parametrize("case", ["fig2", "panda_box"])
def test_a_torque_override_built_on_joint_acceleration_is_eq_18(case):
    # joint_acceleration inside a called-back torque works at the state the core passed
    # (square: J^-1, Jdot; redundant: its q and N too, FollowerForceControl.take_kinematics).
    plain = build_run(load_scenario(case), "adaptive-robust")
    expected = simulate(plain.plant, plain.controller, 0.05).arrays()
    run = build_run(load_scenario(case), "adaptive-robust")
    run.controller.follower = _as(run.controller.follower, ComposedFollower)
    hooked = simulate(run.plant, run.controller, 0.05)
    assert not hooked.diverged
    for name in COMPARED:
        np.testing.assert_allclose(
            hooked.arrays()[name], expected[name], rtol=0, atol=TOLERANCE, err_msg=name
        )


def test_a_redundant_followers_torque_called_back_is_eq_18_with_its_null_space():
    # panda_box: the core calls the override with its own J, J^+, Jdot; super().torque
    # (the core's eq 18, with N = I - J^+ J of those) gives the run without the override.
    plain = build_run(load_scenario("panda_box"), "adaptive-robust")
    assert plain.controller.follower.redundant
    expected = simulate(plain.plant, plain.controller, 0.05).arrays()
    run = build_run(load_scenario("panda_box"), "adaptive-robust")
    run.controller.follower = _as(run.controller.follower, CountingFollower)
    hooked = simulate(run.plant, run.controller, 0.05)
    assert run.controller.follower.calls >= 50 and not hooked.diverged
    for name in COMPARED:
        np.testing.assert_allclose(
            hooked.arrays()[name], expected[name], rtol=0, atol=TOLERANCE, err_msg=name
        )


@pytest.mark.parametrize("what", HOOKED[:4])
def test_an_overridden_step_is_called_back_by_the_cores_single_step(what):
    # controller.step from a user's own loop: the core's controller with the same hooks
    # as a run's loop (never ``control``), against the oracle calling the override.
    plant, controller = _variant(what)
    _, oracle = _variant(what)
    for k in range(5):
        m = plant.measure()
        mine, theirs = controller.step(m), oracle_step(oracle, m)
        for name in ("tau_leader", "tau_follower", "U", "estimate"):
            np.testing.assert_allclose(
                getattr(mine, name), getattr(theirs, name), rtol=1e-9, atol=1e-9,
                err_msg=f"{what} period {k}: {name}",
            )  # fmt: skip
        plant.step(mine.tau_leader, mine.tau_follower, controller.period)
    np.testing.assert_allclose(controller.estimate, oracle.estimate, rtol=1e-9, atol=1e-9)


def test_the_estimate_a_hooked_law_leaves_is_the_python_objects():
    plant, controller = _variant("adaptive_update")
    log = simulate(plant, controller, 0.05)
    np.testing.assert_array_equal(controller.law.estimate, controller.estimate)
    assert not np.array_equal(controller.law.estimate, log.arrays()["estimate"][0])


class Mine(CooperativeController):
    """A controller that overrides its whole step (here: eq 7/18 with the leader's torque
    scaled), which the core calls back each period."""

    def step(self, m):
        out = super().step(m)
        return type(out)(**{**out.__dict__, "tau_leader": 1.01 * out.tau_leader})


def test_a_controller_that_overrides_its_step_runs_whole_in_python_in_the_same_loop():
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    mine = _as(run.controller, Mine)
    reason = compiled.controller_in_python(mine)
    assert "Mine" in reason and "overrides step" in reason and "robust_term" in reason
    assert compiled.hooks(mine).keys() == {"control"}
    fast = simulate(run.plant, mine, DURATION)
    assert fast.engine == "compiled" and any("controller's step" in p for p in fast.python)
    again = build_run(load_scenario("fig2"), "adaptive-robust")
    slow = run_loop("python", again.plant, _as(again.controller, Mine), DURATION)
    for name in COMPARED:
        np.testing.assert_allclose(
            fast.arrays()[name], slow.arrays()[name], rtol=0, atol=TOLERANCE, err_msg=name
        )
    # The Python controller adapted its own estimate as it ran.
    assert not np.array_equal(mine.estimate, fast.arrays()["estimate"][0])


def test_a_hook_that_returns_the_wrong_size_stops_with_its_name():
    run = build_run(load_scenario("fig2"), "adaptive-robust")

    class Broken(LeaderPositionControl):
        def torque(self, q, v, qdd_d, E, E_dot, U):
            return np.zeros(2)

    run.controller.leader = _as(run.controller.leader, Broken)
    with pytest.raises(StateError, match=r"the leader's torque gave .*expected 3 numbers"):
        simulate(run.plant, run.controller, 0.01)


def test_a_hook_whose_torque_turns_nan_ends_the_run_as_diverged_before_that_period():
    # A researcher's override that returns NaN: the run has diverged there, and nothing
    # non-finite is logged (the period whose torque is NaN was logged, NaN and all).
    run = build_run(load_scenario("fig2"), "adaptive-robust")

    class NanLater(LeaderPositionControl):
        def torque(self, q, v, qdd_d, E, E_dot, U):
            self.calls = getattr(self, "calls", 0) + 1  # one call a period
            tau = super().torque(q, v, qdd_d, E, E_dot, U)
            return tau * np.nan if self.calls >= 30 else tau

    run.controller.leader = _as(run.controller.leader, NanLater)
    log = simulate(run.plant, run.controller, 0.1)
    assert log.diverged and log.size == 29
    assert "t = 0.0290 s: the controller's torques are not finite (leader [nan" in log.message
    signals = log.arrays()
    assert all(np.isfinite(signals[name]).all() for name in ("tau_leader", "tau_follower", "t"))


class Damped(LeaderPositionControl):
    """The README's example: eq 7 with joint damping."""

    def torque(self, q, v, qdd_d, E, E_dot, U):
        return super().torque(q, v, qdd_d, E, E_dot, U) - 2.0 * v


def _damp(run) -> None:
    run.controller.leader = Damped(run.controller.leader.arm, run.controller.leader.gains)


def test_execute_runs_a_prepared_controller_and_writes_its_folder(tmp_path):
    # A researcher's part, swapped in by prepare=, runs through the one way (run folder,
    # metrics, figures), called back by the core; the folder says who prepared it.
    scenario = load_scenario("fig2")
    plain = execute(scenario, "adaptive-robust", None, duration=0.2)
    damped = execute(scenario, "adaptive-robust", tmp_path, duration=0.2, prepare=_damp)
    assert damped.metrics["python_callbacks"] == ["the leader_torque hook"]
    assert "python_callbacks" not in plain.metrics
    assert not np.array_equal(damped.signals["tau_leader"], plain.signals["tau_leader"])
    info = json.loads((damped.folder / "run.json").read_text())
    assert info["prepared_by"].endswith("test_hooks._damp")
    # The same swap by hand on build_run gives the same torques (one loop either way).
    run = build_run(scenario, "adaptive-robust")
    _damp(run)
    by_hand = simulate(run.plant, run.controller, 0.2).arrays()["tau_leader"]
    np.testing.assert_array_equal(by_hand, damped.signals["tau_leader"])
    with pytest.raises(CoopCtrlError, match="prepare must be a function of the built Run, got 42"):
        execute(scenario, "adaptive-robust", tmp_path / "never", prepare=42)
    assert not (tmp_path / "never").exists()


def test_an_exception_in_a_hook_reaches_the_caller():
    run = build_run(load_scenario("fig2"), "adaptive-robust")

    class Failing(AdaptiveLaw):
        def advance(self, projected, dt):
            raise ZeroDivisionError("the researcher's bug")

    run.controller.law = _as(run.controller.law, Failing)
    with pytest.raises(ZeroDivisionError, match="the researcher's bug"):
        simulate(run.plant, run.controller, 0.01)


class MinimalPlant:
    """A foreign plant: PlantInterface only (time, measure, step), here wrapping
    coopctrl's own so that the result can be checked; it reports no truth."""

    def __init__(
        self, inner: SimulatedPlant, fail_at: float | None = None, nan_at: float | None = None
    ) -> None:
        self._inner = inner
        self._fail_at = fail_at  # its step raises DivergenceError from then on
        self._nan_at = nan_at  # its measured wrench is NaN from then on

    @property
    def time(self) -> float:
        return self._inner.time

    def measure(self) -> Measurement:
        m = self._inner.measure()
        if self._nan_at is not None and m.t >= self._nan_at - 1e-12:
            m = Measurement(
                m.t, m.q_leader, m.v_leader, m.q_follower, m.v_follower, m.wrench * np.nan,
                m.wrench_rate,
            )  # fmt: skip
        return m

    def step(self, tau_leader, tau_follower, duration) -> None:
        if self._fail_at is not None and self._inner.time >= self._fail_at:
            raise DivergenceError(f"t = {self._inner.time:.4f} s: the foreign plant gave up")
        self._inner.step(tau_leader, tau_follower, duration)


def test_a_foreign_plant_runs_through_the_same_loop():
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    foreign = MinimalPlant(run.plant)
    log = simulate(foreign, run.controller, DURATION)
    assert log.engine == "compiled" and not log.diverged
    assert "reports no true parameters" in log.no_truth
    assert np.isnan(log.arrays()["true_parameters"]).all() and "eq34" not in log.columns
    own = build_run(load_scenario("fig2"), "adaptive-robust")
    expected = simulate(own.plant, own.controller, DURATION).arrays()
    for name in COMPARED:
        np.testing.assert_allclose(
            log.arrays()[name], expected[name], rtol=0, atol=TOLERANCE, err_msg=name
        )
    assert foreign.time == pytest.approx(DURATION, abs=1e-12)


def test_a_foreign_plant_that_reports_its_truth_has_it_logged():
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    foreign = MinimalPlant(run.plant)
    foreign.system, foreign.stiffness = run.plant.system, run.plant.stiffness
    log = simulate(foreign, run.controller, 0.05)
    assert log.no_truth == "" and np.isfinite(log.arrays()["true_parameters"]).all()
    assert log.arrays()["eq34"].shape == (50, 2)


def test_a_method_replaced_on_the_instance_is_called_back_too():
    """``plant.measure = ...`` on coopctrl's own plant: the core drives the plant through
    the replacement (it does not silently use its own measure)."""
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    measure, bias = run.plant.measure, np.array([0.5, 0.0, 0.0])

    def biased() -> Measurement:
        m = measure()
        return Measurement(
            m.t, m.q_leader, m.v_leader, m.q_follower, m.v_follower, m.wrench + bias,
            m.wrench_rate,
        )  # fmt: skip

    run.plant.measure = biased
    assert "overrides measure" in compiled.plant_in_python(run.plant)
    log = simulate(run.plant, run.controller, 0.01)
    assert any("measure" in item for item in log.python)
    own = build_run(load_scenario("fig2"), "adaptive-robust")
    plain = simulate(own.plant, own.controller, 0.01).arrays()["wrench"]
    np.testing.assert_allclose(log.arrays()["wrench"][0] - plain[0], bias, atol=1e-12)


def test_a_foreign_plant_that_diverges_stops_the_run_and_says_so():
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    log = simulate(MinimalPlant(run.plant, fail_at=0.02), run.controller, 0.1)
    assert log.diverged and "the foreign plant gave up" in log.message
    assert log.size == 21


def test_a_foreign_plant_whose_measurement_turns_nan_has_diverged():
    # As coopctrl's own plant: the run ends there, as diverged, with what came before.
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    log = simulate(MinimalPlant(run.plant, nan_at=0.02), run.controller, 0.1)
    assert log.diverged and log.size == 20
    assert "t = 0.0200 s: the plant's measure().wrench is not finite" in log.message
    assert np.isfinite(log.arrays()["wrench"]).all()


def test_a_foreign_plant_that_starts_from_nan_or_tells_no_time_is_refused():
    # Not a divergence: the plant's start (or its clock) is broken.
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    with pytest.raises(StateError, match=r"the plant's first measure\(\).wrench is not finite"):
        simulate(MinimalPlant(run.plant, nan_at=0.0), run.controller, 0.1)

    class NoClock(MinimalPlant):
        def measure(self) -> Measurement:
            return dataclasses.replace(super().measure(), t=np.nan)

    with pytest.raises(StateError, match=r"the plant's measure\(\).t is not finite"):
        simulate(NoClock(run.plant), run.controller, 0.1)


def test_execute_takes_a_foreign_plant_and_writes_null_truth_metrics(tmp_path):
    scenario = load_scenario("fig2")
    inner = build_run(scenario, "adaptive-robust").plant
    result = execute(
        scenario,
        "adaptive-robust",
        tmp_path,
        plant=MinimalPlant(inner),
        duration=0.2,
        figures=False,
    )
    metrics = result.metrics
    assert result.engine == "compiled" and not result.diverged
    assert "reports no true parameters" in metrics["no_truth"]
    assert metrics["eq34_max"] is None and metrics["lyapunov"] is None
    for entry in metrics["parameters"].values():
        assert entry["actual_final"] is None and entry["relative_error_final"] is None
        assert np.isfinite(entry["estimate_final"])
    assert "true_parameters" not in result.signals
    assert (result.folder / "manifest.json").is_file()


def _noisy(**keys):
    """fig2 adaptive-robust with these ``[uncertainty]`` keys (tuples as TOML lists)."""
    overrides = [
        f"uncertainty.{key}={list(value) if isinstance(value, tuple) else value!r}"
        for key, value in keys.items()
    ]
    return build_run(load_scenario("fig2", overrides), "adaptive-robust")


def test_uncertainty_off_changes_nothing():
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    assert not run.uncertainty.active
    with_table = simulate(run.plant, run.controller, 0.1, uncertainty=Uncertainty()).arrays()
    again = build_run(load_scenario("fig2"), "adaptive-robust")
    without = simulate(again.plant, again.controller, 0.1).arrays()
    for name in COMPARED:
        np.testing.assert_array_equal(with_table[name], without[name], err_msg=name)


def test_the_controller_sees_the_noise_and_bias_the_log_keeps_the_truth():
    run = _noisy(force_noise=0.03, torque_noise=0.003, force_bias=(0.2, -0.1), seed=7)
    log = simulate(run.plant, run.controller, 0.1).arrays()
    nb = run.system.leader.nv
    seen = log["X"][:, nb:] + log["wrench_desired"]  # E_f + F_da: what the controller saw
    noise = run.uncertainty.settings(run.system.task, 100, 6)["noise"]
    expected = log["wrench"] + np.array([0.2, -0.1, 0.0]) + noise
    np.testing.assert_allclose(seen, expected, rtol=0, atol=1e-12)
    assert noise[:, :2].std() == pytest.approx(0.03, rel=0.2)
    assert noise[:, 2].std() == pytest.approx(0.003, rel=0.2)


def test_the_same_seed_gives_the_same_run_and_another_seed_another():
    runs = [_noisy(force_noise=0.03, seed=seed) for seed in (1, 1, 2)]
    logs = [simulate(r.plant, r.controller, 0.05).arrays()["tau_follower"] for r in runs]
    np.testing.assert_array_equal(logs[0], logs[1])
    assert np.abs(logs[0] - logs[2]).max() > 0


def test_encoder_quantisation_and_differenced_velocities():
    resolution = 1e-4
    run = _noisy(encoder_resolution=resolution)
    log = simulate(run.plant, run.controller, 0.05).arrays()
    seen = log["X"][:, :3] + log["q_desired"]  # E + q_db
    steps = seen / resolution
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    assert np.abs(seen - log["q_leader"]).max() <= resolution / 2 + 1e-12
    velocity = log["Y"][1:, :3]  # Edot + qd_db: the differenced positions
    assert np.isfinite(velocity).all()


def test_a_delay_shows_the_controller_older_measurements():
    run = _noisy(delay_periods=3)
    log = simulate(run.plant, run.controller, 0.05).arrays()
    seen = log["X"][:, :3] + log["q_desired"]
    np.testing.assert_allclose(seen[3:], log["q_leader"][:-3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(seen[:3], np.repeat(log["q_leader"][:1], 3, 0), atol=1e-12)


def test_torque_limits_clip_what_the_plant_holds():
    limits = (40.0, 30.0, 5.0, 40.0, 30.0, 5.0)
    run = _noisy(torque_limit=limits)
    log = simulate(run.plant, run.controller, 0.2).arrays()
    held = np.hstack([log["tau_leader"], log["tau_follower"]])
    assert np.all(np.abs(held) <= np.array(limits) + 1e-12)
    assert np.any(np.isclose(np.abs(held), limits))


def test_uncertainty_reaches_a_controller_run_in_python_too():
    run = _noisy(force_bias=(0.5, 0.0))
    mine = _as(run.controller, Mine)
    log = simulate(run.plant, mine, 0.02).arrays()
    seen = log["X"][:, 3:] + log["wrench_desired"]
    np.testing.assert_allclose(seen - log["wrench"], [[0.5, 0.0, 0.0]] * 20, atol=1e-12)


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ("uncertainty.force_noise=-1.0", "a finite number >= 0"),
        ("uncertainty.force_bias=[1.0]", "a list of 0 or 2 or 3 numbers"),
        ("uncertainty.delay_periods=1.5", "a whole number"),
    ],
)
def test_bad_uncertainty_keys_are_refused(override, expected):
    with pytest.raises(CoopCtrlError, match=expected):
        load_scenario("fig2", [override])


def test_a_torque_limit_of_the_wrong_length_is_refused():
    run = _noisy(torque_limit=(1.0, 2.0))
    expected = r"'uncertainty\.torque_limit' has 2 entries; expected 6, one per joint"
    with pytest.raises(CoopCtrlError, match=expected):
        simulate(run.plant, run.controller, 0.01)
