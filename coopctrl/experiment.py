"""One run, front to back: :func:`execute` builds, simulates, computes the metrics and
writes the run folder. The command line, the benchmarks and scripts all call it.

The run is checked before anything is allocated (:mod:`coopctrl.budget`); a value that
overflows during the run stops it as diverged, at the first period where a logged signal
is not finite or exceeds :data:`OVERFLOW` in magnitude, so that every number written is
finite.
"""

from __future__ import annotations

import importlib.metadata
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import budget as sizes
from .budget import Budget
from .build import BuildCache, Run, build_run, system_from_scenario
from .control import CONTROLLERS
from .control.bounds import eq33_report, eq34_along_path, eq34_warning
from .control.consistency import consistency_violations
from .control.extended import ExtendedController
from .control.lyapunov import ellipsoid, lyapunov
from .errors import CoopCtrlError, GainError, ReachabilityError, ScenarioError
from .figureworker import FigureWorker
from .metrics import compute_metrics
from .model import TwoArmSystem
from .plant import PlantInterface
from .runio import METRICS, RUN_INFO, TRAJECTORY, RunWriter
from .scenario import Scenario
from .simulate import Trajectory, simulate

#: A logged or derived signal beyond this magnitude counts as overflowed: the metrics
#: square and sum signals over up to 1e8 rows, which stays finite below it.
OVERFLOW = 1e100


@dataclass(frozen=True)
class RunResult:
    """What :func:`execute` gives back: the metrics, the signals, where the run was written."""

    metrics: dict[str, Any]
    signals: dict[str, np.ndarray]
    folder: Path | None
    diverged: bool
    message: str
    engine: str


def execute(
    scenario: Scenario,
    controller: str = "adaptive-robust",
    out: str | Path | None = None,
    *,
    system: TwoArmSystem | None = None,
    plant: PlantInterface | None = None,
    figures: bool = True,
    trajectory: bool = True,
    progress: Callable[[float], None] | None = None,
    duration: float | None = None,
    budget: Budget | None = None,
    cache: BuildCache | None = None,
    drawer: FigureWorker | None = None,
    prepare: Callable[[Run], None] | None = None,
) -> RunResult:
    """Simulate ``scenario`` with ``controller``; write the run folder ``out`` if given.

    ``system`` (from :func:`~coopctrl.model.build_system`) replaces the arms and object of
    the scenario's ``[system]`` table, and ``plant`` its plant (see
    :func:`~coopctrl.build.build_run`); the folder records the system, so that ``play``
    draws it. ``figures`` and ``trajectory`` say whether the PNGs and ``trajectory.npz``
    are written (a folder without them is still complete). ``duration`` [s] stops the run
    early: the first seconds of the scenario's motion (``--set duration=...`` instead
    makes the whole motion happen in that time); beyond the scenario's duration it is cut
    to it, with a warning. ``budget`` sets the limits of :mod:`coopctrl.budget`. ``out``
    is checked for writing before the run; a diverged run is written too, its figures and
    trajectory up to the divergence (run.json's ``diverged_at_s``), so that ``play`` shows
    it.
    ``cache`` (:class:`~coopctrl.build.BuildCache`) shares the system and the path check
    between the runs of one process, as a sweep worker does. ``drawer``
    (:class:`~coopctrl.figureworker.FigureWorker`, started before) draws the figures in
    a second process while the trajectory is written, as ``coopctrl run`` does.
    ``prepare`` is called with the built :class:`~coopctrl.build.Run` before it starts:
    it swaps in a researcher's parts (``run.controller.leader = Damped(...)``, README
    "Python API"), which the core then calls back; run.json names it (``prepared_by``)
    and metrics.json lists what ran in Python (``python_callbacks``).
    """
    if not isinstance(scenario, Scenario):
        raise ScenarioError(
            f"execute takes a Scenario (coopctrl.scenario.load_scenario), got"
            f" {type(scenario).__name__}"
        )
    if prepare is not None and not callable(prepare):
        raise CoopCtrlError(
            f"prepare must be a function of the built Run, got {prepare!r}", value=prepare
        )
    budget = budget or Budget()
    length = _run_length(scenario, duration)
    writer = RunWriter(Path(out)) if out is not None else None
    if writer is not None:
        writer.check()
    if system is not None:
        built = system
    else:
        built = cache.system(scenario) if cache is not None else system_from_scenario(scenario)
    _check_loop_size(scenario, built, plant, length, budget)
    run = build_run(scenario, controller, system=built, plant=plant, budget=budget, cache=cache)
    if prepare is not None:
        prepare(run)
    eq34 = _check_eq34(run) if CONTROLLERS[controller][1] and plant is None else ""
    # Overflow is detected in the signals afterwards (:func:`_first_overflow`).
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        log = simulate(
            run.plant,
            run.controller,
            length,
            progress=progress,
            uncertainty=run.uncertainty,
        )
        signals, diverged, message = _signals(run, log)
        metrics = _metrics(run, log, signals, diverged, message)
    if eq34:
        metrics["eq34_prerun_warning"] = eq34
    if writer is None:
        return RunResult(metrics, signals, None, diverged, message, log.engine)
    info = run_info(run, log, diverged, message, length)
    if prepare is not None:
        info["prepared_by"] = _qualified_name(prepare)
    if diverged and len(signals.get("t", ())):
        info["diverged_at_s"] = float(signals["t"][-1])  # the last period logged whole
    folder = _write(
        writer, info, metrics, signals, trajectory=trajectory, figures=figures, drawer=drawer
    )
    return RunResult(metrics, signals, folder, diverged, message, log.engine)


