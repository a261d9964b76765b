#include "reference.hpp"

#include <Eigen/LU>

#include <algorithm>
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
    stale = false;
    recent.clear();
  }

  void LeaderReference::resume(const VecX & q)
  {
    restart(q);
    known = true;
    stale = true;
  }

  void LeaderReference::refresh()
  {
    if (!known || !stale)
      return;
    arm.jacobians(q_guess);
    known_placement = arm.frame_placement(tool);
    arm.frame_jacobian(tool, full_);
    task.rows(full_, known_jacobian);
    stale = false;
  }

  void LeaderReference::continue_from(const LeaderReference & other)
  {
    if (other.arm.nq() != arm.nq() || other.arm.nv() != arm.nv() || other.free != free
        || other.task.spatial != task.spatial
        || !other.tool_in_object.isApprox(tool_in_object, 0.0))
      throw std::invalid_argument(
        "continue_from: the references differ in their arm, grasp, task or free joints");
    q_guess = other.q_guess;
    known = other.known;
    stale = other.stale;
    known_placement = other.known_placement;
    known_jacobian = other.known_jacobian;
    recent = other.recent;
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

  const MatX & free_columns(const MatX & J, const std::vector<int> & free, MatX & scratch)
  {
    const int m = (int)free.size();
    bool all = m == (int)J.cols();
    for (int c = 0; all && c < m; ++c)
      all = free[c] == c;
    if (all)
      return J;
    scratch.resize(J.rows(), m);
    for (int c = 0; c < m; ++c)
      scratch.col(c) = J.col(free[c]);
    return scratch;
  }

  bool newton_ik(
    ArmModel & arm, int frame, const TaskSpace & task, const std::vector<int> & free,
    const VecX & goal, const SE3 & target, double tolerance, int max_iterations,
    const VecX * lower, const VecX * upper, VecX & q, SE3 & placement, MatX & J, VecX & error,
    bool have_pose, NewtonScratch & s)
  {
    const int m = (int)free.size();
    s.full.resize(6, arm.nv());
    for (int iteration = 0; iteration < max_iterations; ++iteration)
    {
      if (!have_pose)
      {
        arm.jacobians(q);
        placement = arm.frame_placement(frame);
        arm.frame_jacobian(frame, s.full);
        task.rows(s.full, J);
        have_pose = true;
      }
      task.ik_error(placement, goal, target, error);
      const double squared = error.dot(error);
      if (std::sqrt(squared) < tolerance)
        return true;
      const MatX & J_free = free_columns(J, free, s.J_free);
      const double damping = 1e-10 + 1e-3 * std::min(1.0, squared);
      if (J_free.rows() < J_free.cols())
      {
        // More free joints than task coordinates: the same step as J^T (J J^T + lambda 1)^-1
        // e, which lies in J's row space, where (J^T J + lambda 1)^-1 would amplify the
        // round-off along the null space by 1 / lambda.
        s.normal.noalias() = J_free * J_free.transpose();
        s.normal.diagonal().array() += damping;
        solve_small(s.normal, error, s.rhs);
        s.step.noalias() = J_free.transpose() * s.rhs;
      }
      else
      {
        s.normal.noalias() = J_free.transpose() * J_free;
        s.normal.diagonal().array() += damping;
        s.rhs.noalias() = J_free.transpose() * error;
        solve_small(s.normal, s.rhs, s.step);
      }
      for (int c = 0; c < m; ++c)
        q[free[c]] -= s.step[c];
      if (lower != nullptr && upper != nullptr)
        q = q.cwiseMax(*lower).cwiseMin(*upper);
      have_pose = false;
    }
    return false;
  }

  void LeaderReference::scatter(const VecX & part, VecX & out) const
  {
    out.setZero(arm.nv());
    for (int c = 0; c < (int)free.size(); ++c)
      out[free[c]] = part[c];
  }

  void LeaderReference::solve(
    double t, const FrameMotion & target, VecX & q, MatX & J, VecX & error)
  {
    bool have_pose = false;
    SE3 placement;
    if (!known)
      recent.clear();
    else if (!predict(t, q))
    {
      refresh();
      placement = known_placement;
      J = known_jacobian;
      have_pose = true;
    }
    if (newton_ik(
          arm, tool, task, free, target.pose, target.placement, tolerance, max_iterations,
          nullptr, nullptr, q, placement, J, error, have_pose, newton_))
    {
      known = true;
      stale = false;
      known_placement = placement;
      known_jacobian = J;
      return;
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
    tool_motion(task, tool_in_object, x, xd, xdd, target_);
    q_ = q_guess;
    solve(t, target_, q_, J_, error_);
    q_guess = q_;
    invert_jacobian(
      free_columns(J_, free, J_free_), [t] { return format("leader at t = %.3f s", t); },
      J_inv_);
    // qd = J^-1 xd, qdd = J^-1 (xdd - Jdot qd) on the free joints.
    free_part_.noalias() = J_inv_.lazyProduct(target_.rate);
    scatter(free_part_, qd_);
    arm.jacobians_rate(q_, qd_);
    arm.frame_jacobian_rate(tool, full_);
    task.rows(full_, J_dot_);
    task_ = target_.acceleration;
    task_.noalias() -= J_dot_.lazyProduct(qd_);
    free_part_.noalias() = J_inv_.lazyProduct(task_);
    scatter(free_part_, qdd_);
    // The next prediction starts from q refined by one Newton step of its residual. Once
    // four are kept, the oldest entry is rotated to the back and overwritten (its vectors
    // reused, and the deque's blocks: a period allocates nothing).
    while (recent.size() > 4)
      recent.pop_front();
    if (recent.size() == 4)
      std::rotate(recent.begin(), recent.begin() + 1, recent.end());
    else
      recent.emplace_back();
    Recent & entry = recent.back();
    entry.t = t;
    entry.q = q_;
    free_part_.noalias() = J_inv_.lazyProduct(error_);
    for (int c = 0; c < (int)free.size(); ++c)
      entry.q[free[c]] -= free_part_[c];
    entry.qd = qd_;
    entry.qdd = qdd_;
    q_d = q_;
    qd_d = qd_;
    qdd_d = qdd_;
  }
} // namespace coopctrl
