// The closed loop of the paper's planar case, compiled: plant, leader reference, controller.
//
// This file mirrors, line for line, the Python modules that specify it (they stay the
// reference implementation, and the tests hold the two together to 1e-9):
//
//   Plant        coopctrl/plant.py          RK4 of eq 1, 6 and 16 on one model of both arms
//   Reference    coopctrl/reference.py      LeaderReference: IK (kinematics.newton_ik) with
//                                           the Stormer predictor, then qd and qdd
//   Controller   coopctrl/control/*.py      eq 7 (leader), eq 18 (follower), eq 29
//                                           (adaptive law), eq 31-33 (robust terms)
//
// Pinocchio supplies every model quantity, as in Python: the models are rebuilt here from
// the Python models' joints, placements and inertias (coopctrl/compiled.py). The task space
// is the plane (x, y, phi): rows 0, 1, 5 of LOCAL_WORLD_ALIGNED frame Jacobians, and both
// arms are square (3 joints). The controller sees a Measurement only.
//
// Pinocchio is used header-only with a joint collection of the one-DOF joints an arm's URDF
// gives (revolute and prismatic, axis-aligned or not): the default collection's 25 joint
// types cost minutes of compile time and are not needed here.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <pinocchio/multibody.hpp>
#include <pinocchio/spatial.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/regressor.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include <Eigen/SVD>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <deque>
#include <string>
#include <vector>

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

namespace py = pybind11;

namespace coopctrl
{
  namespace pin = pinocchio;
  typedef pin::ModelTpl<double, 0, pin::JointCollectionArmTpl> Model;
  typedef pin::DataTpl<double, 0, pin::JointCollectionArmTpl> Data;
  typedef pin::JointCollectionArmTpl<double, 0> Joints;
  typedef Eigen::Vector3d Vec3;
  typedef Eigen::Matrix3d Mat3;
  typedef Eigen::VectorXd VecX;
  typedef Eigen::MatrixXd MatX;
  typedef Eigen::Matrix<double, 6, Eigen::Dynamic> Mat6X;
  typedef Eigen::Matrix<double, 3, Eigen::Dynamic> Mat3X;
  typedef py::array_t<double, py::array::c_style | py::array::forcecast> Array;

  /// The task space's rows of a LOCAL_WORLD_ALIGNED twist [v; omega]: x, y, phi.
  constexpr int kRows[3] = {0, 1, 5};
  constexpr double kPi = 3.141592653589793;
  constexpr double kTwoPi = 2 * kPi;
  constexpr double kEps = 2.220446049250313e-16;
  /// Weights of the four-point Stormer formula (reference.py, _STORMER).
  constexpr double kStormer[4] = {323.0 / 360.0, -11.0 / 15.0, 53.0 / 120.0, -19.0 / 180.0};
  constexpr double kEvenGrid = 1e-9;

  /// How a run stopped early; the Python side raises or logs the matching error.
  enum Failure
  {
    kNone = 0,
    kDivergence = 1,   // DivergenceError from the plant (logged, the run stops)
    kSingularity = 2,  // SingularityError in the controller (logged, the run stops)
    kState = 3,        // StateError: a measurement is not finite (raised)
    kReachability = 4  // ReachabilityError: the leader's IK failed (raised)
  };

  struct Stop
  {
    Failure kind;
    std::string message;
  };

  std::string format(const char * pattern, ...)
  {
    char buffer[512];
    va_list args;
    va_start(args, pattern);
    std::vsnprintf(buffer, sizeof(buffer), pattern, args);
    va_end(args);
    return std::string(buffer);
  }

  std::string vector_text(const double * x, int n, const char * pattern = "%.6g")
  {
    std::string text = "[";
    for (int i = 0; i < n; ++i)
    {
      text += format(pattern, x[i]);
      if (i + 1 < n)
        text += ", ";
    }
    return text + "]";
  }

  /// A list as Python prints ``np.round(x, 6).tolist()``: shortest round-trip floats.
  std::string rounded_text(const double * x, int n)
  {
    std::string text = "[";
    for (int i = 0; i < n; ++i)
    {
      char buffer[64];
      const double value = std::round(x[i] * 1e6) / 1e6 + 0.0; // + 0.0: no "-0"
      const std::to_chars_result done = std::to_chars(buffer, buffer + sizeof(buffer), value);
      std::string number(buffer, done.ptr);
      if (number.find_first_of(".en") == std::string::npos)
        number += ".0";
      text += number + (i + 1 < n ? ", " : "");
    }
    return text + "]";
  }

  const double * data_of(const Array & array, py::ssize_t size, const char * what)
  {
    if (array.size() != size)
      throw std::invalid_argument(
        format("%s: expected %zd numbers, got %zd", what, size, array.size()));
    return array.data();
  }

  // ---------------------------------------------------------------------------------------
  // Models

  /// A Pinocchio model rebuilt from a Python model's joints, placements and inertias.
  struct ArmModel
  {
    Model model;
    Data data;

