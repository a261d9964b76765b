// The Pinocchio side of the core: models of one-DOF joints and the algorithms on them.
//
// Pinocchio is used header-only with a joint collection of the one-DOF joints an arm's URDF
// gives (revolute and prismatic, axis-aligned or not): the default collection's 25 joint
// types cost minutes of compile time and are not needed here.
#include "model.hpp"

#include <pinocchio/multibody.hpp>
#include <pinocchio/spatial.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/regressor.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include <stdexcept>

namespace pinocchio
{
  /// The one-DOF joints of serial arms (and the mimic joint, which Model's code names).
  template<typename _Scalar, int _Options>
  struct JointCollectionArmTpl
  {
    typedef _Scalar Scalar;
    static constexpr int Options = _Options;

    typedef JointModelRevoluteTpl<Scalar, Options, 0> JointModelRX;
    typedef JointModelRevoluteTpl<Scalar, Options, 1> JointModelRY;
    typedef JointModelRevoluteTpl<Scalar, Options, 2> JointModelRZ;
    typedef JointModelRevoluteUnalignedTpl<Scalar, Options> JointModelRevoluteUnaligned;
    typedef JointModelPrismaticTpl<Scalar, Options, 0> JointModelPX;
    typedef JointModelPrismaticTpl<Scalar, Options, 1> JointModelPY;
    typedef JointModelPrismaticTpl<Scalar, Options, 2> JointModelPZ;
    typedef JointModelPrismaticUnalignedTpl<Scalar, Options> JointModelPrismaticUnaligned;
    typedef JointModelMimicTpl<Scalar, Options, ::pinocchio::JointCollectionArmTpl>
      JointModelMimic;
    typedef boost::variant<
      JointModelRX,
      JointModelRY,
      JointModelRZ,
      JointModelRevoluteUnaligned,
      JointModelPX,
      JointModelPY,
      JointModelPZ,
      JointModelPrismaticUnaligned,
      boost::recursive_wrapper<JointModelMimic>>
      JointModelVariant;

    typedef JointDataRevoluteTpl<Scalar, Options, 0> JointDataRX;
    typedef JointDataRevoluteTpl<Scalar, Options, 1> JointDataRY;
    typedef JointDataRevoluteTpl<Scalar, Options, 2> JointDataRZ;
    typedef JointDataRevoluteUnalignedTpl<Scalar, Options> JointDataRevoluteUnaligned;
    typedef JointDataPrismaticTpl<Scalar, Options, 0> JointDataPX;
    typedef JointDataPrismaticTpl<Scalar, Options, 1> JointDataPY;
    typedef JointDataPrismaticTpl<Scalar, Options, 2> JointDataPZ;
    typedef JointDataPrismaticUnalignedTpl<Scalar, Options> JointDataPrismaticUnaligned;
    typedef JointDataMimicTpl<Scalar, Options, ::pinocchio::JointCollectionArmTpl> JointDataMimic;
    typedef boost::variant<
      JointDataRX,
      JointDataRY,
      JointDataRZ,
      JointDataRevoluteUnaligned,
      JointDataPX,
      JointDataPY,
      JointDataPZ,
      JointDataPrismaticUnaligned,
      boost::recursive_wrapper<JointDataMimic>>
      JointDataVariant;
  };
} // namespace pinocchio


namespace coopctrl
{
  namespace pin = pinocchio;
  typedef pin::ModelTpl<double, 0, pin::JointCollectionArmTpl> Model;
  typedef pin::DataTpl<double, 0, pin::JointCollectionArmTpl> Data;
  typedef pin::JointCollectionArmTpl<double, 0> Joints;

  const char * const kCallNames[kCallKinds] = {
    "computeJointJacobians",
    "computeJointJacobiansTimeVariation",
    "updateFramePlacement",
    "getFrameJacobian",
    "getFrameJacobianTimeVariation",
    "rnea",
    "aba",
    "computeJointTorqueRegressor",
    "computeMinverse",
    "crba",
    "forwardKinematics",
    "aba+fext",
    "computeJointTorqueRegressor(bodies)",
    "computeGeneralizedGravity",
    "computeCoriolisMatrix",
    "bodyMomentum"};

  struct ArmModel::Impl
  {
    Model model;
    Data data;
    std::vector<pin::FrameIndex> frames;
    MatX symmetric; // inverse_inertia / inertia output
    PINOCCHIO_ALIGNED_STD_VECTOR(pin::Force) fext; // aba's external forces, one per joint
  };

