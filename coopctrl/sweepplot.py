"""Summary figures of a sweep's table: the final estimate error over a 2-D grid (a heat map
per controller and parameter) and box plots of chosen metrics per controller.

``coopctrl sweep-plot DIR`` (or ``coopctrl sweep ... --plot``) writes them into
``DIR/figures``; matplotlib is imported only here.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from .errors import OutputError
from .runio import read_json, write_bytes
from .scenario import Scenario
from .sweep import SPEC, read_table, require_sweep_extra

#: Metrics box-plotted by default, and how known metrics are shown: label, unit, scale.
DEFAULT_METRICS = ("rms_position_error_m", "rms_force_error_norm", "relative_error_final")
_SHOWN = {
    "rms_position_error_m": ("RMS position error", "mm", 1e3),
    "max_position_error_m": ("peak position error", "mm", 1e3),
    # The norm of the whole wrench error: forces and torques (planar T_z) together.
    "rms_force_error_norm": ("RMS wrench error |F - F_d|", "N and N m", 1.0),
    "rms_orientation_error_rad": ("RMS orientation error", "mrad", 1e3),
    "rms_torque_leader": ("RMS leader torque", "N m", 1.0),
    "rms_torque_follower": ("RMS follower torque", "N m", 1.0),
}
DPI = 110


def plot_sweep(folder: str | Path, metrics: list[str] | None = None) -> list[Path]:
    """The summary PNGs of the sweep in ``folder``; the paths written. Needs coopctrl's
    sweep extra (pandas reads the table): :class:`DependencyError` before anything else."""
    require_sweep_extra()
    import matplotlib

    matplotlib.use("Agg")

    folder = Path(folder)
    table = read_table(folder)
    spec = read_json(folder / SPEC) if (folder / SPEC).is_file() else {}
    out = folder / "figures"
    out.mkdir(exist_ok=True)
    written = []
    axes = list(spec.get("grid", {}))
    if len(axes) >= 2:
        written.append(_save(heat_map(table, axes[0], axes[1]), out / "estimate_error_grid.png"))
    else:
        warnings.warn(
            f"no estimate_error_grid.png: the heat map needs a grid of two axes, the spec has"
            f" {len(axes)} ({', '.join(axes) or 'none'})",
            stacklevel=2,
        )
    written.append(_save(box_plots(table, _metric_columns(table, metrics)), out / "metrics.png"))
    return written


def _metric_columns(table, metrics: list[str] | None) -> list[str]:
    """The columns to box-plot: those asked for (checked), or the defaults present."""
    if metrics:
        numeric = [c for c in table.columns if table[c].dtype.kind in "fiu"]
        missing = [name for name in metrics if name not in table.columns]
        if missing:
            raise OutputError(
                f"no column {', '.join(map(repr, missing))} in the sweep's table; numeric"
                f" columns: {', '.join(numeric)}"
            )
        text = [name for name in metrics if name not in numeric]
        if text:
            raise OutputError(
                f"column {', '.join(map(repr, text))} of the sweep's table is not numeric;"
                f" a box plot needs one of: {', '.join(numeric)}"
            )
        return metrics
    wanted = []
    for name in DEFAULT_METRICS:
        wanted += [c for c in table.columns if c == name or c.endswith(f".{name}")]
    return wanted


def _unit(key: str) -> str:
    """The unit of a dotted scenario key ('' when it has none or is not one)."""
    units = {name: info.unit for name, _, info in Scenario.all_keys()}
    unit = units.get(key, "")
    return f" [{unit}]" if unit else ""


def _shown(column: str) -> tuple[str, str, float]:
    """How a metric column is labelled: its name, unit and scale."""
    if column in _SHOWN:
        return _SHOWN[column]
    if column.endswith(".relative_error_final"):
        name = column.removeprefix("parameters.").removesuffix(".relative_error_final")
        return f"final error of {name}", "%", 100.0
    return column, "", 1.0


def _label(column: str) -> str:
    name, unit, _ = _shown(column)
    return f"{name} [{unit}]" if unit else name


def heat_map(table, x_key: str, y_key: str):
    """Final relative estimate error [%] over the grid of ``x_key`` x ``y_key``: one panel
    per controller (rows) and estimated parameter (columns); mean over the other axes."""
    import matplotlib.pyplot as plt

    x_col, y_col = f"set.{x_key}", f"set.{y_key}"
    errors = sorted(c for c in table.columns if c.endswith(".relative_error_final"))
    controllers = sorted(table["controller"].unique())
    figure, axes = plt.subplots(
        len(controllers),
        max(1, len(errors)),
        figsize=(4.6 * max(1, len(errors)), 3.6 * len(controllers)),
        squeeze=False,
    )
    xs, ys = sorted(table[x_col].unique()), sorted(table[y_col].unique())
    for row, controller in enumerate(controllers):
        runs = table[table["controller"] == controller]
        for col, column in enumerate(errors):
            _heat_panel(axes[row, col], runs, x_col, y_col, xs, ys, column)
            axes[row, col].set_title(f"{controller}: {_label(column)}", fontsize=9)
            axes[row, col].set_xlabel(f"{x_key}{_unit(x_key)}")
            axes[row, col].set_ylabel(f"{y_key}{_unit(y_key)}")
    figure.suptitle("Final relative estimate error |estimate - actual| / actual (mean per cell)")
    figure.tight_layout()
    return figure


def _heat_panel(axis, runs, x_col, y_col, xs, ys, column) -> None:
    """One heat map; a cell without a run that ended ok names its runs' status, in grey."""
    grid = np.full((len(ys), len(xs)), np.nan)
    notes = {}
    for i, y in enumerate(ys):
        for j, x in enumerate(xs):
            cell = runs[(runs[x_col] == x) & (runs[y_col] == y)]
            ok = cell[cell["status"] == "ok"][column]
            if len(ok):
                grid[i, j] = 100.0 * ok.mean()
            else:
                notes[i, j] = "/".join(sorted(set(cell["status"]))) or "no run"
    axis.set_facecolor("0.85")
    image = axis.imshow(grid, origin="lower", cmap="viridis", aspect="auto")
    axis.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
    axis.set_yticks(range(len(ys)), [f"{y:g}" for y in ys])
    for (i, j), note in notes.items():
        axis.text(j, i, note, ha="center", va="center", fontsize=7)
    for i, j in zip(*np.nonzero(np.isfinite(grid)), strict=True):
        # Dark text on viridis's bright (yellow-green) end, white on its dark end.
        red, green, blue, _ = image.cmap(image.norm(grid[i, j]))
        bright = 0.299 * red + 0.587 * green + 0.114 * blue > 0.5
        color = "k" if bright else "w"
        axis.text(j, i, f"{grid[i, j]:.2g}", ha="center", va="center", fontsize=7, color=color)
    axis.figure.colorbar(image, ax=axis, label="final error [%]")


