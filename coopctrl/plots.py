"""Figures laid out like the paper's panels (Fig. 2, Fig. 3).

``forces_errors.png``: the sensor wrench above (measured solid, desired dashed; planar:
T_z, F_x, F_y as in the paper, spatial: F_x ... T_z) and the object's position errors
E_x, E_y (, E_z) below, in space also its orientation error |log3(R R_d^T)|;
``estimates.png``: estimated against actual parameters (actual dashed), as panels (c).
Disturbance windows are shaded and parameter steps dotted, within the run's time span.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

_UNITS = {"F_x": "N", "F_y": "N", "F_z": "N", "T_x": "N m", "T_y": "N m", "T_z": "N m"}


def _mark_events(axis, info: dict[str, Any], end_time: float = np.inf) -> None:
    for start, end, _ in info.get("disturbance_windows", []):
        if start < end_time:
            axis.axvspan(start, min(end, end_time), color="tab:red", alpha=0.08, lw=0)
    for t in info.get("parameter_change_times", []):
        if t <= end_time:
            axis.axvline(t, color="tab:purple", lw=0.8, ls=":")


def plot_run(folder: Path, signals: dict[str, np.ndarray], info: dict[str, Any]) -> list[Path]:
    """Write the run's figures into ``folder``; returns their paths."""
    t = signals["t"]
    labels = info["wrench_labels"]
    title = f"{info['scenario'].get('name', '')}: {info['controller']}"
    planar = list(labels) == ["F_x", "F_y", "T_z"]
    order = (
        [labels.index(name) for name in ("T_z", "F_x", "F_y")]
        if planar
        else list(range(len(labels)))
    )
    positions = [label for label in info.get("pose_labels", ("x", "y")) if label in "xyz"]
    rows = len(order) + len(positions) + (0 if planar else 1)
    figure, axes = plt.subplots(rows, 1, figsize=(7, max(9, 1.3 * rows)), sharex=True)
    for axis, index in zip(axes, order, strict=False):
        axis.plot(t, signals["wrench"][:, index], lw=1.0, label="measured")
        axis.plot(t, signals["wrench_desired"][:, index], "k--", lw=0.8, label="desired")
        axis.set_ylabel(f"{labels[index]} [{_UNITS.get(labels[index], '')}]")
        _mark_events(axis, info, t[-1])
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(title)
    n = len(positions)
    error = signals["object_pose"][:, :n] - signals["object_pose_desired"][:, :n]
    names = [f"E_{label}" for label in positions]
    for axis, column, name in zip(axes[len(order) : len(order) + n], range(n), names, strict=True):
        axis.plot(t, error[:, column], lw=1.0)
        axis.set_ylabel(f"{name} [m]")
        _mark_events(axis, info, t[-1])
    if not planar:
        from .taskspace import SpatialTaskSpace

        angle = SpatialTaskSpace().orientation_error(
            signals["object_pose"], signals["object_pose_desired"]
        )
        axes[-1].plot(t, angle, lw=1.0)
        axes[-1].set_ylabel("|E_R| [rad]")
        _mark_events(axes[-1], info, t[-1])
    axes[-1].set_xlabel("t [s]")
    axes[-1].set_xlim(t[0], t[-1])
    figure.tight_layout()
    paths = [folder / "forces_errors.png"]
    figure.savefig(paths[0], dpi=110)
    plt.close(figure)
    names = info.get("parameter_names", [])
    if names:
        figure, axes = plt.subplots(len(names), 1, figsize=(7, 2.2 * len(names) + 0.6), sharex=True)
        axes = np.atleast_1d(axes)
        for index, (axis, name) in enumerate(zip(axes, names, strict=True)):
            axis.plot(t, signals["estimate"][:, index], lw=1.2, label="estimate")
            axis.plot(t, signals["true_parameters"][:, index], "k--", lw=1.0, label="actual")
            axis.set_ylabel(name)
            _mark_events(axis, info, t[-1])
        axes[0].legend(loc="lower right", fontsize=8)
        axes[0].set_title(f"{title}: estimated vs actual")
        axes[-1].set_xlabel("t [s]")
        figure.tight_layout()
        paths.append(folder / "estimates.png")
        figure.savefig(paths[-1], dpi=110)
        plt.close(figure)
    return paths
