#include "monitor.hpp"

#include "linalg.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>

namespace coopctrl
{
  MatX frame_poses(ArmModel & arm, int frame, const TaskSpace & task, const MatX & q)
  {
    MatX poses(q.rows(), task.dim());
    for (Eigen::Index row = 0; row < q.rows(); ++row)
    {
      arm.forward_kinematics(q.row(row).transpose());
      poses.row(row) = task.pose(arm.frame_placement(frame)).transpose();
    }
    return poses;
  }

  MatX eq34(
    ArmModel & true_leader, ArmModel & nominal_leader, ArmModel & true_follower,
    ArmModel & nominal_follower, int tool, const TaskSpace & task, const VecX & stiffness,
    const MatX & q_b, const MatX & q_a)
  {
    MatX values(q_b.rows(), 2);
    Mat6X full(6, nominal_follower.nv());
    MatX J;
    for (Eigen::Index row = 0; row < q_b.rows(); ++row)
    {
      const VecX qb = q_b.row(row).transpose(), qa = q_a.row(row).transpose();
      const int nb = (int)qb.size(), na = (int)qa.size();
      const MatX H = true_leader.inertia(qb);
      const MatX inner_b =
        H.partialPivLu().solve(nominal_leader.inertia(qb)) - MatX::Identity(nb, nb);
      values(row, 0) = spectral_norm(inner_b);
      const MatX H_a = true_follower.inertia(qa);
      const MatX inner_a =
        H_a.partialPivLu().solve(nominal_follower.inertia(qa)) - MatX::Identity(na, na);
      nominal_follower.jacobians(qa);
      nominal_follower.frame_jacobian(tool, full);
      task.rows(full, J);
      const MatX J_inv = J.rows() == J.cols()
                           ? MatX(J.partialPivLu().inverse())
                           : MatX(J.transpose() * (J * J.transpose()).llt().solve(
                               MatX::Identity(J.rows(), J.rows())));
      const MatX mapped = stiffness.asDiagonal() * (J * inner_a * J_inv)
                          * stiffness.cwiseInverse().asDiagonal();
      values(row, 1) = spectral_norm(mapped);
    }
    return values;
  }
} // namespace coopctrl
