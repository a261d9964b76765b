// Task spaces (coopctrl/taskspace.py holds their rows and poses; the deflection's Python
// statement is tests/oracle_plant.py): which twist rows a task uses, and how poses, the
// sensor deflection and inverse-kinematics errors are read in it.
//
// Planar: (x, y, phi), rows 0, 1, 5 of a LOCAL_WORLD_ALIGNED twist. Spatial: 6-D twists
// [v; omega] in world axes; every orientation difference is the SO(3) log of the relative
// rotation: e = [p_a - p_c; log3(R_a R_c^T)] (eq 16 in space).
#pragma once

#include "model.hpp"

namespace coopctrl
{
  struct TaskSpace
  {
    bool spatial = false;

    int dim() const
    {
      return spatial ? 6 : 3;
    }
    /// The task rows of a 6 x n LOCAL_WORLD_ALIGNED matrix.
    void rows(const Mat6X & full, MatX & out) const;
    /// A task wrench as the 6-D [f; m] whose task rows it is (rows() transposed).
    Vec6 full_wrench(const VecX & wrench) const;
    /// Task coordinates of a placement: (x, y, phi) or (p, roll, pitch, yaw).
    VecX pose(const SE3 & placement) const;
    /// Sensor deflection e = x_a - x_c of the follower's tool from the contact (eq 16),
    /// into ``out``.
    void deflection(const SE3 & tool, const SE3 & contact, VecX & out) const;
    /// de/dt from the relative twist J_a qd_a - J_c qd_b and the contact's twist J_c qd_b:
    /// the relative twist in the plane, in space with the exact rate of the SO(3) log,
    /// Jlog3(R_e) R_e^T (omega_a - R_e omega_c), R_e = R_a R_c^T. In place: ``rate`` holds
    /// the relative twist on entry, de/dt on return.
    void deflection_rate(
      const SE3 & tool, const SE3 & contact, const Vec6 & contact_twist, VecX & rate) const;
    /// Inverse-kinematics error of a frame at ``placement`` from its target, into ``error``:
    /// planar, the
    /// pose minus the goal with the angle wrapped to [-pi, pi); spatial, [p - p_t;
    /// log3(R R_t^T)].
    void ik_error(const SE3 & placement, const VecX & goal, const SE3 & target, VecX & error)
      const;
  };

  /// A frame's desired motion: placement (spatial) or task pose (planar), and the task
  /// twist and its rate, in world axes.
  struct FrameMotion
  {
    SE3 placement;
    VecX pose, rate, acceleration;
  };

  /// The leader's tool motion for a desired object motion (x, xd, xdd in task coordinates)
  /// into ``out``,
  /// the tool being welded to the object at ``tool_in_object`` (tests/oracle_reference.py:
  /// planar_tool_motion in the plane; pose_motion and rigid_point_motion in space, with
  /// the world angular velocity and acceleration of R = Rz(y) Ry(p) Rx(r)).
  void tool_motion(
    const TaskSpace & task, const SE3 & tool_in_object, const double * x, const double * xd,
    const double * xdd, FrameMotion & out);

  /// The closed-form 3-vector cross product (tests/oracle_linalg.py cross).
  inline Vec3 cross(const Vec3 & a, const Vec3 & b)
  {
    return Vec3(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]);
  }
} // namespace coopctrl
