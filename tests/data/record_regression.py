"""Record what tests/test_regression.py holds the fast path to, with the code of the time.

Run from the repository root, before speed work:

    .venv/bin/python tests/data/record_regression.py [--samples] [--steps] [--metrics]
        [--group planar|spatial]

(no flag: all three). Each part is a separate file, so that one can be recorded without
touching the others. ``--group planar`` (the default) records fig2 and fig3 into
``regression_*``; ``--group spatial`` records ur5_box and panda_box into
``regression_spatial_*`` (recorded at 39c9432, before the one-core work: the Python loop,
which then ran every spatial case):

- ``--samples``, ``regression_samples.npz``: the first 3 s of fig2 (through the
  disturbance pulses) and fig3 (through the parameter step) with adaptive-robust, every
  100th control period, as ``simulate`` logs it.
- ``--steps``, ``regression_steps.npz``: one-period transitions at every 20th period of
  the full 10 s of both cases, plus the periods next to the parameter step of fig3. For
  period k it keeps the complete state going in (``in/...``: time, q and v of both arms,
  the estimate Phat, the leader reference's IK warm start ``q_guess``, the plant's true
  parameters) and what that period produces (``out/...``: the measurement's wrench and
  rate, the controller's torques, X, Y, U, q_db, F_da, Phat after the update, the warm
  start after it, the plant's time, state, true parameters, wrench and rate after the
  period). The loop is ``simulate`` itself; the steps are observed, not re-run.
- ``--metrics``, ``regression_metrics.json``: ``coopctrl.experiment.execute`` of the
  10 s runs (the numbers ``coopctrl reproduce`` writes to metrics.json).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from coopctrl.build import build_run
from coopctrl.experiment import execute
from coopctrl.scenario import load_scenario
from coopctrl.simulate import simulate

HERE = Path(__file__).parent
#: The cases of each group, and the prefix of its files.
GROUPS = {
    "planar": (("fig2", "fig3"), "regression"),
    "spatial": (("ur5_box", "panda_box"), "regression_spatial"),
}
CONTROLLER = "adaptive-robust"

SIGNALS = (
    "q_leader",
    "v_leader",
    "q_follower",
    "v_follower",
    "wrench",
    "wrench_rate",
    "tau_leader",
    "tau_follower",
    "estimate",
)
SECONDS = 3.0  # [s] simulated of each case for the samples
EVERY = 100  # keep one control period in this many

STEP_EVERY = 20  # one transition in this many periods, over the whole run
#: Periods next to the parameter steps (fig3 at 2 s: period 2000 starts with the new truth;
#: the spatial cases at 5 s) and the last period.
STEP_EXTRA = {
    "fig2": (1999, 2000, 2001, 9999),
    "fig3": (1999, 2000, 2001, 9999),
    "ur5_box": (4999, 5000, 5001, 9999),
    "panda_box": (4999, 5000, 5001, 9999),
}
#: The plant's state, read from its public attributes.
PLANT_STATE = ("q_leader", "v_leader", "q_follower", "v_follower")
#: What one period's ControlOutput carries besides the estimate before the update.
OUTPUTS = ("tau_leader", "tau_follower", "q_desired", "wrench_desired", "X", "Y", "U")


def record(case: str) -> dict[str, np.ndarray]:
    run = build_run(load_scenario(case), CONTROLLER)
    log = simulate(run.plant, run.controller, SECONDS).arrays()
    return {f"{case}/{name}": log[name][::EVERY] for name in ("t", *SIGNALS)}


def record_steps(case: str) -> dict[str, np.ndarray]:
    """The transitions of ``case`` at the sampled periods, observed inside ``simulate``."""
    run = build_run(load_scenario(case), CONTROLLER)
    plant, controller = run.plant, run.controller
    steps = round(run.duration / controller.period)
    wanted = set(range(0, steps, STEP_EVERY)) | {k for k in STEP_EXTRA[case] if k < steps}
    rows: dict[str, list[np.ndarray]] = {}
    counter = {"k": -1}
    pending: dict[str, np.ndarray] = {}
    controller_step, plant_step = controller.step, plant.step

    def keep(name: str, value) -> None:
        rows.setdefault(name, []).append(np.array(value, dtype=float, copy=True))

    def truth() -> np.ndarray:
        return controller.parameters.values(plant.system)

    def observed_controller_step(m):
        counter["k"] += 1
        if counter["k"] not in wanted:
            return controller_step(m)
        pending.clear()
        pending["k"] = np.array(counter["k"], dtype=float)
        pending["in/t"] = np.array(plant.time)
        for name in PLANT_STATE:
            pending[f"in/{name}"] = getattr(plant, name).copy()
        pending["in/estimate"] = controller.estimate
        pending["in/q_guess"] = controller.leader_reference.q_guess.copy()
        pending["in/true_parameters"] = truth()
        out = controller_step(m)
        pending["out/wrench"] = m.wrench.copy()
        pending["out/wrench_rate"] = m.wrench_rate.copy()
        for name in OUTPUTS:
            pending[f"out/{name}"] = getattr(out, name).copy()
        pending["out/estimate"] = controller.estimate
        pending["out/q_guess"] = controller.leader_reference.q_guess.copy()
        return out

    def observed_plant_step(tau_leader, tau_follower, duration):
        plant_step(tau_leader, tau_follower, duration)
        if not pending:
            return
        pending["out/t"] = np.array(plant.time)
        for name in PLANT_STATE:
            pending[f"out/{name}"] = getattr(plant, name).copy()
        pending["out/true_parameters"] = truth()
        after = plant.measure()
        pending["out/wrench_next"] = after.wrench.copy()
        pending["out/wrench_rate_next"] = after.wrench_rate.copy()
        for name, value in pending.items():
            keep(name, value)
        pending.clear()

    controller.step = observed_controller_step
    plant.step = observed_plant_step
    log = simulate(plant, controller, run.duration)
    if log.diverged:
        raise RuntimeError(f"{case} diverged: {log.message}")
    return {f"{case}/{name}": np.stack(values) for name, values in rows.items()}


def record_metrics(case: str) -> dict:
    """metrics.json of the 10 s run of ``case``."""
    return execute(load_scenario(case), CONTROLLER, figures=False).metrics


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", action="store_true", help="regression_samples.npz")
    parser.add_argument("--steps", action="store_true", help="regression_steps.npz")
    parser.add_argument("--metrics", action="store_true", help="regression_metrics.json")
    parser.add_argument("--group", choices=sorted(GROUPS), default="planar")
    args = parser.parse_args(argv)
    cases, prefix = GROUPS[args.group]
    every = not (args.samples or args.steps or args.metrics)
    if every or args.samples:
        samples = {}
        for case in cases:
            samples.update(record(case))
        path = HERE / f"{prefix}_samples.npz"
        np.savez_compressed(path, **samples)
        print(f"wrote {path}")
    if every or args.steps:
        transitions = {}
        for case in cases:
            transitions.update(record_steps(case))
        path = HERE / f"{prefix}_steps.npz"
        np.savez_compressed(path, **transitions)
        print(f"wrote {path}")
    if every or args.metrics:
        path = HERE / f"{prefix}_metrics.json"
        metrics = {case: record_metrics(case) for case in cases}
        path.write_text(json.dumps(metrics, indent=2) + "\n")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
