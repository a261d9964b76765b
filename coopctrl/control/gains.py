"""Gains of the control laws, validated when they are made."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import require_nonnegative, require_positive


@dataclass(frozen=True)
class PositionGains:
    """K_db, K_pb of eq 7 (scalar gains on every joint) [1/s, 1/s^2]."""

    K_db: float = 6.0
    K_pb: float = 10.0

    def __post_init__(self) -> None:
        require_positive("K_db", self.K_db, owner="PositionGains")
        require_positive("K_pb", self.K_pb, owner="PositionGains")


@dataclass(frozen=True)
class ForceGains:
    """K_df, K_pf of eq 18 (scalar gains on every wrench component) [1/s, 1/s^2]."""

    K_df: float = 0.6
    K_pf: float = 10.0

    def __post_init__(self) -> None:
        require_positive("K_df", self.K_df, owner="ForceGains")
        require_positive("K_pf", self.K_pf, owner="ForceGains")


@dataclass(frozen=True)
class RobustGains:
    """eps of eq 31 and b1, b2, b3 of eq 33 for one arm: rho = b1 + b2 |X| + b3 |Y|."""

    eps: float
    b1: float
    b2: float = 0.0
    b3: float = 0.0

    def __post_init__(self) -> None:
        require_positive("eps", self.eps, owner="RobustGains")
        require_nonnegative("b1", self.b1, owner="RobustGains")
        require_nonnegative("b2", self.b2, owner="RobustGains")
        require_nonnegative("b3", self.b3, owner="RobustGains")


@dataclass(frozen=True)
class PostureGains:
    """Null-space posture gains of a redundant follower: xi = -K_p (q - q_rest) - K_d qd.

    [1/s^2, 1/s]; the follower's torque gains Hbar_a (I - J^+ J) xi, which moves the arm
    in the null space of its task Jacobian only.
    """

    K_p: float = 10.0
    K_d: float = 6.0

    def __post_init__(self) -> None:
        require_nonnegative("K_p", self.K_p, owner="PostureGains")
        require_nonnegative("K_d", self.K_d, owner="PostureGains")
