#include "uncertainty.hpp"

#include <cmath>

namespace coopctrl
{
  VecX Uncertainty::quantised(const VecX & q) const
  {
    if (resolution <= 0)
      return q;
    VecX out(q.size());
    for (int i = 0; i < q.size(); ++i)
      out[i] = resolution * std::round(q[i] / resolution);
    return out;
  }

  Measurement Uncertainty::corrupt(const Measurement & m, long long k, double period)
  {
    Measurement out = m;
    if (bias.size())
      out.wrench = out.wrench + bias;
    if (noise)
      out.wrench = out.wrench + Eigen::Map<const VecX>(noise + k * m.wrench.size(), m.wrench.size());
    if (resolution > 0)
    {
      out.q_leader = quantised(m.q_leader);
      out.q_follower = quantised(m.q_follower);
      if (have_last_)
      {
        out.v_leader = (out.q_leader - last_leader_) / period;
        out.v_follower = (out.q_follower - last_follower_) / period;
      }
      else
      {
        out.v_leader.setZero();
        out.v_follower.setZero();
      }
      last_leader_ = out.q_leader;
      last_follower_ = out.q_follower;
      have_last_ = true;
    }
    if (delay <= 0)
      return out;
    seen_.push_back(out);
    while ((int)seen_.size() > delay + 1)
      seen_.pop_front();
    Measurement late = seen_.front();
    late.t = m.t; // the controller's own clock runs on
    return late;
  }

  void Uncertainty::limit(VecX & tau) const
  {
    if (!torque_limit.size())
      return;
    tau = tau.cwiseMax(-torque_limit).cwiseMin(torque_limit);
  }

  void Uncertainty::restart()
  {
    seen_.clear();
    have_last_ = false;
  }
} // namespace coopctrl
