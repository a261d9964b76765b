"""Eq 26 (Lyapunov function), eq 32-34 (robust bounds) and eq 37 (ellipsoid)."""

from __future__ import annotations

import numpy as np
import pytest

from coopctrl.build import build_run
from coopctrl.control import RobustGains
from coopctrl.control.bounds import estimate_bounds
from coopctrl.control.lyapunov import ellipsoid, lyapunov
from coopctrl.experiment import execute
from coopctrl.scenario import load_scenario
from coopctrl.simulate import simulate


def test_lyapunov_matches_eq_26_written_out():
    rng = np.random.default_rng(7)
    X, Y = rng.normal(size=(4, 6)), rng.normal(size=(4, 6))
    P_err = rng.normal(size=(4, 2))
    C = np.r_[np.full(3, 6.0), np.full(3, 0.6)]
    G = np.r_[np.full(3, 10.0), np.full(3, 10.0)]
    Gamma = np.array([1 / 14.5, 1 / 3.0])
    for row in range(4):
        x, y, p = X[row], Y[row], P_err[row]
        expected = 0.5 * ((y + C * x) @ (y + C * x) + y @ y + 2 * x @ (G * x) + p @ (Gamma * p))
        got = lyapunov(X[row : row + 1], Y[row : row + 1], C, G, P_err[row : row + 1], Gamma)
        np.testing.assert_allclose(got[0], expected, rtol=1e-12)
    assert np.all(lyapunov(X, Y, C, G, P_err, Gamma) > 0)


def test_ellipsoid_shrinks_with_eps():
    radii = [ellipsoid(RobustGains(eps, 5.0, 2.0, 1.0), 6.0, 10.0) for eps in (0.1, 0.03, 1e-6)]
    assert radii[0].eta_x > radii[1].eta_x > radii[2].eta_x
    assert radii[0].eta_y > radii[1].eta_y > radii[2].eta_y
    assert radii[2].eta_x < 1e-3 and radii[2].eta_y < 1e-2


def test_bounds_vanish_with_exact_estimates_and_grow_with_uncertainty():
    config = load_scenario("fig2", ["estimate.initial=[20.0,3.0]"])
    exact = estimate_bounds(
        config, {"object.mass": (20.0, 20.0), "object.Izz": (3.0, 3.0)}, samples=8
    )
    assert exact["leader"].eq34_max < 1e-9
    assert exact["leader"].b2 < 1e-8 and exact["leader"].b3 < 1e-8
    wide = estimate_bounds(
        config, {"object.mass": (16.0, 24.0), "object.Izz": (2.5, 3.5)}, samples=8
    )
    assert 0 < wide["leader"].eq34_max < 1
    assert wide["leader"].b1 > exact["leader"].b1
    # A box that puts H*-bar beyond twice H* breaks eq 34: no finite rho exists.
    broken = estimate_bounds(config, {"object.mass": (2.0, 20.0)}, samples=8)
    assert broken["leader"].eq34_max > 1 and np.isinf(broken["leader"].b1)


def test_eq34_violation_warns():
    config = load_scenario("fig2", ["estimate.initial=[80.0,12.0]"])
    run = build_run(config, "inverse-dynamics")
    with pytest.warns(RuntimeWarning, match="eq 34"):
        log = simulate(run.plant, run.controller, 0.01)
    assert "eq 34" in log.eq34_warning


def test_run_metrics_hold_lyapunov_and_ellipsoid(tmp_path):
    config = load_scenario("fig2").override(["duration=0.3"])
    metrics = execute(config, "adaptive-robust", tmp_path, figures=False).metrics
    assert metrics["lyapunov"]["initial"] > 0
    for arm in ("leader", "follower"):
        region = metrics["ellipsoid_eq37"][arm]
        assert region["eta_x"] > 0 and 0 <= region["fraction_of_time_inside"] <= 1
    signals = np.load(tmp_path / "trajectory.npz")
    assert signals["lyapunov"].shape == signals["t"].shape


BOX = [
    'parameter_box.parameters=["object.mass", "object.Izz"]',
    "parameter_box.low=[19.0, 2.8]",
    "parameter_box.high=[21.0, 3.2]",
    "parameter_box.samples=8",
    "estimate.initial=[20.0, 3.0]",  # Pbar inside the box: eq 34 holds
]


def _gains(arm: str, bounds, factor: float) -> list[str]:
    """``robust.ARM.b1..b3`` set to ``factor`` times what eq 33 asks (at least 1e-6)."""
    need = (bounds[arm].b1, bounds[arm].b2, bounds[arm].b3)
    return [f"robust.{arm}.b{k}={float(max(factor * b, 1e-6))!r}" for k, b in enumerate(need, 1)]


