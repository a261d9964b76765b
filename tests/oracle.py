"""The closed loop in Python: the oracle the core's loop is checked against.

This is the loop coopctrl ran in Python before the core (``core/loop.cpp``) took it
over; it drives coopctrl's plant through the oracle plant (``oracle_plant.py``: eq 1, 6
and 16 in Python, on the plant's own state, truth and disturbance), any other plant
through its own ``measure`` and ``step``, and the controller through the oracle controller
(``oracle_control.py``: eq 7, 17-18, 29 and 31-33, and ``extended``'s terms, in Python;
a controller whose class overrides ``step`` through that ``step``). Tests compare
the core's trajectory with this one to 1e-9 (test_compiled.py, test_hooks.py,
test_regression.py).
"""

from __future__ import annotations

import numpy as np
from oracle_control import oracle_step
from oracle_plant import OraclePlant

from coopctrl.compiled import overridden, plant_in_python
from coopctrl.control.cooperative import CooperativeController
from coopctrl.errors import DivergenceError, SingularityError
from coopctrl.simulate import LOGGED, Trajectory, TruthMonitor, truth_missing


def python_loop(plant, controller, duration: float) -> Trajectory:
    """:func:`coopctrl.simulate.simulate` with every step in Python."""
    steps = max(1, round(duration / controller.period))
    missing = truth_missing(plant)
    monitor = None if missing else TruthMonitor(plant, controller)
    log = Trajectory(steps, no_truth=missing, engine="python")
    times = log.columns["t"] = np.zeros(steps)
    unknown = np.full(len(controller.parameters), np.nan)
    packed = None
    # coopctrl's plant steps in Python (the oracle); another plant as it is.
    stepped = OraclePlant(plant) if plant_in_python(plant) is None else plant
    control = python_step(controller)
    for k in range(steps):
        m = stepped.measure()
        try:
            out = control(m)
        except (DivergenceError, SingularityError) as error:
            log.diverged, log.message = True, f"t = {m.t:.4f} s: {error}"
            break
        row = (
            m.q_leader,
            m.v_leader,
            m.q_follower,
            m.v_follower,
            m.wrench,
            m.wrench_rate,
            monitor.true_parameters(k) if monitor is not None else unknown,
            out.tau_leader,
            out.tau_follower,
            out.q_desired,
            out.wrench_desired,
            out.X,
            out.Y,
            out.U,
            out.estimate,
        )
        if packed is None:
            packed = log.pack(dict(zip(LOGGED, row, strict=True)))
        times[k] = m.t
        np.concatenate(row, out=packed[k])
        log.size = k + 1
        try:
            stepped.step(out.tau_leader, out.tau_follower, controller.period)
        except DivergenceError as error:
            log.diverged, log.message = True, str(error)
            break
    if log.size:
        columns, size = log.columns, log.size
        q_leader, q_follower = columns["q_leader"][:size], columns["q_follower"][:size]
        columns["object_pose"] = controller.system.object_poses(q_leader)
        if monitor is not None:
            columns["eq34"] = monitor.eq34_rows(q_leader, q_follower, eq34_python(monitor))
    return log


def eq34_python(monitor: TruthMonitor):
    """eq 34 for rows of joint positions and a true system, in Python (the function that
    :meth:`TruthMonitor.eq34_rows` takes; the core's is coopctrl.compiled.eq34_evaluator):
    max ||H_b*^-1 Hbar_b* - I|| and ||K_pp J_a (H_a^-1 Hbar_a - I) J_a^-1 K_pp^-1||."""
    nominal, scale = monitor.controller.system, monitor.plant.stiffness

    def evaluate(truth, q_leader: np.ndarray, q_follower: np.ndarray) -> np.ndarray:
        values = np.empty((len(q_leader), 2))
        arms = (
            (truth.leader, nominal.leader, q_leader),
            (truth.follower, nominal.follower, q_follower),
        )
        for column, (true_arm, nominal_arm, q) in enumerate(arms):
            H, H_bar = true_arm.mass_matrices(q), nominal_arm.mass_matrices(q)
            M = np.linalg.solve(H, H_bar) - np.eye(q.shape[1])
            if column == 1:
                # K_pp acts in task space; map through J_a: K J (H^-1 Hbar - I) J^-1 K^-1.
                J = truth.tool_jacobians(q)
                # A redundant arm: J^+ in place of J^-1, as in its control law.
                J_inv = np.linalg.inv(J) if J.shape[1] == J.shape[2] else np.linalg.pinv(J)
                M = (scale[:, None] * (J @ M @ J_inv)) / scale[None, :]
            values[:, column] = np.linalg.norm(M, 2, axis=(1, 2))
        return values

    return evaluate


def python_step(controller):
    """The controller's period in Python: the oracle's statement (oracle_control.py), or
    the controller's own ``step`` where its class overrides it (or is not coopctrl's)."""
    if not isinstance(controller, CooperativeController) or "step" in overridden(
        controller, CooperativeController
    ):
        return controller.step
    return lambda m: oracle_step(controller, m)


def run_loop(engine: str, plant, controller, duration: float, **options) -> Trajectory:
    """The oracle (``engine="python"``) or the core's loop (``"compiled"``) on one run."""
    if engine == "python":
        return python_loop(plant, controller, duration)
    from coopctrl.simulate import simulate

    return simulate(plant, controller, duration, **options)
