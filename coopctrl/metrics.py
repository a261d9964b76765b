"""Numbers of a run: tracking and force errors, final estimates, eq 34, divergence."""

from __future__ import annotations

from typing import Any

import numpy as np

from .taskspace import PlanarTaskSpace, TaskSpace


def _rms(values: np.ndarray, axis: int = 0) -> np.ndarray:
    return np.sqrt(np.mean(values**2, axis=axis))


def compute_metrics(
    signals: dict[str, np.ndarray],
    parameter_names: list[str],
    wrench_labels: tuple[str, ...],
    diverged: bool,
    task: TaskSpace | None = None,
) -> dict[str, Any]:
    """metrics.json of a run (the keys are documented in the README).

    Without ``true_parameters`` and ``eq34`` (a plant that reports no truth) the
    truth-dependent numbers are None.

    ``task`` (planar by default) says how poses are compared: the position error is the
    distance of the object's frame from its desired place, the orientation error the
    angle between its orientation and the desired one (in space, |log3(R R_d^T)|).
    """
    if diverged or len(signals.get("t", ())) == 0:
        return {"diverged": True, "steps": len(signals.get("t", ()))}
    task = task or PlanarTaskSpace()
    distance = task.position_error(signals["object_pose"], signals["object_pose_desired"])
    force_error = signals["wrench"] - signals["wrench_desired"]
    orientation_error = task.orientation_error(
        signals["object_pose"], signals["object_pose_desired"]
    )
    metrics: dict[str, Any] = {
        "diverged": False,
        "duration_s": float(signals["t"][-1] - signals["t"][0]),
        "rms_position_error_m": float(_rms(distance)),
        "max_position_error_m": float(distance.max()),
        "rms_orientation_error_rad": float(_rms(orientation_error)),
        "rms_force_error": dict(zip(wrench_labels, _rms(force_error).tolist(), strict=True)),
        "max_force_error": dict(
            zip(wrench_labels, np.abs(force_error).max(axis=0).tolist(), strict=True)
        ),
        "rms_force_error_norm": float(_rms(np.linalg.norm(force_error, axis=1))),
        "rms_torque_leader": float(_rms(np.linalg.norm(signals["tau_leader"], axis=1))),
        "rms_torque_follower": float(_rms(np.linalg.norm(signals["tau_follower"], axis=1))),
        "eq34_max": None,
        "parameters": {},
    }
    if "eq34" in signals:
        metrics["eq34_max"] = {
            "leader": float(signals["eq34"][:, 0].max()),
            "follower": float(signals["eq34"][:, 1].max()),
        }
    estimate, truth = signals["estimate"], signals.get("true_parameters")
    if truth is None:
        # A plant that reports no truth: the estimates alone (metrics["no_truth"] says why).
        for index, name in enumerate(parameter_names):
            metrics["parameters"][name] = {
                "actual_final": None,
                "estimate_initial": float(estimate[0, index]),
                "estimate_final": float(estimate[-1, index]),
                "relative_error_final": None,
                "time_within_5_percent_s": None,
            }
        return metrics
    for index, name in enumerate(parameter_names):
        actual, final = float(truth[-1, index]), float(estimate[-1, index])
        metrics["parameters"][name] = {
            "actual_final": actual,
            "estimate_initial": float(estimate[0, index]),
            "estimate_final": final,
            "relative_error_final": abs(final - actual) / abs(actual) if actual else abs(final),
            "time_within_5_percent_s": _settling_time(
                signals["t"], estimate[:, index], truth[:, index]
            ),
        }
    return metrics


def _settling_time(t: np.ndarray, estimate: np.ndarray, actual: np.ndarray) -> float | None:
    """First time after which the estimate stays within 5 % of the actual value (or None)."""
    outside = np.abs(estimate - actual) > 0.05 * np.abs(actual)
    if outside[-1]:
        return None
    indices = np.flatnonzero(outside)
    return float(t[0]) if len(indices) == 0 else float(t[min(indices[-1] + 1, len(t) - 1)])
