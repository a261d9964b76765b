"""Robust control of eq 31-33, applied per arm on that arm's slice of mu = 2Y + CX.

    U = -rho mu / |mu|   if |mu| > eps
    U = -rho mu / eps    if |mu| <= eps                                      (eq 31)
    rho = b1 + b2 |X| + b3 |Y|                                               (eq 33)

Both branches agree at |mu| = eps, so U is continuous.
"""

from __future__ import annotations

import numpy as np

from .gains import RobustGains


def robust_bound(gains: RobustGains, X: np.ndarray, Y: np.ndarray) -> float:
    """rho of eq 33 for one arm's error X and its rate Y."""
    return gains.b1 + gains.b2 * float(np.linalg.norm(X)) + gains.b3 * float(np.linalg.norm(Y))


def robust_control(gains: RobustGains, mu: np.ndarray, rho: float) -> np.ndarray:
    """U of eq 31 for one arm: a unit vector against mu, scaled by rho, linear inside eps."""
    norm = float(np.linalg.norm(mu))
    return -rho * mu / max(norm, gains.eps)