    /// ``types`` are Pinocchio's short names (JointModelRZ ...); ``axes`` (n x 3) the axes of
    /// unaligned joints; ``placements`` (n x 4 x 4) jointPlacements; ``inertias`` (n x 10)
    /// as mass, lever (3) and the rotational inertia about the COM (xx, xy, yy, xz, yz, zz);
    /// ``frames`` (parent joint, 4 x 4 placement) in order: their indices are returned by
    /// frame_index(k).
    ArmModel(
      const std::vector<std::string> & types,
      const std::vector<int> & parents,
      const Array & axes,
      const Array & placements,
      const Array & inertias,
      const Array & armature,
      const Array & gravity,
      const std::vector<std::pair<int, Array>> & frames)
    {
      const py::ssize_t n = (py::ssize_t)types.size();
      if ((py::ssize_t)parents.size() != n)
        throw std::invalid_argument("one parent per joint");
      const double * axis = data_of(axes, 3 * n, "axes");
      const double * placement = data_of(placements, 16 * n, "placements");
      data_of(inertias, 10 * n, "inertias");
      for (py::ssize_t j = 0; j < n; ++j)
      {
        const Vec3 a(axis[3 * j], axis[3 * j + 1], axis[3 * j + 2]);
        const pin::SE3 M = se3(placement + 16 * j);
        const std::string name = format("joint%zd", j + 1);
        const std::string & type = types[j];
        const pin::JointIndex parent = (pin::JointIndex)parents[j];
        if (parent > (pin::JointIndex)j)
          throw std::invalid_argument(format("joint %zd: parent %d comes later", j + 1, parents[j]));
        if (type == "JointModelRX")
          model.addJoint(parent, Joints::JointModelRX(), M, name);
        else if (type == "JointModelRY")
          model.addJoint(parent, Joints::JointModelRY(), M, name);
        else if (type == "JointModelRZ")
          model.addJoint(parent, Joints::JointModelRZ(), M, name);
        else if (type == "JointModelRevoluteUnaligned")
          model.addJoint(parent, Joints::JointModelRevoluteUnaligned(a), M, name);
        else if (type == "JointModelPX")
          model.addJoint(parent, Joints::JointModelPX(), M, name);
        else if (type == "JointModelPY")
          model.addJoint(parent, Joints::JointModelPY(), M, name);
        else if (type == "JointModelPZ")
          model.addJoint(parent, Joints::JointModelPZ(), M, name);
        else if (type == "JointModelPrismaticUnaligned")
          model.addJoint(parent, Joints::JointModelPrismaticUnaligned(a), M, name);
        else
          throw std::invalid_argument(format(
            "joint %zd is a %s; the compiled loop takes revolute and prismatic joints only",
            j + 1, type.c_str()));
      }
      set_inertias(inertias);
      const double * rotor = data_of(armature, model.nv, "armature");
      for (int i = 0; i < model.nv; ++i)
        model.armature[i] = rotor[i];
      const double * g = data_of(gravity, 3, "gravity");
      model.gravity.linear(Vec3(g[0], g[1], g[2]));
      model.gravity.angular(Vec3::Zero());
      for (std::size_t k = 0; k < frames.size(); ++k)
      {
        const int parent = frames[k].first;
        if (parent < 0 || parent >= (int)model.njoints)
          throw std::invalid_argument(format("frame %zu: no joint %d", k, parent));
        const pin::SE3 M = se3(data_of(frames[k].second, 16, "frame placement"));
        frame_ids.push_back(model.addFrame(
          Model::Frame(format("frame%zu", k), (pin::JointIndex)parent, M, pin::OP_FRAME)));
      }
      data = Data(model);
    }

    static pin::SE3 se3(const double * h)
    {
      Mat3 R;
      R << h[0], h[1], h[2], h[4], h[5], h[6], h[8], h[9], h[10];
      return pin::SE3(R, Vec3(h[3], h[7], h[11]));
    }

    /// Joint inertias (n x 10, as in the constructor), e.g. after a change of the truth.
    void set_inertias(const Array & inertias)
    {
      const double * I = data_of(inertias, 10 * (model.njoints - 1), "inertias");
      for (int j = 1; j < (int)model.njoints; ++j)
      {
        const double * p = I + 10 * (j - 1);
        Eigen::Matrix<double, 6, 1> entries;
        entries << p[4], p[5], p[6], p[7], p[8], p[9];
        model.inertias[j] =
          pin::Inertia(p[0], Vec3(p[1], p[2], p[3]), pin::Symmetric3(entries));
      }
    }

    int frame_index(int k) const
    {
      return (int)frame_ids.at(k);
    }

    std::vector<pin::FrameIndex> frame_ids;
  };

  /// The task rows (x, y, phi) of a frame's LOCAL_WORLD_ALIGNED Jacobian; needs
  /// computeJointJacobians (or its time variation) on ``data``.
  template<typename Out>
  void task_jacobian(ArmModel & arm, pin::FrameIndex frame, Mat6X & full, Out & out)
  {
    full.setZero();
    pin::getFrameJacobian(arm.model, arm.data, frame, pin::LOCAL_WORLD_ALIGNED, full);
    for (int r = 0; r < 3; ++r)
      out.row(r) = full.row(kRows[r]);
  }

  template<typename Out>
  void task_jacobian_dot(ArmModel & arm, pin::FrameIndex frame, Mat6X & full, Out & out)
  {
    full.setZero();
    pin::getFrameJacobianTimeVariation(
      arm.model, arm.data, frame, pin::LOCAL_WORLD_ALIGNED, full);
    for (int r = 0; r < 3; ++r)
      out.row(r) = full.row(kRows[r]);
  }

  /// PlanarTaskSpace.pose: (x, y, atan2(R10, R00)).
  Vec3 planar_pose(const pin::SE3 & M)
  {
    const Mat3 & R = M.rotation();
    return Vec3(M.translation()[0], M.translation()[1], std::atan2(R(1, 0), R(0, 0)));
  }

  /// PlanarTaskSpace.deflection: e = x_a - x_c, the angle of R_c^T R_t.
  Vec3 planar_deflection(const pin::SE3 & tool, const pin::SE3 & contact)
  {
    const Mat3 & T = tool.rotation();
    const Mat3 & C = contact.rotation();
    const double cosine = C(0, 0) * T(0, 0) + C(1, 0) * T(1, 0) + C(2, 0) * T(2, 0);
    const double sine = C(0, 1) * T(0, 0) + C(1, 1) * T(1, 0) + C(2, 1) * T(2, 0);
    return Vec3(
      tool.translation()[0] - contact.translation()[0],
      tool.translation()[1] - contact.translation()[1], std::atan2(sine, cosine));
  }

  /// model.invert_jacobian for a 3 x 3 J: the closed form of _linalg.regular_inverse when
  /// the cheap bound proves the pose regular, else the SVD test and a general inverse.
  template<typename What>
  Mat3 invert_jacobian(const Mat3 & J, const What & what, double min_sigma = 1e-6)
  {
    const double a = J(0, 0), b = J(0, 1), c = J(0, 2);
    const double d = J(1, 0), e = J(1, 1), f = J(1, 2);
    const double g = J(2, 0), h = J(2, 1), i = J(2, 2);
    const double A = e * i - f * h, B = f * g - d * i, C = d * h - e * g;
    const double det = a * A + b * B + c * C;
    const double frob2 =
      a * a + b * b + c * c + d * d + e * e + f * f + g * g + h * h + i * i;
    const double product_bound = frob2 / 2.0;
    const double frob = std::sqrt(frob2);
    if (std::isfinite(frob) && frob != 0.0)
    {
      const double allowance = 32.0 * kEps * frob * frob * frob;
      if (std::abs(det) - allowance >= 2.0 * min_sigma * std::max(1.0, frob) * product_bound)
      {
        const double r = 1.0 / det;
        Mat3 inverse;
        inverse << A * r, (c * h - b * i) * r, (b * f - c * e) * r, B * r, (a * i - c * g) * r,
          (c * d - a * f) * r, C * r, (b * g - a * h) * r, (a * e - b * d) * r;
        return inverse;
      }
    }
    const Vec3 sigma = Eigen::JacobiSVD<Mat3>(J).singularValues();
    const double bound = min_sigma * std::max(1.0, sigma[0]);
    if (!(sigma[2] >= bound))
      throw Stop{
        kSingularity,
        format(
          "%s: Jacobian is singular (smallest singular value %.3g, expected > %.3g)",
          what().c_str(), sigma[2], bound)};
    return J.inverse();
  }

