// Robust control of eq 31-33, per arm on that arm's slice of mu = 2Y + CX (tests/oracle_laws.py):
//
//     U = -rho mu / max(|mu|, eps),   rho = b1 + b2 |X| + b3 |Y|             (eq 31, 33)
#pragma once

#include "common.hpp"

#include <algorithm>

namespace coopctrl
{
  struct RobustGains
  {
    double eps = 1.0, b1 = 0.0, b2 = 0.0, b3 = 0.0;

    /// rho of eq 33 for one arm's error X and its rate Y.
    double bound(const VecX & X, const VecX & Y) const
    {
      return b1 + b2 * norm(X) + b3 * norm(Y);
    }
    /// U of eq 31 for one arm, into ``U``.
    void control(const VecX & mu, const VecX & X, const VecX & Y, VecX & U) const
    {
      U = (-bound(X, Y) / std::max(norm(mu), eps)) * mu;
    }
  };
} // namespace coopctrl
