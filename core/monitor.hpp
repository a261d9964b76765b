// What simulate logs beside the loop, from the logged joint positions, after the run
// (coopctrl/simulate.py: TwoArmSystem.object_poses, TruthMonitor.eq34_rows): the object's
// pose, and condition eq 34 of the true and nominal models,
//
//     max |H_b*^-1 Hbar_b* - I| < 1,   max |K_pp J_a (H_a^-1 Hbar_a - I) J_a^-1 K_pp^-1| < 1
//
// (the 2-norm; for a redundant follower the undamped J^+ = J^T (J J^T)^-1, its law's
// pseudo-inverse away from singularities).
#pragma once

#include "task_space.hpp"

namespace coopctrl
{
  /// Task coordinates of frame ``frame`` of ``arm`` at each row of ``q`` (rows x nq).
  MatX frame_poses(ArmModel & arm, int frame, const TaskSpace & task, const MatX & q);

  /// eq 34 (leader, follower) at each row of q_b, q_a (rows x 2), from the true and the
  /// nominal models; ``tool`` is the follower tool's frame in ``nominal_follower``.
  MatX eq34(
    ArmModel & true_leader, ArmModel & nominal_leader, ArmModel & true_follower,
    ArmModel & nominal_follower, int tool, const TaskSpace & task, const VecX & stiffness,
    const MatX & q_b, const MatX & q_a);
} // namespace coopctrl
