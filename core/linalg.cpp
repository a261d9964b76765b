#include "linalg.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/SVD>

#include <algorithm>
#include <cmath>

namespace coopctrl
{
  namespace
  {
    [[noreturn]] void singular(const What & what, double sigma_min, double bound)
    {
      throw Stop{
        kSingularity,
        format(
          "%s: Jacobian is singular (smallest singular value %.3g, expected > %.3g)",
          what().c_str(), sigma_min, bound)};
    }

    /// The closed form when the cheap bound proves J regular (oracle_linalg.regular_inverse).
    bool closed_form(const MatX & J, double min_sigma, MatX & out)
    {
      const int n = (int)J.rows();
      double det, frob2, product_bound;
      if (n == 3)
      {
        const double a = J(0, 0), b = J(0, 1), c = J(0, 2), d = J(1, 0), e = J(1, 1),
                     f = J(1, 2), g = J(2, 0), h = J(2, 1), i = J(2, 2);
        const double A = e * i - f * h, B = f * g - d * i, C = d * h - e * g;
        det = a * A + b * B + c * C;
        frob2 = a * a + b * b + c * c + d * d + e * e + f * f + g * g + h * h + i * i;
        product_bound = frob2 / 2.0;
        const double frob = std::sqrt(frob2);
        if (!std::isfinite(frob) || frob == 0.0)
          return false;
        const double allowance = 32.0 * kEps * frob * frob * frob;
        if (!(std::abs(det) - allowance >= 2.0 * min_sigma * std::max(1.0, frob) * product_bound))
          return false;
        const double r = 1.0 / det;
        out.resize(3, 3);
        out << A * r, (c * h - b * i) * r, (b * f - c * e) * r, B * r, (a * i - c * g) * r,
          (c * d - a * f) * r, C * r, (b * g - a * h) * r, (a * e - b * d) * r;
        return true;
      }
      if (n == 2)
      {
        const double a = J(0, 0), b = J(0, 1), c = J(1, 0), d = J(1, 1);
        det = a * d - b * c;
        frob2 = a * a + b * b + c * c + d * d;
        product_bound = std::sqrt(frob2);
        const double frob = std::sqrt(frob2);
        if (!std::isfinite(frob) || frob == 0.0)
          return false;
        const double allowance = 32.0 * kEps * frob * frob;
        if (!(std::abs(det) - allowance >= 2.0 * min_sigma * std::max(1.0, frob) * product_bound))
          return false;
        const double r = 1.0 / det;
        out.resize(2, 2);
        out << d * r, -b * r, -c * r, a * r;
        return true;
      }
      return false;
    }
    /// The LU inverse of a square J, with fixed-size (unrolled) code for 4 to 7 rows, into
    /// ``out``.
    template<int N>
    void fixed_inverse(const MatX & J, MatX & out)
    {
      const Eigen::Matrix<double, N, N> A = J;
      out = Eigen::Matrix<double, N, N>(A.inverse());
    }

    void lu_inverse(const MatX & J, MatX & out)
    {
      switch (J.rows())
      {
      case 4:
        return fixed_inverse<4>(J, out);
      case 5:
        return fixed_inverse<5>(J, out);
      case 6:
        return fixed_inverse<6>(J, out);
      case 7:
        return fixed_inverse<7>(J, out);
      default:
        out = J.partialPivLu().inverse();
      }
    }

    /// (J J^T)^-1 of a wide J from a Cholesky factorisation (fixed size for 6 rows), or
    /// false if it fails.
    bool gram_inverse(const MatX & A, MatX & out)
    {
      if (A.rows() == 6)
      {
        const Eigen::Matrix<double, 6, 6> B = A;
        Eigen::LLT<Eigen::Matrix<double, 6, 6>> cholesky(B);
        if (cholesky.info() != Eigen::Success)
          return false;
        out = cholesky.solve(Eigen::Matrix<double, 6, 6>::Identity());
        return true;
      }
      Eigen::LLT<MatX> cholesky(A);
      if (cholesky.info() != Eigen::Success)
        return false;
      out = cholesky.solve(MatX::Identity(A.rows(), A.rows()));
      return true;
    }
  } // namespace

