// An arm's Pinocchio model, rebuilt in C++ from the Python model, and the Pinocchio calls
// the loop makes on it.
//
// This is the core's only unit that includes Pinocchio's algorithms: every other unit calls
// the methods below, so an edited law recompiles in seconds and Pinocchio's templates are
// instantiated once. Each call is counted (``calls``), which is how the floor of the loop
// (the Pinocchio calls one period makes, timed alone) is known to be the loop's own.
#pragma once

#include "common.hpp"

#include <pinocchio/spatial.hpp>

#include <array>
#include <memory>
#include <vector>

namespace coopctrl
{
  typedef pinocchio::SE3Tpl<double, 0> SE3;
  typedef Eigen::Matrix<double, 6, Eigen::Dynamic> Mat6X;
  /// A vector argument: a VecX or a contiguous segment of one, without a copy.
  typedef Eigen::Ref<const VecX> VecRef;

  /// The Pinocchio calls the core makes, for the per-period counts of the floor.
  enum Call
  {
    kJacobians,       // computeJointJacobians
    kJacobiansRate,   // computeJointJacobiansTimeVariation
    kFramePlacement,  // updateFramePlacement
    kFrameJacobian,   // getFrameJacobian (LOCAL_WORLD_ALIGNED)
    kFrameJacobianRate, // getFrameJacobianTimeVariation (LOCAL_WORLD_ALIGNED)
    kRnea,
    kAba,             // WORLD convention
    kRegressor,       // computeJointTorqueRegressor
    kMinverse,        // computeMinverse
    kCrba,
    kForwardKinematics,
    kAbaWrenches,     // aba under external wrenches (WORLD convention)
    kBodyRegressors,  // computeJointTorqueRegressor's columns of some bodies only
    kGravity,         // computeGeneralizedGravity
    kCoriolis,        // computeCoriolisMatrix
    kBodyMomentum,    // a body's momentum regressor and its joint's WORLD Jacobian and rate
    kCallKinds
  };
  extern const char * const kCallNames[kCallKinds];

  /// One joint of a model description: Pinocchio's short type name, parent, axis (for the
  /// unaligned joints) and placement in the parent joint's frame.
  struct JointDescription
  {
    std::string type;
    int parent;
    Vec3 axis;
    SE3 placement;
  };

  /// An external wrench on a model: [f; m] at a frame's origin, in world axes, with the
  /// frame's placement at the joint positions of the call.
  struct FrameWrench
  {
    int frame;
    SE3 placement;
    Vec6 wrench;
  };

  class ArmModel
  {
  public:
    /// ``inertias`` (n x 10 row-major): mass, lever (3), rotational inertia about the COM
    /// (xx, xy, yy, xz, yz, zz); ``frames``: (parent joint, placement), their indices are
    /// frame_index(k).
    ArmModel(
      const std::vector<JointDescription> & joints,
      const double * inertias,
      const double * armature,
      const Vec3 & gravity,
      const std::vector<std::pair<int, SE3>> & frames);
    ~ArmModel();
    ArmModel(const ArmModel &) = delete;
    ArmModel & operator=(const ArmModel &) = delete;

    int nq() const;
    int nv() const;
    int njoints() const;
    int frame_index(int k) const;
    /// Joint inertias (njoints - 1 rows of 10, as in the constructor).
    void set_inertias(const double * inertias);

    // The algorithms; results stay in the model's data until the next call.
    void jacobians(const VecRef & q);
    void jacobians_rate(const VecRef & q, const VecRef & v);
    void forward_kinematics(const VecRef & q);
    /// Needs joint placements of the last jacobians/jacobians_rate/forward_kinematics.
    const SE3 & frame_placement(int frame);
    /// 6 x nv, LOCAL_WORLD_ALIGNED; needs jacobians or jacobians_rate.
    void frame_jacobian(int frame, Mat6X & J);
    /// Time derivative of frame_jacobian; needs jacobians_rate.
    void frame_jacobian_rate(int frame, Mat6X & J_dot);
    const VecX & rnea(const VecRef & q, const VecRef & v, const VecRef & a);
    const VecX & aba(const VecRef & q, const VecRef & v, const VecRef & tau);
    /// qdd under tau and ``count`` external wrenches: H qdd + C = tau + sum J_k^T W_k, J_k the
    /// LOCAL_WORLD_ALIGNED Jacobian of wrench k's frame, computed without any Jacobian
    /// (Pinocchio's fext, one force per joint).
    const VecX & aba(
      const VecRef & q, const VecRef & v, const VecRef & tau, const FrameWrench * wrenches,
      int count);
    /// The joint torque regressor, nv x 10 (njoints - 1).
    const MatX & regressor(const VecRef & q, const VecRef & v, const VecRef & a);
    /// The same matrix with only the column blocks of bodies ``joints[0 .. count)`` filled
    /// (the rest zero): Pinocchio's own passes, the backward one for those bodies alone,
    /// so those blocks equal regressor()'s.
    const MatX & body_regressors(
      const VecRef & q, const VecRef & v, const VecRef & a, const int * joints, int count);
    /// The bodies of the last body_regressors call (for the floor's replay).
    const std::vector<int> & last_bodies() const
    {
      return last_bodies_;
    }
    /// g(q), the generalised gravity.
    const VecX & gravity(const VecRef & q);
    /// C(q, qd), Pinocchio's Coriolis matrix (Hdot = C + C^T).
    const MatX & coriolis(const VecRef & q, const VecRef & v);
    /// For the body of ``joint``: ``Y`` (6 x 10) with its spatial momentum in world axes
    /// h = Y pi (pi its dynamic parameters in the joint's frame), and the joint's WORLD
    /// Jacobian ``J`` and its rate ``J_dot`` (6 x nv). Needs jacobians_rate at (q, qd).
    void body_momentum(int joint, Eigen::Matrix<double, 6, 10> & Y, Mat6X & J, Mat6X & J_dot);
    /// H(q)^-1 (symmetric, both triangles filled).
    const MatX & inverse_inertia(const VecRef & q);
    /// H(q) (symmetric, both triangles filled).
    const MatX & inertia(const VecRef & q);

    std::array<long long, kCallKinds> calls{};

  private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
    std::vector<int> last_bodies_;
  };
} // namespace coopctrl
