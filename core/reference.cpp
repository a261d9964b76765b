#include "reference.hpp"

#include <Eigen/LU>

#include <cmath>

namespace coopctrl
{
  namespace
  {
    /// Weights of qdd at t1, t1 - h, t1 - 2h, t1 - 3h in q(t1 + h) - q1 - h qd1, over h^2.
    constexpr double kStormer[4] = {323.0 / 360.0, -11.0 / 15.0, 53.0 / 120.0, -19.0 / 180.0};
    /// How even (relative to the step) the last times must be for the prediction.
    constexpr double kEvenGrid = 1e-9;
  } // namespace

  LeaderReference::LeaderReference(
    ArmModel & arm_, int tool_, const TaskSpace & task_, const SE3 & tool_in_object_)
  : arm(arm_), tool(tool_), task(task_), tool_in_object(tool_in_object_), full_(6, arm_.nv())
  {
    for (int i = 0; i < arm.nv(); ++i)
      free.push_back(i);
    q_guess = VecX::Zero(arm.nq());
  }

  void LeaderReference::restart(const VecX & q)
  {
    q_guess = q;
    known = false;
    recent.clear();
  }

  bool LeaderReference::predict(double t, VecX & q) const
  {
    if (recent.size() < 4)
      return false;
    const Recent & r1 = recent[3];
    const Recent & r2 = recent[2];
    const Recent & r3 = recent[1];
    const Recent & r4 = recent[0];
    const double h = t - r1.t;
    const double allowed = kEvenGrid * h;
    if (!(h > 0 && std::abs(r1.t - r2.t - h) <= allowed && std::abs(r2.t - r3.t - h) <= allowed
          && std::abs(r3.t - r4.t - h) <= allowed))
      return false;
    const double h2 = h * h;
    q = r1.q + h * r1.qd + (h2 * kStormer[0]) * r1.qdd + (h2 * kStormer[1]) * r2.qdd
        + (h2 * kStormer[2]) * r3.qdd + (h2 * kStormer[3]) * r4.qdd;
    return true;
  }

  void LeaderReference::solve(
    double t, const FrameMotion & target, VecX & q, MatX & J, VecX & error)
  {
    const int m = (int)free.size();
    bool have_pose = false;
    SE3 placement;
    if (!known)
      recent.clear();
    else if (!predict(t, q))
    {
      placement = known_placement;
      J = known_jacobian;
      have_pose = true;
    }
    for (int iteration = 0; iteration < max_iterations; ++iteration)
    {
      if (!have_pose)
      {
        arm.jacobians(q);
        placement = arm.frame_placement(tool);
        arm.frame_jacobian(tool, full_);
        task.rows(full_, J);
        have_pose = true;
      }
      error = task.ik_error(placement, target.pose, target.placement);
      const double squared = error.dot(error);
      if (std::sqrt(squared) < tolerance)
      {
        known = true;
        known_placement = placement;
        known_jacobian = J;
        return;
      }
      MatX J_free(J.rows(), m);
      for (int c = 0; c < m; ++c)
        J_free.col(c) = J.col(free[c]);
      const double damping = 1e-10 + 1e-3 * std::min(1.0, squared);
      const MatX normal =
        J_free.transpose() * J_free + damping * MatX::Identity(m, m);
      const VecX step = solve_small(normal, J_free.transpose() * error);
      for (int c = 0; c < m; ++c)
        q[free[c]] -= step[c];
      have_pose = false;
    }
    const std::string goal = task.spatial
                               ? format(
                                   "the placement p = %s",
                                   rounded_text(target.placement.translation().data(), 3).c_str())
                               : format("pose %s", rounded_text(target.pose.data(), 3).c_str());
    throw Stop{
      kReachability,
      format(
        "leader at t = %.3f s: inverse kinematics did not reach %s (residual %.3g after %d"
        " iterations)",
        t, goal.c_str(), norm(error), max_iterations)};
  }

  void LeaderReference::evaluate(
    double t, const double * x, const double * xd, const double * xdd, VecX & q_d, VecX & qd_d,
    VecX & qdd_d)
  {
    const FrameMotion target = tool_motion(task, tool_in_object, x, xd, xdd);
    VecX q = q_guess, error;
    MatX J;
    solve(t, target, q, J, error);
    q_guess = q;
    const int m = (int)free.size();
    MatX J_free(J.rows(), m);
    for (int c = 0; c < m; ++c)
      J_free.col(c) = J.col(free[c]);
    const MatX J_inv =
      invert_jacobian(J_free, [t] { return format("leader at t = %.3f s", t); });
    // qd = J^-1 xd, qdd = J^-1 (xdd - Jdot qd) on the free joints.
    const VecX qd_free = J_inv * target.rate;
    VecX qd = VecX::Zero(arm.nv());
    for (int c = 0; c < m; ++c)
      qd[free[c]] = qd_free[c];
    arm.jacobians_rate(q, qd);
    arm.frame_jacobian_rate(tool, full_);
    MatX J_dot;
    task.rows(full_, J_dot);
    const VecX qdd_free = J_inv * (target.acceleration - J_dot * qd);
    VecX qdd = VecX::Zero(arm.nv());
    for (int c = 0; c < m; ++c)
      qdd[free[c]] = qdd_free[c];
    // The next prediction starts from q refined by one Newton step of its residual.
    VecX refined = q;
    const VecX correction = J_inv * error;
    for (int c = 0; c < m; ++c)
      refined[free[c]] -= correction[c];
    recent.push_back(Recent{t, refined, qd, qdd});
    if (recent.size() > 4)
      recent.pop_front();
    q_d = q;
    qd_d = qd;
    qdd_d = qdd;
  }
} // namespace coopctrl
