#include "controller.hpp"

namespace coopctrl
{
  Controller::Controller(
    ArmModel & leader_arm, int leader_tool, ArmModel & follower_arm, int follower_tool,
    const TaskSpace & task_, const SE3 & tool_in_object)
  : task(task_), reference(leader_arm, leader_tool, task_, tool_in_object),
    leader{leader_arm, 6.0, 10.0}, follower(follower_arm, follower_tool, task_)
  {
  }

  void Controller::check(const Measurement & m)
  {
    const VecX * fields[6] = {&m.q_leader,   &m.v_leader, &m.q_follower,
                              &m.v_follower, &m.wrench,   &m.wrench_rate};
    const char * names[6] = {"q_leader",   "v_leader", "q_follower",
                             "v_follower", "wrench",   "wrench_rate"};
    for (int i = 0; i < 6; ++i)
      if (!fields[i]->allFinite())
        throw Stop{
          kState, format(
                    "measurement '%s' at t = %.4f s is not finite: %s", names[i], m.t,
                    vector_text(fields[i]->data(), (int)fields[i]->size()).c_str())};
  }

  const Output & Controller::step(const Measurement & m, long long k, double * logged)
  {
    Output & out = out_;
    if (hooks.control)
    {
      out = hooks.control(m, logged);
      return out;
    }
    check(m);
    const int d = task.dim();
    const double * p = path + 3 * d * k;
    reference.evaluate(m.t, p, p + d, p + 2 * d, out.q_desired, qd_d_, qdd_d_);
    const double * f = force + 3 * d * k;
    const Eigen::Map<const VecX> F_d(f, d), Fd_d(f + d, d);
    Fdd_d_ = Eigen::Map<const VecX>(f + 2 * d, d);
    const VecX & Fdd_d = Fdd_d_;
    E_ = m.q_leader - out.q_desired;
    E_dot_ = m.v_leader - qd_d_;
    E_f_ = m.wrench - F_d;
    E_f_dot_ = m.wrench_rate - Fd_d;
    // 2 Y + C X; x + x is 2 x exactly.
    mu_b_ = E_dot_ + E_dot_ + leader.K_db * E_;
    mu_f_ = E_f_dot_ + E_f_dot_ + follower.K_df * E_f_;
    if (robust)
    {
      if (hooks.robust_term)
      {
        U_b_ = hooks.robust_term(0, mu_b_, E_, E_dot_);
        U_f_ = hooks.robust_term(1, mu_f_, E_f_, E_f_dot_);
      }
      else
      {
        robust_leader.control(mu_b_, E_, E_dot_, U_b_);
        robust_follower.control(mu_f_, E_f_, E_f_dot_, U_f_);
      }
    }
    else
    {
      U_b_.setZero(E_.size());
      U_f_.setZero(d);
    }
    follower.kinematics(m.q_follower, m.v_follower);
    if (extended)
      contact_terms(m);
    if (hooks.leader_torque)
      out.tau_leader = hooks.leader_torque(m.q_leader, m.v_leader, qdd_d_, E_, E_dot_, U_b_);
    else
      leader.torque(m.q_leader, m.v_leader, qdd_d_, E_, E_dot_, U_b_, out.tau_leader);
    if (extended && extended->gains.coupling != 0.0)
    {
      // Term 1: -w1 J_c^T F_a.
      pushed_back_.noalias() = extended->J_c.transpose() * m.wrench;
      out.tau_leader += -extended->gains.coupling * pushed_back_;
    }
    if (hooks.follower_torque)
      out.tau_follower = hooks.follower_torque(
        m.q_follower, m.v_follower, m.wrench, m.wrench_rate, Fdd_d, E_f_, E_f_dot_, U_f_,
        follower.J, follower.J_inv, follower.J_dot);
    else
      follower.torque(
        m.q_follower, m.v_follower, m.wrench, m.wrench_rate, Fdd_d, E_f_, E_f_dot_, U_f_,
        out.tau_follower, extended && extended->contact.size() ? &extended->contact : nullptr);
    const VecX & current = adapting ? law.estimate : law.nominal;
    std::copy(current.data(), current.data() + current.size(), logged);
    if (adapting)
      adapt(m, Fdd_d, out.tau_leader, out.tau_follower);
    if (extended)
    {
      extended->held_leader = out.tau_leader;
      extended->held_follower = out.tau_follower;
      extended->held = true;
    }
    out.wrench_desired = F_d;
    const int nb = (int)E_.size();
    out.X.resize(nb + d);
    out.Y.resize(nb + d);
    out.U.resize(nb + d);
    out.X << E_, E_f_;
    out.Y << E_dot_, E_f_dot_;
    out.U << U_b_, U_f_;
    return out;
  }

