// The controller ``extended``: adaptive-robust (eq 7, 18, 29, 31-33) plus four terms beyond
// the paper (tests/oracle_extended.py states each; docs/extended.md derives them). Signs follow
// the sensor convention: F_a pushes on the object, the leader with the object receives
// +J_c^T F_a, the follower -J_a^T F_a.
//
//   1. coupling (eq 7):   tau_b += -w1 J_c(q_b)^T F_a
//   2. contact (eq 18):   beta += w2 J_a^-1 (xdd_c - Jdot_a J_a^-1 xd_c),
//                         xd_c = J_c qd_b, xdd_c = J_c qdd_db + Jdot_c qd_b
//   3. projection (eq 29): the Euler step of Phat projected onto the physically consistent
//                         estimates in Gamma's metric (the test here, the projection itself
//                         through a hook when an estimate leaves the set)
//   4. composite (eq 29): W^T mu gains w Phi^T K e, e = Phi Phat + c_f the filtered
//                         generalised-momentum prediction error of each arm, K = kappa (S +
//                         nu 1)^-1, S = Phi Gamma^-1 Phi^T, w the disturbance gate
#pragma once

#include "adaptive.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>

#include <functional>

namespace coopctrl
{
  struct ExtendedGains
  {
    double coupling = 0.0;    // w1
    double contact = 0.0;     // w2
    double composite = 0.0;   // kappa [1/s]
    double coefficient = 0.0; // a = 1 - exp(-lambda T), the prediction filter's
    double regularization = 1e-6; // delta
    double gate = 0.0;            // r0 [N m]; 0: no gate
    bool gate_adaptive = false;   // the gate scales eq 29's own term too
  };

  /// One sample of an arm's momentum balance: p, beta = g - C^T qd, the sensor's
  /// generalised force f, and their regressors Y_p and Y_beta = Y_g - Y_c.
  struct MomentumSample
  {
    VecX p, beta, f;
    MatX Y_p, Y_b;
  };

  /// Term 4's prediction error of one arm (tests/oracle_extended.py prediction_update;
  /// its state is control/extended.py MomentumPrediction):
  ///
  ///   Psi_k = (Y_p,k - Y_p,k-1) / T + (Y_b,k + Y_b,k-1) / 2
  ///   eps_k = (p_k - p_k-1) / T + (beta_k + beta_k-1) / 2 - tau_k-1 - (f_k + f_k-1) / 2
  ///   Phi <- Phi + a (Psi - Phi),  c_f <- c_f + a (eps - Psi Pbar - c_f),  e = Phi theta + c_f
  class MomentumPrediction
  {
  public:
    MomentumPrediction(
      ArmModel & arm, const std::vector<Block> & blocks, const std::vector<int> & columns,
      double period, double coefficient, const VecX & nominal);

    ArmModel & arm; // the controller's nominal model of the arm
    const std::vector<Block> & blocks;
    std::vector<int> columns; // the arm's parameters in the parameter vector
    double period, coefficient;
    VecX nominal; // Pbar of the arm's parameters
    MatX Phi;
    VecX offset;  // c_f
    MomentumSample previous;
    bool has_previous = false;

    /// The measurement at t_k, with ``torque`` held since t_k-1 (null at the first one).
    void update(const VecX & q, const VecX & v, const VecX & external, const VecX * torque);
    /// e = Phi theta + c_f.
    void error(const VecX & theta, VecX & e) const;

  private:
    MomentumSample current_;
    Eigen::Matrix<double, 6, 10> momentum_;
    Mat6X J_, J_dot_;
    MatX Y_c_, Psi_, block_;
    VecX zero_, defect_;
    void sample(const VecX & q, const VecX & v, const VecX & external, MomentumSample & s);
  };

  /// composite_direction's matrices, kept between periods so that a period allocates nothing.
  struct CompositeScratch
  {
    MatX weighted, S, shifted; // Phi diag(rates), its product with Phi^T, that shifted
    VecX y;
    Eigen::PartialPivLU<MatX> lu;
  };

  /// Term 4's Phi^T K e into ``direction`` and r = nu y (the part of e outside Phi's range)
  /// into ``unexplained`` (tests/oracle_extended.py composite_direction).
  void composite_direction(
    const MatX & Phi, const VecX & error, const VecX & rates, double kappa, double delta,
    CompositeScratch & scratch, VecX & direction, VecX & unexplained);

  /// w = 1 / (1 + (|r| / r0)^4); 1 for r0 = 0.
  double disturbance_gate(const VecX & unexplained, double r0);

  /// Term 3's set, as the test of whether an estimate lies in it (control/consistency.py
  /// ConsistentSet.project's test): per body, a theta + b >= 0 when all its inequalities
  /// are linear, else A_0 + sum_i theta_i A_i > 0 for each of its LMIs.
  struct ConsistentBody
  {
    std::vector<int> indices;
    bool linear = false;
    MatX a;
    VecX b;
    std::vector<MatX> A0;
    std::vector<std::vector<MatX>> A; // per LMI, one matrix per adapted parameter
  };

  /// Scratch of the test, kept between periods.
  struct ConsistencyScratch
  {
    VecX theta, value; // a body's parameters; a theta + b of its linear test
    MatX M;
    Eigen::LLT<MatX> llt;
  };

  /// Whether ``estimate`` passes every body's test (no projection needed).
  bool consistent(
    const std::vector<ConsistentBody> & bodies, const VecX & estimate, ConsistencyScratch & scratch);

  /// The four terms' gains, state and scratch, owned by the Controller when it is ``extended``.
  struct Extended
  {
    ExtendedGains gains;
    std::vector<MomentumPrediction> predictions; // per adapted arm, leader first
    std::vector<int> roles;                       // 0 leader, 1 follower, per prediction
    double weights[2] = {1.0, 1.0};               // the gate's w per role, last period
    bool projection = false;
    std::vector<ConsistentBody> bodies;
    ConsistencyScratch tested_;
    /// The projection onto the set for (target, previous), called when the test fails.
    std::function<VecX(const VecX & target, const VecX & previous)> project;
    long long projections = 0; // periods in which the projection moved the estimate
    VecX held_leader, held_follower; // the torques of the last period (tau_k-1)
    bool held = false;
    // Contact kinematics of the leader's model at the measurement (task rows).
    MatX J_c, J_c_dot;
    VecX contact; // term 2's joint acceleration
    VecX xd_c, xdd_c, inner; // term 2's contact twist, its acceleration, J_a^-1 xd_c
    VecX external_, error_, direction_, unexplained_, theta_, rates_;
    CompositeScratch composite_;
    Mat6X full_;

    /// Term 4 added to ``projected`` (W^T mu) for the measured state, before eq 29's step.
    void compose(
      const VecX & q_b, const VecX & v_b, const VecX & q_a, const VecX & v_a,
      const VecX & wrench, const MatX & J_a, const AdaptiveLaw & law, VecX & projected);
    /// Term 3 on the law's new estimate (``previous`` the one before the step).
    void keep_consistent(AdaptiveLaw & law, const VecX & previous);
  };
} // namespace coopctrl