  double norm(const Vec3 & x)
  {
    return std::sqrt(x.dot(x));
  }

  // ---------------------------------------------------------------------------------------
  // Plant (plant.py, SimulatedPlant)

  /// What the plant knows of the sensor at one state (plant.py, _Sensor).
  struct Sensor
  {
    Vec3 wrench;      // F_a = K_pp (x_a - x_c)
    Mat3X relative;   // J_a - J_c, task rows, columns [q_b, q_a]
  };

  struct Measurement
  {
    double t;
    Vec3 q_leader, v_leader, q_follower, v_follower, wrench, wrench_rate;
  };

  struct Plant
  {
    ArmModel & both; // leader joints first (TwoArmSystem.combined)
    pin::FrameIndex tool, contact;
    Vec3 stiffness;
    int substeps;
    double max_speed, max_deflection;
    // State [q_b, q_a, v_b, v_a] and time.
    Eigen::Matrix<double, 12, 1> state;
    double time = 0.0;
    Sensor sensed;       // at ``state``
    Sensor stage_sensor; // at an inner RK4 stage
    Mat6X full, full_contact;
    Eigen::Matrix<double, 12, 4> stages; // RK4 stage derivatives [v; qdd], a column each
    // Disturbances [D_b, D_a] at t, t + h/2 of each substep (and at the end), or none.
    const double * disturbance_at = nullptr;
    const double * disturbance_mid = nullptr;
    long long substep_index = 0; // substeps taken since the inputs were set

    Plant(ArmModel & both_, int tool_, int contact_)
    : both(both_), tool((pin::FrameIndex)tool_), contact((pin::FrameIndex)contact_),
      full(6, 6), full_contact(6, 6)
    {
      sensed.relative.resize(3, 6);
      stage_sensor.relative.resize(3, 6);
    }

    /// _kinematics: F_a and J_a - J_c at joint positions q (one Jacobian pass).
    void kinematics(const Eigen::Matrix<double, 6, 1> & q, Sensor & out)
    {
      pin::computeJointJacobians(both.model, both.data, q);
      const pin::SE3 & tool_placement = pin::updateFramePlacement(both.model, both.data, tool);
      const pin::SE3 & contact_placement =
        pin::updateFramePlacement(both.model, both.data, contact);
      const Vec3 deflection = planar_deflection(tool_placement, contact_placement);
      full.setZero();
      full_contact.setZero();
      pin::getFrameJacobian(both.model, both.data, tool, pin::LOCAL_WORLD_ALIGNED, full);
      pin::getFrameJacobian(
        both.model, both.data, contact, pin::LOCAL_WORLD_ALIGNED, full_contact);
      for (int r = 0; r < 3; ++r)
        out.relative.row(r) = full.row(kRows[r]) - full_contact.row(kRows[r]);
      out.wrench = stiffness.cwiseProduct(deflection);
    }

    /// _rate: dF_a/dt = K_pp (J_a qd_a - J_c qd_b).
    Vec3 rate(const Sensor & s, const Eigen::Matrix<double, 12, 1> & x) const
    {
      const Vec3 contact_twist = s.relative.leftCols(3) * x.segment<3>(6); // -J_c qd_b
      const Vec3 relative = s.relative.rightCols(3) * x.segment<3>(9) + contact_twist;
      return stiffness.cwiseProduct(relative);
    }

    Measurement measure() const
    {
      Measurement m;
      m.t = time;
      m.q_leader = state.segment<3>(0);
      m.q_follower = state.segment<3>(3);
      m.v_leader = state.segment<3>(6);
      m.v_follower = state.segment<3>(9);
      m.wrench = sensed.wrench;
      m.wrench_rate = rate(sensed, state);
      return m;
    }

    /// _acceleration: qdd of both arms under ``torque`` plus -(J_a - J_c)^T F_a.
    Eigen::Matrix<double, 6, 1> acceleration(
      const Eigen::Matrix<double, 6, 1> & q,
      const Eigen::Matrix<double, 6, 1> & v,
      const Eigen::Matrix<double, 6, 1> & torque,
      const Sensor & s)
    {
      const Eigen::Matrix<double, 6, 1> held = torque - s.relative.transpose() * s.wrench;
      return pin::aba(both.model, both.data, q, v, held);
    }

    Eigen::Matrix<double, 6, 1> held(const Eigen::Matrix<double, 6, 1> & tau, const double * d)
    {
      if (d == nullptr)
        return tau;
      return tau + Eigen::Map<const Eigen::Matrix<double, 6, 1>>(d);
    }

    /// step: hold tau for one control period of ``substeps`` RK4 steps of ``h``.
    void step(const Eigen::Matrix<double, 6, 1> & tau, double duration)
    {
      if (!std::isfinite(tau.dot(tau)) && !tau.allFinite())
        throw Stop{
          kDivergence,
          format(
            "t = %.4f s: controller returned non-finite torques (leader %s, follower %s)", time,
            vector_text(tau.data(), 3).c_str(), vector_text(tau.data() + 3, 3).c_str())};
      const double h = duration / substeps;
      const double half = h / 2;
      const double w1 = h / 6, w2 = h / 3;
      Eigen::Matrix<double, 12, 1> x = state, y;
      double t = time;
      for (int s = 0; s < substeps; ++s, ++substep_index)
      {
        const double * d0 = disturbance_at ? disturbance_at + 6 * substep_index : nullptr;
        const double * dm = disturbance_mid ? disturbance_mid + 6 * substep_index : nullptr;
        const double * d1 = disturbance_at ? disturbance_at + 6 * (substep_index + 1) : nullptr;
        const Eigen::Matrix<double, 6, 1> held0 = held(tau, d0), held_mid = held(tau, dm);
        // Stage 1: the kinematics of the state are known (sensed, or computed below).
        if (s > 0)
          kinematics(x.head<6>(), sensed);
        stages.col(0).head<6>() = x.tail<6>();
        stages.col(0).tail<6>() = acceleration(x.head<6>(), x.tail<6>(), held0, sensed);
        y = x + half * stages.col(0);
        kinematics(y.head<6>(), stage_sensor);
        stages.col(1).head<6>() = y.tail<6>();
        stages.col(1).tail<6>() = acceleration(y.head<6>(), y.tail<6>(), held_mid, stage_sensor);
        y = x + half * stages.col(1);
        kinematics(y.head<6>(), stage_sensor);
        stages.col(2).head<6>() = y.tail<6>();
        stages.col(2).tail<6>() = acceleration(y.head<6>(), y.tail<6>(), held_mid, stage_sensor);
        y = x + h * stages.col(2);
        kinematics(y.head<6>(), stage_sensor);
        stages.col(3).head<6>() = y.tail<6>();
        stages.col(3).tail<6>() =
          acceleration(y.head<6>(), y.tail<6>(), held(tau, d1), stage_sensor);
        x = x + (w1 * stages.col(0) + w2 * stages.col(1) + w2 * stages.col(2) + w1 * stages.col(3));
        t += h;
      }
      set_state(x, t);
    }

