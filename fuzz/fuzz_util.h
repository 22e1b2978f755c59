#pragma once
/// @file fuzz_util.h
/// Shared by the libFuzzer targets: what counts as a finding. hyperskin::Error is the documented way to reject bad
/// input, so it is swallowed; any other exception escapes to libFuzzer (which reports it as a crash), and a broken
/// postcondition aborts with a message. Crashes and sanitizer reports are findings on their own.

#include <hyperskin/types.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string_view>

namespace hyperskin::fuzz {

/// The fuzz input as text.
inline std::string_view as_text(const std::uint8_t* data, std::size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

/// Aborts (a libFuzzer crash) with why when ok is false.
inline void require(bool ok, const char* why) {
  if (!ok) {
    std::fprintf(stderr, "fuzz postcondition failed: %s\n", why);
    std::abort();
  }
}

/// Runs body(); a hyperskin::Error is an accepted outcome, everything else propagates.
template <class Body>
void expect_only_hyperskin_errors(Body&& body) {
  try {
    body();
  } catch (const hyperskin::Error& error) {
    // The message must name something: an empty one would leave the user guessing.
    require(error.what()[0] != '\0', "hyperskin::Error with an empty message");
  }
}

/// What a reader promises of the Animation it returns: N by 3 finite rest positions, 3P by N finite poses (P ≥ 1),
/// faces inside [0, N), one name (and, if any, one time) per pose, mesh ranges that cover the vertices.
inline void check_animation(const hyperskin::Animation& a) {
  const Eigen::Index n = a.rest.rows();
  require(n > 0 && a.rest.cols() == 3 && a.rest.allFinite(), "bad rest positions");
  require(a.poses.cols() == n && a.poses.rows() >= 3 && a.poses.rows() % 3 == 0 && a.poses.allFinite(), "bad poses");
  require(a.faces.size() == 0 || (a.faces.cols() == 3 && a.faces.minCoeff() >= 0 && a.faces.maxCoeff() < n),
          "face index out of range");
  require(static_cast<int>(a.pose_names.size()) == a.num_poses(), "not one name per pose");
  require(a.times.empty() || static_cast<int>(a.times.size()) == a.num_poses(), "not one time per pose");
  require(a.face_texcoords.size() == 0 ||
              (a.face_texcoords.rows() == a.faces.rows() && a.face_texcoords.minCoeff() >= 0 &&
               a.face_texcoords.maxCoeff() < a.texcoords.rows()),
          "texture index out of range");
  require(a.mesh_names.empty() || (a.mesh_offsets.size() == a.mesh_names.size() + 1 && a.mesh_offsets.front() == 0 &&
                                   a.mesh_offsets.back() == n),
          "mesh ranges do not cover the vertices");
}

}  // namespace hyperskin::fuzz
