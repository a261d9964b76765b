#include "task_space.hpp"

#include <pinocchio/math.hpp>
#include <pinocchio/spatial.hpp>

#include <cmath>

namespace coopctrl
{
  namespace pin = pinocchio;

  void TaskSpace::rows(const Mat6X & full, MatX & out) const
  {
    if (spatial)
    {
      out = full;
      return;
    }
    out.resize(3, full.cols());
    out.row(0) = full.row(0);
    out.row(1) = full.row(1);
    out.row(2) = full.row(5);
  }

  Vec6 TaskSpace::full_wrench(const VecX & wrench) const
  {
    if (spatial)
      return wrench;
    Vec6 out = Vec6::Zero();
    out[0] = wrench[0];
    out[1] = wrench[1];
    out[5] = wrench[2];
    return out;
  }

  VecX TaskSpace::pose(const SE3 & M) const
  {
    const Mat3 & R = M.rotation();
    if (!spatial)
      return Vec3(M.translation()[0], M.translation()[1], std::atan2(R(1, 0), R(0, 0)));
    VecX out(6);
    out << M.translation(), pin::rpy::matrixToRpy(R);
    return out;
  }

  void TaskSpace::deflection(const SE3 & tool, const SE3 & contact, VecX & out) const
  {
    const Mat3 & T = tool.rotation();
    const Mat3 & C = contact.rotation();
    if (!spatial)
    {
      // The angle of R_c^T R_t from its first column.
      const double cosine = C(0, 0) * T(0, 0) + C(1, 0) * T(1, 0) + C(2, 0) * T(2, 0);
      const double sine = C(0, 1) * T(0, 0) + C(1, 1) * T(1, 0) + C(2, 1) * T(2, 0);
      out.resize(3);
      out << tool.translation()[0] - contact.translation()[0],
        tool.translation()[1] - contact.translation()[1], std::atan2(sine, cosine);
      return;
    }
    out.resize(6);
    out << tool.translation() - contact.translation(), pin::log3(Mat3(T * C.transpose()));
  }

  void TaskSpace::deflection_rate(
    const SE3 & tool, const SE3 & contact, const Vec6 & contact_twist, VecX & rate) const
  {
    if (!spatial)
      return; // the relative twist itself
    const Mat3 R_e = tool.rotation() * contact.rotation().transpose();
    const Vec3 omega_c = contact_twist.tail<3>();
    const Vec3 omega_e = rate.tail<3>() + omega_c - R_e * omega_c;
    Mat3 Jlog;
    pin::Jlog3(R_e, Jlog);
    rate.tail<3>() = Jlog * (R_e.transpose() * omega_e);
  }

  void TaskSpace::ik_error(
    const SE3 & placement, const VecX & goal, const SE3 & target, VecX & error) const
  {
    if (!spatial)
    {
      const Mat3 & R = placement.rotation();
      error.resize(3);
      error << placement.translation()[0] - goal[0], placement.translation()[1] - goal[1],
        std::atan2(R(1, 0), R(0, 0)) - goal[2]; // pose(placement) - goal
      // The angle: Python's (x + pi) % 2pi - pi.
      double wrapped = std::fmod(error[2] + kPi, kTwoPi);
      if (wrapped != 0.0 && wrapped < 0.0)
        wrapped += kTwoPi;
      error[2] = wrapped - kPi;
      return;
    }
    error.resize(6);
    error << placement.translation() - target.translation(),
      pin::log3(Mat3(placement.rotation() * target.rotation().transpose()));
  }

  void tool_motion(
    const TaskSpace & task, const SE3 & tool_in_object, const double * x, const double * xd,
    const double * xdd, FrameMotion & out)
  {
    if (!task.spatial)
    {
      const Mat3 & R = tool_in_object.rotation();
      const double o0 = tool_in_object.translation()[0], o1 = tool_in_object.translation()[1];
      const double angle = std::atan2(R(1, 0), R(0, 0));
      const double c = std::cos(x[2]), s = std::sin(x[2]);
      const double r0 = c * o0 - s * o1, r1 = s * o0 + c * o1; // r_w; S r_w = (-r1, r0)
      const double spin = xd[2] * xd[2];
      out.pose = Vec3(x[0] + r0, x[1] + r1, x[2] + angle);
      out.rate = Vec3(xd[0] + xd[2] * -r1, xd[1] + xd[2] * r0, xd[2]);
      out.acceleration =
        Vec3(xdd[0] + xdd[2] * -r1 - spin * r0, xdd[1] + xdd[2] * r0 - spin * r1, xdd[2]);
      return;
    }
    // pose_motion: omega = y' e_z + p' a_y + r' a_x, with a_y = Rz(y) e_y and
    // a_x = Rz(y) Ry(p) e_x; alpha adds the rates of a_y and a_x.
    const double cy = std::cos(x[5]), sy = std::sin(x[5]), cp = std::cos(x[4]),
                 sp = std::sin(x[4]);
    const Vec3 e_z(0.0, 0.0, 1.0), a_y(-sy, cy, 0.0), a_x(cy * cp, sy * cp, -sp);
    const Vec3 w_yaw = xd[5] * e_z, w_pitch = xd[4] * a_y, w_roll = xd[3] * a_x;
    const Vec3 omega = w_yaw + w_pitch + w_roll;
    const Vec3 alpha = xdd[5] * e_z + xdd[4] * a_y + xdd[3] * a_x + cross(w_yaw, w_pitch)
                       + cross(w_yaw + w_pitch, w_roll);
    const SE3 object(pin::rpy::rpyToMatrix(x[3], x[4], x[5]), Vec3(x[0], x[1], x[2]));
    // rigid_point_motion: v' = v + omega x r, a' = a + alpha x r + omega x (omega x r).
    const Vec3 r = object.rotation() * tool_in_object.translation();
    const Vec3 spin = cross(omega, r);
    out.placement = object * tool_in_object;
    out.rate.resize(6);
    out.acceleration.resize(6);
    out.rate << Vec3(xd[0], xd[1], xd[2]) + spin, omega;
    out.acceleration << Vec3(xdd[0], xdd[1], xdd[2]) + cross(alpha, r) + cross(omega, spin),
      alpha;
  }
} // namespace coopctrl