    /// _set_state: the divergence checks, then the sensor at the new state.
    void set_state(const Eigen::Matrix<double, 12, 1> & x, double t)
    {
      if (!std::isfinite(x.dot(x)) && !x.allFinite())
        throw Stop{
          kDivergence, format("t = %.4f s: the plant state became NaN or infinite", t)};
      const double speed = x.tail<6>().cwiseAbs().maxCoeff();
      if (speed > max_speed)
        throw Stop{
          kDivergence, format(
                         "t = %.4f s: a joint speed reached %.3g rad/s (limit %g); the closed"
                         " loop diverged",
                         t, speed, max_speed)};
      state = x;
      time = t;
      kinematics(state.head<6>(), sensed);
      const double deflection = sensed.wrench.cwiseQuotient(stiffness).cwiseAbs().maxCoeff();
      if (deflection > max_deflection)
        throw Stop{
          kDivergence, format(
                         "t = %.4f s: the sensor deflection reached %.3g (limit %g); the arms"
                         " lost contact or crushed the object",
                         t, deflection, max_deflection)};
    }
  };

  // ---------------------------------------------------------------------------------------
  // Leader reference (reference.py, LeaderReference; kinematics.py, newton_ik, frame_rates)

  struct Recent
  {
    double t;
    Vec3 q, qd, qdd;
  };

  struct LeaderReference
  {
    ArmModel & arm; // the controller's nominal leader
    pin::FrameIndex tool;
    double tolerance = 1e-12;
    int max_iterations = 100;
    Vec3 q_guess;
    // The last solution's pose and Jacobian, valid while q_guess is that solution.
    bool known = false;
    Vec3 known_pose, known_error;
    Mat3 known_jacobian;
    std::deque<Recent> recent;
    Mat6X full;

    LeaderReference(ArmModel & arm_, int tool_)
    : arm(arm_), tool((pin::FrameIndex)tool_), full(6, 3)
    {
    }

    bool predict(double t, Vec3 & q) const
    {
      if (recent.size() < 4)
        return false;
      const Recent & r1 = recent[3];
      const Recent & r2 = recent[2];
      const Recent & r3 = recent[1];
      const Recent & r4 = recent[0];
      const double h = t - r1.t;
      const double allowed = kEvenGrid * h;
      if (!(h > 0 && std::abs(r1.t - r2.t - h) <= allowed && std::abs(r2.t - r3.t - h) <= allowed
            && std::abs(r3.t - r4.t - h) <= allowed))
        return false;
      const double h2 = h * h;
      const double w[6] = {1.0,
                           h,
                           h2 * kStormer[0],
                           h2 * kStormer[1],
                           h2 * kStormer[2],
                           h2 * kStormer[3]};
      q = w[0] * r1.q + w[1] * r1.qd + w[2] * r1.qdd + w[3] * r2.qdd + w[4] * r3.qdd
          + w[5] * r4.qdd;
      return true;
    }

    /// evaluate: q_db, qd_db, qdd_db at t for the tool's pose, rate and acceleration.
    void evaluate(double t, const double * motion, Vec3 & q_d, Vec3 & qd_d, Vec3 & qdd_d)
    {
      const Vec3 goal(motion[0], motion[1], motion[2]);
      const Vec3 rate(motion[3], motion[4], motion[5]);
      const Vec3 acc(motion[6], motion[7], motion[8]);
      Vec3 q = q_guess;
      bool have_pose = false, have_jacobian = false;
      Vec3 pose;
      Mat3 J;
      if (!known)
        recent.clear();
      else if (!predict(t, q))
      {
        pose = known_pose;
        J = known_jacobian;
        have_pose = have_jacobian = true;
      }
      Vec3 error = Vec3::Zero();
      bool solved = false;
      for (int iteration = 0; iteration < max_iterations; ++iteration)
      {
        if (!have_pose)
        {
          pin::computeJointJacobians(arm.model, arm.data, q);
          pose = planar_pose(pin::updateFramePlacement(arm.model, arm.data, tool));
          have_pose = true;
          have_jacobian = false;
        }
        error = pose - goal;
        // The angle: Python's (x + pi) % 2pi - pi.
        double wrapped = std::fmod(error[2] + kPi, kTwoPi);
        if (wrapped != 0.0 && wrapped < 0.0)
          wrapped += kTwoPi;
        error[2] = wrapped - kPi;
        const double squared = error.dot(error);
        if (std::sqrt(squared) < tolerance)
        {
          if (!have_jacobian)
            task_jacobian(arm, tool, full, J);
          solved = true;
          break;
        }
        if (!have_jacobian)
          task_jacobian(arm, tool, full, J);
        const double damping = 1e-10 + 1e-3 * std::min(1.0, squared);
        const Mat3 normal = J.transpose() * J + damping * Mat3::Identity();
        q = q - normal.partialPivLu().solve(J.transpose() * error);
        have_pose = false;
      }
      if (!solved)
        throw Stop{
          kReachability,
          format(
            "leader at t = %.3f s: inverse kinematics did not reach pose %s (residual %.3g after"
            " %d iterations)",
            t, rounded_text(goal.data(), 3).c_str(), norm(error), max_iterations)};
      q_guess = q;
      known = true;
      known_pose = pose;
      known_error = error;
      known_jacobian = J;
      const Mat3 J_inv = invert_jacobian(J, [t] { return format("leader at t = %.3f s", t); });
      // frame_rates: qd = J^-1 xd, qdd = J^-1 (xdd - Jdot qd).
      const Vec3 qd = J_inv * rate;
      pin::computeJointJacobiansTimeVariation(arm.model, arm.data, q, qd);
      Mat3 J_dot;
      task_jacobian_dot(arm, tool, full, J_dot);
      const Vec3 qdd = J_inv * (acc - J_dot * qd);
      recent.push_back(Recent{t, q - J_inv * error, qd, qdd});
      if (recent.size() > 4)
        recent.pop_front();
      q_d = q;
      qd_d = qd;
      qdd_d = qdd;
    }
  };

  // ---------------------------------------------------------------------------------------
  // Controller (control/cooperative.py and the modules it composes)

  struct RobustGains
  {
    double eps, b1, b2, b3;
  };

