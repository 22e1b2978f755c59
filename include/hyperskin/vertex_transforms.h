#pragma once
/// @file vertex_transforms.h
/// Step 1 of the method: one affine transform per vertex per pose, fitted over the vertex's neighbourhood
/// (its one-ring on the rest mesh; its k nearest neighbours if it belongs to no face).

#include <hyperskin/options.h>
#include <hyperskin/types.h>

namespace hyperskin {

struct VertexTransformsOptions {
  /// Weight of two virtual points at v_i ± h·n_i (h: the mean one-ring edge length, n_i: the area-weighted vertex
  /// normal) mapped to v'_i ± h·n'_i (n'_i: the normal in the deformed pose). They pin the transform's action along the
  /// normal, which a planar one-ring leaves undetermined (the authors' pseudoinverse picks an arbitrary minimum-norm
  /// answer there). 0 turns them off.
  double normal_weight = 1.0;
  /// Neighbours used for vertices that belong to no face (point clouds, isolated vertices).
  int isolated_neighbors = 8;
};

/// The declarations of VertexTransformsOptions (options.h).
inline constexpr std::array kVertexTransformsOptions = {
    declare("normal_weight", &VertexTransformsOptions::normal_weight, OptionGroup::solver, closed(0),
            "Step 1: weight of the virtual points along the normal (0 = the plain one-ring, as the authors)"),
    declare("isolated_neighbors", &VertexTransformsOptions::isolated_neighbors, OptionGroup::solver, closed(3, 64),
            "Step 1: neighbours of the vertices that are in no face"),
};
constexpr const auto& declarations(std::type_identity<VertexTransformsOptions>) { return kVertexTransformsOptions; }
static_assert(field_count<VertexTransformsOptions>() == kVertexTransformsOptions.size(),
              "every field of VertexTransformsOptions needs a declaration");

struct VertexTransformsResult {
  /// 12P by N: column i is vertex i's 12P vector (types.h), i.e. its 3x4 affine transform in every pose.
  Eigen::MatrixXd transforms;
  /// N: the fit residual sqrt(Σ_{j∈S_i} |T v̄_j − v'_j|² / (P · d²)), d the rest bounding-box diagonal (the authors'
  /// selection measure). Lower is better; vertices whose one-ring moves affinely have ~0.
  Eigen::VectorXd errors;
};

/// One-ring adjacency of the rest mesh, in compressed rows: the neighbours of vertex i are
/// neighbors[offsets[i] .. offsets[i+1]). Vertices in no face get their k nearest neighbours (by rest position).
struct Neighborhoods {
  std::vector<int> offsets;    ///< N + 1
  std::vector<int> neighbors;  ///< sorted within each vertex, the vertex itself excluded
};

/// @param[in] rest   N by 3 rest positions
/// @param[in] faces  F by 3 triangles (0-based); may be empty
/// @param[in] k      neighbours for vertices in no face
/// @throws Error(InvalidInput) if faces is not F by 3 or holds an index outside [0, N).
Neighborhoods mesh_neighborhoods(const Eigen::MatrixXd& rest, const Eigen::MatrixXi& faces, int k);

/// Step 1: least-squares affine transform of every vertex's neighbourhood, for all poses at once (one 4x4 normal
/// matrix per vertex shared by all 3P right-hand sides).
/// @param[in] animation  N vertices, P ≥ 1 poses
/// @param[in] only       optional: the vertices to estimate (their neighbourhoods still come from the whole mesh);
///                       the result then has one column / entry per entry of `only`, in its order. Empty = all N.
/// @throws Error(InvalidInput) if the animation has no vertices or no poses, or a face index outside [0, N).
VertexTransformsResult estimate_vertex_transforms(const Animation& animation,
                                                  const VertexTransformsOptions& options = {},
                                                  const std::vector<int>& only = {});

}  // namespace hyperskin
