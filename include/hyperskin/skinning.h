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

/// The weights with every entry below `threshold` set to 0 and each row renormalised to sum to 1 (a row whose every
/// entry is below it keeps its largest alone). Engines store weights in 8 or 16 bits and drop the smallest; pruning
/// before export lets the error be measured as they will play it.
/// @param[in]  weights    N by H, rows ≥ 0 summing to 1
/// @param[out] pruned     optional: how many non-zero weights were set to 0
/// @return N by H
Eigen::MatrixXd prune_weights(const Eigen::MatrixXd& weights, double threshold, int* pruned = nullptr);

}  // namespace hyperskin