def _check_loop_size(scenario, system, plant, length: float, budget: Budget) -> None:
    """The run's log and loop fit the budget (:func:`coopctrl.budget.loop`), before any
    is allocated."""
    substeps = getattr(plant, "substeps", 1) if plant is not None else scenario.plant_substeps
    budget.check(
        sizes.loop(
            sizes.periods(length, scenario.control_period),
            int(substeps),
            system.leader.nv,
            system.follower.nv,
            system.task.dim,
            len(scenario.estimate.parameters),
        )
    )


def _write(
    writer: RunWriter,
    info,
    metrics,
    signals,
    *,
    trajectory: bool,
    figures: bool,
    drawer: FigureWorker | None = None,
) -> Path:
    """The run folder, whole: trajectory, run.json, metrics.json, figures (a diverged
    run's up to the divergence, which they mark).

    The trajectory is written by a second thread while the figures are drawn (here, or
    by ``drawer``'s process): zlib compresses without holding the GIL. Leaving the block
    waits for that thread first.
    """
    with writer, ThreadPoolExecutor(max_workers=1) as background:
        written = (
            background.submit(writer.write_arrays, TRAJECTORY, signals) if trajectory else None
        )
        writer.write_json(RUN_INFO, info)
        writer.write_json(METRICS, metrics)
        if figures and len(signals.get("t", ())):
            if drawer is not None:
                drawer.draw(writer.folder, signals, info)
            else:
                from .plots import plot_run

                plot_run(writer.folder, signals, info)
        if written is not None:
            written.result()  # its error, if any, is raised here
        return writer.commit()


def _qualified_name(function: Callable) -> str:
    """``module.name`` of a callable, for run.json (its repr when it has no name)."""
    name = getattr(function, "__qualname__", None)
    module = getattr(function, "__module__", None)
    return f"{module}.{name}" if name and module else repr(function)


def _check_eq34(run: Run) -> str:
    """Eq 34 along the path before the run (:func:`~coopctrl.control.bounds.eq34_along_path`);
    a warning naming the arm and time where it fails, also returned. The check never stops
    the run: the path check has found the motion reachable, so an IK solve of this
    check's coarser samples that fails leaves eq 34 unchecked, with a warning saying so."""
    try:
        message = eq34_warning(eq34_along_path(run))
    except ReachabilityError as error:
        message = f"eq 34 was not checked before the run: {error}"
    if message:
        warnings.warn(message, UserWarning, stacklevel=3)
    return message


def _run_length(scenario: Scenario, duration: float | None) -> float:
    """The simulated time [s]: the scenario's duration, or ``duration`` up to it."""
    period = scenario.control_period
    if duration is None:
        return scenario.duration
    if isinstance(duration, bool) or not isinstance(duration, (int, float)):
        raise GainError(
            f"the run's duration (duration=, or --until) must be a number of seconds, got"
            f" {duration!r}",
            key="duration",
            value=duration,
        )
    if not duration < float("inf") or not duration >= period:
        raise GainError(
            f"the run's duration (duration=, or --until) must be a finite time of at least one"
            f" control period ({period:g} s), got {duration!r} s",
            key="duration",
            value=duration,
        )
    if duration > scenario.duration:
        warnings.warn(
            f"the run's duration (duration=, or --until) {duration:g} s is beyond the"
            f" scenario's; running its {scenario.duration:g} s",
            UserWarning,
            stacklevel=3,
        )
        return scenario.duration
    return float(duration)