  /// The columns of the joint torque regressor of one body and their map to parameters.
  struct Block
  {
    int joint;          // Pinocchio joint carrying the body
    MatX AB;            // 10 x k
    std::vector<int> columns; // in the role's block
  };

  struct Output
  {
    Vec3 tau_leader, tau_follower, q_desired, wrench_desired;
    Eigen::Matrix<double, 6, 1> X, Y, U;
  };

  struct Controller
  {
    ArmModel & leader;   // nominal leader with the object
    ArmModel & follower; // nominal follower
    pin::FrameIndex follower_tool;
    LeaderReference reference;
    Vec3 stiffness, compliance;
    double K_db, K_pb, K_df, K_pf;
    bool adaptive, robust;
    RobustGains robust_leader{1, 0, 0, 0}, robust_follower{1, 0, 0, 0};
    double period;
    std::vector<Block> blocks_leader, blocks_follower;
    std::vector<int> leader_columns, follower_columns; // into the parameter vector
    VecX nominal, rates, estimate;
    bool law = false; // adaptive with parameters
    // Reference rows of this run.
    const double * motion = nullptr; // N x 9: tool pose, rate, acceleration
    const double * force = nullptr;  // N x 9: F_da, Fd_da, Fdd_da
    Mat6X full;

    Controller(ArmModel & leader_, int leader_tool, ArmModel & follower_, int follower_tool_)
    : leader(leader_), follower(follower_), follower_tool((pin::FrameIndex)follower_tool_),
      reference(leader_, leader_tool), full(6, 3)
    {
    }

    static void check(const Measurement & m)
    {
      const Vec3 * fields[6] = {&m.q_leader,   &m.v_leader, &m.q_follower,
                                &m.v_follower, &m.wrench,   &m.wrench_rate};
      const char * names[6] = {"q_leader",   "v_leader", "q_follower",
                               "v_follower", "wrench",   "wrench_rate"};
      for (int i = 0; i < 6; ++i)
        if (!fields[i]->allFinite())
          throw Stop{
            kState, format(
                      "measurement '%s' at t = %.4f s is not finite: %s", names[i], m.t,
                      vector_text(fields[i]->data(), 3).c_str())};
    }

    static Vec3 robust_control(const RobustGains & g, const Vec3 & mu, const Vec3 & X, const Vec3 & Y)
    {
      const double rho = g.b1 + g.b2 * norm(X) + g.b3 * norm(Y);
      return (-rho / std::max(norm(mu), g.eps)) * mu;
    }

    /// W of one role: the joint torque regressor (computed on ``arm``) times the blocks' A B.
    static Mat3X regressor(ArmModel & arm, const std::vector<Block> & blocks, int size)
    {
      Mat3X W = Mat3X::Zero(3, size);
      for (const Block & block : blocks)
      {
        const Mat3X part = arm.data.jointTorqueRegressor.middleCols(10 * (block.joint - 1), 10)
                           * block.AB;
        for (std::size_t c = 0; c < block.columns.size(); ++c)
          W.col(block.columns[c]) = part.col(c);
      }
      return W;
    }

    static Mat3 inverse_inertia(ArmModel & arm, const Vec3 & q)
    {
      pin::computeMinverse(arm.model, arm.data, q);
      arm.data.Minv.triangularView<Eigen::StrictlyLower>() =
        arm.data.Minv.transpose().triangularView<Eigen::StrictlyLower>();
      return arm.data.Minv;
    }

    /// step: torques for one period from a measurement (then updates Phat); ``logged``
    /// receives Phat before the update.
    Output step(const Measurement & m, long long k, double * logged)
    {
      check(m);
      Output out;
      Vec3 q_d, qd_d, qdd_d;
      reference.evaluate(m.t, motion + 9 * k, q_d, qd_d, qdd_d);
      const double * f = force + 9 * k;
      const Vec3 F_d(f[0], f[1], f[2]), Fd_d(f[3], f[4], f[5]), Fdd_d(f[6], f[7], f[8]);
      const Vec3 E = m.q_leader - q_d, E_dot = m.v_leader - qd_d;
      const Vec3 E_f = m.wrench - F_d, E_f_dot = m.wrench_rate - Fd_d;
      const Vec3 mu_b = E_dot + E_dot + K_db * E;
      const Vec3 mu_f = E_f_dot + E_f_dot + K_df * E_f;
      Vec3 U_b = Vec3::Zero(), U_f = Vec3::Zero();
      if (robust)
      {
        U_b = robust_control(robust_leader, mu_b, E, E_dot);
        U_f = robust_control(robust_follower, mu_f, E_f, E_f_dot);
      }
      // Follower kinematics (FollowerForceControl.kinematics).
      pin::computeJointJacobiansTimeVariation(follower.model, follower.data, m.q_follower, m.v_follower);
      Mat3 J, J_dot;
      task_jacobian(follower, follower_tool, full, J);
      task_jacobian_dot(follower, follower_tool, full, J_dot);
      const Mat3 J_inv = invert_jacobian(J, [] { return std::string("follower tool"); });
      // eq 7.
      const Vec3 command = qdd_d - K_db * E_dot - K_pb * E + U_b;
      Vec3 tau_b = pin::rnea(leader.model, leader.data, m.q_leader, m.v_leader, command);
      // eq 18.
      const Vec3 M = Fdd_d - K_df * E_f_dot - K_pf * E_f;
      const Vec3 rate = J_inv * compliance.cwiseProduct(m.wrench_rate);
      const Vec3 beta = J_inv * (compliance.cwiseProduct(M + U_f) - J_dot * rate);
      Vec3 tau_a = pin::rnea(follower.model, follower.data, m.q_follower, m.v_follower, beta);
      tau_a += J.transpose() * m.wrench;
      // Phat as it is now (logged), then eq 29.
      const VecX & current = law ? estimate : nominal;
      for (int i = 0; i < current.size(); ++i)
        logged[i] = current[i];
      if (law)
      {
        const VecX delta = estimate - nominal;
        VecX projected = VecX::Zero(estimate.size());
        if (!leader_columns.empty())
        {
          pin::computeJointTorqueRegressor(leader.model, leader.data, m.q_leader, m.v_leader, qdd_d);
          const Mat3X W_b = regressor(leader, blocks_leader, (int)leader_columns.size());
          VecX delta_b(leader_columns.size());
          for (std::size_t i = 0; i < leader_columns.size(); ++i)
            delta_b[i] = delta[leader_columns[i]];
          tau_b = tau_b + W_b * delta_b;
          const VecX part = W_b.transpose() * (inverse_inertia(leader, m.q_leader) * mu_b);
          for (std::size_t i = 0; i < leader_columns.size(); ++i)
            projected[leader_columns[i]] = part[i];
        }
        if (!follower_columns.empty())
        {
          const Vec3 alpha = J_inv * (compliance.cwiseProduct(Fdd_d) - J_dot * rate);
          pin::computeJointTorqueRegressor(
            follower.model, follower.data, m.q_follower, m.v_follower, alpha);
          const Mat3X W_f = regressor(follower, blocks_follower, (int)follower_columns.size());
          VecX delta_f(follower_columns.size());
          for (std::size_t i = 0; i < follower_columns.size(); ++i)
            delta_f[i] = delta[follower_columns[i]];
          tau_a = tau_a + W_f * delta_f;
          const Vec3 pushed = J.transpose() * stiffness.cwiseProduct(mu_f);
          const VecX part = W_f.transpose() * (inverse_inertia(follower, m.q_follower) * pushed);
          for (std::size_t i = 0; i < follower_columns.size(); ++i)
            projected[follower_columns[i]] = part[i];
        }
        estimate = estimate + period * (-rates.cwiseProduct(projected));
      }
      out.tau_leader = tau_b;
      out.tau_follower = tau_a;
      out.q_desired = q_d;
      out.wrench_desired = F_d;
      out.X << E, E_f;
      out.Y << E_dot, E_f_dot;
      out.U << U_b, U_f;
      return out;
    }
  };

