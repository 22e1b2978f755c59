#pragma once
/// @file exact_rigs.h
/// Animations that are exactly linear blend skinning, for the exact-rig tests (issue 17): tubes of synthetic.h with
/// rigid (or affine) bones, and several of them side by side as one mesh of separate pieces.

#include <hyperskin/skinning.h>
#include <hyperskin/synthetic.h>
#include <hyperskin/types.h>

#include <Eigen/Dense>

#include <algorithm>
#include <vector>

namespace hyperskin::test {

/// A tube of `handles` bones (synthetic.h) with `rings` rings of 16 vertices; `affine`: the size of each bone
/// transform's non-rigid part (SyntheticOptions::affine; 0 = rigid bones).
inline SyntheticAnimation tube(int handles, int poses, unsigned seed, int rings, double max_angle, double cutoff,
                               double affine) {
  SyntheticOptions so;
  so.handles = handles;
  so.poses = poses;
  so.rings = rings;
  so.segments = 16;
  so.affine = affine;
  so.seed = seed;
  so.max_angle = max_angle;
  so.weight_cutoff = cutoff;
  return make_synthetic_animation(so);
}

/// A tube of `handles` rigid bones with `rings` rings of 16 vertices and weights cut off below `cutoff`, whose bone
/// `seed % handles` turns in 2 of the `poses` poses only (1 and poses / 2 + 1; elsewhere its rotation is the identity,
/// its translation kept), as a quarter of hyperskin_bench's random exact rigs.
inline SyntheticAnimation tube_with_a_bone_moving_twice(int handles, int poses, unsigned seed, int rings,
                                                        double max_angle, double cutoff) {
  SyntheticAnimation s = tube(handles, poses, seed, rings, max_angle, cutoff, 0.0);
  const int j = static_cast<int>(seed % static_cast<unsigned>(handles));
  for (int p = 0; p < poses; ++p)
    if (p % std::max(1, poses / 2) != 1) set_transform_at(s.truth.transforms, p, j, Eigen::Matrix3d::Identity());
  s.animation.poses = skin(s.animation.rest, s.truth);
  return s;
}

/// A tube of `handles` rigid bones with `rings` rings of 16 vertices.
inline SyntheticAnimation rigid_tube(int handles, int poses, unsigned seed, int rings, double max_angle = 0.6,
                                     double cutoff = 0.0) {
  return tube(handles, poses, seed, rings, max_angle, cutoff, 0.0);
}

/// The pieces side by side along y (3 tube radii apart), each with its own bones: one mesh of several components.
inline Animation side_by_side(const std::vector<SyntheticAnimation>& parts) {
  Animation all;
  const int P = parts[0].animation.num_poses();
  int n = 0, f = 0;
  for (const SyntheticAnimation& s : parts)
    n += s.animation.num_vertices(), f += static_cast<int>(s.animation.faces.rows());
  all.rest.resize(n, 3);
  all.faces.resize(f, 3);
  all.poses.resize(3 * P, n);
  int at = 0, face_at = 0;
  for (size_t k = 0; k < parts.size(); ++k) {
    const Animation& a = parts[k].animation;
    const int m = a.num_vertices(), g = static_cast<int>(a.faces.rows());
    all.rest.middleRows(at, m) = a.rest;
    all.rest.middleRows(at, m).col(1).array() += 3.0 * static_cast<double>(k);
    all.faces.middleRows(face_at, g) = a.faces.array() + at;
    all.poses.middleCols(at, m) = a.poses;
    for (int p = 0; p < P; ++p) all.poses.block(3 * p + 1, at, 1, m).array() += 3.0 * static_cast<double>(k);
    at += m;
    face_at += g;
  }
  return all;
}

/// The pieces side by side along y as side_by_side places them, skinned again by all their bones together from that
/// rest shape (as hyperskin_bench's random exact rigs of several pieces): each piece's bones turn about points up to
/// 3k tube radii away from it, so that its motions are large translations as well as turns. Its rig is `truth`.
inline Animation skinned_together(const std::vector<SyntheticAnimation>& parts, Rig& truth) {
  Animation all = side_by_side(parts);
  const int n = all.num_vertices(), P = all.num_poses();
  int H = 0;
  for (const SyntheticAnimation& s : parts) H += s.truth.num_handles();
  truth.weights = Eigen::MatrixXd::Zero(n, H);
  truth.transforms.resize(12 * P, H);
  int at = 0, handle_at = 0;
  for (const SyntheticAnimation& s : parts) {
    const int m = s.animation.num_vertices(), h = s.truth.num_handles();
    truth.weights.block(at, handle_at, m, h) = s.truth.weights;
    truth.transforms.middleCols(handle_at, h) = s.truth.transforms;
    at += m, handle_at += h;
  }
  all.poses = skin(all.rest, truth);
  return all;
}

/// Four tubes of 3, 2, 2 and 2 bones (9 in all) side by side, 12 rings each, weights cut off below 0.05; piece k
/// has seed first_seed + k. Rigid bones, or with `affine` > 0 affine ones (tube).
inline Animation four_pieces(int poses, unsigned first_seed, double max_angle, double affine = 0.0) {
  std::vector<SyntheticAnimation> parts;
  const int bones[4] = {3, 2, 2, 2};
  for (int k = 0; k < 4; ++k) parts.push_back(tube(bones[k], poses, first_seed + k, 12, max_angle, 0.05, affine));
  return side_by_side(parts);
}

/// The same mesh with a face from each of its `pieces` pieces to the next (pieces of equal vertex counts, in order, as
/// four_pieces makes them): one connected mesh, so that Step 2's start from the pieces (closest_flat.cpp) does not
/// apply.
inline Animation joined(Animation a, int pieces) {
  const int m = a.num_vertices() / pieces, f = static_cast<int>(a.faces.rows());
  a.faces.conservativeResize(f + pieces - 1, 3);
  for (int k = 0; k + 1 < pieces; ++k) a.faces.row(f + k) << k * m, k * m + 1, (k + 1) * m;
  return a;
}

}  // namespace hyperskin::test