def _signals(run: Run, log: Trajectory) -> tuple[dict[str, np.ndarray], bool, str]:
    """The logged and derived signals, cut before the first overflow; diverged, message."""
    signals = log.arrays()
    diverged, message = log.diverged, log.message
    if log.no_truth:
        signals.pop("true_parameters", None)  # unknown, not NaN results
    if len(signals.get("t", ())):
        times = signals["t"]
        signals["object_pose_desired"] = np.asarray(run.object_path.evaluate_many(times)[0])
        active = np.zeros(len(times), dtype=bool)
        for start, end, _ in run.disturbance_windows:
            active |= (times >= start) & (times < end)
        signals["disturbance_active"] = active
        if not log.no_truth:
            _add_lyapunov(run, signals)
    found = _first_overflow(signals)
    if found is not None:
        row, name, value = found
        t = float(signals["t"][row])
        signals = {key: array[:row] for key, array in signals.items()}
        diverged = True
        message = (
            f"t = {t:.4f} s (period {row}): signal '{name}' overflowed ({value:.3g};"
            f" |x| > {OVERFLOW:g} counts as overflow)"
        )
    return signals, diverged, message


def _first_overflow(signals: dict[str, np.ndarray]) -> tuple[int, str, float] | None:
    """(row, signal, value) of the first row with a value that is not finite or too large."""
    first: tuple[int, str, float] | None = None
    for name, array in signals.items():
        if array.dtype.kind != "f" or not len(array):
            continue
        bad = ~(np.abs(array.reshape(len(array), -1)) <= OVERFLOW)
        rows = np.flatnonzero(bad.any(axis=1))
        if len(rows) and (first is None or rows[0] < first[0]):
            row = int(rows[0])
            value = array.reshape(len(array), -1)[row][bad[row]][0]
            first = (row, name, float(value))
    return first


def _metrics(run: Run, log: Trajectory, signals, diverged: bool, message: str) -> dict[str, Any]:
    task = run.controller.system.task
    names = list(run.controller.parameters.names)
    metrics = compute_metrics(signals, names, task.wrench_labels, diverged, task)
    metrics["path_check"] = run.path_report.as_dict()
    if len(signals.get("t", ())):
        # Logged estimates outside the physically consistent set (issue 14).
        metrics["consistency_violations"] = consistency_violations(
            run.controller.parameters, run.controller.system, signals["estimate"]
        )
    projections = getattr(run.controller.law, "projections", None)
    if projections is not None:
        # extended's term 3: the periods in which the projection moved the estimate.
        metrics["projections"] = int(projections)
    metrics.update(_lyapunov_summary(run, signals))
    if log.eq34_warning:
        metrics["eq34_warning"] = log.eq34_warning
    if log.no_truth:
        metrics["no_truth"] = log.no_truth
    metrics["scenario"] = run.name
    metrics["controller"] = run.controller_name
    metrics["engine"] = log.engine
    if log.python:
        metrics["python_callbacks"] = log.python
    if diverged:
        metrics["message"] = message
    return metrics


def run_info(run: Run, log: Trajectory, diverged: bool, message: str, length: float) -> dict:
    """run.json: the resolved scenario, the system, the controller and what happened."""
    task = run.controller.system.task
    spec = run.system.spec
    return {
        "format": 1,
        "coopctrl": version(),
        "scenario": run.scenario.as_dict(),
        "scenario_digest": run.scenario.digest(),
        "system": spec.as_dict() if spec is not None else None,
        "controller": run.controller_name,
        "engine": log.engine,
        "diverged": diverged,
        "message": message,
        "duration_s": length,
        "control_period": run.controller.period,
        "parameter_names": list(run.controller.parameters.names),
        "pose_labels": list(task.pose_labels),
        "wrench_labels": list(task.wrench_labels),
        "sensor_stiffness": getattr(run.plant, "stiffness", run.controller.follower.stiffness),
        "disturbance_windows": [list(window) for window in run.disturbance_windows],
        "parameter_change_times": run.change_times,
    }


def version() -> str:
    """The installed coopctrl's version ("unknown" when it is run from a checkout only)."""
    try:
        return importlib.metadata.version("coopctrl")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - not installed
        return "unknown"


