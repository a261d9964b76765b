"""Figures of a run, and the paper's Fig. 2 and Fig. 3 from two runs.

Per run: ``forces_errors.png`` (planar: T_z, F_x, F_y measured solid and desired dashed,
then the object's position errors E_x, E_y in mm); in space the same on three pages,
``forces.png`` (F_x, F_y, F_z), ``torques.png`` (T_x, T_y, T_z) and ``pose_errors.png``
(E_x, E_y, E_z in mm and the orientation error |log3(R R_d^T)| in mrad); ``estimates.png``,
estimated against actual parameters (actual dashed), as panels (c). :func:`plot_paper_figure`
lays out the paper's figure: panels (a) inverse dynamics, (b) adaptive-robust, (c) the
estimates, side by side, (a) and (b) on shared y-limits. Disturbance windows are shaded and
parameter steps dotted, both named in the legend. A diverged run's figures end at the
divergence, marked by a red line and named in the title.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

Signals = dict[str, np.ndarray]
Info = dict[str, Any]

_UNITS = {"F": "N", "T": "N m"}
#: Units of inertial parameters by kind (coopctrl.parameters): mass, first moments, inertia.
_PARAMETER_UNITS = {"mass": "kg", "mx": "kg m", "my": "kg m", "mz": "kg m"}
_DISTURBANCE = {"color": "tab:red", "alpha": 0.08, "lw": 0}
_STEP = {"color": "tab:purple", "lw": 0.8, "ls": ":"}
_DIVERGED = {"color": "tab:red", "lw": 1.5, "ls": "-"}
_MEASURED = {"lw": 1.0, "color": "tab:blue"}
_DESIRED = {"lw": 0.8, "color": "k", "ls": "--"}
_ACTUAL = {"lw": 1.0, "color": "k", "ls": "-."}
_MM = 1e3  # [mm/m]
_MRAD = 1e3  # [mrad/rad]
_DPI = 110
#: A run's page of stacked panels is laid out by hand [in], in the bands that constrained
#: layout gave the shipped cases (which measured every panel twice before each draw):
#: the title's band, the gap between panels, the right margin (room for a time tick at
#: the axis's end), the time axis's band below the panels and the legend's below it. The
#: left margin is the y axis that reaches furthest left plus _PAD.
_TITLE_BAND, _TITLE_Y = 0.29, 0.04
_GAP, _RIGHT, _PAD = 0.13, 0.15, 0.04
_TIME_BAND, _LEGEND_BAND = 0.47, 0.29


def _wrench_unit(label: str) -> str:
    return _UNITS[label[0]]


def _parameter_label(name: str) -> str:
    """``object.mass`` -> ``object.mass [kg]``; inertia kinds in kg m²."""
    kind = name.rsplit(".", 1)[-1]
    return f"{name} [{_PARAMETER_UNITS.get(kind, 'kg m²')}]"


def _mark_events(axis: Axes, info: Info, end_time: float = np.inf) -> None:
    for start, end, _ in info.get("disturbance_windows", []):
        if start < end_time:
            axis.axvspan(start, min(end, end_time), **_DISTURBANCE)
    for t in info.get("parameter_change_times", []):
        if t <= end_time:
            axis.axvline(t, **_STEP)
    if info.get("diverged_at_s") is not None:
        axis.axvline(info["diverged_at_s"], **_DIVERGED)


def _event_handles(info: Info, end_time: float) -> list[Any]:
    """Legend entries for the shading and the step line that the run's span shows."""
    handles = []
    if any(start < end_time for start, _, _ in info.get("disturbance_windows", [])):
        handles.append(Patch(facecolor="tab:red", alpha=0.2, label="disturbance"))
    if any(t <= end_time for t in info.get("parameter_change_times", [])):
        handles.append(Line2D([], [], **_STEP, label="parameter step"))
    if info.get("diverged_at_s") is not None:
        handles.append(Line2D([], [], **_DIVERGED, label="diverged"))
    return handles


def _signal_handles() -> list[Any]:
    return [
        Line2D([], [], **_MEASURED, label="measured"),
        Line2D([], [], **_DESIRED, label="desired"),
    ]


def _position_errors(signals: Signals, info: Info) -> tuple[list[str], np.ndarray]:
    """Names (E_x, E_y, E_z) and values [mm] of the object's position errors."""
    positions = [label for label in info.get("pose_labels", ("x", "y")) if label in "xyz"]
    n = len(positions)
    error = signals["object_pose"][:, :n] - signals["object_pose_desired"][:, :n]
    return [f"E_{label}" for label in positions], _MM * error


def _orientation_error(signals: Signals) -> np.ndarray:
    """|log3(R R_d^T)| of the spatial object pose [mrad]."""
    from .taskspace import SpatialTaskSpace

    angle = SpatialTaskSpace().orientation_error(
        signals["object_pose"], signals["object_pose_desired"]
    )
    return _MRAD * np.asarray(angle)


