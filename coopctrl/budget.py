"""A size budget: what a run will allocate and compute, estimated before anything is.

Each estimate (:class:`Estimate`) counts bytes, RK4 steps and inverse-kinematics solves
from the scenario's sizes (periods, substeps, path-check and bounds samples, the arms'
joints); :meth:`Budget.check` refuses it with a :class:`~coopctrl.errors.BudgetError`
that states the estimate, when it exceeds the memory the machine has available now (or
an explicit limit) or the compute limits. The byte counts are estimates of the largest
arrays and lists made, not a measurement; they err on the large side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from .errors import BudgetError

FLOAT = 8  # [bytes] one float64
PYTHON_FLOAT = 32  # [bytes] a float in a Python list: the object and its pointer
#: Default compute limits: at about 15 us per RK4 step and 50 us per IK solve (this
#: project's 2-core machine), each is hours of work; an explicit limit raises them.
DEFAULT_MAX_STEPS = 1e9  # RK4 steps of the plant
DEFAULT_MAX_IK = 1e7  # inverse-kinematics solves


@dataclass(frozen=True)
class Estimate:
    """What one piece of work will need: memory [bytes], RK4 steps and IK solves."""

    what: str
    bytes: float
    rk4_steps: float = 0.0
    ik_calls: float = 0.0


@dataclass(frozen=True)
class Budget:
    """Limits for a run: ``memory`` [bytes] (None: the memory available when checked),
    ``steps`` (RK4 steps) and ``ik_calls`` (inverse-kinematics solves)."""

    memory: float | None = None
    steps: float = DEFAULT_MAX_STEPS
    ik_calls: float = DEFAULT_MAX_IK

    def check(self, estimate: Estimate) -> None:
        """Raise :class:`BudgetError` if ``estimate`` exceeds a limit; the memory first."""
        limit, hint = self.memory, "--max-memory, Budget(memory=...)"
        if limit is None:
            limit, hint = available_memory(), "the memory available now; --max-memory sets another"
        if limit is not None and estimate.bytes > limit:
            raise BudgetError(estimate.what, estimate.bytes, limit, "bytes", hint)
        if estimate.rk4_steps > self.steps:
            raise BudgetError(
                estimate.what, estimate.rk4_steps, self.steps, "RK4 steps", "--max-steps raises it"
            )
        if estimate.ik_calls > self.ik_calls:
            raise BudgetError(
                estimate.what, estimate.ik_calls, self.ik_calls, "IK solves", "--max-ik raises it"
            )


def available_memory() -> float | None:
    """Bytes of memory available to a new allocation now (psutil, else /proc/meminfo)."""
    try:
        import psutil
    except ImportError:
        psutil = None
    if psutil is not None:
        return float(psutil.virtual_memory().available)
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return float(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def periods(duration: float, period: float) -> float:
    """Control periods in ``duration`` [s] (a float: it may be far beyond any list's size)."""
    return float(round(duration / period)) if duration / period < 2**62 else duration / period


def path_check(duration: float, spacing: float) -> Estimate:
    """The path check (:func:`coopctrl.pathcheck.check_path`): samples every ``spacing`` [s].

    Its times are an array and a list; each sample solves the leader's and the follower's
    inverse kinematics.
    """
    ratio = duration / spacing
    samples = (math.ceil(ratio - 1e-9) if ratio < 2**62 else ratio) + 1
    return Estimate(
        f"the path check ({samples:.3g} samples every {spacing:g} s)",
        samples * (FLOAT + PYTHON_FLOAT),
        ik_calls=2 * samples,
    )


def loop(count: float, substeps: int, nb: int, na: int, dim: int, parameters: int) -> Estimate:
    """``count`` control periods of ``substeps`` RK4 steps, for arms of nb and na joints.

    The log holds 7 nb + 3 na + 6 dim + 2 p values a period (:data:`coopctrl.simulate.LOGGED`)
    and 2 dim + 5 more after the run (time, poses, eq 34, V); it is counted twice, for the
    copies that metrics and the trajectory file make. The compiled loop's inputs, made
    ahead, add per RK4 step two clock entries (array and list) and two rows of disturbance
    torques, and per period the tool's motion (9) and F_da with its rates (3 dim). The
    leader reference solves its inverse kinematics once a period.
    """
    row = 7 * nb + 3 * na + 8 * dim + 2 * parameters + 5
    per_period = 2 * row * FLOAT + (9 + 3 * dim) * FLOAT
    per_step = 2 * (FLOAT + PYTHON_FLOAT) + 3 * (nb + na) * FLOAT
    steps = count * substeps
    return Estimate(
        f"the run's log and inputs ({count:.3g} periods x {row} values, {steps:.3g} RK4 steps)",
        count * per_period + steps * per_step,
        rk4_steps=steps,
        ik_calls=count,
    )


def bounds(samples: int, corners: int, nb: int, na: int, dim: int, seeds: int = 0) -> Estimate:
    """``coopctrl bounds``: the desired states at ``samples`` times (eleven arrays each, one
    follower IK solve each, and ``seeds`` solves between samples far apart), evaluated at
    ``corners`` corners of the parameter box (about an RK4 step's work each)."""
    per_sample = 11 * 100 + FLOAT * (3 * nb + 2 * na + 6 * dim + dim * nb)
    return Estimate(
        f"the bounds ({samples} samples x {corners} corners)",
        samples * per_sample,
        rk4_steps=float(samples) * corners,
        ik_calls=samples + seeds,
    )
