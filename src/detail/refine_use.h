#pragma once
/// @file refine_use.h
/// refine_rig for one of its two uses. Its last Gauss–Newton steps (RefineOptions::newton_steps) go on longer near
/// an exact fit for a rig that is fit()'s answer than for a rig that is only one of Step 2's starts, whose own
/// iterations and Gauss–Newton steps then go on from it (closest_flat.cpp).

#include <hyperskin/refine.h>

namespace hyperskin::detail {

enum class RefineUse {
  /// The rig is the answer (refine_rig, fit()): within E_RMS kNearExactERms of an exact fit the steps stop only
  /// once three together gain less than 5 % (refine.cpp).
  answer,
  /// The rig is one of Step 2's starts: the steps stop once three together gain less than 20 %, at any error.
  flat_start,
};

/// refine_rig(animation, start, options, progress, clusters) for `use`.
RefineResult refine_rig(const Animation& animation, const Rig& start, const RefineOptions& options,
                        const ProgressCallback& progress, const RigidClusters* clusters, RefineUse use);

}  // namespace hyperskin::detail
