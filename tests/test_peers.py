"""benchmarks/peers.py gives its peers coopctrl's two-arm system and runs their loop.

Skipped where the optional extra is absent (``pip install -e '.[peers]'``; CI does not
install it). No timing is checked: the machine is shared and noisy.
"""

from __future__ import annotations

import importlib.util
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "peers.py"
#: Pinocchio and the peers compute M and the bias forces of the same model.
SAME_MODEL = 1e-12
PERIODS = 20


@pytest.fixture(scope="module")
def peers():
    spec = importlib.util.spec_from_file_location("peers", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["peers"] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def fig2(peers):
    from coopctrl.build import build_run
    from coopctrl.scenario import load_scenario

    config = load_scenario("fig2").override(["duration=0.05"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the disturbances never act
        return build_run(config, "adaptive-robust"), build_run(config, "adaptive-robust")


@pytest.mark.parametrize("name,module", [("mujoco", "mujoco"), ("drake", "pydrake")])
def test_peer_has_coopctrl_model_and_runs(peers, fig2, name, module) -> None:
    pytest.importorskip(module)
    run, fresh = fig2
    found, skipped = peers.make_peers(run, [name])
    assert not skipped
    peer = found[name]
    assert peers.model_difference(run, peer) < SAME_MODEL
    law = peers.ComputedTorque(run, peers.reference_of(fresh, PERIODS))
    start = peers.start_state(run)
    timed = peers.time_peer(peer, law, start, PERIODS)
    assert 0 < timed["law_s"] < timed["wall_s"]
    q, v = peer.state()
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(v))
    assert not np.array_equal(q, start[0])  # it moved
