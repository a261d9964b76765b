"""The compiled loop (core/*.cpp) against the Python modules that specify it.

tests/test_regression.py holds both loops to the recording made before any speed work;
here the compiled one is compared with the Python one directly: its Pinocchio twins of the
models, every controller, a divergence, a parameter change, bad states, and handing a run
from one loop to the other.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import warnings

import numpy as np
import pinocchio as pin
import pytest
from oracle import eq34_python, run_loop

from coopctrl import compiled
from coopctrl.build import build_run
from coopctrl.control import CooperativeController
from coopctrl.errors import CoopCtrlError, DimensionError, StateError
from coopctrl.plant import ParameterChange
from coopctrl.scenario import load_scenario
from coopctrl.simulate import simulate

TOLERANCE = 1e-9
#: The robust controllers amplify round-off tenfold every ~0.13 s (test_regression.py):
#: whole trajectories are compared up to here.
HORIZON = 0.5


def test_the_compiled_loop_is_built():
    # The project's own install (pyproject.toml + setup.py) must build it: a silent
    # fallback to Python would hide a broken build.
    assert compiled.available()


def _random_states(model: pin.Model, count: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield rng.uniform(-2, 2, model.nq), rng.uniform(-2, 2, model.nv), rng.normal(size=model.nv)


def _assert_twin(model: pin.Model, frames: list[int]) -> None:
    twin = compiled.arm_model(model, frames)
    data = model.createData()
    assert twin.nv == model.nv and twin.njoints == model.njoints
    rng = np.random.default_rng(1)
    for q, v, a in _random_states(model, 20):
        np.testing.assert_allclose(twin.rnea(q, v, a), pin.rnea(model, data, q, v, a), atol=1e-11)
        np.testing.assert_allclose(twin.aba(q, v, a), pin.aba(model, data, q, v, a), atol=1e-10)
        _assert_regressors(twin, model, q, v, a)
        for k, frame in enumerate(frames):
            # The plant's sensor path: a wrench [f; m] at the frame, in world axes, as
            # Pinocchio's external force, against tau + J^T W with its LWA Jacobian.
            wrench = rng.normal(size=6)
            pin.computeJointJacobians(model, data, q)
            jacobian = pin.getFrameJacobian(model, data, frame, pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(
                twin.aba_wrench(q, v, a, k, wrench),
                pin.aba(model, data, q, v, a + jacobian.T @ wrench),
                rtol=1e-10,
                atol=1e-10,
            )
            placement, jacobian = twin.frame_kinematics(k, q)
            pin.computeJointJacobians(model, data, q)
            expected = pin.updateFramePlacement(model, data, frame)
            np.testing.assert_allclose(placement, expected.homogeneous, atol=1e-13)
            np.testing.assert_allclose(
                jacobian,
                pin.getFrameJacobian(model, data, frame, pin.LOCAL_WORLD_ALIGNED),
                atol=1e-13,
            )


def _assert_regressors(twin, model: pin.Model, q, v, a) -> None:
    """The core's joint torque regressor is Pinocchio's, and its columns of a few bodies
    alone (what the adaptive law asks for) are exactly those blocks, the rest zero."""
    data = model.createData()
    expected = pin.computeJointTorqueRegressor(model, data, q, v, a)
    np.testing.assert_allclose(twin.regressor(q, v, a), expected, atol=1e-10)
    full = twin.regressor(q, v, a)
    for bodies in ([model.njoints - 1], [1], sorted({1, model.njoints - 1})):
        some = twin.body_regressors(q, v, a, bodies)
        columns = np.zeros(full.shape[1], dtype=bool)
        for body in bodies:
            columns[10 * (body - 1) : 10 * body] = True
        np.testing.assert_array_equal(some[:, columns], full[:, columns])
        assert not some[:, ~columns].any()


def test_twins_of_the_paper_models_match_pinocchio():
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    both = run.plant.system.combined()
    _assert_twin(both.model, [both.tool_frame_id, both.contact_frame_id])
    leader = run.controller.system.leader  # with the object folded in
    _assert_twin(leader.model, [leader.tool_frame_id])


def test_twin_of_unaligned_and_prismatic_joints_matches_pinocchio():
    model = pin.Model()
    rng = np.random.default_rng(3)
    joints = [
        pin.JointModelRevoluteUnaligned(*(np.array([1.0, 2.0, 2.0]) / 3)),
        pin.JointModelPY(),
        pin.JointModelPrismaticUnaligned(*(np.array([0.0, 0.6, 0.8]))),
        pin.JointModelRX(),
    ]
    parent = 0
    for index, joint in enumerate(joints):
        placement = pin.SE3(pin.rpy.rpyToMatrix(*rng.normal(size=3)), rng.normal(size=3))
        parent = model.addJoint(parent, joint, placement, f"j{index}")
        model.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
    model.armature[:] = [0.1, 0.0, 0.2, 0.05]
    tool = model.addFrame(
        pin.Frame("tool", parent, pin.SE3(np.eye(3), np.array([0.1, 0.2, 0.3])), pin.OP_FRAME)
    )
    _assert_twin(model, [tool])


def test_a_joint_it_does_not_take_is_refused_by_name():
    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(CoopCtrlError, match=r"ball.*JointModelSpherical"):
        compiled.arm_model(model, [])


def _both(case: str, controller: str, duration: float, overrides=(), config=None):
    config = (config or load_scenario(case)).override(list(overrides))
    logs = {}
    for engine in ("python", "compiled"):
        run = build_run(config, controller)
        log = run_loop(engine, run.plant, run.controller, duration)
        assert log.engine == engine
        logs[engine] = log
    return logs["python"], logs["compiled"]


def _assert_same(python, compiled_log, tolerance=TOLERANCE):
    assert python.size == compiled_log.size
    a, b = python.arrays(), compiled_log.arrays()
    assert set(a) == set(b)
    for name in a:
        np.testing.assert_allclose(b[name], a[name], rtol=0, atol=tolerance, err_msg=name)


@pytest.mark.parametrize(
    "controller", ["inverse-dynamics", "adaptive", "robust", "adaptive-robust"]
)
@pytest.mark.parametrize("case", ["fig2", "fig3"])
def test_both_loops_give_the_same_trajectory(case, controller):
    python, compiled_log = _both(case, controller, HORIZON)
    assert not python.diverged
    _assert_same(python, compiled_log)


def test_both_loops_agree_with_several_rk4_steps_per_period():
    # Two RK4 steps per period, across fig2's first disturbance pulse (2.0-2.5 s, moved
    # to the start here): the disturbance is read at each substep's start and middle.
    config = load_scenario("fig2", ["disturbance[0].start=0.05", "disturbance[0].end=0.25"])
    python, compiled_log = _both("fig2", "adaptive-robust", 0.3, ["plant_substeps=2"], config)
    _assert_same(python, compiled_log)
    # The pulse moved the leader off its reference: it was felt.
    quiet = _both("fig2", "adaptive-robust", 0.3, ["plant_substeps=2"])[1]
    moved = np.abs(compiled_log.arrays()["X"] - quiet.arrays()["X"]).max()
    assert moved > 1e-6


def test_a_divergence_stops_both_loops_at_the_same_period_with_the_same_message():
    # The adaptive law alone loses fig3 (the paper's panels need the robust term too).
    python, compiled_log = _both("fig3", "adaptive", 10.0)
    assert python.diverged and compiled_log.diverged
    assert compiled_log.message == python.message
    assert "sensor deflection" in python.message
    # Without the robust term nothing amplifies round-off: the whole run agrees.
    _assert_same(python, compiled_log, tolerance=1e-6)


def test_a_parameter_change_reaches_the_compiled_plant():
    # fig3's step of the true mass and inertia, moved early so that the run is short.
    python, compiled_log = _both("fig3", "inverse-dynamics", 0.4, ["object.step.t=0.2"])
    truth = compiled_log.arrays()["true_parameters"]
    t = compiled_log.arrays()["t"]
    changed = np.flatnonzero(np.any(truth != truth[0], axis=1))
    # Applied at the end of the period that ends at 0.2 s: the row at 0.2 s has it.
    assert changed.size and t[changed[0]] == pytest.approx(0.2, abs=1e-9)
    _assert_same(python, compiled_log)


@pytest.mark.parametrize("engine", ["python", "compiled"])
def test_a_measurement_that_is_not_finite_is_a_state_error(engine):
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    run.plant.v_follower[1] = np.nan
    with pytest.raises(StateError, match="v_follower"):
        run_loop(engine, run.plant, run.controller, 0.01)


def test_a_run_can_go_on_in_the_other_loop():
    # The compiled loop hands back the plant's state and time, Phat and the reference's
    # warm start, so that the Python loop continues the same run.
    config = load_scenario("fig2")
    whole = build_run(config, "adaptive-robust")
    expected = run_loop("python", whole.plant, whole.controller, 0.4).arrays()
    split = build_run(config, "adaptive-robust")
    first = run_loop("compiled", split.plant, split.controller, 0.2)
    assert split.plant.time == pytest.approx(0.2, abs=1e-12)
    reference = split.controller.leader_reference
    known, recent = reference.warm_start()
    assert known and len(recent) == 4  # the IK's warm start came back
    second = run_loop("python", split.plant, split.controller, 0.2)
    for name in ("q_leader", "v_follower", "wrench", "estimate", "tau_follower"):
        joined = np.concatenate([first.arrays()[name], second.arrays()[name]])
        np.testing.assert_allclose(joined, expected[name], rtol=0, atol=TOLERANCE, err_msg=name)


def test_a_subclass_that_overrides_nothing_runs_compiled():
    # A researcher's variant with only new attributes: nothing for the core to call back.
    run = build_run(load_scenario("fig2"), "adaptive-robust")

    class Mine(CooperativeController):
        """A variant that only adds a label."""

        label = "mine"

    mine = Mine.__new__(Mine)
    mine.__dict__.update(run.controller.__dict__)
    assert compiled.refusal(run.plant, mine) is None
    assert compiled.hooks(mine) == {}
    assert simulate(run.plant, mine, 0.01).engine == "compiled"


#: The spatial cases pass 1e-9 from 0.38 s on under a one-ulp change of the start
#: (tests/data/measure_horizon.py): whole trajectories are compared up to here.
SPATIAL_HORIZON = 0.2


@pytest.mark.parametrize("controller", ["inverse-dynamics", "adaptive-robust"])
@pytest.mark.parametrize("case", ["ur5_box", "panda_box"])
def test_both_loops_give_the_same_trajectory_in_space(case, controller):
    # Six-DOF arms with the SO(3)-log sensor; the Panda pair adds the damped pseudo-inverse
    # and null-space posture of a redundant follower and a leader with a held joint.
    python, compiled_log = _both(case, controller, SPATIAL_HORIZON)
    assert not python.diverged
    _assert_same(python, compiled_log)


def test_the_scenario_disturbance_in_batches_is_the_same_as_one_at_a_time():
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    disturbance = run.plant.disturbance
    times = np.linspace(0.0, 10.0, 4001)
    rows = disturbance.many(times)
    single = np.array([np.concatenate(disturbance(t)) for t in times])
    assert np.any(single != 0)
    np.testing.assert_allclose(rows, single, rtol=1e-15, atol=1e-15)


def test_progress_is_reported():
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    seen = []
    run_loop("compiled", run.plant, run.controller, 1.2, progress=seen.append)
    assert len(seen) >= 2 and seen == sorted(seen) and seen[-1] <= 1.2


def test_a_case_it_runs_warns_nothing():
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert simulate(run.plant, run.controller, 0.01).engine == "compiled"


#: Run before coopctrl is imported: the extension cannot be found, as after a failed build.
_WITHOUT_CORE = """
import importlib.abc, sys

