// Python overrides of single steps (coopctrl/compiled.py installs a hook for each method a
// Python subclass overrides; the rest stays compiled). This is the pattern of Drake's
// LeafSystem and Crocoddyl's ActionModelAbstract, with std::function in place of a
// virtual method so that the compiled laws stay plain structs:
//
//   adaptive_update  AdaptiveLaw.advance                Phat after one period of eq 29
//   robust_term      CooperativeController.robust_term  U of eq 31 for one arm
//   leader_torque    LeaderPositionControl.torque       tau_b of eq 7
//   follower_torque  FollowerForceControl.torque        tau_a of eq 18
//   control          CooperativeController.step         the whole controller
//
// An empty hook means the compiled law runs; ``control`` (a subclass that overrides the
// controller's step, or one whose parts the core cannot mirror) replaces them all. The
// controller a Python CooperativeController steps one period at a time (Loop.control,
// coopctrl.compiled.CoreController) never gets ``control``: a subclass's step reaches it
// through super().step. A foreign plant is driven through PlantDriver (plant.hpp).
#pragma once

#include "plant.hpp"

#include <functional>

namespace coopctrl
{
  /// What the controller computed in one period.
  struct Output
  {
    VecX tau_leader, tau_follower, q_desired, wrench_desired, X, Y, U;
  };

  struct Hooks
  {
    /// The whole controller: the Output for a measurement; ``logged`` receives Phat
    /// before this period's update.
    std::function<Output(const Measurement & m, double * logged)> control;
    /// Phat after one period from Phat and W^T mu (eq 29).
    std::function<VecX(const VecX & estimate, const VecX & projected, double dt)>
      adaptive_update;
    /// U of eq 31 for arm 0 (the leader, on mu_b) or 1 (the follower, on mu_f).
    std::function<VecX(int arm, const VecX & mu, const VecX & X, const VecX & Y)> robust_term;
    /// tau_b of eq 7 at (q_b, qd_b) for qdd_db, E, Edot and U_b.
    std::function<VecX(
      const VecX & q, const VecX & v, const VecX & qdd_d, const VecX & E, const VecX & E_dot,
      const VecX & U)>
      leader_torque;
    /// tau_a of eq 18; J, J_inv, J_dot are the follower's at (q_a, qd_a).
    std::function<VecX(
      const VecX & q, const VecX & v, const VecX & wrench, const VecX & wrench_rate,
      const VecX & force_acc_d, const VecX & E_f, const VecX & E_f_dot, const VecX & U,
      const MatX & J, const MatX & J_inv, const MatX & J_dot)>
      follower_torque;
  };
} // namespace coopctrl