def box_plots(table, columns: list[str]):
    """One box plot per metric column, a box per controller, over the runs that ended ok."""
    import matplotlib.pyplot as plt

    controllers = sorted(table["controller"].unique())
    count = max(1, len(columns))
    figure, axes = plt.subplots(
        1, count, figsize=(max(4.0, 1.1 * len(controllers) + 2) * count, 4.2), squeeze=False
    )
    ok = table[table["status"] == "ok"]
    for axis, column in zip(axes[0], columns, strict=False):
        _, _, scale = _shown(column)
        data = [
            scale * ok[ok["controller"] == c][column].dropna().to_numpy(dtype=float)
            for c in controllers
        ]
        axis.boxplot(data, tick_labels=controllers)
        axis.set_ylabel(_label(column))
        axis.tick_params(axis="x", labelrotation=20, labelsize=8)
        axis.grid(alpha=0.3, axis="y")
        if all(len(d) and d.min() > 0 for d in data) and _spread(data) > 100:
            axis.set_yscale("log")
        notes = ", ".join(f"{c} {len(d)}" for c, d in zip(controllers, data, strict=True))
        axis.set_title(f"runs ok: {notes}", fontsize=8)
    not_ok = len(table) - len(ok)
    figure.suptitle(
        f"{len(table)} runs by controller"
        + (f" ({not_ok} diverged or refused, left out)" if not_ok else "")
    )
    figure.tight_layout()
    return figure


def _spread(data: list[np.ndarray]) -> float:
    values = (
        np.concatenate([d for d in data if len(d)]) if any(len(d) for d in data) else np.ones(1)
    )
    return float(values.max() / values.min())


def _save(figure: Any, path: Path) -> Path:
    """The figure as a PNG, written whole."""
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI)
    plt.close(figure)
    write_bytes(path, buffer.getvalue())
    return path


__all__ = ["DEFAULT_METRICS", "box_plots", "heat_map", "plot_sweep"]