  void Controller::adapt(const Measurement & m, const VecX & Fdd_d, VecX & tau_b, VecX & tau_a)
  {
    delta_ = law.estimate - law.nominal;
    projected_.setZero(law.estimate.size());
    const int r = (int)law.leader_columns.size(), s = (int)law.follower_columns.size();
    if (r)
    {
      role_regressor(leader.arm, law.blocks_leader, r, m.q_leader, m.v_leader, qdd_d_, W_b_);
      sliced_b_.resize(r);
      for (int i = 0; i < r; ++i)
        sliced_b_[i] = delta_[law.leader_columns[i]];
      tau_b.noalias() += W_b_.lazyProduct(sliced_b_);
      inverse_mu_b_.noalias() = leader.arm.inverse_inertia(m.q_leader).lazyProduct(mu_b_);
      part_b_.noalias() = W_b_.transpose().lazyProduct(inverse_mu_b_);
      for (int i = 0; i < r; ++i)
        projected_[law.leader_columns[i]] = part_b_[i];
    }
    if (s)
    {
      follower.joint_acceleration(Fdd_d, m.wrench_rate, m.v_follower, alpha_);
      if (extended && extended->contact.size())
        alpha_ += extended->contact; // W_f at the acceleration eq 18 now commands
      role_regressor(
        follower.arm, law.blocks_follower, s, m.q_follower, m.v_follower, alpha_, W_f_);
      sliced_f_.resize(s);
      for (int i = 0; i < s; ++i)
        sliced_f_[i] = delta_[law.follower_columns[i]];
      tau_a.noalias() += W_f_.lazyProduct(sliced_f_);
      stiff_mu_f_ = follower.stiffness.cwiseProduct(mu_f_);
      pushed_.noalias() = follower.J.transpose().lazyProduct(stiff_mu_f_);
      inverse_mu_f_.noalias() = follower.arm.inverse_inertia(m.q_follower).lazyProduct(pushed_);
      part_f_.noalias() = W_f_.transpose().lazyProduct(inverse_mu_f_);
      for (int i = 0; i < s; ++i)
        projected_[law.follower_columns[i]] = part_f_[i];
    }
    if (extended)
    {
      extended->compose(
        m.q_leader, m.v_leader, m.q_follower, m.v_follower, m.wrench, follower.J, law,
        projected_);
      before_ = law.estimate;
      law.advance(projected_, period);
      extended->keep_consistent(law, before_);
    }
    else if (hooks.adaptive_update)
      law.estimate = hooks.adaptive_update(law.estimate, projected_, period);
    else
      law.advance(projected_, period);
  }

  void Controller::contact_terms(const Measurement & m)
  {
    Extended & x = *extended;
    ArmModel & arm = leader.arm;
    x.full_.resize(6, arm.nv());
    arm.jacobians_rate(m.q_leader, m.v_leader);
    arm.frame_jacobian(leader_contact, x.full_);
    task.rows(x.full_, x.J_c);
    arm.frame_jacobian_rate(leader_contact, x.full_);
    task.rows(x.full_, x.J_c_dot);
    if (x.gains.contact == 0.0)
    {
      x.contact.resize(0);
      return;
    }
    // Term 2: w2 J_a^-1 (xdd_c - Jdot_a J_a^-1 xd_c), xdd_c from the desired qdd_db.
    x.xd_c.noalias() = x.J_c * m.v_leader;
    x.xdd_c.noalias() = x.J_c * qdd_d_;
    x.xdd_c.noalias() += x.J_c_dot * m.v_leader;
    x.inner.noalias() = follower.J_inv * x.xd_c;
    x.xdd_c.noalias() -= follower.J_dot * x.inner;
    x.contact.noalias() = follower.J_inv * x.xdd_c;
    x.contact *= x.gains.contact;
  }
} // namespace coopctrl
