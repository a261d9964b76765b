"""Sweeps: many runs of one spec (:mod:`coopctrl.sweepspec`), one folder each, one table.

:func:`run_sweep` resolves and checks every run first, skips those already complete in
``out`` (resumable, idempotent), runs the rest on a local process pool or a Dask cluster,
and writes ``out/sweep.parquet`` and ``out/sweep.csv``: one row per run, sorted by id,
with its overrides (``set.KEY``), its status (ok, diverged, refused, failed) and reason,
and every number of its ``metrics.json`` under dotted names. Layout of ``out``::

    spec.json                the spec as resolved
    runs/<id>/               each run folder, written whole (coopctrl.runio)
    rows/<id>.json           each run's row (status, reason, timing, host)
    sweep.parquet, sweep.csv the table

A worker task (:func:`run_task`) is pure in what it leaves behind: run twice, it leaves
one folder (the second finds the first complete) and the table one row.
"""

from __future__ import annotations

import importlib.util
import json
import os
import socket
import time
import warnings
from collections.abc import Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from .build import BuildCache
from .errors import CoopCtrlError, DependencyError, OutputError, RunFolderError
from .pathstore import PathStore
from .progress import Progress
from .runio import (
    METRICS,
    RUN_INFO,
    TRAJECTORY,
    check_complete,
    ensure_writable,
    read_json,
    write_bytes,
    write_json,
    write_text,
)
from .sweepspec import PlannedRun, SweepSpec, load_spec

STATUSES = ("ok", "diverged", "refused", "failed")
#: Columns that differ from one execution of the same sweep to another.
TIMING_COLUMNS = ("wall_s", "cpu_s", "host", "worker")
TABLE = "sweep.parquet"
CSV = "sweep.csv"
SPEC = "spec.json"
RUNS, ROWS = "runs", "rows"
_ORDER = ("id", "label", "case", "scenario", "controller", "draw", "repetition", "seed")
_ORDER_TAIL = ("status", "reason", "engine", *TIMING_COLUMNS)
#: One per worker process and path store: systems and path checks shared between its
#: runs (passed path checks kept on disk for other workers and reruns when the sweep
#: was given a store, :mod:`coopctrl.pathstore`).
_CACHES: dict[PathStore | None, BuildCache] = {}


def run_sweep(
    spec: SweepSpec | str | Path | dict,
    out: str | Path,
    *,
    jobs: int | None = None,
    dask: bool = False,
    scheduler: str | None = None,
    trajectories: bool = True,
    figures: bool = False,
    progress: bool = True,
    store: PathStore | None = None,
):
    """Run every run of ``spec`` not yet complete in ``out``; the table as a DataFrame.

    ``jobs`` worker processes (default: the CPU count); ``dask`` runs them on a
    ``LocalCluster`` on 127.0.0.1, ``scheduler`` (``tcp://HOST:PORT``) on an existing
    cluster. ``trajectories`` keeps each run's ``trajectory.npz``, ``figures`` its PNGs.
    ``store`` keeps passed path checks between workers and sweeps (``coopctrl sweep``
    gives :meth:`PathStore.default() <coopctrl.pathstore.PathStore.default>`).
    """
    require_sweep_extra(dask or scheduler is not None)
    if scheduler is not None:
        from .sweepdask import check_address

        check_address(scheduler)
    spec = spec if isinstance(spec, SweepSpec) else load_spec(spec)
    jobs = _jobs(jobs)
    plan = spec.plan()  # every run checked before any starts
    out = Path(out)
    ensure_writable(out / RUNS)
    ensure_writable(out / ROWS)
    write_json(out / SPEC, spec.as_dict() | {"runs": len(plan)})
    tasks = [_task(run, out, trajectories, figures, store) for run in plan]
    recorded = [_recorded(out, task) for task in tasks]
    todo = [task for task, row in zip(tasks, recorded, strict=True) if row is None]
    done = [row for row in recorded if row is not None]
    for row in done:  # the rows of folders completed just before an interruption
        if not (out / ROWS / f"{row['id']}.json").is_file():
            write_json(out / ROWS / f"{row['id']}.json", row)
    with Progress(len(tasks), spec.name, enabled=progress) as bar:
        not_ok = sum(row.get("status") != "ok" for row in done)
        bar.update(not_ok, skipped=True, failed=True)  # done before, not ok: as the table says
        bar.update(len(done) - not_ok, skipped=True)
        for row in _execute(todo, jobs, dask, scheduler):
            write_json(out / ROWS / f"{row['id']}.json", row)
            bar.update(1, failed=row["status"] != "ok")
    return write_table(out, [_recorded(out, task) or _lost(task) for task in tasks])


