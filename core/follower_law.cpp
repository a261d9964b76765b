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
    task_inverse(J, [] { return std::string("follower tool"); }, J_inv, kMinSigma, &gram_);
    if (redundant)
    {
      null.setIdentity(arm.nv(), arm.nv());
      null.noalias() -= J_inv * J;
    }
  }

  void FollowerLaw::set_kinematics(
    const VecX & q, const MatX & J_, const MatX & J_inv_, const MatX & J_dot_,
    const MatX * null_)
  {
    q_ = q;
    J = J_;
    J_inv = J_inv_;
    J_dot = J_dot_;
    if (null_ != nullptr)
      null = *null_;
    else if (redundant)
      null = MatX::Identity(arm.nv(), arm.nv()) - J_inv * J;
  }

  void FollowerLaw::joint_acceleration(
    const VecX & force_acc, const VecX & wrench_rate, const VecX & v, VecX & beta)
  {
    task_ = compliance.cwiseProduct(wrench_rate);
    rate_.noalias() = J_inv.lazyProduct(task_);
    task_ = compliance.cwiseProduct(force_acc);
    if (!redundant)
    {
      task_.noalias() -= J_dot.lazyProduct(rate_);
      beta.noalias() = J_inv.lazyProduct(task_);
      return;
    }
    xi_ = -posture_K_p * (q_ - rest) - posture_K_d * v;
    twist_ = rate_;
    twist_.noalias() += null.lazyProduct(v);
    task_.noalias() -= J_dot.lazyProduct(twist_);
    beta.noalias() = J_inv.lazyProduct(task_);
    beta.noalias() += null.lazyProduct(xi_);
  }

  void FollowerLaw::torque(
    const VecX & q, const VecX & v, const VecX & wrench, const VecX & wrench_rate,
    const VecX & force_acc_d, const VecX & E_f, const VecX & E_f_dot, const VecX & U, VecX & tau,
    const VecX * extra)
  {
    command_ = force_acc_d - K_df * E_f_dot - K_pf * E_f + U; // M + U_f of eq 18
    joint_acceleration(command_, wrench_rate, v, beta_);
    if (extra != nullptr)
      beta_ += *extra;
    tau = arm.rnea(q, v, beta_);
    tau.noalias() += J.transpose().lazyProduct(wrench);
  }
} // namespace coopctrl
