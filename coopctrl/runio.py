"""A run's output folder: what a run writes and how it is read back.

``DIR/trajectory.npz`` holds every logged signal (one row per control period), and
``DIR/run.json`` the scenario as run (after overrides), the controller's name and whether
the run diverged. ``DIR/metrics.json`` holds the numbers of :mod:`coopctrl.metrics`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import CoopCtrlError

TRAJECTORY = "trajectory.npz"
RUN_INFO = "run.json"
METRICS = "metrics.json"


class RunFolderError(CoopCtrlError):
    """A folder is not a run's output, or its run diverged."""


@dataclass
class RunRecord:
    """A finished run as stored on disk."""

    folder: Path
    info: dict[str, Any]
    signals: dict[str, np.ndarray]

    @property
    def config(self) -> dict[str, Any]:
        """The scenario dict the run used."""
        return self.info["scenario"]

    @property
    def diverged(self) -> bool:
        return bool(self.info.get("diverged", False))


def save_run(folder: Path, info: dict[str, Any], signals: dict[str, np.ndarray]) -> None:
    """Write ``trajectory.npz`` and ``run.json`` into ``folder`` (created if needed)."""
    folder.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(folder / TRAJECTORY, **signals)
    (folder / RUN_INFO).write_text(json.dumps(info, indent=2, default=_jsonable))


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON, refusing NaN and infinity."""
    path.write_text(json.dumps(data, indent=2, allow_nan=False, default=_jsonable) + "\n")


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def load_run(folder: str | Path, *, allow_diverged: bool = False) -> RunRecord:
    """Read a run folder; :class:`RunFolderError` if it is not one (or diverged).

    A folder that holds exactly one run below it (the ``--out`` folder of one
    ``coopctrl run``) stands for that run.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise RunFolderError(f"'{folder}' is not a folder")
    missing = [name for name in (TRAJECTORY, RUN_INFO) if not (folder / name).is_file()]
    if missing:
        # The --out folder of `coopctrl run` holds the run at OUT/<scenario>/<controller>.
        inside = sorted(path.parent for path in folder.glob(f"*/*/{RUN_INFO}"))
        if len(inside) == 1:
            return load_run(inside[0], allow_diverged=allow_diverged)
        if inside:
            raise RunFolderError(
                f"'{folder}' holds {len(inside)} runs; name one:"
                f" {', '.join(str(path) for path in inside)}"
            )
        raise RunFolderError(
            f"'{folder}' is not a run's output folder: {', '.join(missing)} missing"
            " (expected a folder written by `coopctrl run`, e.g. DIR/fig2/adaptive-robust)"
        )
    try:
        info = json.loads((folder / RUN_INFO).read_text())
        with np.load(folder / TRAJECTORY) as data:
            signals = {key: data[key] for key in data.files}
    except (OSError, ValueError) as error:
        raise RunFolderError(f"'{folder}' holds an unreadable run: {error}") from error
    record = RunRecord(folder, info, signals)
    if record.diverged and not allow_diverged:
        raise RunFolderError(
            f"the run in '{folder}' diverged ({info.get('message', 'no message')}); nothing to play"
        )
    return record