class NoCore(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name == "coopctrl._loop":
            raise ImportError("No module named 'coopctrl._loop'")

sys.meta_path.insert(0, NoCore())
"""


def test_without_the_extension_a_run_is_refused_saying_how_to_get_it(tmp_path):
    # What an install whose build failed gets: no silent fallback (the wheel is the way).
    code = _WITHOUT_CORE + "from coopctrl.cli import main\nsys.exit(main())"
    command = [sys.executable, "-c", code, "run", "fig2", "--until", "0.01", "--out", str(tmp_path)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("coopctrl: error: coopctrl's core"), lines
    assert "is not built" in lines[0] and "binary wheel" in lines[0]
    assert not list(tmp_path.iterdir())  # nothing written


@pytest.mark.parametrize("engine", ["python", "compiled"])
def test_an_error_between_stretches_leaves_the_run_where_it_stopped(engine):
    # A parameter change is checked when it applies; the compiled loop applies it between
    # two stretches, and must still hand the state back as the Python loop leaves it.
    run = build_run(load_scenario("fig2"), "inverse-dynamics")
    plant = dataclasses.replace(run.plant, changes=[ParameterChange(0.05, {"object.mass": -1.0})])
    with pytest.raises(CoopCtrlError, match="mass"):
        run_loop(engine, plant, run.controller, 0.2)
    assert plant.time == pytest.approx(0.05, abs=1e-12)
    # The Python loop's state there, for both engines.
    again = build_run(load_scenario("fig2"), "inverse-dynamics")
    run_loop("python", again.plant, again.controller, 0.05)
    np.testing.assert_allclose(plant.state, again.plant.state, rtol=0, atol=TOLERANCE)


def _subclass(value):
    """``value`` as an instance of a trivial subclass of its class (a researcher's variant)."""
    variant = type(f"My{type(value).__name__}", (type(value),), {})
    copied = object.__new__(variant)
    copied.__dict__.update(value.__dict__)
    return copied


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        ("parameters", "the parameters are a MyParameterSet"),
        ("object_path", "the object's path is a MyTaskReference"),
    ],
)
def test_what_the_core_would_not_see_runs_the_controller_in_python(change, expected):
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    controller = run.controller
    if change == "parameters":
        controller.parameters = _subclass(controller.parameters)
    else:
        object.__setattr__(
            controller.leader_reference,
            "object_path",
            _subclass(controller.leader_reference.object_path),
        )
    assert expected in compiled.controller_in_python(controller)
    log = simulate(run.plant, controller, 0.01)  # the whole controller called back
    assert any(expected in part for part in log.python), log.python


