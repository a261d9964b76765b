#include "adaptive.hpp"

#include <array>

namespace coopctrl
{
  void role_regressor(
    ArmModel & arm, const std::vector<Block> & blocks, int size, const VecX & q, const VecX & v,
    const VecX & a, MatX & W)
  {
    // Only the blocks' bodies: Pinocchio's backward pass for those alone.
    std::array<int, 16> joints;
    const bool few = blocks.size() <= joints.size();
    for (std::size_t b = 0; few && b < blocks.size(); ++b)
      joints[b] = blocks[b].joint;
    const MatX & Y = few ? arm.body_regressors(q, v, a, joints.data(), (int)blocks.size())
                         : arm.regressor(q, v, a);
    W.setZero(arm.nv(), size);
    for (const Block & block : blocks)
      for (std::size_t c = 0; c < block.columns.size(); ++c)
        W.col(block.columns[c]).noalias() =
          Y.middleCols(10 * (block.joint - 1), 10).lazyProduct(block.AB.col((Eigen::Index)c));
  }
} // namespace coopctrl
