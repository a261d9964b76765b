// The adaptive law of eq 29 on the regressor W of eq 24 (tests/oracle_laws.py,
// parameters.py, tests/oracle_control.py adaptive_terms):
//
//     W = blockdiag(Hbar_b*^-1 W_b, K_pp J_a Hbar_a^-1 W_f)                   (eq 24)
//     Phat' = -Gamma^-1 W^T (2Y + CX)                                          (eq 29)
//
// integrated with explicit Euler at the controller's period. W_b = W(q_b, qd_b, qdd_db)
// and W_f = W(q_a, qd_a, alpha) are inverse-dynamics regressors: Pinocchio's joint torque
// regressor of each body's joint times a constant 10 x k map A B (ParameterSet). The
// adaptive torques W_b (Phat_b - Pbar_b), W_f (Phat_f - Pbar_f) are added to eq 7 and 18.
// W is never formed: W^T mu = W_b^T (Hbar_b^-1 mu_b) and W_f^T Hbar_a^-1 J_a^T K_pp mu_f.
#pragma once

#include "model.hpp"

namespace coopctrl
{
  /// The regressor columns of one body and their map to the chosen parameters.
  struct Block
  {
    int joint;                // Pinocchio joint carrying the body
    MatX AB;                  // 10 x k
    std::vector<int> columns; // in the role's block
  };

  /// W of one role at (q, v, a), into ``W``: the joint torque regressor times the blocks'
  /// A B.
  void role_regressor(
    ArmModel & arm, const std::vector<Block> & blocks, int size, const VecX & q, const VecX & v,
    const VecX & a, MatX & W);

  struct AdaptiveLaw
  {
    VecX nominal, rates, estimate;
    std::vector<Block> blocks_leader, blocks_follower;
    std::vector<int> leader_columns, follower_columns; // into the parameter vector

    /// Phat += dt (-Gamma^-1 W^T mu) for a known W^T mu.
    void advance(const VecX & projected, double dt)
    {
      estimate = estimate + dt * (-rates.cwiseProduct(projected));
    }
  };
} // namespace coopctrl
