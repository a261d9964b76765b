#include "adaptive.hpp"

namespace coopctrl
{
  void role_regressor(
    ArmModel & arm, const std::vector<Block> & blocks, int size, const VecX & q, const VecX & v,
    const VecX & a, MatX & W)
  {
    const MatX & Y = arm.regressor(q, v, a);
    W.setZero(arm.nv(), size);
    for (const Block & block : blocks)
      for (std::size_t c = 0; c < block.columns.size(); ++c)
        W.col(block.columns[c]).noalias() =
          Y.middleCols(10 * (block.joint - 1), 10) * block.AB.col((Eigen::Index)c);
  }
} // namespace coopctrl
