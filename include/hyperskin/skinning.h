#pragma once
/// @file skinning.h
/// Forward linear blend skinning: the reconstruction of the animation from a rig.

#include <hyperskin/types.h>

namespace hyperskin {

/// v'_{p,i} = Σ_j W(i,j) · T_{p,j} · v̄_i for every pose.
/// @param[in] rest  N by 3 rest positions
/// @param[in] rig   N by H weights, 12P by H transforms
/// @return 3P by N deformed positions (the layout of Animation::poses)
/// @throws Error(InvalidArgument) if the sizes disagree.
Eigen::MatrixXd skin(const Eigen::MatrixXd& rest, const Rig& rig);

}  // namespace hyperskin
