"""The fast path must reproduce the trajectory recorded before any speed work (1e-9)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coopctrl.scenario import build_run, load_config
from coopctrl.simulate import simulate

DATA = Path(__file__).parent / "data"
TOLERANCE = 1e-9  # absolute, on every recorded signal


@pytest.mark.parametrize("case", ["fig2", "fig3"])
def test_trajectory_matches_recorded_samples(case):
    recorded = np.load(DATA / "regression_samples.npz")
    t = recorded[f"{case}/t"]
    run = build_run(load_config(case), "adaptive-robust")
    every = round((t[1] - t[0]) / run.controller.period)
    log = simulate(run.plant, run.controller, float(t[-1]) + run.controller.period).arrays()
    np.testing.assert_allclose(log["t"][::every][: len(t)], t, atol=1e-12)
    # Every signal the recorder kept (tests/data/record_regression.py names them).
    signals = [key.split("/", 1)[1] for key in recorded.files if key.startswith(f"{case}/")]
    assert len(signals) > 5
    for name in (s for s in signals if s != "t"):
        np.testing.assert_allclose(
            log[name][::every][: len(t)],
            recorded[f"{case}/{name}"],
            rtol=0,
            atol=TOLERANCE,
            err_msg=f"{case}: {name}",
        )
