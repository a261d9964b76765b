#include "plant.hpp"

#include <cmath>

namespace coopctrl
{
  Plant::Plant(ArmModel & both_, int leader_nv, int tool, int contact, const TaskSpace & task_)
  : both(both_), task(task_), nb(leader_nv), na(both_.nv() - leader_nv), n(both_.nv()),
    tool_(tool), contact_(contact), full_(6, both_.nv()), full_contact_(6, both_.nv()),
    stages_(2 * both_.nv(), 4)
  {
    if (both.nq() != both.nv())
      throw std::invalid_argument("the plant takes joints with nq == nv");
    state = VecX::Zero(2 * n);
    stiffness = VecX::Ones(task.dim());
  }

  void Plant::kinematics(const VecRef & q, Sensor & out)
  {
    both.jacobians(q);
    sense(out);
    both.frame_jacobian(tool_, full_);
    both.frame_jacobian(contact_, full_contact_);
    full_ -= full_contact_;
    task.rows(full_, out.relative);
  }

  void Plant::stage_kinematics(const VecRef & q, Sensor & out)
  {
    both.forward_kinematics(q);
    sense(out);
  }

  void Plant::sense(Sensor & out)
  {
    out.tool = both.frame_placement(tool_);
    out.contact = both.frame_placement(contact_);
    task.deflection(out.tool, out.contact, deflection_);
    out.wrench = stiffness.cwiseProduct(deflection_);
  }

  VecX Plant::rate(const Sensor & s, const VecX & x) const
  {
    VecX out;
    rate(s, x, out);
    return out;
  }

  void Plant::rate(const Sensor & s, const VecX & x, VecX & out) const
  {
    contact_twist_.noalias() = s.relative.leftCols(nb).lazyProduct(x.segment(n, nb)); // -J_c qd_b
    relative_.noalias() = s.relative.rightCols(na).lazyProduct(x.segment(n + nb, na));
    relative_ += contact_twist_;
    if (task.spatial)
      task.deflection_rate(s.tool, s.contact, Vec6(-contact_twist_), relative_);
    out = stiffness.cwiseProduct(relative_);
  }

  Measurement Plant::measure() const
  {
    Measurement m;
    measure(m);
    return m;
  }

  void Plant::measure(Measurement & m) const
  {
    m.t = time;
    m.q_leader = state.segment(0, nb);
    m.q_follower = state.segment(nb, na);
    m.v_leader = state.segment(n, nb);
    m.v_follower = state.segment(n + nb, na);
    m.wrench = sensed_.wrench;
    rate(sensed_, state, m.wrench_rate);
  }

  void Plant::accelerate(
    const VecRef & q, const VecRef & v, const VecX & torque, const Sensor & s,
    Eigen::Ref<VecX> out)
  {
    // tau - (J_a - J_c)^T F_a without the Jacobians: the wrench on each frame.
    const Vec6 wrench = task.full_wrench(s.wrench);
    wrenches_[0] = FrameWrench{tool_, s.tool, -wrench};
    wrenches_[1] = FrameWrench{contact_, s.contact, wrench};
    out = both.aba(q, v, torque, wrenches_, 2);
  }

  void Plant::derivative(const VecX & x, const VecX & torque, Eigen::Ref<VecX> out)
  {
    if (x.size() != 2 * n || torque.size() != n || out.size() != 2 * n)
      throw std::invalid_argument(format("derivative: expected %d states, %d torques", 2 * n, n));
    stage_kinematics(x.head(n), stage_);
    out.head(n) = x.tail(n);
    accelerate(x.head(n), x.tail(n), torque, stage_, out.tail(n));
  }

  void Plant::step(const VecX & tau, double duration)
  {
    if (!std::isfinite(tau.dot(tau)) && !tau.allFinite())
      throw Stop{
        kDivergence,
        format(
          "t = %.4f s: controller returned non-finite torques (leader %s, follower %s)", time,
          vector_text(tau.data(), nb).c_str(), vector_text(tau.data() + nb, na).c_str())};
    const double h = duration / substeps;
    const double half = h / 2;
    const double w1 = h / 6, w2 = h / 3;
    x_ = state;
    double t = time;
    for (int s = 0; s < substeps; ++s, ++substep_index)
    {
      held0_ = tau;
      held_mid_ = tau;
      held1_ = tau;
      if (disturbance_at)
      {
        held0_ += Eigen::Map<const VecX>(disturbance_at + n * substep_index, n);
        held_mid_ += Eigen::Map<const VecX>(disturbance_mid + n * substep_index, n);
        held1_ += Eigen::Map<const VecX>(disturbance_at + n * (substep_index + 1), n);
      }
      // Stage 1: the kinematics of the state are known (sensed_, or computed here).
      if (s > 0)
        stage_kinematics(x_.head(n), sensed_);
      stages_.col(0).head(n) = x_.tail(n);
      accelerate(x_.head(n), x_.tail(n), held0_, sensed_, stages_.col(0).tail(n));
      y_ = x_ + half * stages_.col(0);
      stage_kinematics(y_.head(n), stage_);
      stages_.col(1).head(n) = y_.tail(n);
      accelerate(y_.head(n), y_.tail(n), held_mid_, stage_, stages_.col(1).tail(n));
      y_ = x_ + half * stages_.col(1);
      stage_kinematics(y_.head(n), stage_);
      stages_.col(2).head(n) = y_.tail(n);
      accelerate(y_.head(n), y_.tail(n), held_mid_, stage_, stages_.col(2).tail(n));
      y_ = x_ + h * stages_.col(2);
      stage_kinematics(y_.head(n), stage_);
      stages_.col(3).head(n) = y_.tail(n);
      accelerate(y_.head(n), y_.tail(n), held1_, stage_, stages_.col(3).tail(n));
      x_ = x_
           + (w1 * stages_.col(0) + w2 * stages_.col(1) + w2 * stages_.col(2)
              + w1 * stages_.col(3));
      t += h;
    }
    checked(x_, t);
  }

  void Plant::set_state(const VecX & x, double t)
  {
    if (x.size() != 2 * n)
      throw std::invalid_argument(format("state: expected %d numbers", 2 * n));
    state = x;
    time = t;
    kinematics(state.head(n), sensed_);
  }

  void Plant::checked(const VecX & x, double t)
  {
    if (!std::isfinite(x.dot(x)) && !x.allFinite())
      throw Stop{kDivergence, format("t = %.4f s: the plant state became NaN or infinite", t)};
    const double speed = x.tail(n).cwiseAbs().maxCoeff();
    if (speed > max_speed)
      throw Stop{
        kDivergence,
        format(
          "t = %.4f s: a joint speed reached %.3g rad/s (limit %g); the closed loop diverged", t,
          speed, max_speed)};
    set_state(x, t);
    const double deflection = sensed_.wrench.cwiseQuotient(stiffness).cwiseAbs().maxCoeff();
    if (deflection > max_deflection)
      throw Stop{
        kDivergence,
        format(
          "t = %.4f s: the sensor deflection reached %.3g (limit %g); the arms lost contact or"
          " crushed the object",
          t, deflection, max_deflection)};
  }
} // namespace coopctrl