  // ---------------------------------------------------------------------------------------
  // The loop (simulate.py, simulate)

  /// Plant and controller of one run, sharing nothing but the Measurement and the torques.
  struct Loop
  {
    Plant plant;
    Controller controller;
    int parameters;
    // Inputs of the run: references and disturbances on the plant's time grid.
    Array motion, force, disturbance_at, disturbance_mid;
    long long rows = 0;

    Loop(
      ArmModel & both, int tool, int contact, ArmModel & leader, int leader_tool,
      ArmModel & follower, int follower_tool, const py::dict & settings)
    : plant(both, tool, contact), controller(leader, leader_tool, follower, follower_tool)
    {
      auto vec3 = [&](const char * key) {
        const Array a = settings[key].cast<Array>();
        const double * p = data_of(a, 3, key);
        return Vec3(p[0], p[1], p[2]);
      };
      auto number = [&](const char * key) { return settings[key].cast<double>(); };
      auto vecx = [&](const char * key) {
        const Array a = settings[key].cast<Array>();
        return VecX(Eigen::Map<const VecX>(a.data(), a.size()));
      };
      auto robust = [&](const char * key) {
        const std::vector<double> g = settings[key].cast<std::vector<double>>();
        if (g.size() != 4)
          throw std::invalid_argument(format("%s: expected eps, b1, b2, b3", key));
        return RobustGains{g[0], g[1], g[2], g[3]};
      };
      auto blocks = [&](const char * key) {
        std::vector<Block> out;
        for (const py::handle item : settings[key].cast<py::list>())
        {
          const py::tuple entry = item.cast<py::tuple>();
          Block block;
          block.joint = entry[0].cast<int>();
          const Array AB = entry[1].cast<Array>();
          if (AB.ndim() != 2 || AB.shape(0) != 10)
            throw std::invalid_argument(format("%s: A B must be 10 x k", key));
          block.AB = Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
            AB.data(), 10, AB.shape(1));
          block.columns = entry[2].cast<std::vector<int>>();
          out.push_back(block);
        }
        return out;
      };
      plant.stiffness = vec3("sensor_stiffness");
      plant.substeps = settings["substeps"].cast<int>();
      plant.max_speed = number("max_speed");
      plant.max_deflection = number("max_deflection");
      Controller & c = controller;
      c.stiffness = vec3("stiffness");
      c.compliance = Vec3(1.0 / c.stiffness[0], 1.0 / c.stiffness[1], 1.0 / c.stiffness[2]);
      c.K_db = number("K_db");
      c.K_pb = number("K_pb");
      c.K_df = number("K_df");
      c.K_pf = number("K_pf");
      c.adaptive = settings["adaptive"].cast<bool>();
      c.robust = settings["robust"].cast<bool>();
      if (c.robust)
      {
        c.robust_leader = robust("robust_leader");
        c.robust_follower = robust("robust_follower");
      }
      c.period = number("period");
      c.nominal = vecx("nominal");
      c.rates = vecx("rates");
      c.estimate = vecx("estimate");
      c.law = settings["law"].cast<bool>();
      c.blocks_leader = blocks("blocks_leader");
      c.blocks_follower = blocks("blocks_follower");
      c.leader_columns = settings["leader_columns"].cast<std::vector<int>>();
      c.follower_columns = settings["follower_columns"].cast<std::vector<int>>();
      parameters = (int)c.nominal.size();
      if (c.law && (c.rates.size() != parameters || c.estimate.size() != parameters))
        throw std::invalid_argument("rates and estimate need one entry per parameter");
    }

    void set_state(const Array & state, double t)
    {
      const double * x = data_of(state, 12, "state");
      plant.state = Eigen::Map<const Eigen::Matrix<double, 12, 1>>(x);
      plant.time = t;
      plant.kinematics(plant.state.head<6>(), plant.sensed);
    }

    Array state() const
    {
      Array out(12);
      std::copy(plant.state.data(), plant.state.data() + 12, out.mutable_data());
      return out;
    }

    double time() const
    {
      return plant.time;
    }

    /// The leader reference's state: q_guess, and whether to start over from it.
    void set_reference(const Array & q_guess, bool fresh)
    {
      const double * q = data_of(q_guess, 3, "q_guess");
      controller.reference.q_guess = Vec3(q[0], q[1], q[2]);
      if (fresh)
      {
        controller.reference.known = false;
        controller.reference.recent.clear();
      }
    }

    /// Continue the reference from the Python reference's state: its last solution (q,
    /// pose, Jacobian) and its latest (t, q, qd, qdd) rows, oldest first.
    void set_reference_history(
      const Array & q,
      const Array & pose,
      const Array & jacobian,
      const Array & error,
      const Array & history)
    {
      LeaderReference & r = controller.reference;
      const double * x = data_of(q, 3, "q");
      const double * p = data_of(pose, 3, "pose");
      const double * J = data_of(jacobian, 9, "jacobian");
      r.q_guess = Vec3(x[0], x[1], x[2]);
      r.known_pose = Vec3(p[0], p[1], p[2]);
      const double * e = data_of(error, 3, "error");
      r.known_error = Vec3(e[0], e[1], e[2]);
      r.known_jacobian = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(J);
      r.known = true;
      r.recent.clear();
      const double * h = history.data();
      for (py::ssize_t i = 0; i < history.size() / 10; ++i, h += 10)
        r.recent.push_back(
          Recent{h[0], Vec3(h[1], h[2], h[3]), Vec3(h[4], h[5], h[6]), Vec3(h[7], h[8], h[9])});
    }

