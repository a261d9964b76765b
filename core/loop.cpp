#include "loop.hpp"

#include <chrono>

namespace coopctrl
{
  Loop::Loop(
    ArmModel & both, int tool, int contact, ArmModel & leader, int leader_tool,
    ArmModel & follower, int follower_tool, const TaskSpace & task, const SE3 & tool_in_object)
  : plant(both, leader.nv(), tool, contact, task),
    controller(leader, leader_tool, follower, follower_tool, task, tool_in_object)
  {
    if (leader.nv() + follower.nv() != both.nv())
      throw std::invalid_argument("the plant's model must hold both arms' joints");
  }

  const char * const kLogColumnNames[kLogColumns] = {
    "q_leader", "v_leader", "q_follower",     "v_follower", "wrench", "wrench_rate",
    "true_parameters", "tau_leader", "tau_follower", "q_desired", "wrench_desired",
    "X",        "Y",        "U",              "estimate"};

  int Loop::column_size(LogColumn column) const
  {
    const int nb = plant.nb, na = plant.na, d = plant.task.dim();
    switch (column)
    {
    case kQLeader:
    case kVLeader:
    case kTauLeader:
    case kQDesired:
      return nb;
    case kQFollower:
    case kVFollower:
    case kTauFollower:
      return na;
    case kWrench:
    case kWrenchRate:
    case kWrenchDesired:
      return d;
    case kX:
    case kY:
    case kU:
      return nb + d;
    case kTrueParameters:
    case kEstimate:
      return (int)controller.law.nominal.size();
    default:
      throw std::invalid_argument("no such log column");
    }
  }

  std::vector<std::pair<std::string, int>> Loop::columns() const
  {
    std::vector<std::pair<std::string, int>> out;
    for (int c = 0; c < kLogColumns; ++c)
      out.emplace_back(kLogColumnNames[c], column_size((LogColumn)c));
    return out;
  }

  int Loop::column_offset(LogColumn column) const
  {
    int offset = 0;
    for (int c = 0; c < column; ++c)
      offset += column_size((LogColumn)c);
    return offset;
  }

  int Loop::width() const
  {
    return column_offset(kLogColumns);
  }

  const double * Loop::logged(int c, const Measurement & m, const Output & out) const
  {
    switch (c)
    {
    case kQLeader:
      return m.q_leader.data();
    case kVLeader:
      return m.v_leader.data();
    case kQFollower:
      return m.q_follower.data();
    case kVFollower:
      return m.v_follower.data();
    case kWrench:
      return m.wrench.data();
    case kWrenchRate:
      return m.wrench_rate.data();
    case kTauLeader:
      return tau_.data();
    case kTauFollower:
      return tau_.data() + plant.nb;
    case kQDesired:
      return out.q_desired.data();
    case kWrenchDesired:
      return out.wrench_desired.data();
    case kX:
      return out.X.data();
    case kY:
      return out.Y.data();
    case kU:
      return out.U.data();
    default:
      return nullptr; // true parameters, estimate
    }
  }

  void Loop::set_inputs(
    long long rows, const double * path, const double * force, const double * at,
    const double * mid)
  {
    rows_ = rows;
    controller.path = path;
    controller.force = force;
    plant.disturbance_at = at;
    plant.disturbance_mid = mid;
    plant.substep_index = 0;
  }

  std::pair<long long, Stop> Loop::run(long long first, long long last, double * log, double * clock)
  {
    typedef std::chrono::steady_clock Clock;
    if (first < 0 || last > rows_ || first > last)
      throw std::invalid_argument("periods outside the inputs");
    const int w = width();
    const int estimate_column = column_offset(kEstimate);
    plant.substep_index = first * plant.substeps;
    long long k = first;
    try
    {
      for (; k < last; ++k)
      {
        const Clock::time_point start = Clock::now();
        if (driver)
          measured_ = driver->measure();
        else
          plant.measure(measured_);
        const Measurement & m = measured_;
        double * row = log + (long long)w * k;
        const Output * stepped = nullptr;
        try
        {
          if (uncertainty.active)
            stepped = &controller.step(
              uncertainty.corrupt(m, k, controller.period), k, row + estimate_column);
          else
            stepped = &controller.step(m, k, row + estimate_column);
        }
        catch (Stop & stop)
        {
          if (stop.kind == kSingularity)
            stop.message = format("t = %.4f s: ", m.t) + stop.message;
          throw;
        }
        const Output & out = *stepped;
        tau_.resize(plant.nb + plant.na);
        tau_ << out.tau_leader, out.tau_follower;
        if (!tau_.allFinite()) // e.g. a Python override's NaN: the period is not logged
          throw Stop{
            kDivergence,
            format(
              "t = %.4f s: the controller's torques are not finite (leader %s, follower %s)",
              m.t, vector_text(out.tau_leader.data(), (int)out.tau_leader.size()).c_str(),
              vector_text(out.tau_follower.data(), (int)out.tau_follower.size()).c_str())};
        if (uncertainty.active)
          uncertainty.limit(tau_); // the log keeps the torques the plant holds
        double * r = row;
        for (int c = 0; c < kLogColumns; ++c)
        {
          const int size = column_size((LogColumn)c);
          if (const double * value = logged(c, m, out))
            std::copy(value, value + size, r);
          r += size;
        }
        const Clock::time_point controlled = Clock::now();
        try
        {
          if (driver)
            driver->step(tau_, controller.period);
          else
            plant.step(tau_, controller.period);
        }
        catch (Stop &)
        {
          ++k; // this period was logged
          throw;
        }
        if (clock)
        {
          const Clock::time_point stepped = Clock::now();
          clock[2 * k] =
            (double)std::chrono::duration_cast<std::chrono::nanoseconds>(controlled - start)
              .count();
          clock[2 * k + 1] =
            (double)std::chrono::duration_cast<std::chrono::nanoseconds>(stepped - controlled)
              .count();
        }
      }
    }
    catch (const Stop & stop)
    {
      return {k - first, stop};
    }
    return {k - first, Stop{kNone, std::string()}};
  }

