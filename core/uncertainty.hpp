// What a real cell puts between the plant and the controller (coopctrl/uncertainty.py,
// Uncertainty). The controller sees the corrupted measurement; the log keeps the true one,
// so every metric is computed against the plant's true wrench and pose.
//
//   F_a       + bias + noise (noise drawn ahead in Python from the scenario's seed, a row
//             per period; the rate channel dF_a/dt is left exact)
//   q         quantised to the encoder's resolution r: r round(q / r)
//   qd        as an encoder gives it: the backward difference of the quantised q over one
//             period (0 on the first period)
//   delay     the controller sees the measurement of d periods ago (the first until then)
//   tau       each joint's torque clipped to +-limit before the plant holds it (the log
//             keeps the applied torque)
#pragma once

#include "plant.hpp"

#include <deque>

namespace coopctrl
{
  struct Uncertainty
  {
    bool active = false;
    VecX bias;                      // per task coordinate, or empty
    const double * noise = nullptr; // rows x dim, one row per period, or null
    double resolution = 0.0;        // encoder resolution [rad or m], 0: exact
    int delay = 0;                  // whole periods
    VecX torque_limit;              // [tau_b, tau_a] limits, or empty

    /// What the controller sees at period k of the truth ``m``.
    Measurement corrupt(const Measurement & m, long long k, double period);
    /// Clip [tau_b, tau_a] to the limits.
    void limit(VecX & tau) const;
    /// Forget the measurements seen (a new run).
    void restart();

  private:
    std::deque<Measurement> seen_;
    VecX last_leader_, last_follower_;
    bool have_last_ = false;
    VecX quantised(const VecX & q) const;
  };
} // namespace coopctrl