  void solve_small(const MatX & A, const VecX & b, VecX & x)
  {
    if (A.rows() == 6 && A.cols() == 6)
    {
      const Eigen::Matrix<double, 6, 6> B = A;
      x = B.partialPivLu().solve(Eigen::Matrix<double, 6, 1>(b));
      return;
    }
    if (A.rows() == 3 && A.cols() == 3)
    {
      const Eigen::Matrix3d B = A;
      x = B.partialPivLu().solve(Eigen::Vector3d(b));
      return;
    }
    x = A.partialPivLu().solve(b);
  }

  void invert_jacobian(const MatX & J, const What & what, MatX & out, double min_sigma)
  {
    if (J.rows() != J.cols())
      throw std::invalid_argument("invert_jacobian needs a square matrix");
    if (closed_form(J, min_sigma, out))
      return;
    if (J.rows() > 3)
    {
      lu_inverse(J, out);
      const double frob = std::sqrt(J.squaredNorm());
      const double inverse_frob = std::sqrt(out.squaredNorm());
      if (std::isfinite(frob) && std::isfinite(inverse_frob)
          && 2.0 * inverse_frob * min_sigma * std::max(1.0, frob) <= 1.0)
        return;
    }
    const VecX sigma = Eigen::JacobiSVD<MatX>(J).singularValues();
    const double bound = min_sigma * std::max(1.0, sigma[0]);
    if (!(sigma[sigma.size() - 1] >= bound))
      singular(what, sigma[sigma.size() - 1], bound);
    lu_inverse(J, out);
  }

  void pseudo_inverse(
    const MatX & J, const What & what, MatX & out, double min_sigma, GramScratch * kept)
  {
    const int m = (int)J.rows();
    GramScratch local;
    GramScratch & s = kept != nullptr ? *kept : local;
    s.A.noalias() = J * J.transpose(); // sigma_i^2 are its eigenvalues
    const MatX & A = s.A;
    double sigma_min = -1.0; // unknown
    bool undamped = false;
    if (gram_inverse(A, s.A_inv))
    {
      // lambda_min(A) >= 1 / ||A^-1||_F, sigma_max(J) <= ||J||_F: a factor 2 for rounding.
      const double inverse_frob = std::sqrt(s.A_inv.squaredNorm());
      const double frob = std::sqrt(J.squaredNorm());
      if (std::isfinite(inverse_frob) && std::isfinite(frob))
      {
        const double lower = std::sqrt(1.0 / (2.0 * inverse_frob)); // <= sigma_min
        const bool regular = lower >= min_sigma * std::max(1.0, frob);
        undamped = regular && lower >= kDampingSigma;
        if (undamped)
        {
          out.noalias() = J.transpose() * s.A_inv;
          return;
        }
      }
    }
    const MatX identity = MatX::Identity(m, m);
    const VecX eigen = Eigen::SelfAdjointEigenSolver<MatX>(A, Eigen::EigenvaluesOnly).eigenvalues();
    sigma_min = std::sqrt(std::max(eigen[0], 0.0));
    const double sigma_max = std::sqrt(std::max(eigen[m - 1], 0.0));
    const double bound = min_sigma * std::max(1.0, sigma_max);
    if (sigma_min < bound)
      singular(what, sigma_min, bound);
    const double ratio = sigma_min / kDampingSigma;
    const double damping = ratio >= 1.0 ? 0.0 : (1.0 - ratio * ratio) * kMaxDamping * kMaxDamping;
    out = J.transpose() * (A + damping * identity).llt().solve(identity);
  }

  void task_inverse(
    const MatX & J, const What & what, MatX & out, double min_sigma, GramScratch * kept)
  {
    if (J.rows() < J.cols())
      pseudo_inverse(J, what, out, min_sigma, kept);
    else
      invert_jacobian(J, what, out, min_sigma);
  }

  double spectral_norm(const MatX & M)
  {
    return SpectralNorm()(M);
  }

  double SpectralNorm::operator()(const MatX & M)
  {
    // The largest singular value as the root of M^T M's largest eigenvalue: a symmetric
    // eigenvalue problem of the small size here is several times cheaper than a Jacobi SVD,
    // and the largest value keeps full relative accuracy (its error is eps |M|^2).
    gram_.noalias() = M.transpose() * M;
    solver_.compute(gram_, Eigen::EigenvaluesOnly);
    return std::sqrt(std::max(solver_.eigenvalues().maxCoeff(), 0.0));
  }
} // namespace coopctrl