  namespace
  {
    /// ``count[kind]`` calls of each kind on ``arm`` at (q, v), on scratch outputs.
    void replay(ArmModel & arm, const std::array<long long, kCallKinds> & count, const VecX & q,
                const VecX & v, int frame, Mat6X & J)
    {
      const VecX zero = VecX::Zero(arm.nv());
      for (long long i = 0; i < count[kJacobians]; ++i)
        arm.jacobians(q);
      for (long long i = 0; i < count[kJacobiansRate]; ++i)
        arm.jacobians_rate(q, v);
      for (long long i = 0; i < count[kForwardKinematics]; ++i)
        arm.forward_kinematics(q);
      for (long long i = 0; i < count[kFramePlacement]; ++i)
        arm.frame_placement(frame);
      for (long long i = 0; i < count[kFrameJacobian]; ++i)
        arm.frame_jacobian(frame, J);
      for (long long i = 0; i < count[kFrameJacobianRate]; ++i)
        arm.frame_jacobian_rate(frame, J);
      for (long long i = 0; i < count[kRnea]; ++i)
        arm.rnea(q, v, zero);
      for (long long i = 0; i < count[kAba]; ++i)
        arm.aba(q, v, zero);
      const FrameWrench none{frame, SE3::Identity(), Vec6::Zero()};
      for (long long i = 0; i < count[kAbaWrenches]; ++i)
        arm.aba(q, v, zero, &none, 1);
      for (long long i = 0; i < count[kRegressor]; ++i)
        arm.regressor(q, v, zero);
      const std::vector<int> bodies = arm.last_bodies();
      for (long long i = 0; i < count[kBodyRegressors]; ++i)
        arm.body_regressors(q, v, zero, bodies.data(), (int)bodies.size());
      for (long long i = 0; i < count[kGravity]; ++i)
        arm.gravity(q);
      for (long long i = 0; i < count[kCoriolis]; ++i)
        arm.coriolis(q, v);
      Eigen::Matrix<double, 6, 10> momentum;
      Mat6X J_dot(6, arm.nv());
      for (long long i = 0; i < count[kBodyMomentum]; ++i)
        arm.body_momentum(arm.njoints() - 1, momentum, J, J_dot);
      for (long long i = 0; i < count[kMinverse]; ++i)
        arm.inverse_inertia(q);
      for (long long i = 0; i < count[kCrba]; ++i)
        arm.inertia(q);
    }
  } // namespace

  std::vector<double> Loop::floor_calls(
    const std::vector<std::array<long long, kCallKinds>> & counts, int iterations)
  {
    typedef std::chrono::steady_clock Clock;
    if (counts.size() != 3)
      throw std::invalid_argument("floor_calls: counts of the leader, follower and both models");
    ArmModel & leader = controller.leader.arm;
    ArmModel & follower = controller.follower.arm;
    ArmModel & both = plant.both;
    const int nb = plant.nb, na = plant.na, n = nb + na;
    const VecX x = plant.state;
    const VecX q_b = x.segment(0, nb), q_a = x.segment(nb, na);
    const VecX v_b = x.segment(n, nb), v_a = x.segment(n + nb, na);
    const VecX q = x.head(n), v = x.tail(n);
    Mat6X J_b(6, nb), J_a(6, na), J(6, n);
    // The counters count the loop's calls; the floor's are not added to them.
    const auto saved = std::make_tuple(leader.calls, follower.calls, both.calls);
    std::vector<double> out(iterations);
    for (int i = 0; i < iterations; ++i)
    {
      const Clock::time_point start = Clock::now();
      replay(leader, counts[0], q_b, v_b, controller.reference.tool, J_b);
      replay(follower, counts[1], q_a, v_a, controller.follower.tool, J_a);
      replay(both, counts[2], q, v, plant.tool_frame(), J);
      out[i] =
        (double)std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now() - start).count();
    }
    std::tie(leader.calls, follower.calls, both.calls) = saved;
    return out;
  }
} // namespace coopctrl
