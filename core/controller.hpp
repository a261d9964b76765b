// The paper's four controllers from one composition of eq 7, 18, 29 and 31
// (control/cooperative.py, CooperativeController): inverse-dynamics (eq 7 + eq 18),
// adaptive (+ U_b1, U_f1 and eq 29), robust (+ U_b2, U_f2 of eq 31-33), adaptive-robust.
// It sees the Measurement only, and its own nominal models. With ``extended`` set it is the
// fifth controller, adaptive-robust plus the four terms of extended.hpp.
#pragma once

#include "adaptive.hpp"
#include "extended.hpp"
#include "follower_law.hpp"
#include "hooks.hpp"
#include "leader_law.hpp"
#include "plant.hpp"
#include "reference.hpp"
#include "robust.hpp"

#include <memory>

namespace coopctrl
{
  class Controller
  {
  public:
    Controller(
      ArmModel & leader, int leader_tool, ArmModel & follower, int follower_tool,
      const TaskSpace & task, const SE3 & tool_in_object);

    TaskSpace task;
    LeaderReference reference;
    LeaderLaw leader;
    FollowerLaw follower;
    AdaptiveLaw law;
    bool adaptive = false, robust = false, adapting = false; // adapting: adaptive with parameters
    RobustGains robust_leader, robust_follower;
    double period = 1e-3;
    Hooks hooks; // Python overrides of single steps (hooks.hpp)
    /// The terms of ``extended`` (extended.hpp), or null for the paper's controllers.
    std::unique_ptr<Extended> extended;
    int leader_contact = -1; // the contact frame on the leader's model (for ``extended``)
    // Inputs of this run, one row per period: the object's path (x, xd, xdd) and F_da
    // (F, Fd, Fdd), dim numbers each.
    const double * path = nullptr;
    const double * force = nullptr;

    /// Torques for period k from a measurement (then updates Phat); ``logged`` receives
    /// Phat before the update. The Output stays valid until the next step.
    const Output & step(const Measurement & m, long long k, double * logged);
    /// Stop{kState} if any measured quantity is NaN or infinite.
    static void check(const Measurement & m);

  private:
    Output out_;
    // One period's vectors, kept so that a period allocates nothing once they are sized.
    VecX qd_d_, qdd_d_, E_, E_dot_, E_f_, E_f_dot_, mu_b_, mu_f_, U_b_, U_f_;
    VecX Fdd_d_; // this period's F_d'' (kept: the laws take a VecX, a Map would be copied)
    VecX delta_, projected_, pushed_, alpha_, stiff_mu_f_;
    // Per role, so that no buffer changes size within a period (a period allocates nothing).
    VecX sliced_b_, sliced_f_, part_b_, part_f_, inverse_mu_b_, inverse_mu_f_;
    VecX before_, pushed_back_;
    MatX W_b_, W_f_;
    void adapt(const Measurement & m, const VecX & Fdd_d, VecX & tau_b, VecX & tau_a);
    /// ``extended``'s J_c, Jdot_c and term 2's acceleration at the measurement.
    void contact_terms(const Measurement & m);
  };
} // namespace coopctrl