def require_sweep_extra(dask: bool = False) -> None:
    """Raise :class:`DependencyError` before any run starts if the table's (and with
    ``dask`` the cluster's) libraries, coopctrl's ``sweep`` extra, are not installed."""
    needed = ["pandas", "pyarrow", *(["distributed"] if dask else [])]
    missing = [name for name in needed if importlib.util.find_spec(name) is None]
    if missing:
        raise DependencyError(
            f"a sweep needs {', '.join(missing)} (coopctrl's sweep extra), which"
            " this environment lacks: pip install -e '.[sweep]' in the checkout"
        )


def _jobs(jobs: int | None) -> int:
    if jobs is None:
        return os.cpu_count() or 1
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise CoopCtrlError(
            f"--jobs must be a whole number >= 1, got {jobs!r}", key="jobs", value=jobs
        )
    return jobs


def _task(
    run: PlannedRun, out: Path, trajectories: bool, figures: bool, store: PathStore | None
) -> dict[str, Any]:
    """What a worker needs for one run: plain data and the typed scenario (picklable)."""
    return {
        "run": run,
        "folder": str(out / RUNS / run.id),
        "trajectory": trajectories,
        "figures": figures,
        "store": store,
    }


def _cache(store: PathStore | None) -> BuildCache:
    """This worker's cache for the path store ``store`` (or none)."""
    if store not in _CACHES:
        _CACHES[store] = BuildCache(store=store)
    return _CACHES[store]


def _execute(tasks: list[dict], jobs: int, dask: bool, scheduler: str | None) -> Iterator[dict]:
    """Each task's row as it completes, on the backend asked for."""
    if not tasks:
        return iter(())
    if dask or scheduler:
        from .sweepdask import run_on_dask

        return run_on_dask(run_task, tasks, jobs=jobs, scheduler=scheduler)
    if jobs == 1 or len(tasks) == 1:
        return (run_task(task) for task in tasks)
    return _pool(tasks, jobs)


def _pool(tasks: list[dict], jobs: int) -> Iterator[dict]:
    with ProcessPoolExecutor(min(jobs, len(tasks))) as pool:
        futures = [pool.submit(run_task, task) for task in tasks]
        for future in as_completed(futures):
            yield future.result()


# ---------------------------------------------------------------------------- one run


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    """Run one planned run into its folder unless it is complete there; its row.

    Idempotent: a second call (a resubmitted task) finds the folder complete and returns
    the same row without running. Errors become rows: ``refused`` for a
    :class:`~coopctrl.errors.CoopCtrlError` (the run cannot be made), ``failed`` for
    anything else.
    """
    from .experiment import execute

    run: PlannedRun = task["run"]
    folder = Path(task["folder"])
    row = _row_from_folder(run, folder, task["trajectory"])
    if row is not None:
        return row
    start, cpu = time.perf_counter(), time.process_time()
    status, reason = "ok", ""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = execute(
                run.scenario,
                run.controller,
                folder,
                figures=task["figures"],
                trajectory=task["trajectory"],
                duration=run.duration,
                cache=_cache(task.get("store")),
            )
        if result.diverged:
            status, reason = "diverged", result.message
    except OutputError as error:  # the folder, not the run: a rerun retries it
        status, reason = "failed", f"OutputError: {error}"
    except CoopCtrlError as error:
        status, reason = "refused", f"{type(error).__name__}: {' '.join(str(error).split())}"
    except Exception as error:  # a run's crash is a row, never the sweep's
        status, reason = "failed", f"{type(error).__name__}: {' '.join(str(error).split())}"
    row = _base_row(run) | {"status": status, "reason": reason}
    if status in ("ok", "diverged"):
        row |= _metrics_columns(read_json(folder / METRICS))
    return row | _timing(time.perf_counter() - start, time.process_time() - cpu)


def _row_from_folder(run: PlannedRun, folder: Path, trajectory: bool) -> dict[str, Any] | None:
    """The row of a complete run folder (None: not complete, or without a trajectory asked for)."""
    try:
        manifest = check_complete(folder)
    except RunFolderError:
        return None
    if trajectory and TRAJECTORY not in manifest["files"] and not _diverged(folder):
        return None
    info = read_json(folder / RUN_INFO)
    status = "diverged" if info.get("diverged") else "ok"
    row = _base_row(run) | {
        "status": status,
        "reason": info.get("message", "") if status != "ok" else "",
    }
    return row | _metrics_columns(read_json(folder / METRICS)) | _timing(None, None)


