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

}  // namespace hyperskin::fuzz
