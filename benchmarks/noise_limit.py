"""How well can an estimator that reads the contact wrench from the noisy sensor know
the object? The Cramér-Rao bound of issue 14's noise cases, beside what ``extended``
reaches.

With the sensor's noise n_k (white, standard deviation 0.03 N per force component and
0.003 N m per torque component, one draw per control period: ``extended.py``'s NOISE),
the leader's dynamics with the object read, at each period k,

    tau_b - (the arm's own terms) - J_c^T F_k  =  W_b(q_k, qd_k, qdd_k) theta - J_c^T n_k,

where F_k is the sensed wrench, J_c the Jacobian of the contact frame where the sensor's
wrench acts on the leader's body and the object (the task's rows, in which the noise is
drawn), and W_b the regressor of the adapted parameters theta
(coopctrl.parameters.ParameterSet.regressor). An unbiased estimator that takes the
wrench from this equation and its noisy reading, and is told everything else exactly
(the torques, the joint states, their accelerations, the disturbances), has at best the
covariance of the bound

    Cov(theta_hat) >= I^-1,   I = sum_k W_k^T (J_k^T Sigma J_k)^-1 W_k,

Sigma = diag of the noise variances, summed over the periods since the last change of
the true parameters (fig3's step at 2 s: only those tell about the final values). Being
told the accelerations can only help, so a real estimator of this kind does no better.
J_c must be square (the leader as many joints as the task has coordinates).

What the bound does not cover: the measurement has more than the noisy wrench. The
plant's noise model (coopctrl.uncertainty) corrupts the wrench and leaves its rate exact,
so an estimator that integrated the rate would know the wrench up to its start value
with no noise; and the follower's exact model and torques would give the wrench outside
the disturbances. A real cell has neither in that form, and no estimator here uses them
(the follower's force law, eq 18, does use the exact rate); the bound is the reference
for estimators of the paper's kind, not a limit of every estimator. Nor does it bound
a biased estimator (``extended`` is one: its noiseless error is not zero).

The bound is evaluated along the noiseless ``extended`` run of each case (the noisy runs
follow the same path to within millimetres) and compared with issue 14's target, the
noisy final error at most twice the noiseless one: for each parameter, the bound's
relative standard deviation, the target, and the chance that an estimator reaching the
bound exactly (unbiased, Gaussian) meets the target in all of ``extended.py``'s three
seeds.

Usage:
    .venv/bin/python benchmarks/noise_limit.py [--case fig2 --case fig3] [--until SECONDS]
        [--save benchmarks/results/noise_limit.json]
"""

from __future__ import annotations

import argparse
import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin
from _common import machine, save_json
from extended import NOISE, SEEDS

from coopctrl.build import build_run
from coopctrl.experiment import execute
from coopctrl.scenario import load_scenario

CASES = ("fig2", "fig3")


def noise_variances(overrides: Sequence[str], labels: Sequence[str]) -> np.ndarray:
    """The diagonal of Sigma, per wrench component (F_* forces, T_* torques)."""
    values = dict(item.split("=", 1) for item in overrides)
    force = float(values["uncertainty.force_noise"])
    torque = float(values["uncertainty.torque_noise"])
    return np.array([(force if label.startswith("F") else torque) ** 2 for label in labels])


def regression_rows(run, signals: dict[str, np.ndarray]) -> tuple[list, list]:
    """W_k and J_k (the contact's task Jacobian) of the leader's equation in the module's
    docstring, at the logged periods since the last change of the true parameters."""
    controller = run.controller
    system, parameters = controller.system, controller.parameters
    arm, task = system.leader, system.task
    if arm.nv != task.dim:
        raise SystemExit(
            f"the bound needs a square contact Jacobian: the leader has {arm.nv} joints,"
            f" the task {task.dim} coordinates"
        )
    t, q, v = signals["t"], signals["q_leader"], signals["v_leader"]
    a = np.gradient(v, t, axis=0)  # the bound is told the accelerations
    truth = signals["true_parameters"]
    columns = parameters.role_indices["leader"]
    rows, jacobians = [], []
    for k in np.flatnonzero(np.all(truth == truth[-1], axis=1)):
        W = np.zeros((arm.nv, len(parameters)))
        W[:, columns] = parameters.regressor("leader", arm, q[k], v[k], a[k])
        pin.computeJointJacobians(arm.model, arm.data, q[k])
        pin.updateFramePlacements(arm.model, arm.data)
        rows.append(W)
        jacobians.append(task.jacobian(arm.model, arm.data, system.contact_frame_id))
    return rows, jacobians


