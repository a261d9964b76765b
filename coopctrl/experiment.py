"""Run a scenario with a controller and write its output folder (trajectory, metrics, figures)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .metrics import compute_metrics
from .runio import METRICS, save_run, write_json
from .scenario import build_run
from .simulate import simulate


def execute(
    config: dict[str, Any],
    controller_name: str,
    out: Path | None = None,
    *,
    progress: Callable[[float], None] | None = None,
    figures: bool = True,
) -> dict[str, Any]:
    """Simulate ``config`` with ``controller_name``; write to ``out`` if given; return metrics."""
    run = build_run(config, controller_name)
    log = simulate(run.plant, run.controller, run.duration, progress=progress)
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
    metrics = compute_metrics(
        signals, list(run.controller.parameters.names), task.wrench_labels, log.diverged
    )
    metrics["scenario"] = run.name
    metrics["controller"] = controller_name
    if log.diverged:
        metrics["message"] = log.message
    if out is not None:
        info = {
            "scenario": config,
            "controller": controller_name,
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
