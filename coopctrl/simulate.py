"""The closed loop: a controller and a plant, sampled at the controller's rate.

The controller sees measurements only. A :class:`TruthMonitor` may look at the plant's
true system beside the loop to log what only a simulation can know: the true parameters
(for P-tilde in eq 26) and condition eq 34. It never feeds anything back.
"""

from __future__ import annotations

import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .control import CooperativeController
from .errors import DivergenceError, GainError, SingularityError
from .parameters import ParameterSet
from .plant import SimulatedPlant


@dataclass
class Trajectory:
    """Logged signals of a run, one row per control period, in preallocated arrays."""

    rows: int
    columns: dict[str, np.ndarray] = field(default_factory=dict)
    size: int = 0
    diverged: bool = False
    message: str = ""
    eq34_warning: str = ""

    def record(self, row: int, **values) -> None:
        """Write one row of every signal (arrays are made on the first row)."""
        columns = self.columns
        for key, value in values.items():
            column = columns.get(key)
            if column is None:
                column = columns[key] = np.zeros((self.rows, *np.shape(value)))
            column[row] = value
        self.size = row + 1

    def arrays(self) -> dict[str, np.ndarray]:
        """Every signal, trimmed to the rows written."""
        return {key: value[: self.size] for key, value in self.columns.items()}


class TruthMonitor:
    """Reads the plant's true system beside the loop for logging (never for control).

    Condition eq 34 depends on the configuration only, slowly: it is evaluated every
    ``every`` control periods and held in between.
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
        self._eq34 = (0.0, 0.0)

    def true_parameters(self) -> np.ndarray:
        """P of the plant now, in the controller's parameter description."""
        system = self.plant.system
        revision = (
            getattr(system.leader, "revision", None),
            getattr(system.follower, "revision", None),
        )
        if revision != self._revision or revision == (None, None):
            self._values = self.parameters.values(system)
            self._revision = revision
        return self._values

    def eq34_at(self, step: int) -> tuple[float, float]:
        """:meth:`eq34`, refreshed every ``every`` steps."""
        if step % self.every == 0:
            self._eq34 = self.eq34()
        return self._eq34

    def eq34(self) -> tuple[float, float]:
        """max ||H_b*^-1 Hbar_b* - I|| and ||K_pp (H_a^-1 Hbar_a - I) K_pp^-1|| now (eq 34)."""
        plant, nominal = self.plant, self.controller.system
        values = []
        for true_arm, nominal_arm, q, scale in (
            (plant.system.leader, nominal.leader, plant.q_leader, None),
            (plant.system.follower, nominal.follower, plant.q_follower, plant.stiffness),
        ):
            H = pin.crba(true_arm.model, true_arm.data, q)
            H_bar = pin.crba(nominal_arm.model, nominal_arm.data, q)
            M = np.linalg.solve(H, H_bar) - np.eye(len(q))
            if scale is not None:
                # K_pp acts in task space; map through J_a: K J (H^-1 Hbar - I) J^-1 K^-1.
                pin.computeJointJacobians(true_arm.model, true_arm.data, q)
                J = plant.system.task.jacobian(
                    true_arm.model, true_arm.data, true_arm.tool_frame_id
                )
                # A redundant arm: J^+ in place of J^-1, as in its control law.
                J_inv = np.linalg.inv(J) if J.shape[0] == J.shape[1] else np.linalg.pinv(J)
                M = (scale[:, None] * (J @ M @ J_inv)) / scale[None, :]
            values.append(float(np.linalg.norm(M, 2)))
        return values[0], values[1]


def simulate(
    plant: SimulatedPlant,
    controller: CooperativeController,
    duration: float,
    *,
    progress: Callable[[float], None] | None = None,
) -> Trajectory:
    """Run the loop for ``duration`` seconds at the controller's period.

    On divergence the run stops; the trajectory holds what was logged before, with
    ``diverged`` set and ``message`` saying when and why.
    """
    if not duration > 0:
        raise GainError(f"duration must be > 0 s, got {duration!r}")
    period = controller.period
    steps = round(duration / period)
    monitor = TruthMonitor(plant, controller)
    log = Trajectory(steps)
    system = plant.system
    for k in range(steps):
        m = plant.measure()
        try:
            out = controller.step(m)
        except (DivergenceError, SingularityError) as error:
            # A singular pose reached mid-run means the loop has already left its region.
            log.diverged, log.message = True, f"t = {m.t:.4f} s: {error}"
            break
        eq34 = monitor.eq34_at(k)
        if not log.eq34_warning and max(eq34) >= 1.0:
            log.eq34_warning = (
                f"t = {m.t:.3f} s: condition eq 34 fails (leader {eq34[0]:.3f},"
                f" follower {eq34[1]:.3f}; each must stay < 1); the robust bound rho of eq 32"
                " no longer exists"
            )
            warnings.warn(log.eq34_warning, RuntimeWarning, stacklevel=2)
        log.record(
            k,
            t=m.t,
            q_leader=m.q_leader,
            v_leader=m.v_leader,
            q_follower=m.q_follower,
            v_follower=m.v_follower,
            wrench=m.wrench,
            wrench_rate=m.wrench_rate,
            true_parameters=monitor.true_parameters(),
            eq34=eq34,
            tau_leader=out.tau_leader,
            tau_follower=out.tau_follower,
            q_desired=out.q_desired,
            wrench_desired=out.wrench_desired,
            X=out.X,
            Y=out.Y,
            U=out.U,
            estimate=out.estimate,
        )
        try:
            plant.step(out.tau_leader, out.tau_follower, period)
        except DivergenceError as error:
            log.diverged, log.message = True, str(error)
            break
        if progress is not None and k % 500 == 0:
            progress(m.t)
    if log.size:
        log.columns["object_pose"] = system.object_poses(log.columns["q_leader"][: log.size])
    return log


def print_progress(label: str) -> Callable[[float], None]:
    """A progress callback that rewrites one line on stderr."""
    start = time.perf_counter()

    def report(t: float) -> None:
        elapsed = time.perf_counter() - start
        sys.stderr.write(f"\r{label}: t = {t:6.2f} s ({elapsed:5.1f} s wall)")
        sys.stderr.flush()

    return report
