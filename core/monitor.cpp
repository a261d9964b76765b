#include "monitor.hpp"

#include "linalg.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include <algorithm>
#include <cmath>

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
    const int nb = (int)q_b.cols(), na = (int)q_a.cols();
    MatX values(q_b.rows(), 2);
    Mat6X full(6, nominal_follower.nv());
    // Every row's matrices, sized once (10^4 rows a run).
    MatX J, J_inv, inner_b(nb, nb), inner_a(na, na), mapped, gram;
    VecX qb(nb), qa(na);
    Eigen::PartialPivLU<MatX> lu_b(nb), lu_a(na), lu_J;
    Eigen::LLT<MatX> llt;
    SpectralNorm norm_b, norm_a;
    const VecX compliance = stiffness.cwiseInverse();
    for (Eigen::Index row = 0; row < q_b.rows(); ++row)
    {
      qb = q_b.row(row).transpose();
      qa = q_a.row(row).transpose();
      lu_b.compute(true_leader.inertia(qb));
      inner_b.noalias() = lu_b.solve(nominal_leader.inertia(qb));
      inner_b.diagonal().array() -= 1.0;
      values(row, 0) = norm_b(inner_b);
      lu_a.compute(true_follower.inertia(qa));
      inner_a.noalias() = lu_a.solve(nominal_follower.inertia(qa));
      inner_a.diagonal().array() -= 1.0;
      nominal_follower.jacobians(qa);
      nominal_follower.frame_jacobian(tool, full);
      task.rows(full, J);
      if (J.rows() == J.cols())
        J_inv = lu_J.compute(J).inverse();
      else
      {
        gram.noalias() = J * J.transpose();
        llt.compute(gram);
        J_inv = J.transpose() * llt.solve(MatX::Identity(J.rows(), J.rows()));
      }
      mapped.noalias() = J * inner_a * J_inv;
      mapped = stiffness.asDiagonal() * mapped * compliance.asDiagonal();
      values(row, 1) = norm_a(mapped);
    }
    return values;
  }
} // namespace coopctrl
