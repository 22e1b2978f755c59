#pragma once
/// @file flat_start.h
/// Step 2's start: the flat through the mean of the best-fitted vertices' Step-1 transforms, spanned by their
/// principal directions (PCA, as the authors start).

#include <Eigen/Core>
#include <vector>

namespace hyperskin::detail {

/// Top `rank` principal directions (12P by rank, orthonormal columns) of the columns of `data` (12P by n, already
/// centred), by randomized subspace iteration (Halko, Martinsson, Tropp 2011) with a fixed seed.
Eigen::MatrixXd principal_directions(const Eigen::MatrixXd& data, int rank);

/// The PCA start: 12P by H, the mean of the transforms of the first `count` vertices of `order` plus each of their
/// H − 1 principal directions.
/// @param[in] transforms  12P by M, Step 1's transforms
/// @param[in] order       vertex indices into transforms' columns, best fitted first
Eigen::MatrixXd pca_start(const Eigen::MatrixXd& transforms, const std::vector<int>& order, int count, int handles);

}  // namespace hyperskin::detail
