"""The Lyapunov function of eq 26 and the ellipsoid of eq 36-37.

    2V = <Y + CX, Y + CX> + <Y, Y> + 2 <GX, X> + <Ptilde, Gamma Ptilde>        (eq 26)

with X = [E; E_f], Y = Xdot, C = blockdiag(K_db, K_df), G = blockdiag(K_pb, K_pf) and
Ptilde = Phat - P. With the robust term of eq 31 on one arm (its own eps, b1..b3):

    d      = (eps/4) b1 + (eps b2)^2 / (64 lambda_cG) + (eps b3)^2 / (64 lambda_g)
    eta_x  = eps b2 / (8 lambda_cG) + sqrt(d / lambda_cG)
    eta_y  = eps b3 / (8 lambda_g)  + sqrt(d / lambda_g)                       (eq 37)

lambda_cG and lambda_g are the smallest eigenvalues of CG and C (per arm: K_d K_p, K_d).
V is a simulation diagnostic: it needs the true P, which no controller has.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .gains import RobustGains


def lyapunov(
    X: np.ndarray,
    Y: np.ndarray,
    damping: np.ndarray,
    stiffness: np.ndarray,
    parameter_error: np.ndarray,
    gamma: np.ndarray,
) -> np.ndarray:
    """V of eq 26 for rows of X, Y (n_rows x 2n) and Ptilde (n_rows x k).

    ``damping`` and ``stiffness`` are the diagonals of C and G; ``gamma`` that of Gamma.
    """
    CX = X * damping
    V = np.sum((Y + CX) ** 2, axis=1) + np.sum(Y**2, axis=1) + 2 * np.sum(stiffness * X**2, axis=1)
    if parameter_error.size:
        V = V + np.sum(gamma * parameter_error**2, axis=1)
    return 0.5 * V


@dataclass(frozen=True)
class Ellipsoid:
    """Radii of the region of eq 37 for one arm: |X_arm| <= eta_x and |Y_arm| <= eta_y."""

    eta_x: float
    eta_y: float
    d: float


def ellipsoid(gains: RobustGains, K_d: float, K_p: float) -> Ellipsoid:
    """eta_x, eta_y of eq 37 for an arm with gains K_d, K_p and robust gains ``gains``."""
    lambda_cg, lambda_g = K_d * K_p, K_d
    eps = gains.eps
    d = eps / 4 * gains.b1 + (eps * gains.b2) ** 2 / (64 * lambda_cg)
    d += (eps * gains.b3) ** 2 / (64 * lambda_g)
    return Ellipsoid(
        eps * gains.b2 / (8 * lambda_cg) + np.sqrt(d / lambda_cg),
        eps * gains.b3 / (8 * lambda_g) + np.sqrt(d / lambda_g),
        d,
    )