def fisher_information(rows: list, jacobians: list, variances: np.ndarray) -> np.ndarray:
    """I = sum_k W_k^T (J_k^T Sigma J_k)^-1 W_k for the noise variances (Sigma's diagonal)."""
    information = np.zeros((rows[0].shape[1],) * 2)
    for W, J in zip(rows, jacobians, strict=True):
        noise = J.T.dot(variances[:, None] * J)  # covariance of J_k^T n_k
        information += W.T.dot(np.linalg.solve(noise, W))
    return information


def measure(case: str, until: float | None) -> dict[str, Any]:
    """The bound, the noiseless and the noisy final errors of ``extended`` on ``case``."""
    base = [] if until is None else [f"duration={until}"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a cut run's steps and pulses that never act
        clean = execute(load_scenario(case, base), "extended", figures=False)
        noisy = [
            execute(
                load_scenario(case, [*base, *NOISE, f"uncertainty.seed={seed}"]),
                "extended",
                figures=False,
            ).metrics
            for seed in SEEDS
        ]
        run = build_run(load_scenario(case, base), "extended")
    clean_metrics = clean.metrics
    labels = run.controller.system.task.wrench_labels
    rows, jacobians = regression_rows(run, clean.signals)
    information = fisher_information(rows, jacobians, noise_variances(NOISE, labels))
    bound = np.sqrt(np.diag(np.linalg.inv(information)))
    truth = clean.signals["true_parameters"][-1]
    parameters: dict[str, Any] = {}
    for index, name in enumerate(run.controller.parameters.names):
        noiseless = clean_metrics["parameters"][name]["relative_error_final"]
        errors = [m["parameters"][name]["relative_error_final"] for m in noisy]
        sigma = float(bound[index] / abs(truth[index]))
        target = 2.0 * noiseless
        one = math.erf(target / (sigma * math.sqrt(2.0)))  # P(|Z| sigma <= target)
        parameters[name] = {
            "bound_relative_std": sigma,
            "noiseless_relative_error": noiseless,
            "noisy_relative_errors": errors,
            "target_relative_error": target,
            "target_over_bound": target / sigma,
            "noisy_over_bound": max(errors) / sigma,
            "chance_all_seeds_meet_target_at_bound": one ** len(SEEDS),
        }
    since = np.all(clean.signals["true_parameters"] == truth, axis=1)
    return {"periods": int(since.sum()), "parameters": parameters}


def main(argv: Sequence[str] | None = None) -> int:
    """Measure the cases asked for, print one line per parameter, save if asked."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--case", action="append", choices=CASES, help="default: both")
    parser.add_argument("--until", type=float, help="cut each run (a quick look)")
    parser.add_argument("--save", help="write the results to this JSON file")
    args = parser.parse_args(argv)
    results: dict[str, Any] = {"benchmark": "noise_limit", "machine": machine(), "noise": NOISE}
    for case in args.case or CASES:
        results[case] = measure(case, args.until)
        for name, p in results[case]["parameters"].items():
            print(
                f"{case} {name}: bound {100 * p['bound_relative_std']:.5f} %, noisy"
                f" {', '.join(f'{100 * e:.5f}' for e in p['noisy_relative_errors'])} %"
                f" ({p['noisy_over_bound']:.1f}x the bound), target (2x noiseless)"
                f" {100 * p['target_relative_error']:.5f} % = {p['target_over_bound']:.2f}x"
                f" the bound: an estimator at the bound meets it in all {len(SEEDS)} seeds"
                f" with probability {p['chance_all_seeds_meet_target_at_bound']:.2f}"
            )
    if args.save:
        save_json(args.save, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