  namespace
  {
    void add_joint(Model & model, const JointDescription & joint, const std::string & name)
    {
      const pin::JointIndex parent = (pin::JointIndex)joint.parent;
      const std::string & type = joint.type;
      if (type == "JointModelRX")
        model.addJoint(parent, Joints::JointModelRX(), joint.placement, name);
      else if (type == "JointModelRY")
        model.addJoint(parent, Joints::JointModelRY(), joint.placement, name);
      else if (type == "JointModelRZ")
        model.addJoint(parent, Joints::JointModelRZ(), joint.placement, name);
      else if (type == "JointModelRevoluteUnaligned")
        model.addJoint(
          parent, Joints::JointModelRevoluteUnaligned(joint.axis), joint.placement, name);
      else if (type == "JointModelPX")
        model.addJoint(parent, Joints::JointModelPX(), joint.placement, name);
      else if (type == "JointModelPY")
        model.addJoint(parent, Joints::JointModelPY(), joint.placement, name);
      else if (type == "JointModelPZ")
        model.addJoint(parent, Joints::JointModelPZ(), joint.placement, name);
      else if (type == "JointModelPrismaticUnaligned")
        model.addJoint(
          parent, Joints::JointModelPrismaticUnaligned(joint.axis), joint.placement, name);
      else
        throw std::invalid_argument(format(
          "joint '%s' is a %s; the compiled core takes revolute and prismatic joints only",
          name.c_str(), type.c_str()));
    }
  } // namespace

  ArmModel::ArmModel(
    const std::vector<JointDescription> & joints,
    const double * inertias,
    const double * armature,
    const Vec3 & gravity,
    const std::vector<std::pair<int, SE3>> & frames)
  : impl_(new Impl)
  {
    Model & model = impl_->model;
    for (std::size_t j = 0; j < joints.size(); ++j)
    {
      if (joints[j].parent < 0 || joints[j].parent > (int)j)
        throw std::invalid_argument(format("joint %zu: parent %d", j + 1, joints[j].parent));
      add_joint(model, joints[j], format("joint%zu", j + 1));
    }
    set_inertias(inertias);
    for (int i = 0; i < model.nv; ++i)
      model.armature[i] = armature[i];
    model.gravity.linear(gravity);
    model.gravity.angular(Vec3::Zero());
    for (std::size_t k = 0; k < frames.size(); ++k)
    {
      const int parent = frames[k].first;
      if (parent < 0 || parent >= (int)model.njoints)
        throw std::invalid_argument(format("frame %zu: no joint %d", k, parent));
      impl_->frames.push_back(model.addFrame(
        Model::Frame(format("frame%zu", k), (pin::JointIndex)parent, frames[k].second,
                     pin::OP_FRAME)));
    }
    impl_->data = Data(model);
    impl_->fext.assign(model.njoints, pin::Force::Zero());
    impl_->symmetric = MatX::Zero(model.nv, model.nv);
  }

  ArmModel::~ArmModel() = default;

  int ArmModel::nq() const
  {
    return impl_->model.nq;
  }
  int ArmModel::nv() const
  {
    return impl_->model.nv;
  }
  int ArmModel::njoints() const
  {
    return (int)impl_->model.njoints;
  }
  int ArmModel::frame_index(int k) const
  {
    return (int)impl_->frames.at(k);
  }

  void ArmModel::set_inertias(const double * inertias)
  {
    Model & model = impl_->model;
    for (int j = 1; j < (int)model.njoints; ++j)
    {
      const double * p = inertias + 10 * (j - 1);
      Eigen::Matrix<double, 6, 1> entries;
      entries << p[4], p[5], p[6], p[7], p[8], p[9];
      model.inertias[j] = pin::Inertia(p[0], Vec3(p[1], p[2], p[3]), pin::Symmetric3(entries));
    }
  }

  void ArmModel::jacobians(const VecRef & q)
  {
    ++calls[kJacobians];
    pin::computeJointJacobians(impl_->model, impl_->data, q);
  }

  void ArmModel::jacobians_rate(const VecRef & q, const VecRef & v)
  {
    ++calls[kJacobiansRate];
    pin::computeJointJacobiansTimeVariation(impl_->model, impl_->data, q, v);
  }

  void ArmModel::forward_kinematics(const VecRef & q)
  {
    ++calls[kForwardKinematics];
    pin::forwardKinematics(impl_->model, impl_->data, q);
  }

  const SE3 & ArmModel::frame_placement(int frame)
  {
    ++calls[kFramePlacement];
    return pin::updateFramePlacement(impl_->model, impl_->data, (pin::FrameIndex)frame);
  }

  void ArmModel::frame_jacobian(int frame, Mat6X & J)
  {
    ++calls[kFrameJacobian];
    J.setZero();
    pin::getFrameJacobian(
      impl_->model, impl_->data, (pin::FrameIndex)frame, pin::LOCAL_WORLD_ALIGNED, J);
  }

  void ArmModel::frame_jacobian_rate(int frame, Mat6X & J_dot)
  {
    ++calls[kFrameJacobianRate];
    J_dot.setZero();
    pin::getFrameJacobianTimeVariation(
      impl_->model, impl_->data, (pin::FrameIndex)frame, pin::LOCAL_WORLD_ALIGNED, J_dot);
  }

  const VecX & ArmModel::rnea(const VecRef & q, const VecRef & v, const VecRef & a)
  {
    ++calls[kRnea];
    return pin::rnea(impl_->model, impl_->data, q, v, a);
  }

  const VecX & ArmModel::aba(const VecRef & q, const VecRef & v, const VecRef & tau)
  {
    ++calls[kAba];
    return pin::aba(impl_->model, impl_->data, q, v, tau, pin::Convention::WORLD);
  }