    /// The reference's state for the Python one: (q_guess, whether the last solution is
    /// known, its pose, Jacobian and residual, and the latest (t, q, qd, qdd) rows).
    py::tuple reference_state() const
    {
      const LeaderReference & r = controller.reference;
      auto copy = [](const double * x, py::ssize_t n) {
        Array out(n);
        std::copy(x, x + n, out.mutable_data());
        return out;
      };
      const Eigen::Matrix<double, 3, 3, Eigen::RowMajor> J = r.known_jacobian;
      Array history(std::vector<py::ssize_t>{(py::ssize_t)r.recent.size(), 10});
      double * h = history.mutable_data();
      for (const Recent & row : r.recent)
      {
        *h++ = row.t;
        for (const Vec3 * v : {&row.q, &row.qd, &row.qdd})
          for (int i = 0; i < 3; ++i)
            *h++ = (*v)[i];
      }
      return py::make_tuple(
        copy(r.q_guess.data(), 3), r.known, copy(r.known_pose.data(), 3), copy(J.data(), 9),
        copy(r.known_error.data(), 3), history);
    }

    Array estimate() const
    {
      Array out(controller.estimate.size());
      std::copy(
        controller.estimate.data(), controller.estimate.data() + controller.estimate.size(),
        out.mutable_data());
      return out;
    }

    /// Inputs on the grid: per period, the tool's motion (N x 9) and F_da rows (N x 9);
    /// per substep, the disturbance at its start (N S + 1 rows of 6) and middle (N S rows),
    /// or empty arrays for none.
    void set_inputs(
      const Array & motion_, const Array & force_, const Array & at, const Array & mid)
    {
      rows = motion_.size() / 9;
      if (motion_.size() != 9 * rows || force_.size() != 9 * rows)
        throw std::invalid_argument("motion and force need 9 numbers per period");
      const long long substeps = rows * plant.substeps;
      if (at.size() != 0 && (at.size() != 6 * (substeps + 1) || mid.size() != 6 * substeps))
        throw std::invalid_argument("disturbance rows do not match the grid");
      motion = motion_;
      force = force_;
      disturbance_at = at;
      disturbance_mid = mid;
      controller.motion = motion.data();
      controller.force = force.data();
      plant.disturbance_at = at.size() ? disturbance_at.data() : nullptr;
      plant.disturbance_mid = at.size() ? disturbance_mid.data() : nullptr;
      plant.substep_index = 0;
    }

