"""Robust control of eq 31-33, applied per arm on that arm's slice of mu = 2Y + CX.

    U = -rho mu / |mu|   if |mu| > eps
    U = -rho mu / eps    if |mu| <= eps                                      (eq 31)
    rho = b1 + b2 |X| + b3 |Y|                                               (eq 33)

Both branches agree at |mu| = eps, so U is continuous.
"""

from __future__ import annotations

import math

import numpy as np

from .gains import RobustGains


def _norm(x: np.ndarray) -> float:
    # What numpy.linalg.norm computes for a float vector, sqrt(x.x), without its checks.
    return math.sqrt(x.dot(x))


def robust_bound(gains: RobustGains, X: np.ndarray, Y: np.ndarray) -> float:
    """rho of eq 33 for one arm's error X and its rate Y."""
    return gains.b1 + gains.b2 * _norm(X) + gains.b3 * _norm(Y)


def robust_control(gains: RobustGains, mu: np.ndarray, rho: float) -> np.ndarray:
    """U of eq 31 for one arm: a unit vector against mu, scaled by rho, linear inside eps."""
    return (-rho / max(_norm(mu), gains.eps)) * mu
