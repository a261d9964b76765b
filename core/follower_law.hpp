// Inverse-dynamics force control of the follower (arm a), eq 17-18 (tests/oracle_laws.py):
//
//     tau_a = rhobar_1 K_pp^-1 (M + U_f) + rhobar_2 K_pp^-1 Fd_a + J_a^T F_a + Cbar_a
//     M = Fdd_da - K_df Edot_f - K_pf E_f,  E_f = F_a - F_da                    (eq 18)
//
// rhobar_1 x + rhobar_2 y = Hbar_a J_a^-1 (x - Jdot_a J_a^-1 y): one RNEA of the nominal
// model at beta. A redundant arm (README "Redundant arms") uses the damped pseudo-inverse
// J^+ and a null-space posture term:
//
//     beta = J^+ (K_pp^-1 (M + U_f) - Jdot (J^+ K_pp^-1 Fd_a + N qd_a)) + N xi,
//     N = I - J^+ J,  xi = -K_p (q_a - q_rest) - K_d qd_a.
#pragma once

#include "linalg.hpp"
#include "task_space.hpp"

namespace coopctrl
{
  class FollowerLaw
  {
  public:
    FollowerLaw(ArmModel & arm, int tool, const TaskSpace & task);

    ArmModel & arm; // nominal follower
    int tool;
    TaskSpace task;
    VecX stiffness, compliance; // K_pp, K_pp^-1
    double K_df = 0.6, K_pf = 10.0;
    double posture_K_p = 10.0, posture_K_d = 6.0;
    VecX rest;
    bool redundant = false;

    // Kinematics at the last call of kinematics(): J_a, J_a^-1 (or J^+), Jdot_a, N.
    MatX J, J_inv, J_dot, null;

    /// J_a, its inverse and Jdot_a at (q, v).
    void kinematics(const VecX & q, const VecX & v);
    /// The kinematics at ``q`` given instead (a caller that computed them): N = ``null``,
    /// or I - J^+ J of the given ones when ``null`` is null (redundant arms).
    void set_kinematics(
      const VecX & q, const MatX & J, const MatX & J_inv, const MatX & J_dot,
      const MatX * null = nullptr);
    /// beta for Fdd_a = ``force_acc``: J^-1 (K_pp^-1 force_acc - Jdot J^-1 K_pp^-1 Fd_a),
    /// and for a redundant arm the terms of the header, into ``beta``.
    void joint_acceleration(
      const VecX & force_acc, const VecX & wrench_rate, const VecX & v, VecX & beta);
    /// tau_a of eq 18 into ``tau``; ``extra`` (if not null) is added to beta before the
    /// RNEA (``extended``'s term 2).
    void torque(
      const VecX & q, const VecX & v, const VecX & wrench, const VecX & wrench_rate,
      const VecX & force_acc_d, const VecX & E_f, const VecX & E_f_dot, const VecX & U,
      VecX & tau, const VecX * extra = nullptr);

  private:
    VecX q_; // of the last kinematics() call
    Mat6X full_;
    GramScratch gram_; // a redundant arm's J J^T and its inverse, kept between periods
    VecX rate_, task_, twist_, xi_, command_, beta_; // scratch, sized on first use
  };
} // namespace coopctrl
