"""How long a last-bit change of the start stays within 1e-9, and what it does to the metrics.

Run from the repository root:

    .venv/bin/python tests/data/measure_horizon.py [--seconds 3] [--metrics] [--cases ...]

For fig2 and fig3 (adaptive-robust; ``--cases ur5_box panda_box`` for the spatial ones) it
moves one start coordinate (each joint position of
either arm, up and down) by one ulp and reports the first time at which any signal that
tests/test_regression.py compares differs from the unperturbed run by more than 1e-9.
With ``--metrics`` it also runs the 10 s cases with each of these changes and with the
true object mass or Izz one ulp off, and reports the largest relative change of each
metric. These figures size the horizon of the whole-trajectory check and the tolerance
of the metrics check in tests/test_regression.py.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from coopctrl import experiment
from coopctrl.build import build_run
from coopctrl.experiment import execute
from coopctrl.scenario import load_scenario
from coopctrl.simulate import simulate

CASES = ("fig2", "fig3")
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
THRESHOLD = 1e-9


def perturbations(case: str) -> list[tuple[str, int, float]]:
    """(plant attribute, index, direction) for one ulp on every joint position of ``case``."""
    plant = build_run(load_scenario(case), CONTROLLER).plant
    return [
        (name, index, direction)
        for name in ("q_leader", "q_follower")
        for index in range(len(getattr(plant, name)))
        for direction in (np.inf, -np.inf)
    ]


def _run(case: str, seconds: float, change: tuple[str, int, float] | None) -> dict:
    run = build_run(load_scenario(case), CONTROLLER)
    if change is not None:
        name, index, direction = change
        q = getattr(run.plant, name)
        q[index] = np.nextafter(q[index], direction)
    return simulate(run.plant, run.controller, seconds).arrays()


def horizon(case: str, seconds: float) -> list[float]:
    """For each perturbation, the first time [s] a compared signal differs by > 1e-9."""
    base = _run(case, seconds, None)
    times = []
    for change in perturbations(case):
        log = _run(case, seconds, change)
        worst = np.zeros(len(base["t"]))
        for name in SIGNALS:
            difference = np.abs(log[name] - base[name]).reshape(len(worst), -1).max(axis=1)
            worst = np.maximum(worst, difference)
        beyond = np.flatnonzero(worst > THRESHOLD)
        times.append(float(base["t"][beyond[0]]) if beyond.size else float("inf"))
    return times


def _flatten(metrics: dict, prefix: str = "") -> dict[str, float]:
    flat = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{name}."))
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            flat[name] = float(value)
    return flat


def _perturbed_build(change: tuple[str, int, float]):
    """build_run with one start coordinate of the plant moved by one ulp."""

    def build(config, controller_name, **options):
        run = build_run(config, controller_name, **options)
        name, index, direction = change
        q = getattr(run.plant, name)
        q[index] = np.nextafter(q[index], direction)
        return run

    return build


def metric_spread(case: str) -> dict[str, float]:
    """Largest change of every metric (relative, or absolute where it is 0) over the
    one-ulp changes of the start and of the true mass and Izz."""
    config = load_scenario(case)
    base = _flatten(execute(config, CONTROLLER, figures=False).metrics)
    others = []
    for change in perturbations(case):
        experiment.build_run = _perturbed_build(change)
        try:
            others.append(_flatten(execute(config, CONTROLLER, figures=False).metrics))
        finally:
            experiment.build_run = build_run
    for key in ("object.mass", "object.Izz"):
        value = getattr(config.object, key.split(".")[1])
        if value is None:
            continue
        for direction in (np.inf, -np.inf):
            changed = config.override([f"{key}={float(np.nextafter(value, direction))!r}"])
            others.append(_flatten(execute(changed, CONTROLLER, figures=False).metrics))
    spread = dict.fromkeys(base, 0.0)
    for other in others:
        for name, reference in base.items():
            change = abs(other[name] - reference)
            spread[name] = max(spread[name], change / abs(reference) if reference else change)
    return spread


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--metrics", action="store_true")
    parser.add_argument("--cases", nargs="+", default=list(CASES))
    args = parser.parse_args(argv)
    for case in args.cases:
        times = horizon(case, args.seconds)
        print(f"{case}: first time beyond {THRESHOLD:g} per perturbation [s]: {times}")
        print(f"{case}: earliest {min(times):.3f} s")
        if args.metrics:
            spread = metric_spread(case)
            print(f"{case}: largest relative change of each metric:")
            print(json.dumps(spread, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