def _add_lyapunov(run: Run, signals: dict[str, np.ndarray]) -> None:
    """V(t) of eq 26 into ``signals``."""
    damping, stiffness = _gain_diagonals(run)
    rates = np.asarray(run.rates, dtype=float)
    error = signals["estimate"] - signals["true_parameters"]
    gamma = 1.0 / rates if rates.size == error.shape[1] else np.zeros(error.shape[1])
    signals["lyapunov"] = lyapunov(signals["X"], signals["Y"], damping, stiffness, error, gamma)


def _eq37_caveat(run: Run) -> str | None:
    """Why eq 37 is no guarantee for this controller even where its gains meet eq 33, or
    None. The check of eq 33 bounds the paper's Omega; ``extended``'s term 4 adds
    (w/2) |K^1/2 d_f|^2 to eq 27 while a disturbance acts, and ``gate_adaptive`` leaves
    <mu, W P~> uncancelled while the gate is closed (docs/extended.md, term 4)."""
    if not isinstance(run.controller, ExtendedController):  # one of the paper's
        return None
    gains = run.controller.gains
    if not gains.composite:  # terms 1-3 keep eq 26-37 (with smaller bounds)
        return None
    if gains.gate_adaptive and gains.gate:
        return (
            "extended.gate_adaptive: eq 29's term is gated, so the robust term would also"
            " have to cover (1 - w) |W P~|, which the eq 33 check does not include"
        )
    if run.disturbance_windows:
        return (
            "extended's composite term (term 4) adds (w/2) |K^1/2 d_f|^2 to eq 27 while the"
            " scenario's disturbances act, which eq 36-37 do not cover"
        )
    return None


def _gain_diagonals(run: Run) -> tuple[np.ndarray, np.ndarray]:
    """The diagonals of C and G of eq 26: the leader's joints, then the follower's task."""
    controller = run.controller
    nb = controller.system.leader.nv
    na = controller.system.task.dim  # the follower's errors live in task space
    position, force = controller.position_gains, controller.force_gains
    damping = np.r_[np.full(nb, position.K_db), np.full(na, force.K_df)]
    stiffness = np.r_[np.full(nb, position.K_pb), np.full(na, force.K_pf)]
    return damping, stiffness


def _lyapunov_summary(run: Run, signals: dict[str, np.ndarray]) -> dict[str, Any]:
    """V of eq 26 (initial, final, max) and the ellipsoid of eq 37 with the time inside it."""
    controller = run.controller
    if not len(signals.get("t", ())):
        return {}
    V = signals.get("lyapunov")
    summary: dict[str, Any] = {
        "lyapunov": None
        if V is None
        else {"initial": float(V[0]), "final": float(V[-1]), "max": float(V.max())}
    }
    if controller.robust:
        nb = controller.system.leader.nv
        na = controller.system.task.dim
        position, force = controller.position_gains, controller.force_gains
        robust = {"leader": controller.robust_leader, "follower": controller.robust_follower}
        eq33 = summary["eq33"] = eq33_report(run.scenario, robust)
        caveat = _eq37_caveat(run)
        regions = {}
        for arm, rows, gains, K_d, K_p in (
            ("leader", slice(0, nb), controller.robust_leader, position.K_db, position.K_pb),
            ("follower", slice(nb, nb + na), controller.robust_follower, force.K_df, force.K_pf),
        ):
            region = ellipsoid(gains, K_d, K_p)
            inside = (np.linalg.norm(signals["X"][:, rows], axis=1) <= region.eta_x) & (
                np.linalg.norm(signals["Y"][:, rows], axis=1) <= region.eta_y
            )
            satisfied = bool(eq33.get(arm, {}).get("satisfied", False))
            regions[arm] = {
                "eta_x": region.eta_x,
                "eta_y": region.eta_y,
                "fraction_of_time_inside": float(inside.mean()),
                # Eq 37 bounds the error only where the gains meet eq 33 (metrics eq33)
                # and the controller keeps the paper's Lyapunov argument (_eq37_caveat).
                "guaranteed": satisfied and caveat is None,
            }
            if satisfied and caveat is not None:
                regions[arm]["reason"] = caveat
        summary["ellipsoid_eq37"] = regions
    return summary


__all__ = ["OVERFLOW", "RunResult", "execute", "run_info", "version"]