def _diverged(folder: Path) -> bool:
    return bool(read_json(folder / RUN_INFO).get("diverged"))


def _timing(wall: float | None, cpu: float | None) -> dict[str, Any]:
    """The run's wall and CPU time [s] (None: not run here) and where it ran."""
    return {"wall_s": wall, "cpu_s": cpu, "host": socket.gethostname(), "worker": os.getpid()}


def _base_row(run: PlannedRun) -> dict[str, Any]:
    row = {
        "id": run.id,
        "label": run.label,
        "case": run.case,
        "scenario": run.scenario.name,
        "controller": run.controller,
        "draw": run.draw,
        "repetition": run.repetition,
        "seed": run.seed,
    }
    for key, value in run.overrides:
        row[f"set.{key}"] = value if isinstance(value, (int, float, str)) else json.dumps(value)
    return row


def _metrics_columns(metrics: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Every value of metrics.json under its dotted name; the run's own labels left out."""
    columns: dict[str, Any] = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if not prefix and key in ("scenario", "controller", "message"):
            continue
        if isinstance(value, dict):
            columns.update(_metrics_columns(value, f"{name}."))
        elif isinstance(value, list):
            columns[name] = json.dumps(value)
        else:
            columns[name] = value
    return columns


def _recorded(out: Path, task: dict[str, Any]) -> dict[str, Any] | None:
    """The row of a run done before: its folder complete (or its refusal on record)."""
    run: PlannedRun = task["run"]
    path = out / ROWS / f"{run.id}.json"
    if not path.is_file():
        # A folder the sweep completed before it was interrupted, its row not yet written.
        return _row_from_folder(run, Path(task["folder"]), task["trajectory"])
    try:
        row = read_json(path)
    except (OSError, ValueError):
        return None
    if row.get("status") == "refused":
        return row
    if row.get("status") == "failed":
        return None
    fresh = _row_from_folder(run, Path(task["folder"]), task["trajectory"])
    if fresh is None:
        return None
    return fresh | {name: row.get(name) for name in TIMING_COLUMNS}


def _lost(task: dict[str, Any]) -> dict[str, Any]:
    """The row of a run whose result never came back (it failed; a rerun retries it)."""
    return _base_row(task["run"]) | {"status": "failed", "reason": "no result came back"}


# ---------------------------------------------------------------------------- table


def write_table(out: str | Path, rows: Iterable[dict[str, Any]]):
    """The sweep's table from ``rows``, sorted by id, written whole as Parquet and CSV."""
    import io

    import pandas as pd

    frame = pd.DataFrame(list(rows))
    if frame.empty:
        frame = pd.DataFrame(columns=[*_ORDER, *_ORDER_TAIL])
    first = [name for name in _ORDER if name in frame.columns]
    sets = sorted(name for name in frame.columns if name.startswith("set."))
    status = [name for name in ("status", "reason") if name in frame.columns]
    tail = [name for name in _ORDER_TAIL[2:] if name in frame.columns]
    metrics = sorted(set(frame.columns) - {*first, *sets, *status, *tail})
    frame = frame[first + sets + status + metrics + tail]
    frame = frame.sort_values("id", kind="stable").reset_index(drop=True)
    buffer = io.BytesIO()
    frame.to_parquet(buffer, engine="pyarrow", index=False)
    write_bytes(Path(out) / TABLE, buffer.getvalue())
    write_text(Path(out) / CSV, frame.to_csv(index=False))
    return frame


def read_table(out: str | Path):
    """The table of a sweep folder (its Parquet file)."""
    import pandas as pd

    path = Path(out) / TABLE
    if not path.is_file():
        raise OutputError(f"'{out}' holds no sweep table ({TABLE}); run coopctrl sweep first")
    return pd.read_parquet(path)


def comparable(frame) -> Any:
    """The table without its timing and host columns (equal for equal sweeps)."""
    return frame.drop(columns=[name for name in TIMING_COLUMNS if name in frame.columns])


__all__ = [
    "STATUSES",
    "TIMING_COLUMNS",
    "comparable",
    "read_table",
    "run_sweep",
    "run_task",
    "write_table",
]
