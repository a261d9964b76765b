// Jacobian inverses, which coopctrl.model.invert_jacobian and pseudo_inverse call (through
// the bindings' task_inverse); their Python statement: tests/oracle_linalg.py.
#pragma once

#include "common.hpp"

#include <Eigen/Eigenvalues>

#include <functional>

namespace coopctrl
{
  /// What a failed inversion names ("follower tool", "leader at t = ... s").
  typedef std::function<std::string()> What;

  /// The smallest singular value a Jacobian may have, relative to max(1, sigma_max).
  constexpr double kMinSigma = 1e-6;

  /// pseudo_inverse's J J^T and (J J^T)^-1, kept by a caller that inverts every period.
  struct GramScratch
  {
    MatX A, A_inv;
  };

  /// J^-1 of a square task Jacobian; Stop{kSingularity} when sigma_min < min_sigma
  /// max(1, sigma_max). A 2 x 2 or 3 x 3 J that a cheap bound proves regular is inverted
  /// in closed form; a larger one's LU inverse bounds sigma_min itself (sigma_min >=
  /// 1/||J^-1||_F), so that the SVD only decides near the threshold. Written into ``out``
  /// (a control period's inverse of a small J allocates nothing once ``out`` has its size),
  /// which must not be ``J`` and holds nothing usable after a Stop.
  void invert_jacobian(
    const MatX & J, const What & what, MatX & out, double min_sigma = kMinSigma);

  /// Below this smallest singular value the pseudo-inverse of a redundant arm is damped.
  constexpr double kDampingSigma = 0.05;
  /// The damping lambda reached at a singular pose.
  constexpr double kMaxDamping = 0.05;

  /// Damped pseudo-inverse of a wide J: J^T (J J^T + lambda^2 I)^-1, which equals
  /// V diag(sigma / (sigma^2 + lambda^2)) U^T. lambda = 0 while sigma_min >= 0.05 (then
  /// J J^+ = I), else lambda^2 = (1 - (sigma_min/0.05)^2) 0.05^2 (Maciejewski and Klein's
  /// variable damping). sigma_min is bounded from the inverse of J J^T; its eigenvalues
  /// are computed only when the bound cannot decide. Written into ``out``; ``kept`` holds
  /// J J^T and its inverse between calls (a control period allocates nothing then).
  void pseudo_inverse(
    const MatX & J, const What & what, MatX & out, double min_sigma = kMinSigma,
    GramScratch * kept = nullptr);

  /// invert_jacobian for a square J, pseudo_inverse for a wide one, into ``out``.
  void task_inverse(
    const MatX & J, const What & what, MatX & out, double min_sigma = kMinSigma,
    GramScratch * kept = nullptr);

  /// x = A^-1 b for a small square A (LU with partial pivoting; fixed-size for 3 and 6
  /// rows).
  void solve_small(const MatX & A, const VecX & b, VecX & x);

  /// The largest singular value of a square matrix (numpy.linalg.norm(M, 2)).
  double spectral_norm(const MatX & M);

  /// spectral_norm on buffers kept between calls (many matrices of one size: eq 34's rows).
  class SpectralNorm
  {
  public:
    double operator()(const MatX & M);

  private:
    MatX gram_;
    Eigen::SelfAdjointEigenSolver<MatX> solver_;
  };
} // namespace coopctrl
