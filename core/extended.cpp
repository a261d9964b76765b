#include "extended.hpp"


namespace coopctrl
{
  MomentumPrediction::MomentumPrediction(
    ArmModel & arm_, const std::vector<Block> & blocks_, const std::vector<int> & columns_,
    double period_, double coefficient_, const VecX & nominal_)
  : arm(arm_), blocks(blocks_), columns(columns_), period(period_), coefficient(coefficient_),
    nominal(nominal_), Phi(MatX::Zero(arm_.nv(), (Eigen::Index)columns_.size())),
    offset(VecX::Zero(arm_.nv())), J_(6, arm_.nv()), J_dot_(6, arm_.nv()),
    zero_(VecX::Zero(arm_.nv()))
  {
  }

  void MomentumPrediction::sample(
    const VecX & q, const VecX & v, const VecX & external, MomentumSample & s)
  {
    const int size = (int)columns.size();
    s.beta = arm.gravity(q);
    s.p = arm.rnea(q, zero_, v) - s.beta; // Hbar(q) qd
    s.beta.noalias() -= arm.coriolis(q, v).transpose() * v;
    role_regressor(arm, blocks, size, q, zero_, zero_, s.Y_b); // Y_g
    s.Y_p.setZero(arm.nv(), size);
    Y_c_.setZero(arm.nv(), size);
    arm.jacobians_rate(q, v);
    for (const Block & block : blocks)
    {
      arm.body_momentum(block.joint, momentum_, J_, J_dot_);
      for (std::size_t c = 0; c < block.columns.size(); ++c)
      {
        const Vec6 h = momentum_ * block.AB.col((Eigen::Index)c);
        s.Y_p.col(block.columns[c]).noalias() += J_.transpose() * h;
        Y_c_.col(block.columns[c]).noalias() += J_dot_.transpose() * h;
      }
    }
    s.Y_b -= Y_c_;
    s.f = external;
  }

  void MomentumPrediction::update(
    const VecX & q, const VecX & v, const VecX & external, const VecX * torque)
  {
    sample(q, v, external, current_);
    const bool first = !has_previous;
    std::swap(previous, current_); // previous: this sample; current_: the one before
    has_previous = true;
    if (first || torque == nullptr)
      return;
    const MomentumSample & now = previous;
    const MomentumSample & before = current_;
    const double T = period;
    Psi_ = (now.Y_p - before.Y_p) / T + 0.5 * (now.Y_b + before.Y_b);
    defect_ = (now.p - before.p) / T + 0.5 * (now.beta + before.beta) - *torque
              - 0.5 * (now.f + before.f);
    defect_.noalias() -= Psi_ * nominal;
    const double a = coefficient;
    Phi += a * (Psi_ - Phi);
    offset += a * (defect_ - offset);
  }

  void MomentumPrediction::error(const VecX & theta, VecX & e) const
  {
    e.noalias() = Phi * theta;
    e += offset;
  }

  void composite_direction(
    const MatX & Phi, const VecX & error, const VecX & rates, double kappa, double delta,
    CompositeScratch & scratch, VecX & direction, VecX & unexplained)
  {
    direction.setZero(Phi.cols());
    unexplained.setZero(error.size());
    if (Phi.size() == 0)
      return;
    MatX & S = scratch.S;
    scratch.weighted.noalias() = Phi * rates.asDiagonal(); // kept: the product's operand
    S.noalias() = scratch.weighted * Phi.transpose();
    const double scale = S.trace();
    if (!(scale > 0.0))
      return;
    const double nu = (delta + 1e-12) * scale;
    scratch.shifted = S;
    scratch.shifted.diagonal().array() += nu;
    scratch.lu.compute(scratch.shifted);
    scratch.y = scratch.lu.solve(error);
    direction.noalias() = kappa * (Phi.transpose() * scratch.y);
    unexplained = nu * scratch.y;
  }

  double disturbance_gate(const VecX & unexplained, double r0)
  {
    if (r0 == 0.0)
      return 1.0;
    const double ratio = unexplained.squaredNorm() / (r0 * r0);
    return 1.0 / (1.0 + ratio * ratio);
  }

  bool consistent(
    const std::vector<ConsistentBody> & bodies, const VecX & estimate, ConsistencyScratch & scratch)
  {
    VecX & theta = scratch.theta;
    MatX & M = scratch.M;
    for (const ConsistentBody & body : bodies)
    {
      theta.resize((Eigen::Index)body.indices.size());
      for (std::size_t i = 0; i < body.indices.size(); ++i)
        theta[(Eigen::Index)i] = estimate[body.indices[i]];
      if (body.linear)
      {
        scratch.value.noalias() = body.a * theta;
        scratch.value += body.b;
        if ((scratch.value.array() < 0.0).any())
          return false;
        continue;
      }
      for (std::size_t k = 0; k < body.A0.size(); ++k)
      {
        M = body.A0[k];
        for (Eigen::Index i = 0; i < theta.size(); ++i)
          M += theta[i] * body.A[k][(std::size_t)i];
        const bool positive = M.size() == 1 ? M(0, 0) > 0.0
                                            : scratch.llt.compute(M).info() == Eigen::Success;
        if (!positive)
          return false;
      }
    }
    return true;
  }

  void Extended::compose(
    const VecX & q_b, const VecX & v_b, const VecX & q_a, const VecX & v_a, const VecX & wrench,
    const MatX & J_a, const AdaptiveLaw & law, VecX & projected)
  {
    for (std::size_t k = 0; k < predictions.size(); ++k)
    {
      MomentumPrediction & prediction = predictions[k];
      const int role = roles[k];
      if (role == 0)
        external_.noalias() = J_c.transpose() * wrench;
      else
        external_.noalias() = -(J_a.transpose() * wrench);
      const VecX * torque = held ? (role == 0 ? &held_leader : &held_follower) : nullptr;
      if (role == 0)
        prediction.update(q_b, v_b, external_, torque);
      else
        prediction.update(q_a, v_a, external_, torque);
      const std::vector<int> & columns = prediction.columns;
      const Eigen::Index size = (Eigen::Index)columns.size();
      theta_.resize(size);
      rates_.resize(size);
      for (Eigen::Index i = 0; i < size; ++i)
      {
        theta_[i] = law.estimate[columns[(std::size_t)i]];
        rates_[i] = law.rates[columns[(std::size_t)i]];
      }
      prediction.error(theta_, error_);
      composite_direction(
        prediction.Phi, error_, rates_, gains.composite, gains.regularization, composite_,
        direction_, unexplained_);
      const double w = disturbance_gate(unexplained_, gains.gate);
      for (Eigen::Index i = 0; i < size; ++i)
      {
        double & entry = projected[columns[(std::size_t)i]];
        entry = gains.gate_adaptive ? w * (entry + direction_[i]) : entry + w * direction_[i];
      }
      weights[role] = w;
    }
  }

  void Extended::keep_consistent(AdaptiveLaw & law, const VecX & previous)
  {
    if (!projection || consistent(bodies, law.estimate, tested_))
      return;
    const VecX kept = project(law.estimate, previous);
    if (kept.size() != law.estimate.size())
      throw std::invalid_argument("the projection must return one entry per parameter");
    if (kept != law.estimate)
      ++projections;
    law.estimate = kept;
  }
} // namespace coopctrl
