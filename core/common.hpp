// Types, failures and text helpers shared by every unit of coopctrl's compiled core.
//
// The core is the closed loop of coopctrl (coopctrl/simulate.py) compiled: plant (eq 1, 6,
// 16), leader reference, leader law (eq 7), follower law (eq 17-18), adaptive law (eq 24,
// 29) and robust term (eq 31-33). Pinocchio supplies every model quantity; only
// model.cpp includes its algorithms (see model.hpp).
#pragma once

#include <Eigen/Core>

#include <string>

namespace coopctrl
{
  typedef Eigen::Vector3d Vec3;
  typedef Eigen::Matrix3d Mat3;
  typedef Eigen::VectorXd VecX;
  typedef Eigen::MatrixXd MatX;
  typedef Eigen::Matrix<double, 6, 1> Vec6;

  constexpr double kPi = 3.141592653589793;
  constexpr double kTwoPi = 2 * kPi;
  constexpr double kEps = 2.220446049250313e-16;

  /// How a run stopped early; the Python side raises or logs the matching error.
  enum Failure
  {
    kNone = 0,
    kDivergence = 1,   // DivergenceError from the plant (logged, the run stops)
    kSingularity = 2,  // SingularityError in the controller (logged, the run stops)
    kState = 3,        // StateError: a measurement is not finite (raised)
    kReachability = 4  // ReachabilityError: the leader's IK failed (raised)
  };

  /// Thrown inside the loop; Loop::run turns it into (failure, message).
  struct Stop
  {
    Failure kind;
    std::string message;
  };

  /// printf into a std::string.
  std::string format(const char * pattern, ...);
  /// "[x0, x1, ...]" with each entry printed by ``pattern``.
  std::string vector_text(const double * x, int n, const char * pattern = "%.6g");
  /// A list as Python prints ``np.round(x, 6).tolist()``: shortest round-trip floats.
  std::string rounded_text(const double * x, int n);

  inline double norm(const VecX & x)
  {
    return std::sqrt(x.dot(x));
  }
} // namespace coopctrl
