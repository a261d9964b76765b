// The leader's joint reference q_db, qd_db, qdd_db, which coopctrl/reference.py's
// LeaderReference and SpatialLeaderReference run (through the bindings), and the damped
// Newton IK that coopctrl/kinematics.py's newton_ik, newton_ik_spatial call. Their Python
// statements, the oracles: tests/oracle_reference.py, tests/oracle_kinematics.py.
//
// The object's desired motion gives the tool's (tool_motion); damped Newton iterations put
// the tool there, started from the last solution, or, after four calls on an even time
// grid, from q predicted by the four-point Stormer formula (exact for a cubic qdd); then
// qd = J_F^-1 xd and qdd = J_F^-1 (xdd - Jdot qd) on the free joints F (a redundant
// leader holds the others).
#pragma once

#include "linalg.hpp"
#include "task_space.hpp"

#include <deque>

namespace coopctrl
{
  /// Scratch of newton_ik, kept between calls so that a call allocates nothing once sized.
  struct NewtonScratch
  {
    Mat6X full;
    MatX J_free, normal;
    VecX rhs, step;
  };

  /// J's columns of the joints ``free`` (``scratch`` holds them): J itself when every
  /// joint is free, in order.
  const MatX & free_columns(const MatX & J, const std::vector<int> & free, MatX & scratch);

  /// Damped Newton iterations that put ``frame`` of ``arm`` at a task pose (the planar
  /// ``goal``) or placement (the spatial ``target``), TaskSpace::ik_error's e:
  ///
  ///     q_F -= (J_F^T J_F + (1e-10 + 1e-3 min(1, |e|^2)) 1)^-1 J_F^T e
  ///
  /// (computed as J_F^T (J_F J_F^T + lambda 1)^-1 e, the same step, when J_F is wide);
  /// on the joints F = ``free``, each iterate clamped into [lower, upper] when both are
  /// given. With ``have_pose``, ``placement`` and ``J`` are those at ``q`` already. Returns
  /// true when |e| < ``tolerance``: q, placement, J (task rows, all columns) and error are
  /// then the solution's; false after ``max_iterations``, error the last iterate's. The
  /// leader's reference and coopctrl.kinematics (through the bindings) both iterate here.
  bool newton_ik(
    ArmModel & arm, int frame, const TaskSpace & task, const std::vector<int> & free,
    const VecX & goal, const SE3 & target, double tolerance, int max_iterations,
    const VecX * lower, const VecX * upper, VecX & q, SE3 & placement, MatX & J, VecX & error,
    bool have_pose, NewtonScratch & scratch);

  struct Recent
  {
    double t;
    VecX q, qd, qdd;
  };

  class LeaderReference
  {
  public:
    LeaderReference(ArmModel & arm, int tool, const TaskSpace & task, const SE3 & tool_in_object);

    ArmModel & arm; // the controller's nominal leader
    int tool;
    TaskSpace task;
    SE3 tool_in_object;
    std::vector<int> free; // the joints that follow the path (all by default)
    double tolerance = 1e-12;
    int max_iterations = 100;
    VecX q_guess;
    // The last solution's placement and Jacobian, valid while q_guess is that solution
    // (computed when first needed after resume: stale until then).
    bool known = false;
    bool stale = false;
    SE3 known_placement;
    MatX known_jacobian; // task rows, all columns
    std::deque<Recent> recent;

    /// q_db, qd_db, qdd_db at t for the object's motion (x, xd, xdd: dim numbers each).
    void evaluate(
      double t, const double * x, const double * xd, const double * xdd, VecX & q_d, VecX & qd_d,
      VecX & qdd_d);
    /// Forget the last solution and the latest rows (a new q_guess).
    void restart(const VecX & q);
    /// Continue from ``q`` as the last solution (its kinematics computed when first
    /// needed), with no rows yet: another loop's warm start (push its rows to recent).
    void resume(const VecX & q);
    /// The last solution's placement and Jacobian, computed now if stale.
    void refresh();
    /// Continue where ``other`` stands: its q_guess, last solution and latest rows (one
    /// loop handing the warm start to another). ``other`` must be a reference of the same
    /// model (the caller's guarantee: its last solution's kinematics are taken as they
    /// are); the sizes, the grasp, the task and the free joints are checked (the tool's
    /// frame index is each twin's own).
    void continue_from(const LeaderReference & other);

  private:
    Mat6X full_;
    // One call's vectors, kept so that a call allocates nothing once they are sized.
    FrameMotion target_;
    VecX q_, error_, qd_, qdd_, free_part_, task_;
    MatX J_, J_free_, J_inv_, J_dot_;
    NewtonScratch newton_;
    bool predict(double t, VecX & q) const;
    void solve(double t, const FrameMotion & target, VecX & q, MatX & J, VecX & error);
    /// out[free[c]] = part[c], the held joints' entries zero.
    void scatter(const VecX & part, VecX & out) const;
  };
} // namespace coopctrl
