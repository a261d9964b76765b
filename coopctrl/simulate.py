"""The closed loop: a controller and a plant, sampled at the controller's rate.

The controller sees measurements only. A :class:`TruthMonitor` may look at the plant's
true system beside the loop to log what only a simulation can know: the true parameters
(for P-tilde in eq 26) and condition eq 34. It never feeds anything back.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from . import budget, compiled
from .control import CooperativeController
from .errors import CoopCtrlError, GainError, PlantError
from .model import TwoArmSystem
from .parameters import ParameterSet
from .plant import Measurement, SimulatedPlant
from .uncertainty import Uncertainty


@dataclass
class Trajectory:
    """Logged signals of a run, one row per control period, in preallocated arrays."""

    rows: int
    columns: dict[str, np.ndarray] = field(default_factory=dict)
    size: int = 0
    diverged: bool = False
    message: str = ""
    eq34_warning: str = ""
    #: Why the truth-dependent signals (true_parameters, eq34) are missing, or "".
    no_truth: str = ""
    #: The loop that ran: "compiled" (the core's; tests/oracle.py writes "python").
    engine: str = "compiled"
    #: What ran in Python, called back by the core (e.g. "the controller (step)").
    python: list[str] = field(default_factory=list)

    def record(self, row: int, **values) -> None:
        """Write one row of every signal (arrays are made on the first row)."""
        columns = self.columns
        for key, value in values.items():
            column = columns.get(key)
            if column is None:
                column = columns[key] = np.zeros((self.rows, *np.shape(value)))
            column[row] = value
        self.size = row + 1

    def pack(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """Make one column per vector signal of ``values``, all views of one array.

        Returns that array (rows x total width), so that a loop can write a whole row
        with one call; the columns fill as it does.
        """
        widths = [np.size(value) for value in values.values()]
        packed = np.zeros((self.rows, sum(widths)))
        start = 0
        for (key, value), width in zip(values.items(), widths, strict=True):
            column = packed[:, start : start + width].reshape((self.rows, *np.shape(value)))
            if width and not np.shares_memory(column, packed):  # pragma: no cover - a copy
                raise RuntimeError(f"log column '{key}' is not a view of the packed rows")
            self.columns[key] = column
            start += width
        return packed

    def arrays(self) -> dict[str, np.ndarray]:
        """Every signal, trimmed to the rows written."""
        return {key: value[: self.size] for key, value in self.columns.items()}


class TruthMonitor:
    """Reads the plant's true system beside the loop for logging (never for control).

    Condition eq 34 depends on the configuration and the true parameters only, slowly: it
    is evaluated every ``every`` control periods and held in between. The loop only
    notes, at each period, whether the true parameters changed (a copy of the true
    system is kept from then on); :meth:`eq34_rows` evaluates eq 34 after the run from
    the logged joint positions, with the truth of each row.
    """

    def __init__(
        self, plant: SimulatedPlant, controller: CooperativeController, every: int = 10
    ) -> None:
        self.plant = plant
        self.controller = controller
        self.parameters: ParameterSet = controller.parameters
        self.every = every
        self._revision: object = None
        self._values = np.zeros(0)
        #: (first row, copy of the true system) for each stretch of constant truth.
        self._truths: list[tuple[int, TwoArmSystem]] = []

    def true_parameters(self, row: int | None = None) -> np.ndarray:
        """P of the plant now, in the controller's parameter description.

        With ``row`` (the log row of this period), a change of the truth since the last
        call is remembered for :meth:`eq34_rows`.
        """
        system = self.plant.system
        revision = system.revision
        if revision != self._revision:
            self._values = self.parameters.values(system)
            self._revision = revision
            if row is not None:
                self._truths.append((row, system.copy()))
        return self._values

    def eq34_rows(self, q_leader: np.ndarray, q_follower: np.ndarray, evaluate) -> np.ndarray:
        """eq 34 (leader, follower) at each logged row: every ``every`` rows, held between.

        Each sampled row is evaluated with the true system that was in force at that row,
        by ``evaluate(truth, q_leader_rows, q_follower_rows)`` (the core's:
        :func:`coopctrl.compiled.eq34_evaluator`).
        """
        rows = len(q_leader)
        sampled = np.arange(0, rows, self.every)
        values = np.empty((len(sampled), 2))
        starts = [row for row, _ in self._truths] + [rows]
        for (start, truth), end in zip(self._truths, starts[1:], strict=True):
            mine = (sampled >= start) & (sampled < end)
            if np.any(mine):
                picked = sampled[mine]
                values[mine] = evaluate(truth, q_leader[picked], q_follower[picked])
        return np.repeat(values, self.every, axis=0)[:rows]


#: The vectors the loop logs each period besides t, in this order (see :func:`simulate`):
#: the core's layout (:data:`coopctrl.compiled.LOGGED`, ``LogColumn`` in core/loop.hpp).
LOGGED = compiled.LOGGED


def simulate(
    plant,
    controller: CooperativeController,
    duration: float,
    *,
    progress: Callable[[float], None] | None = None,
    uncertainty: Uncertainty | None = None,
) -> Trajectory:
    """Run the loop for ``duration`` seconds at the controller's period.

    On divergence the run stops; the trajectory holds what was logged before, with
    ``diverged`` set and ``message`` saying when and why. Quantities that depend on the
    logged states alone (the object's pose, condition eq 34) are computed after the run.

    The loop is the core's (``core/loop.cpp``, through :mod:`coopctrl.compiled`). What a
    Python subclass overrides is called back (``compiled.OVERRIDABLE``); a controller the
    core cannot mirror (one that overrides its ``step``) runs whole in Python, and so
    does a plant that is not coopctrl's own: ``plant`` is a
    :class:`~coopctrl.plant.SimulatedPlant` or any plant implementing
    :class:`~coopctrl.plant.PlantInterface` (time, measure, step).
    :attr:`Trajectory.python` lists what ran in Python.

    A plant that reports its truth (``plant.system``, its true TwoArmSystem, and
    ``plant.stiffness``, K_pp) has the true parameters and eq 34 logged; for one that does
    not, they are missing and :attr:`Trajectory.no_truth` says why. ``uncertainty``
    (default: the plant's ``uncertainty``) corrupts what the controller sees
    (:mod:`coopctrl.uncertainty`).
    """
    require_loop_plant(plant)
    if uncertainty is None:
        uncertainty = getattr(plant, "uncertainty", None)
    period = controller.period
    steps = _steps(duration, period)
    _check_memory(plant, controller, steps)
    reason = compiled.refusal(plant, controller)
    if reason:
        raise CoopCtrlError(f"the loop cannot run this case: {reason}")
    missing = truth_missing(plant)
    if missing:
        first_measurement(plant)
    monitor = None if missing else TruthMonitor(plant, controller)
    log = Trajectory(steps, no_truth=missing, engine="compiled")
    log.columns["t"] = np.zeros(steps)
    prepared = compiled.run(plant, controller, steps, log, monitor, progress, uncertainty)
    log.python = prepared.python
    if missing:
        log.columns["true_parameters"][:] = np.nan
    if log.size:
        _after_run(
            log,
            monitor,
            lambda q: compiled.object_poses(prepared, q),
            compiled.eq34_evaluator(prepared, getattr(plant, "stiffness", None)),
        )
    return log


def truth_missing(plant: object) -> str:
    """Why ``plant`` reports no truth (""  if it does: a TwoArmSystem ``plant.system``
    and the sensor stiffness ``plant.stiffness``)."""
    if not isinstance(getattr(plant, "system", None), TwoArmSystem):
        return (
            f"the plant ({type(plant).__name__}) reports no true parameters (no .system, a"
            " TwoArmSystem)"
        )
    if getattr(plant, "stiffness", None) is None:
        return f"the plant ({type(plant).__name__}) reports no sensor stiffness (.stiffness)"
    return ""


def require_loop_plant(plant: object) -> None:
    """Refuse a plant the loop cannot drive: one that lacks a part of
    :class:`~coopctrl.plant.PlantInterface` (time, measure, step), by :class:`PlantError`
    naming what is missing."""
    missing = [name for name in ("time", "measure", "step") if not hasattr(plant, name)]
    if missing:
        raise PlantError(
            f"the plant ({type(plant).__name__}) does not implement PlantInterface:"
            f" no {', '.join(missing)}",
            value=type(plant).__name__,
        )


MEASURED = ("t", "q_leader", "v_leader", "q_follower", "v_follower", "wrench", "wrench_rate")


def first_measurement(plant: object) -> Measurement:
    """``plant.measure()``, refused by :class:`PlantError` unless it has every field of
    :class:`~coopctrl.plant.Measurement` (the loop checks the sizes each period)."""
    measured = plant.measure()
    missing = [name for name in MEASURED if not hasattr(measured, name)]
    if missing:
        raise PlantError(
            f"the plant's measure() gave {type(measured).__name__}, without"
            f" {', '.join(missing)}; expected a Measurement (t, q, v of both arms, wrench,"
            " wrench_rate)",
            key="measure",
            value=type(measured).__name__,
        )
    return measured


def _steps(duration: object, period: float) -> int:
    """Control periods in ``duration``; :class:`GainError` unless it is a finite number
    of seconds of at least one period."""
    if isinstance(duration, bool) or not isinstance(duration, (int, float, np.number)):
        raise GainError(
            f"duration must be a number of seconds, got {duration!r}",
            key="duration",
            value=duration,
        )
    if not math.isfinite(duration) or not duration >= period * (1 - 1e-9):
        raise GainError(
            f"duration must be a finite time of at least one control period ({period:g} s),"
            f" got {duration!r} s",
            key="duration",
            value=duration,
        )
    return max(1, round(duration / period))


def _check_memory(plant, controller: CooperativeController, steps: int) -> None:
    """Refuse a run whose log and inputs would not fit in the memory available now."""
    system = controller.system
    estimate = budget.loop(
        steps,
        int(getattr(plant, "substeps", 1)),
        system.leader.nv,
        system.follower.nv,
        system.task.dim,
        len(controller.parameters),
    )
    budget.Budget(steps=math.inf, ik_calls=math.inf).check(estimate)


def _after_run(log: Trajectory, monitor: TruthMonitor, object_poses, eq34=None) -> None:
    """Log the object's pose (by ``object_poses(q_leader)``) and eq 34 (by
    :meth:`TruthMonitor.eq34_rows` with ``eq34``) from the logged states; warn if eq 34
    failed."""
    size, columns = log.size, log.columns
    q_leader, q_follower = columns["q_leader"][:size], columns["q_follower"][:size]
    columns["object_pose"] = object_poses(q_leader)
    if monitor is None:
        return  # eq 34 needs the truth
    eq34 = columns["eq34"] = monitor.eq34_rows(q_leader, q_follower, eq34)
    failed = np.flatnonzero(eq34.max(axis=1) >= 1.0)
    if failed.size:
        row = failed[0]
        log.eq34_warning = (
            f"t = {columns['t'][row]:.3f} s: condition eq 34 fails (leader {eq34[row, 0]:.3f},"
            f" follower {eq34[row, 1]:.3f}; each must stay < 1); the robust bound rho of eq 32"
            " no longer exists"
        )
        warnings.warn(log.eq34_warning, RuntimeWarning, stacklevel=3)
