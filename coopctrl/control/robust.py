"""Robust control of eq 31-33, applied per arm on that arm's slice of mu = 2Y + CX.

    U = -rho mu / |mu|   if |mu| > eps
    U = -rho mu / eps    if |mu| <= eps                                      (eq 31)
    rho = b1 + b2 |X| + b3 |Y|                                               (eq 33)

Both branches agree at |mu| = eps, so U is continuous. The core computes both
(core/robust.hpp), the one statement of eq 31-33 in the package; their Python statement is
the oracle they are tested against (tests/oracle_laws.py).
"""

from __future__ import annotations

import numpy as np

from .. import twins
from ..errors import require_nonnegative
from .gains import RobustGains


def robust_bound(gains: RobustGains, X: np.ndarray, Y: np.ndarray) -> float:
    """rho of eq 33 for one arm's error X and its rate Y."""
    return twins.require_core().robust_bound(gains.b1, gains.b2, gains.b3, X, Y)


def robust_term(gains: RobustGains, mu: np.ndarray, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """U of eq 31 with rho of eq 33 for one arm: a unit vector against mu, scaled by rho,
    linear inside eps."""
    return twins.require_core().robust_term(gains.eps, gains.b1, gains.b2, gains.b3, mu, X, Y)


def robust_control(gains: RobustGains, mu: np.ndarray, rho: float) -> np.ndarray:
    """U of eq 31 for a given rho (eq 33 evaluated by the caller): :func:`robust_term` with
    b1 = rho and b2 = b3 = 0."""
    rho = require_nonnegative("rho", rho, owner="robust_control")
    zero = np.zeros(len(mu))
    return twins.require_core().robust_term(gains.eps, rho, 0.0, 0.0, mu, zero, zero)