def test_a_leader_reference_on_another_model_is_refused_before_the_run():
    # Its step is the core's (CooperativeController.step), whose IK runs on the
    # controller's own model: the run is refused, saying why, before it starts.
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    run.controller.leader_reference.system = run.controller.system.copy()
    with pytest.raises(CoopCtrlError, match="another model than the controller's"):
        simulate(run.plant, run.controller, 0.01)


def test_a_disturbance_of_the_wrong_shape_is_refused():
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    pulses = run.plant.disturbance

    class Transposed:
        def __call__(self, t):
            return pulses(t)

        def many(self, times):
            return pulses.many(times).T

    run.plant.disturbance = Transposed()
    with pytest.raises(DimensionError, match=r"one row of 6 torques .* got shape \(6, "):
        run_loop("compiled", run.plant, run.controller, 0.01)


def test_the_compiled_controller_never_reads_the_plant_truth():
    # Its twin models are built from the controller's nominal system; only the plant's twin
    # sees the truth. A 500 kg object in the plant changes nothing the controller commands
    # in the first period (same measurement), but does change where the plant goes.
    runs = [build_run(load_scenario("fig2"), "adaptive-robust") for _ in range(2)]
    runs[1].plant.system.leader.set_inertia(
        "object", pin.Inertia(500.0, np.zeros(3), np.diag([50.0, 50.0, 50.0]))
    )
    logs = [run_loop("compiled", run.plant, run.controller, 0.001) for run in runs]
    first, second = (log.arrays() for log in logs)
    for name in ("tau_leader", "tau_follower", "estimate", "U"):
        np.testing.assert_array_equal(first[name], second[name], err_msg=name)
    assert not np.allclose(runs[0].plant.v_leader, runs[1].plant.v_leader, rtol=0, atol=1e-6)