  const VecX & ArmModel::aba(
    const VecRef & q, const VecRef & v, const VecRef & tau, const FrameWrench * wrenches,
    int count)
  {
    ++calls[kAbaWrenches];
    Impl & impl = *impl_;
    for (pin::Force & f : impl.fext)
      f.setZero();
    for (int k = 0; k < count; ++k)
    {
      // [f; m] at the frame's origin in world axes -> the frame's axes -> its joint's frame.
      const Model::Frame & frame = impl.model.frames[(pin::FrameIndex)wrenches[k].frame];
      const Mat3 & R = wrenches[k].placement.rotation();
      const pin::Force in_frame(
        R.transpose() * wrenches[k].wrench.head<3>(), R.transpose() * wrenches[k].wrench.tail<3>());
      impl.fext[frame.parentJoint] += frame.placement.act(in_frame);
    }
    return pin::aba(impl.model, impl.data, q, v, tau, impl.fext, pin::Convention::WORLD);
  }

  const MatX & ArmModel::regressor(const VecRef & q, const VecRef & v, const VecRef & a)
  {
    ++calls[kRegressor];
    return pin::computeJointTorqueRegressor(impl_->model, impl_->data, q, v, a);
  }

  const MatX & ArmModel::body_regressors(
    const VecRef & q, const VecRef & v, const VecRef & a, const int * joints, int count)
  {
    ++calls[kBodyRegressors];
    const Model & model = impl_->model;
    Data & data = impl_->data;
    // computeJointTorqueRegressor (regressor.hxx) with its backward loop over these bodies.
    data.v[0].setZero();
    data.a_gf[0] = -model.gravity;
    data.jointTorqueRegressor.setZero();
    typedef pin::JointTorqueRegressorForwardStep<
      double, 0, pin::JointCollectionArmTpl, VecRef, VecRef, VecRef>
      Pass1;
    typename Pass1::ArgsType forward(model, data, q, v, a);
    for (pin::JointIndex i = 1; i < (pin::JointIndex)model.njoints; ++i)
      Pass1::run(model.joints[i], data.joints[i], forward);
    typedef pin::JointTorqueRegressorBackwardStep<double, 0, pin::JointCollectionArmTpl> Pass2;
    last_bodies_.assign(joints, joints + count);
    for (int k = 0; k < count; ++k)
    {
      const pin::JointIndex body = (pin::JointIndex)joints[k];
      if (body < 1 || body >= (pin::JointIndex)model.njoints)
        throw std::invalid_argument(format("body_regressors: no joint %d", joints[k]));
      pin::jointBodyRegressor(model, data, body);
      typename Pass2::ArgsType backward(model, data, body);
      for (pin::JointIndex j = body; j > 0; j = model.parents[j])
        Pass2::run(model.joints[j], data.joints[j], backward);
    }
    return data.jointTorqueRegressor;
  }

  const VecX & ArmModel::gravity(const VecRef & q)
  {
    ++calls[kGravity];
    return pin::computeGeneralizedGravity(impl_->model, impl_->data, q);
  }

  const MatX & ArmModel::coriolis(const VecRef & q, const VecRef & v)
  {
    ++calls[kCoriolis];
    return pin::computeCoriolisMatrix(impl_->model, impl_->data, q, v);
  }

  void ArmModel::body_momentum(
    int joint, Eigen::Matrix<double, 6, 10> & Y, Mat6X & J, Mat6X & J_dot)
  {
    ++calls[kBodyMomentum];
    const Model & model = impl_->model;
    Data & data = impl_->data;
    if (joint < 1 || joint >= (int)model.njoints)
      throw std::invalid_argument(format("body_momentum: no joint %d", joint));
    const pin::JointIndex j = (pin::JointIndex)joint;
    // bodyRegressor(0, v_j) pi = I v_j, the momentum in the joint's frame; to world axes.
    Y.noalias() = data.oMi[j].toDualActionMatrix()
                  * pin::bodyRegressor(pin::Motion::Zero(), data.v[j]);
    J.setZero();
    J_dot.setZero();
    pin::getJointJacobian(model, data, j, pin::WORLD, J);
    pin::getJointJacobianTimeVariation(model, data, j, pin::WORLD, J_dot);
  }

  const MatX & ArmModel::inverse_inertia(const VecRef & q)
  {
    ++calls[kMinverse];
    Data & data = impl_->data;
    pin::computeMinverse(impl_->model, data, q);
    impl_->symmetric = data.Minv;
    impl_->symmetric.triangularView<Eigen::StrictlyLower>() =
      data.Minv.transpose().triangularView<Eigen::StrictlyLower>();
    return impl_->symmetric;
  }

  const MatX & ArmModel::inertia(const VecRef & q)
  {
    ++calls[kCrba];
    Data & data = impl_->data;
    pin::crba(impl_->model, data, q);
    impl_->symmetric = data.M;
    impl_->symmetric.triangularView<Eigen::StrictlyLower>() =
      data.M.transpose().triangularView<Eigen::StrictlyLower>();
    return impl_->symmetric;
  }
} // namespace coopctrl
