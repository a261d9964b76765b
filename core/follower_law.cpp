#include "follower_law.hpp"

namespace coopctrl
{
  FollowerLaw::FollowerLaw(ArmModel & arm_, int tool_, const TaskSpace & task_)
  : arm(arm_), tool(tool_), task(task_), full_(6, arm_.nv())
  {
    redundant = arm.nv() > task.dim();
  }

  void FollowerLaw::kinematics(const VecX & q, const VecX & v)
  {
    q_ = q;
    arm.jacobians_rate(q, v);
    arm.frame_jacobian(tool, full_);
    task.rows(full_, J);
    arm.frame_jacobian_rate(tool, full_);
    task.rows(full_, J_dot);
    J_inv = task_inverse(J, [] { return std::string("follower tool"); });
    if (redundant)
      null = MatX::Identity(arm.nv(), arm.nv()) - J_inv * J;
  }

  VecX FollowerLaw::joint_acceleration(
    const VecX & force_acc, const VecX & wrench_rate, const VecX & v) const
  {
    const VecX rate = J_inv * compliance.cwiseProduct(wrench_rate);
    if (!redundant)
      return J_inv * (compliance.cwiseProduct(force_acc) - J_dot * rate);
    const VecX xi = -posture_K_p * (q_ - rest) - posture_K_d * v;
    return J_inv * (compliance.cwiseProduct(force_acc) - J_dot * (rate + null * v))
           + null * xi;
  }

  VecX FollowerLaw::torque(
    const VecX & q, const VecX & v, const VecX & wrench, const VecX & wrench_rate,
    const VecX & force_acc_d, const VecX & E_f, const VecX & E_f_dot, const VecX & U) const
  {
    const VecX M = force_acc_d - K_df * E_f_dot - K_pf * E_f;
    const VecX beta = joint_acceleration(M + U, wrench_rate, v);
    return arm.rnea(q, v, beta) + J.transpose() * wrench;
  }
} // namespace coopctrl