@pytest.mark.parametrize("case", ["fig3", "panda_box"])
def test_the_after_run_batches_match_python(case):
    # The object's pose and eq 34 after a compiled run come from the core
    # (core/monitor.cpp); the Python loop's come from TwoArmSystem and TruthMonitor.
    from coopctrl.simulate import Trajectory, TruthMonitor

    run = build_run(load_scenario(case), "adaptive-robust")
    log = run_loop("python", run.plant, run.controller, 0.3).arrays()
    q_b, q_a = log["q_leader"], log["q_follower"]
    fresh = build_run(load_scenario(case), "adaptive-robust")
    steps = 3
    trajectory = Trajectory(steps)
    trajectory.columns["t"] = np.zeros(steps)
    prepared = compiled.prepare(fresh.plant, fresh.controller, steps, trajectory)
    np.testing.assert_allclose(
        compiled.object_poses(prepared, q_b), run.plant.system.object_poses(q_b), atol=1e-12
    )
    monitor = TruthMonitor(run.plant, run.controller)
    evaluate = compiled.eq34_evaluator(prepared, run.plant.stiffness)
    np.testing.assert_allclose(
        monitor.eq34_rows(q_b, q_a, evaluate),  # the core's
        monitor.eq34_rows(q_b, q_a, eq34_python(monitor)),  # the oracle's
        rtol=1e-9,
        atol=1e-12,
    )
