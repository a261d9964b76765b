"""Record the trajectory samples that tests/test_regression.py holds the fast path to.

Run once, before speed work, from the repository root:

    .venv/bin/python tests/data/record_regression.py

It simulates the first 3 s of fig2 (through the disturbance pulses) and fig3 (through the
parameter step) with adaptive-robust, and keeps every 100th control period.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coopctrl.scenario import build_run, load_config
from coopctrl.simulate import simulate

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
SECONDS = 3.0  # [s] simulated of each case
EVERY = 100  # keep one control period in this many


def record(case: str) -> dict[str, np.ndarray]:
    run = build_run(load_config(case), "adaptive-robust")
    log = simulate(run.plant, run.controller, SECONDS).arrays()
    return {f"{case}/{name}": log[name][::EVERY] for name in ("t", *SIGNALS)}


if __name__ == "__main__":
    samples = {}
    for case in ("fig2", "fig3"):
        samples.update(record(case))
    path = Path(__file__).with_name("regression_samples.npz")
    np.savez_compressed(path, **samples)
    print(f"wrote {path}")
