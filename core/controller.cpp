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

  Output Controller::step(const Measurement & m, long long k, double * logged)
  {
    if (hooks.control)
      return hooks.control(m, logged);
    check(m);
    const int d = task.dim();
    VecX q_d, qd_d, qdd_d;
    const double * p = path + 3 * d * k;
    reference.evaluate(m.t, p, p + d, p + 2 * d, q_d, qd_d, qdd_d);
    const double * f = force + 3 * d * k;
    const Eigen::Map<const VecX> F_d(f, d), Fd_d(f + d, d), Fdd_d(f + 2 * d, d);
    const VecX E = m.q_leader - q_d, E_dot = m.v_leader - qd_d;
    const VecX E_f = m.wrench - F_d, E_f_dot = m.wrench_rate - Fd_d;
    // 2 Y + C X; x + x is 2 x exactly.
    const VecX mu_b = E_dot + E_dot + leader.K_db * E;
    const VecX mu_f = E_f_dot + E_f_dot + follower.K_df * E_f;
    VecX U_b = VecX::Zero(E.size()), U_f = VecX::Zero(d);
    if (robust)
    {
      U_b = hooks.robust_term ? hooks.robust_term(0, mu_b, E, E_dot)
                              : robust_leader.control(mu_b, E, E_dot);
      U_f = hooks.robust_term ? hooks.robust_term(1, mu_f, E_f, E_f_dot)
                              : robust_follower.control(mu_f, E_f, E_f_dot);
    }
    follower.kinematics(m.q_follower, m.v_follower);
    VecX tau_b = hooks.leader_torque
                   ? hooks.leader_torque(m.q_leader, m.v_leader, qdd_d, E, E_dot, U_b)
                   : leader.torque(m.q_leader, m.v_leader, qdd_d, E, E_dot, U_b);
    VecX tau_a = hooks.follower_torque
                   ? hooks.follower_torque(
                       m.q_follower, m.v_follower, m.wrench, m.wrench_rate, Fdd_d, E_f, E_f_dot,
                       U_f, follower.J, follower.J_inv, follower.J_dot)
                   : follower.torque(
                       m.q_follower, m.v_follower, m.wrench, m.wrench_rate, Fdd_d, E_f, E_f_dot,
                       U_f);
    const VecX & current = adapting ? law.estimate : law.nominal;
    std::copy(current.data(), current.data() + current.size(), logged);
    if (adapting)
      adapt(m, qdd_d, Fdd_d, mu_b, mu_f, tau_b, tau_a);
    Output out;
    out.tau_leader = tau_b;
    out.tau_follower = tau_a;
    out.q_desired = q_d;
    out.wrench_desired = F_d;
    out.X.resize(E.size() + d);
    out.Y.resize(E.size() + d);
    out.U.resize(E.size() + d);
    out.X << E, E_f;
    out.Y << E_dot, E_f_dot;
    out.U << U_b, U_f;
    return out;
  }

  void Controller::adapt(
    const Measurement & m, const VecX & qdd_d, const VecX & Fdd_d, const VecX & mu_b,
    const VecX & mu_f, VecX & tau_b, VecX & tau_a)
  {
    const VecX delta = law.estimate - law.nominal;
    VecX projected = VecX::Zero(law.estimate.size());
    const int r = (int)law.leader_columns.size(), s = (int)law.follower_columns.size();
    if (r)
    {
      const MatX W_b =
        role_regressor(leader.arm, law.blocks_leader, r, m.q_leader, m.v_leader, qdd_d);
      VecX delta_b(r);
      for (int i = 0; i < r; ++i)
        delta_b[i] = delta[law.leader_columns[i]];
      tau_b = tau_b + W_b * delta_b;
      const VecX part = W_b.transpose() * (leader.arm.inverse_inertia(m.q_leader) * mu_b);
      for (int i = 0; i < r; ++i)
        projected[law.leader_columns[i]] = part[i];
    }
    if (s)
    {
      const VecX alpha = follower.joint_acceleration(Fdd_d, m.wrench_rate, m.v_follower);
      const MatX W_f =
        role_regressor(follower.arm, law.blocks_follower, s, m.q_follower, m.v_follower, alpha);
      VecX delta_f(s);
      for (int i = 0; i < s; ++i)
        delta_f[i] = delta[law.follower_columns[i]];
      tau_a = tau_a + W_f * delta_f;
      const VecX pushed = follower.J.transpose() * follower.stiffness.cwiseProduct(mu_f);
      const VecX part = W_f.transpose() * (follower.arm.inverse_inertia(m.q_follower) * pushed);
      for (int i = 0; i < s; ++i)
        projected[law.follower_columns[i]] = part[i];
    }
    if (hooks.adaptive_update)
      law.estimate = hooks.adaptive_update(law.estimate, projected, period);
    else
      law.advance(projected, period);
  }
} // namespace coopctrl
