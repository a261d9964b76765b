"""Run a scenario with a controller and write its output folder (trajectory, metrics, figures)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .control.consistency import consistency_violations
from .control.lyapunov import ellipsoid, lyapunov
from .errors import GainError
from .metrics import compute_metrics
from .runio import METRICS, save_run, write_json
from .scenario import Run, build_run
from .simulate import simulate


def execute(
    config: dict[str, Any],
    controller_name: str,
    out: Path | None = None,
    *,
    progress: Callable[[float], None] | None = None,
    figures: bool = True,
    duration: float | None = None,
    engine: str = "auto",
) -> dict[str, Any]:
    """Simulate ``config`` with ``controller_name``; write to ``out`` if given; return metrics.

    ``duration`` [s] stops the run early: the first seconds of the scenario's motion
    (whereas ``--set duration=...`` makes the whole motion happen in that time).
    ``engine`` picks the loop (:func:`~coopctrl.simulate.simulate`); the metrics say which ran.
    """
    run = build_run(config, controller_name)
    if duration is not None and not duration >= run.controller.period:
        raise GainError(
            f"the run must last at least one control period ({run.controller.period:g} s),"
            f" got {duration!r} s"
        )
    log = simulate(
        run.plant,
        run.controller,
        run.duration if duration is None else duration,
        progress=progress,
        engine=engine,
    )
    signals = log.arrays()
    if len(signals.get("t", ())):
        signals["object_pose_desired"] = np.array(
            [run.object_path.evaluate(t)[0] for t in signals["t"]]
        )
        windows = run.disturbance_windows
        signals["disturbance_active"] = np.array(
            [any(start <= t < end for start, end, _ in windows) for t in signals["t"]]
        )
    task = run.plant.system.task
    lyapunov_summary = _lyapunov(run, signals)
    metrics = compute_metrics(
        signals, list(run.controller.parameters.names), task.wrench_labels, log.diverged, task
    )
    metrics["path_check"] = run.path_report.as_dict()
    if len(signals.get("t", ())):
        # Logged estimates outside the physically consistent set (issue 14).
        metrics["consistency_violations"] = consistency_violations(
            run.controller.parameters, run.controller.system, signals["estimate"]
        )
    metrics.update(lyapunov_summary)
    if log.eq34_warning:
        metrics["eq34_warning"] = log.eq34_warning
    metrics["scenario"] = run.name
    metrics["controller"] = controller_name
    metrics["engine"] = log.engine
    if log.diverged:
        metrics["message"] = log.message
    if out is not None:
        info = {
            "scenario": config,
            "controller": controller_name,
            "engine": log.engine,
            "diverged": log.diverged,
            "message": log.message,
            "control_period": run.controller.period,
            "parameter_names": list(run.controller.parameters.names),
            "pose_labels": list(task.pose_labels),
            "wrench_labels": list(task.wrench_labels),
            "sensor_stiffness": run.plant.stiffness,
            "disturbance_windows": [list(w) for w in run.disturbance_windows],
            "parameter_change_times": run.change_times,
        }
        save_run(out, info, signals)
        write_json(out / METRICS, metrics)
        if figures and not log.diverged:
            from .plots import plot_run

            plot_run(out, signals, info)
    return metrics


def _lyapunov(run: Run, signals: dict[str, np.ndarray]) -> dict[str, Any]:
    """V(t) of eq 26 into ``signals``; the ellipsoid of eq 37 and time spent inside it."""
    controller = run.controller
    if not len(signals.get("t", ())):
        return {}
    nb = controller.system.leader.nv
    na = controller.system.task.dim  # the follower's errors live in task space
    position, force = controller.position_gains, controller.force_gains
    damping = np.r_[np.full(nb, position.K_db), np.full(na, force.K_df)]
    stiffness = np.r_[np.full(nb, position.K_pb), np.full(na, force.K_pf)]
    rates = np.asarray(run.rates, dtype=float)
    error = signals["estimate"] - signals["true_parameters"]
    gamma = 1.0 / rates if rates.size == error.shape[1] else np.zeros(error.shape[1])
    signals["lyapunov"] = lyapunov(signals["X"], signals["Y"], damping, stiffness, error, gamma)
    summary: dict[str, Any] = {
        "lyapunov": {
            "initial": float(signals["lyapunov"][0]),
            "final": float(signals["lyapunov"][-1]),
            "max": float(signals["lyapunov"].max()),
        }
    }
    if controller.robust:
        regions = {}
        for arm, rows, gains, K_d, K_p in (
            ("leader", slice(0, nb), controller.robust_leader, position.K_db, position.K_pb),
            ("follower", slice(nb, nb + na), controller.robust_follower, force.K_df, force.K_pf),
        ):
            region = ellipsoid(gains, K_d, K_p)
            inside = (np.linalg.norm(signals["X"][:, rows], axis=1) <= region.eta_x) & (
                np.linalg.norm(signals["Y"][:, rows], axis=1) <= region.eta_y
            )
            regions[arm] = {
                "eta_x": region.eta_x,
                "eta_y": region.eta_y,
                "fraction_of_time_inside": float(inside.mean()),
            }
        summary["ellipsoid_eq37"] = regions
    return summary
