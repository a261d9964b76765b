#include "adaptive.hpp"

namespace coopctrl
{
  MatX role_regressor(
    ArmModel & arm, const std::vector<Block> & blocks, int size, const VecX & q, const VecX & v,
    const VecX & a)
  {
    const MatX & Y = arm.regressor(q, v, a);
    MatX W = MatX::Zero(arm.nv(), size);
    for (const Block & block : blocks)
    {
      const MatX part = Y.middleCols(10 * (block.joint - 1), 10) * block.AB;
      for (std::size_t c = 0; c < block.columns.size(); ++c)
        W.col(block.columns[c]) = part.col(c);
    }
    return W;
  }
} // namespace coopctrl
