#pragma once
/// @file synthetic.h
/// Synthetic mesh animations with a known rig, generated in code: for tests, benchmarks and the built-in example.
/// A tube along x is bent and twisted by H bones spaced along its axis with smooth random weights.

#include <hyperskin/types.h>

namespace hyperskin {

struct SyntheticOptions {
  int handles = 4;         ///< H bones along the tube. Range [1, 64].
  int poses = 12;          ///< P. Range [1, 10000].
  int rings = 48;          ///< vertex rings along the tube (N = rings · segments). Range [2, inf).
  int segments = 24;       ///< vertices around each ring. Range [3, inf).
  double max_angle = 0.6;  ///< largest bone rotation, radians
  double affine = 0.1;     ///< size of the random non-rigid (scale/shear) part of each transform; 0 = rigid
  /// Sparse weights: every bone's falloff minus this, clipped at 0 (0.1 gives at most 2 influences per vertex and
  /// vertices that move with one bone alone). 0 = dense weights (every bone influences every vertex).
  double weight_cutoff = 0.0;
  double noise = 0.0;  ///< Gaussian noise added to the deformed positions (non-LBS motion), in tube lengths
  unsigned seed = 1;
};

struct SyntheticAnimation {
  Animation animation;  ///< the tube's rest pose, faces and P deformed poses (names "0001", "0002", ...)
  Rig truth;            ///< the rig that made it (exact when noise = 0)
};

SyntheticAnimation make_synthetic_animation(const SyntheticOptions& options = {});

}  // namespace hyperskin