def _run_panels(signals: Signals, info: Info) -> list[tuple[str, np.ndarray, np.ndarray | None]]:
    """Every panel of a run: (axis label with unit, values, desired values or None).

    Planar wrenches in the paper's order T_z, F_x, F_y, then the position errors.
    """
    labels = list(info["wrench_labels"])
    order = ["T_z", "F_x", "F_y"] if labels == ["F_x", "F_y", "T_z"] else labels
    panels = []
    for label in order:
        index = labels.index(label)
        panels.append(
            (
                f"{label} [{_wrench_unit(label)}]",
                signals["wrench"][:, index],
                signals["wrench_desired"][:, index],
            )
        )
    names, errors = _position_errors(signals, info)
    panels += [(f"{name} [mm]", errors[:, i], None) for i, name in enumerate(names)]
    if len(names) == 3:  # spatial
        panels.append(("|E_R| [mrad]", _orientation_error(signals), None))
    return panels


def _draw_panel(axis: Axes, t: np.ndarray, panel, info: Info) -> None:
    label, values, desired = panel
    axis.plot(t, values, **_MEASURED)
    if desired is not None:
        axis.plot(t, desired, **_DESIRED)
    axis.set_ylabel(label)
    _mark_events(axis, info, t[-1])


def _figure(width: float, height: float, **options: Any) -> Figure:
    """A figure [in] drawn by the Agg canvas (no pyplot: nothing global to close)."""
    figure = Figure(figsize=(width, height), dpi=_DPI, **options)
    FigureCanvasAgg(figure)
    return figure


def _stacked(count: int, height: float) -> tuple[Figure, np.ndarray]:
    """A page 7 in wide of ``count`` panels one above the other, sharing the time axis."""
    figure = _figure(7, height)
    return figure, figure.subplots(count, 1, sharex=True, squeeze=False)[:, 0]


def _lay_out(figure: Figure, axes: np.ndarray, legend: bool) -> None:
    """Place the stacked panels with the fixed bands above; the left margin fits the
    y axis (ticks, tick labels and label) that reaches furthest left, measured once the
    panels have their heights (which choose the ticks)."""
    width, height = figure.get_size_inches()
    bottom = _TIME_BAND + (_LEGEND_BAND if legend else 0.0)
    panel = (height - _TITLE_BAND - bottom - (len(axes) - 1) * _GAP) / len(axes)
    figure.subplots_adjust(
        bottom=bottom / height, top=1 - _TITLE_BAND / height, hspace=_GAP / panel
    )
    renderer = figure.canvas.get_renderer()
    reach = max(axis.bbox.x0 - axis.yaxis.get_tightbbox(renderer).x0 for axis in axes)
    figure.subplots_adjust(left=(reach / figure.dpi + _PAD) / width, right=1 - _RIGHT / width)


def _page(path: Path, t: np.ndarray, panels: list, info: Info, title: str) -> Path:
    """One figure of stacked panels sharing the time axis, with its legend, saved to ``path``."""
    figure, axes = _stacked(len(panels), 1.9 * len(panels) + 1.2)
    for axis, panel in zip(axes, panels, strict=True):
        _draw_panel(axis, t, panel, info)
    handles = _event_handles(info, t[-1])
    if any(panel[2] is not None for panel in panels):
        handles = _signal_handles() + handles
    return _finish(figure, axes, path, title, handles, t)


def _finish(figure, axes, path: Path, title: str, handles: list, t: np.ndarray) -> Path:
    """Title, a legend below the panels (clear of the data), the time axis; save."""
    figure.suptitle(title, y=1 - _TITLE_Y / figure.get_size_inches()[1])
    if handles:
        figure.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8)
    axes[-1].set_xlabel("t [s]")
    axes[-1].set_xlim(t[0], t[-1])
    _lay_out(figure, axes, bool(handles))
    figure.savefig(path, dpi=_DPI)
    return path


def plot_run(folder: Path, signals: Signals, info: Info) -> list[Path]:
    """Write the run's figures into ``folder`` (see the module's docstring); their paths."""
    return [draw() for draw in pages(folder, signals, info)]


def pages(folder: Path, signals: Signals, info: Info) -> list[Callable[[], Path]]:
    """The run's figures as one callable a page, each drawing its page into ``folder``
    and returning its path, in :func:`plot_run`'s order (the pages are independent:
    :mod:`coopctrl.figureworker` draws them in two processes)."""
    t = signals["t"]
    title = f"{info['scenario'].get('name', '')}: {info['controller']}"
    if info.get("diverged_at_s") is not None:
        title += f" (diverged at t = {info['diverged_at_s']:.3f} s)"
    panels = _run_panels(signals, info)
    if list(info["wrench_labels"]) == ["F_x", "F_y", "T_z"]:
        groups = {"forces_errors.png": panels}
    else:
        groups = {
            "forces.png": [p for p in panels if p[0].startswith("F_")],
            "torques.png": [p for p in panels if p[0].startswith("T_")],
            "pose_errors.png": [p for p in panels if p[0].startswith(("E_", "|E_R|"))],
        }
    jobs = [partial(_page, folder / name, t, group, info, title) for name, group in groups.items()]
    if info.get("parameter_names", []):
        truth = "estimated vs actual" if "true_parameters" in signals else "estimated"
        estimates = f"{title}: {truth}"
        jobs.append(partial(_estimates_page, folder / "estimates.png", signals, info, estimates))
    return jobs


