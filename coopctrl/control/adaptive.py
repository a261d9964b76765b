"""The adaptive law of eq 29 and the regressor W of eq 24.

    W = blockdiag(Hbar_b*^-1 W_b, K_pp rhobar_1^-1 W_f)                       (eq 24)
    Phat' = -Gamma^-1 W^T (2Y + CX)                                           (eq 29)

Gamma^-1 is diagonal, one update rate per parameter (the paper's "adaptive gains").
The controller integrates the law with explicit Euler at its own sample rate; the step is
the core's (core/adaptive.hpp), its Python statement the oracle (tests/oracle_laws.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .. import twins
from ..errors import DimensionError, GainError, require_positive


class AdaptiveLaw:
    """Parameter estimate Phat with update rates ``rates`` (the diagonal of Gamma^-1)."""

    def __init__(self, initial: Sequence[float], rates: Sequence[float]) -> None:
        self.initial = np.array(initial, dtype=float)
        self.rates = np.array(rates, dtype=float)
        if self.rates.shape != self.initial.shape:
            raise DimensionError(
                f"adaptive rates have shape {self.rates.shape}, estimates {self.initial.shape}"
            )
        if np.any(~np.isfinite(self.rates)) or np.any(self.rates <= 0):
            raise GainError(f"adaptive rates (Gamma^-1) must all be > 0, got {self.rates.tolist()}")
        self.estimate = self.initial.copy()

    def reset(self) -> None:
        """Back to the initial estimate."""
        self.estimate = self.initial.copy()

    def rate(self, W: np.ndarray, mu: np.ndarray) -> np.ndarray:
        """Phat' = -Gamma^-1 W^T mu (eq 29): the core's Euler step of length 1 from zero."""
        projected = self._projected(W, mu)
        return twins.require_core().adaptive_step(
            np.zeros_like(projected), self.rates, projected, 1.0
        )

    def update(self, W: np.ndarray, mu: np.ndarray, dt: float) -> np.ndarray:
        """Advance the estimate by one control period ``dt`` [s]; returns the new estimate."""
        return self.advance(self._projected(W, mu), dt)

    def _projected(self, W: np.ndarray, mu: np.ndarray) -> np.ndarray:
        """W^T mu, once W is (len(mu), one column per parameter)."""
        W, mu = np.asarray(W, dtype=float), np.asarray(mu, dtype=float)
        if W.ndim != 2 or W.shape[1] != len(self.rates) or mu.shape != (W.shape[0],):
            raise DimensionError(
                f"eq 29: W has shape {W.shape} and mu {mu.shape}; expected W of one column"
                f" per parameter ({len(self.rates)}) and one row per entry of mu"
            )
        return W.T.dot(mu)

    def advance(self, projected: np.ndarray, dt: float) -> np.ndarray:
        """:meth:`update` for a known W^T mu (``projected``), without W itself: the core's
        Euler step of eq 29 (core/adaptive.hpp).

        The estimate is replaced, never changed in place, so an earlier one stays valid.
        The core's controller integrates eq 29 itself; a subclass that overrides this
        method is called back by it each period (in a run's loop and in
        :meth:`CooperativeController.step`), with ``self.estimate`` set to the core's Phat,
        and reaches the core's step through ``super().advance``. (A non-finite W^T mu is
        stepped as it is: the run stops on the torques it gives, as without the override.)
        """
        if not 0.0 < dt < math.inf:
            require_positive("dt", dt, owner="AdaptiveLaw.advance")  # raises, naming dt
        if getattr(projected, "shape", None) != self.rates.shape:
            projected = np.asarray(projected, dtype=float)
            if projected.shape != self.rates.shape:
                raise DimensionError(
                    f"AdaptiveLaw.advance: W^T mu has shape {projected.shape}; expected"
                    f" {len(self.rates)} numbers, one per parameter"
                )
        self.estimate = twins.require_core().adaptive_step(self.estimate, self.rates, projected, dt)
        return self.estimate
