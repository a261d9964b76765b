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
            columns["eq34"] = monitor.eq34_rows(q_leader, q_follower)
    return log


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