def _draw_estimates(axes, signals: Signals, info: Info) -> None:
    t = signals["t"]
    for index, (axis, name) in enumerate(zip(axes, info["parameter_names"], strict=True)):
        axis.plot(t, signals["estimate"][:, index], lw=1.2, color="tab:green")
        if "true_parameters" in signals:  # a plant may report no truth
            axis.plot(t, signals["true_parameters"][:, index], **_ACTUAL)
        axis.set_ylabel(_parameter_label(name))
        _mark_events(axis, info, t[-1])


def _estimate_handles(signals: Signals) -> list[Any]:
    """Legend entries of the estimates' panels: "actual" only if the plant reported it."""
    handles = [Line2D([], [], lw=1.2, color="tab:green", label="estimate")]
    if "true_parameters" in signals:
        handles.append(Line2D([], [], **_ACTUAL, label="actual"))
    return handles


def _estimates_page(path: Path, signals: Signals, info: Info, title: str) -> Path:
    count = len(info["parameter_names"])
    figure, axes = _stacked(count, 2.2 * count + 1.0)
    _draw_estimates(axes, signals, info)
    handles = _estimate_handles(signals) + _event_handles(info, signals["t"][-1])
    return _finish(figure, axes, path, title, handles, signals["t"])


def _note_rms(axis: Axes, panel) -> None:
    """Write the RMS of a panel's values in its lower right corner, in its unit."""
    label, values, _ = panel
    unit = label.rsplit("[", 1)[-1].rstrip("]")
    rms = float(np.sqrt(np.mean(values**2)))
    axis.text(
        0.99,
        0.06,
        f"RMS {rms:.3g} {unit}",
        transform=axis.transAxes,
        ha="right",
        va="bottom",
        fontsize=8,
        bbox={"facecolor": "white", "alpha": 0.8, "lw": 0},
    )


def _share_ylimits(axes: list[Axes]) -> None:
    """Give ``axes`` the y-limits that hold all of their data."""
    low = min(axis.get_ylim()[0] for axis in axes)
    high = max(axis.get_ylim()[1] for axis in axes)
    for axis in axes:
        axis.set_ylim(low, high)


def plot_paper_figure(
    path: Path,
    baseline: tuple[Signals, Info],
    adaptive: tuple[Signals, Info],
    title: str,
) -> Path:
    """The paper's figure from two runs of one case, saved to ``path``.

    ``baseline`` (signals and run info of ``inverse-dynamics``) gives panels (a),
    ``adaptive`` (``adaptive-robust``) panels (b) and, its estimates against the actual
    parameters, (c). Each signal of (a) and (b) shares its y-limits, so that the two
    controllers compare at a glance; each position-error panel states its RMS.
    """
    runs = {"(a) inverse dynamics": baseline, "(b) adaptive-robust": adaptive}
    panels = {name: _run_panels(signals, info) for name, (signals, info) in runs.items()}
    rows = len(next(iter(panels.values())))
    figure = _figure(15, 1.75 * rows + 1.6, layout="constrained")
    columns = figure.subfigures(1, 3, wspace=0.02)
    axes = {}
    for column, (name, (signals, info)) in zip(columns, runs.items(), strict=False):
        axes[name] = column.subplots(rows, 1, sharex=True)
        for axis, panel in zip(axes[name], panels[name], strict=True):
            _draw_panel(axis, signals["t"], panel, info)
            if panel[2] is None:  # an error: its RMS, as the paper's text quotes them
                _note_rms(axis, panel)
        column.suptitle(name)
        axes[name][-1].set_xlabel("t [s]")
        axes[name][-1].set_xlim(signals["t"][0], signals["t"][-1])
    for row in range(rows):
        _share_ylimits([axes[name][row] for name in runs])
    signals, info = adaptive
    estimates = np.atleast_1d(columns[2].subplots(len(info["parameter_names"]), 1, sharex=True))
    _draw_estimates(estimates, signals, info)
    columns[2].suptitle("(c) estimated vs actual parameters (adaptive-robust)")
    estimates[-1].set_xlabel("t [s]")
    estimates[-1].set_xlim(signals["t"][0], signals["t"][-1])
    handles = _signal_handles() + _estimate_handles(signals)
    handles += _event_handles(info, signals["t"][-1])
    figure.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=9)
    figure.suptitle(title, fontsize=12)
    figure.savefig(path, dpi=_DPI)
    return path
