"""What a real cell puts between the plant and the controller: the paper's "uncertainty".

The paper's plant measures exactly; a real cell does not. :class:`Uncertainty` describes
what the loop does to a measurement before the controller sees it, and to the torques
before the plant holds them (``core/uncertainty.cpp`` applies it, in the compiled loop):

- the force sensor's F_a gets a constant bias and Gaussian noise (a standard deviation per
  force component [N] and per torque component [N m], drawn ahead from ``seed``: the same
  seed gives the same run); the rate channel dF_a/dt is left exact;
- joint positions are quantised to the encoder's resolution r (r round(q / r)), and joint
  velocities are what an encoder gives: the backward difference of the quantised
  positions over one control period (zero on the first period);
- the controller sees the measurement of ``delay_periods`` periods ago (the first one
  until then); its own clock runs on;
- each joint's torque is clipped to +-``torque_limit`` (leader's joints, then the
  follower's) before the plant holds it; the log keeps the torque held.

The log keeps the true measurement, so every metric is computed against the plant's true
wrench and pose. Everything is off by default, and the paper's cases stay bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import DimensionError, GainError
from .taskspace import TaskSpace


@dataclass(frozen=True)
class Uncertainty:
    """Sensor noise and bias, encoder quantisation, control delay and torque limits."""

    force_noise: float = 0.0  # [N] standard deviation per force component
    torque_noise: float = 0.0  # [N m] standard deviation per torque component
    force_bias: tuple[float, ...] = ()  # [N] one per force component, or none
    torque_bias: tuple[float, ...] = ()  # [N m] one per torque component, or none
    encoder_resolution: float = 0.0  # [rad or m] 0: exact positions and velocities
    delay_periods: int = 0  # whole control periods
    torque_limit: tuple[float, ...] = ()  # [N m or N] leader's joints, then the follower's
    seed: int = 0  # of the noise draws

    def __post_init__(self) -> None:
        for name in ("force_noise", "torque_noise", "encoder_resolution"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise GainError(f"uncertainty {name} must be a finite number >= 0, got {value!r}")
        if not isinstance(self.delay_periods, int) or self.delay_periods < 0:
            raise GainError(
                f"uncertainty delay_periods must be a whole number >= 0, got {self.delay_periods!r}"
            )
        limits = np.asarray(self.torque_limit, dtype=float)
        if limits.size and not (np.all(np.isfinite(limits)) and np.all(limits > 0)):
            raise GainError(
                "uncertainty torque_limit must be > 0 for every joint, got"
                f" {list(self.torque_limit)}"
            )
        for name in ("force_bias", "torque_bias"):
            if not np.all(np.isfinite(np.asarray(getattr(self, name), dtype=float))):
                raise GainError(f"uncertainty {name} must be finite, got {getattr(self, name)}")

    @property
    def active(self) -> bool:
        """Whether anything is corrupted or limited."""
        return bool(
            self.force_noise
            or self.torque_noise
            or any(self.force_bias)
            or any(self.torque_bias)
            or self.encoder_resolution
            or self.delay_periods
            or len(self.torque_limit)
        )

    def per_coordinate(self, task: TaskSpace) -> tuple[np.ndarray, np.ndarray]:
        """The noise's standard deviation and the bias per task coordinate of ``task``.

        A task coordinate is a force if its twist row is linear (rows 0-2), else a torque.
        """
        is_force = task.row_index < 3
        std = np.where(is_force, self.force_noise, self.torque_noise).astype(float)
        bias = np.zeros(task.dim)
        for name, mask in (("force_bias", is_force), ("torque_bias", ~is_force)):
            given = np.asarray(getattr(self, name), dtype=float)
            if given.size == 0:
                continue
            if given.size != int(mask.sum()):
                raise DimensionError(
                    f"uncertainty {name} has {given.size} entries; the {task.name} task has"
                    f" {int(mask.sum())} {name.split('_')[0]} components"
                )
            bias[mask] = given
        return std, bias

    def settings(self, task: TaskSpace, periods: int, joints: int) -> dict:
        """What ``_loop.Loop.set_uncertainty`` takes for a run of ``periods`` periods of a
        system with ``joints`` joints (both arms)."""
        std, bias = self.per_coordinate(task)
        limits = np.asarray(self.torque_limit, dtype=float)
        if limits.size not in (0, joints):
            raise DimensionError(
                f"scenario key 'uncertainty.torque_limit' has {limits.size}"
                f" {'entry' if limits.size == 1 else 'entries'}; expected {joints}, one per"
                " joint of the arms (the leader's, then the follower's)",
                key="uncertainty.torque_limit",
                value=list(self.torque_limit),
            )
        noise = np.zeros(0)
        if np.any(std > 0):
            draws = np.random.default_rng(self.seed).standard_normal((periods, task.dim))
            noise = np.ascontiguousarray(draws * std)
        return {
            "active": self.active,
            "bias": bias if np.any(bias) else np.zeros(0),
            "noise": noise,
            "resolution": float(self.encoder_resolution),
            "delay": int(self.delay_periods),
            "torque_limit": limits,
        }