def test_eq37_is_called_guaranteed_only_where_the_gains_meet_eq33_over_the_box():
    """With the box's b1..b3 (from eq 32-33 at its corners) raised 10 %, metrics.json
    calls eq 37's region guaranteed; with the leader's lowered 10 %, not the leader's."""
    from coopctrl.control.bounds import box_bounds

    bounds = box_bounds(load_scenario("fig2", BOX))
    assert bounds["leader"].eq34_max < 1 and bounds["leader"].b1 > 0
    above = _gains("leader", bounds, 1.1) + _gains("follower", bounds, 1.1)
    met = execute(load_scenario("fig2", BOX + above), "adaptive-robust", None, figures=False,
                  duration=0.05).metrics  # fmt: skip
    assert met["eq33"]["leader"]["satisfied"] and met["eq33"]["follower"]["satisfied"]
    assert met["eq33"]["box"] == {"object.mass": [19.0, 21.0], "object.Izz": [2.8, 3.2]}
    assert all(met["ellipsoid_eq37"][arm]["guaranteed"] for arm in ("leader", "follower"))
    below = _gains("leader", bounds, 0.9) + _gains("follower", bounds, 1.1)
    short = execute(load_scenario("fig2", BOX + below), "adaptive-robust", None, figures=False,
                    duration=0.05).metrics  # fmt: skip
    assert not short["eq33"]["leader"]["satisfied"] and short["eq33"]["follower"]["satisfied"]
    assert not short["ellipsoid_eq37"]["leader"]["guaranteed"]


def test_extended_calls_eq37_guaranteed_only_without_the_terms_it_does_not_cover():
    """Gains that meet eq 33 over the box make eq 37 a guarantee for ``extended`` only
    where its Lyapunov argument is the paper's: term 4 under fig2's pulses and a gated eq
    29 are not covered (docs/extended.md, term 4); with term 4 off it is."""
    from coopctrl.control.bounds import box_bounds

    bounds = box_bounds(load_scenario("fig2", BOX))
    above = _gains("leader", bounds, 1.1) + _gains("follower", bounds, 1.1)
    own = [item.replace("robust.", "extended.robust.", 1) for item in above]

    def regions(*extra: str) -> dict:
        scenario = load_scenario("fig2", [*BOX, *above, *own, *extra])
        metrics = execute(scenario, "extended", None, figures=False, duration=0.05).metrics
        assert metrics["eq33"]["leader"]["satisfied"] and metrics["eq33"]["follower"]["satisfied"]
        return metrics["ellipsoid_eq37"]

    pulses = regions()
    assert not pulses["leader"]["guaranteed"] and "term 4" in pulses["leader"]["reason"]
    gated = regions("extended.gate_adaptive=true")
    assert not gated["follower"]["guaranteed"] and "gate_adaptive" in gated["follower"]["reason"]
    plain = regions("extended.composite=0")
    assert all(plain[arm]["guaranteed"] for arm in ("leader", "follower"))
    assert "reason" not in plain["leader"]


def test_without_a_box_eq37_is_not_a_guarantee_and_a_box_where_eq34_fails_says_so():
    plain = execute(load_scenario("fig2"), "adaptive-robust", None, figures=False, duration=0.05)
    assert (
        plain.metrics["eq33"]["box"] is None
        and "no [parameter_box]" in (plain.metrics["eq33"]["reason"])
    )
    assert not plain.metrics["ellipsoid_eq37"]["leader"]["guaranteed"]
    wide = [*BOX[:1], "parameter_box.low=[5.0, 1.0]", "parameter_box.high=[40.0, 6.0]"]
    failing = execute(load_scenario("fig2", wide), "robust", None, figures=False, duration=0.05)
    leader = failing.metrics["eq33"]["leader"]
    assert leader["eq34_max"] >= 1 and leader["required"] is None and not leader["satisfied"]
    assert "eq 34 fails" in leader["reason"]


def test_the_box_bounds_are_computed_once_for_truths_inside_the_box():
    from coopctrl.control.bounds import box_bounds

    first = box_bounds(load_scenario("fig2", [*BOX, "object.mass=19.5"]))
    again = box_bounds(load_scenario("fig2", [*BOX, "object.mass=20.5", "object.Izz=3.1"]))
    other = box_bounds(load_scenario("fig2", [*BOX, "gains.K_pb=12.0"]))
    assert again is first and other is not first


def test_eq34_before_a_long_run_joins_samples_far_apart_by_seeding_solves():
    # fig2 stretched to 100 s: eq 34's 101 samples are 1 s apart, and each IK solve started
    # from the last failed to reach the leader's pose at 73 s (a user's trial).
    from coopctrl.control.bounds import eq34_along_path

    run = build_run(load_scenario("fig2", ["duration=100"]), "adaptive-robust")
    check = eq34_along_path(run)
    assert check["leader"].first_failure_s is None and 0 < check["leader"].worst < 1


def test_a_failed_solve_of_the_eq34_check_warns_and_the_run_still_starts(monkeypatch):
    from coopctrl import experiment
    from coopctrl.errors import ReachabilityError

    def unreachable(run):
        raise ReachabilityError("leader at t = 1.000 s: inverse kinematics did not reach")

    monkeypatch.setattr(experiment, "eq34_along_path", unreachable)
    with pytest.warns(UserWarning, match="eq 34 was not checked before the run: leader at"):
        result = execute(load_scenario("fig2"), "adaptive-robust", None, duration=0.05)
    assert not result.diverged
    assert result.metrics["eq34_prerun_warning"].startswith("eq 34 was not checked")