    /// Periods first .. last - 1 of the inputs; row k of ``log`` gets period k's signals
    /// (simulate.LOGGED; the true parameters are left to the caller). Returns (periods
    /// logged, failure, message): a failure stops the run where Python's loop stops.
    py::tuple run(long long first, long long last, py::array_t<double> log, py::object timing)
    {
      // Optional: per period, the ns of measure + controller and of the plant step.
      double * clock_out = nullptr;
      if (!timing.is_none())
      {
        py::array_t<double> times = timing.cast<py::array_t<double>>();
        if (times.ndim() != 2 || times.shape(1) != 2 || times.shape(0) < last
            || !(times.flags() & py::array::c_style) || !times.writeable())
          throw std::invalid_argument("timing must be a writable C-contiguous N x 2 array");
        clock_out = times.mutable_data();
      }
      typedef std::chrono::steady_clock Clock;
      if (first < 0 || last > rows || first > last)
        throw std::invalid_argument("periods outside the inputs");
      const int p = parameters;
      const py::ssize_t width = 48 + 2 * p;
      if (log.ndim() != 2 || log.shape(1) != width || log.shape(0) < last)
        throw std::invalid_argument(format("log must have %zd columns", width));
      if (!(log.flags() & py::array::c_style))
        throw std::invalid_argument("log must be C-contiguous");
      double * rows_out = log.mutable_data();
      plant.substep_index = first * plant.substeps;
      long long k = first;
      try
      {
        py::gil_scoped_release release;
        for (; k < last; ++k)
        {
          const Clock::time_point start = Clock::now();
          const Measurement m = plant.measure();
          double * row = rows_out + width * k;
          Output out;
          try
          {
            out = controller.step(m, k, row + 48 + p);
          }
          catch (Stop & stop)
          {
            if (stop.kind == kSingularity)
              stop.message = format("t = %.4f s: ", m.t) + stop.message;
            throw;
          }
          double * r = row;
          auto put = [&](const double * x, int n) {
            std::copy(x, x + n, r);
            r += n;
          };
          put(m.q_leader.data(), 3);
          put(m.v_leader.data(), 3);
          put(m.q_follower.data(), 3);
          put(m.v_follower.data(), 3);
          put(m.wrench.data(), 3);
          put(m.wrench_rate.data(), 3);
          r += p; // true parameters
          put(out.tau_leader.data(), 3);
          put(out.tau_follower.data(), 3);
          put(out.q_desired.data(), 3);
          put(out.wrench_desired.data(), 3);
          put(out.X.data(), 6);
          put(out.Y.data(), 6);
          put(out.U.data(), 6);
          Eigen::Matrix<double, 6, 1> tau;
          tau << out.tau_leader, out.tau_follower;
          const Clock::time_point controlled = Clock::now();
          try
          {
            plant.step(tau, controller.period);
          }
          catch (Stop &)
          {
            ++k; // this period was logged
            throw;
          }
          if (clock_out)
          {
            const Clock::time_point stepped = Clock::now();
            clock_out[2 * k] = (double)std::chrono::duration_cast<std::chrono::nanoseconds>(
                                 controlled - start)
                                 .count();
            clock_out[2 * k + 1] = (double)std::chrono::duration_cast<std::chrono::nanoseconds>(
                                     stepped - controlled)
                                     .count();
          }
        }
      }
      catch (const Stop & stop)
      {
        return py::make_tuple(k - first, (int)stop.kind, stop.message);
      }
      return py::make_tuple(k - first, (int)kNone, std::string());
    }
  };

  /// The floor: ns of each of ``iterations`` runs of exactly the Pinocchio calls that one
  /// period of the loop makes (benchmarks/speed.py, floor_calls, lists them), on the loop's
  /// models at the plant's current state, and nothing else.
  Array floor_calls(Loop & loop, int iterations)
  {
    typedef std::chrono::steady_clock Clock;
    ArmModel & lm = loop.controller.leader;
    ArmModel & fm = loop.controller.follower;
    ArmModel & cm = loop.plant.both;
    const pin::FrameIndex leader_tool = loop.controller.reference.tool;
    const pin::FrameIndex follower_tool = loop.controller.follower_tool;
    const pin::FrameIndex tool = loop.plant.tool, contact = loop.plant.contact;
    const Eigen::Matrix<double, 12, 1> x = loop.plant.state;
    const Vec3 q_b = x.segment<3>(0), q_a = x.segment<3>(3);
    const Vec3 v_b = x.segment<3>(6), v_a = x.segment<3>(9), zero = Vec3::Zero();
    const Eigen::Matrix<double, 6, 1> q = x.head<6>(), v = x.tail<6>(), tau = q * 0.0;
    Mat6X J3(6, 3), J6(6, 6);
    Array out(iterations);
    double * ns = out.mutable_data();
    for (int i = 0; i < iterations; ++i)
    {
      const Clock::time_point start = Clock::now();
      pin::computeJointJacobians(lm.model, lm.data, q_b);
      pin::updateFramePlacement(lm.model, lm.data, leader_tool);
      pin::getFrameJacobian(lm.model, lm.data, leader_tool, pin::LOCAL_WORLD_ALIGNED, J3);
      pin::computeJointJacobiansTimeVariation(lm.model, lm.data, q_b, v_b);
      pin::getFrameJacobianTimeVariation(lm.model, lm.data, leader_tool, pin::LOCAL_WORLD_ALIGNED, J3);
      pin::computeJointJacobiansTimeVariation(fm.model, fm.data, q_a, v_a);
      pin::getFrameJacobian(fm.model, fm.data, follower_tool, pin::LOCAL_WORLD_ALIGNED, J3);
      pin::getFrameJacobianTimeVariation(fm.model, fm.data, follower_tool, pin::LOCAL_WORLD_ALIGNED, J3);
      pin::rnea(lm.model, lm.data, q_b, v_b, zero);
      pin::rnea(fm.model, fm.data, q_a, v_a, zero);
      pin::computeJointTorqueRegressor(lm.model, lm.data, q_b, v_b, zero);
      pin::computeMinverse(lm.model, lm.data, q_b);
      for (int stage = 0; stage < 4; ++stage)
      {
        pin::computeJointJacobians(cm.model, cm.data, q);
        pin::updateFramePlacement(cm.model, cm.data, tool);
        pin::updateFramePlacement(cm.model, cm.data, contact);
        pin::getFrameJacobian(cm.model, cm.data, tool, pin::LOCAL_WORLD_ALIGNED, J6);
        pin::getFrameJacobian(cm.model, cm.data, contact, pin::LOCAL_WORLD_ALIGNED, J6);
        pin::aba(cm.model, cm.data, q, v, tau);
      }
      ns[i] = (double)std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now() - start)
                .count();
    }
    return out;
  }

  /// ``algorithm(model, data, q, v, x)`` of an arm on three arrays of nv numbers (for tests:
  /// RNEA with x = qdd, ABA with x = tau).
  template<typename Algorithm>
  Array on_state(
    ArmModel & arm, const Array & q, const Array & v, const Array & x, Algorithm algorithm)
  {
    const int n = arm.model.nv;
    Eigen::Map<const VecX> Q(data_of(q, n, "q"), n), V(data_of(v, n, "v"), n),
      X(data_of(x, n, "third argument"), n);
    const VecX result = algorithm(arm.model, arm.data, Q, V, X);
    Array out(n);
    std::copy(result.data(), result.data() + n, out.mutable_data());
    return out;
  }

  Array rnea(ArmModel & arm, const Array & q, const Array & v, const Array & a)
  {
    return on_state(arm, q, v, a, [](auto &... args) { return pin::rnea(args...); });
  }

  Array aba(ArmModel & arm, const Array & q, const Array & v, const Array & tau)
  {
    return on_state(arm, q, v, tau, [](auto &... args) { return pin::aba(args...); });
  }

  py::tuple frame_kinematics(ArmModel & arm, int k, const Array & q)
  {
    const int n = arm.model.nv;
    Eigen::Map<const VecX> Q(data_of(q, n, "q"), n);
    const pin::FrameIndex frame = (pin::FrameIndex)arm.frame_index(k);
    pin::computeJointJacobians(arm.model, arm.data, Q);
    const pin::SE3 M = pin::updateFramePlacement(arm.model, arm.data, frame);
    Mat6X J = Mat6X::Zero(6, n);
    pin::getFrameJacobian(arm.model, arm.data, frame, pin::LOCAL_WORLD_ALIGNED, J);
    py::array_t<double> H({4, 4}), out({6, n});
    Eigen::Map<Eigen::Matrix<double, 4, 4, Eigen::RowMajor>>(H.mutable_data()) = M.toHomogeneousMatrix();
    Eigen::Map<Eigen::Matrix<double, 6, Eigen::Dynamic, Eigen::RowMajor>>(out.mutable_data(), 6, n) = J;
    return py::make_tuple(H, out);
  }
} // namespace coopctrl

PYBIND11_MODULE(_loop, m)
{
  using namespace coopctrl;
  m.doc() = "The compiled closed loop of coopctrl's planar case (see coopctrl/compiled.py).";
  py::class_<ArmModel>(m, "ArmModel")
    .def(
      py::init<
        const std::vector<std::string> &, const std::vector<int> &, const Array &, const Array &,
        const Array &, const Array &, const Array &, const std::vector<std::pair<int, Array>> &>(),
      py::arg("types"), py::arg("parents"), py::arg("axes"), py::arg("placements"),
      py::arg("inertias"), py::arg("armature"), py::arg("gravity"), py::arg("frames"))
    .def("set_inertias", &ArmModel::set_inertias)
    .def("frame_index", &ArmModel::frame_index)
    .def_property_readonly("nv", [](const ArmModel & a) { return a.model.nv; })
    .def_property_readonly("njoints", [](const ArmModel & a) { return (int)a.model.njoints; })
    .def("rnea", &rnea)
    .def("aba", &aba)
    .def("frame_kinematics", &frame_kinematics);
  py::class_<Loop>(m, "Loop")
    .def(
      py::init<ArmModel &, int, int, ArmModel &, int, ArmModel &, int, const py::dict &>(),
      py::keep_alive<1, 2>(), py::keep_alive<1, 5>(), py::keep_alive<1, 7>())
    .def("set_state", &Loop::set_state)
    .def("state", &Loop::state)
    .def_property_readonly("time", &Loop::time)
    .def("set_reference", &Loop::set_reference)
    .def("set_reference_history", &Loop::set_reference_history)
    .def("reference_state", &Loop::reference_state)
    .def("estimate", &Loop::estimate)
    .def("set_inputs", &Loop::set_inputs)
    .def(
      "run", &Loop::run, py::arg("first"), py::arg("last"), py::arg("log").noconvert(),
      py::arg("timing") = py::none())
    .def("floor_calls", &floor_calls, py::arg("iterations"));
}
