"""What a Python override costs: fig2 (10 s, adaptive-robust) with one step in Python.

Run from the repository root:

    .venv/bin/python benchmarks/hooks.py [--repeats 5] [--save PATH] [--duration S]

In one run, interleaved, the median (and min-max spread) wall time of ``simulate`` for:

- ``compiled``: coopctrl's own classes, all in the core;
- ``adaptive_update``: an :class:`~coopctrl.control.adaptive.AdaptiveLaw` subclass whose
  ``advance`` is eq 29 written again in Python (the core calls it back every period);
- ``robust_term``: a controller subclass whose ``robust_term`` is eq 31 in Python (called
  twice a period);
- ``foreign_plant``: a plant that implements only PlantInterface (time, measure, step),
  wrapping coopctrl's own plant: the loop is compiled, the plant is called through Python
  each period (its own measure and step run in the core);
- ``controller_step``: a controller subclass that overrides its whole ``step`` (with
  ``super().step``, the core's single step called from Python): the core calls the whole
  controller back each period.

Each is given as times real time (simulated seconds per wall second) and as a ratio to
``compiled`` from the same run. The machine is shared and noisy: compare ratios.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
from _common import InterfacePlant

from coopctrl.build import build_run
from coopctrl.control import CooperativeController
from coopctrl.control.adaptive import AdaptiveLaw
from coopctrl.progress import Progress
from coopctrl.scenario import load_scenario
from coopctrl.simulate import simulate


class PythonLaw(AdaptiveLaw):
    """Eq 29 (explicit Euler) written again in Python: only the place it runs differs."""

    def advance(self, projected, dt):
        self.estimate = self.estimate + dt * (-self.rates * projected)
        return self.estimate


class PythonRobust(CooperativeController):
    """Eq 31-33 written again in Python."""

    def robust_term(self, arm, mu, X, Y):
        gains = self.robust_leader if arm == "leader" else self.robust_follower
        rho = gains.b1 + gains.b2 * np.linalg.norm(X) + gains.b3 * np.linalg.norm(Y)
        return (-rho / max(np.linalg.norm(mu), gains.eps)) * mu


class PythonStep(CooperativeController):
    """The whole controller's step overridden (by itself)."""

    def step(self, m):
        return super().step(m)


def _as(value, variant: type):
    copied = object.__new__(variant)
    copied.__dict__.update(value.__dict__)
    return copied


def _case(name: str, duration: float) -> float:
    """Wall seconds of one run of ``name`` (see the module docstring)."""
    run = build_run(load_scenario("fig2"), "adaptive-robust")
    plant, controller = run.plant, run.controller
    if name == "adaptive_update":
        controller.law = _as(controller.law, PythonLaw)
    elif name == "robust_term":
        controller = _as(controller, PythonRobust)
    elif name == "foreign_plant":
        plant = InterfacePlant(plant)  # PlantInterface only, no truth
    elif name == "controller_step":
        controller = _as(controller, PythonStep)
    start = time.perf_counter()
    log = simulate(plant, controller, duration)
    wall = time.perf_counter() - start
    if (name == "compiled") == bool(log.python) or log.diverged:
        raise RuntimeError(f"{name}: called back {log.python}, diverged={log.diverged}")
    return wall


CASES = ("compiled", "adaptive_update", "robust_term", "foreign_plant", "controller_step")


def measure(repeats: int, duration: float) -> dict:
    walls: dict[str, list[float]] = {name: [] for name in CASES}
    with Progress(repeats * len(CASES), "hooks") as bar:
        for _ in range(repeats):
            for name in CASES:  # interleaved: each repeat runs every case once
                walls[name].append(_case(name, duration))
                bar.update()
    base = float(np.median(walls["compiled"]))
    results = {}
    for name, samples in walls.items():
        median = float(np.median(samples))
        results[name] = {
            "wall_median_s": median,
            "wall_min_s": float(min(samples)),
            "wall_max_s": float(max(samples)),
            "real_time_factor": duration / median,
            "wall_vs_compiled": median / base,
        }
    return {
        "case": "fig2 adaptive-robust",
        "duration_s": duration,
        "repeats": repeats,
        "machine": platform.processor() or platform.machine(),
        "python": sys.version.split()[0],
        "results": results,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--save", type=Path)
    args = parser.parse_args(argv)
    report = measure(args.repeats, args.duration)
    header = ("case", "median s", "spread s", "x real time", "vs compiled")
    print(f"{header[0]:18s} {header[1]:>9s} {header[2]:>15s} {header[3]:>12s} {header[4]:>12s}")
    for name, row in report["results"].items():
        spread = f"{row['wall_min_s']:.3f}-{row['wall_max_s']:.3f}"
        print(
            f"{name:18s} {row['wall_median_s']:9.3f} {spread:>15s}"
            f" {row['real_time_factor']:12.1f} {row['wall_vs_compiled']:12.2f}"
        )
    if args.save:
        args.save.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
