#include "scene_frames.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <unordered_map>

#include "text_file.h"

namespace hyperskin::io::detail {
namespace {

/// Parses a whole token as a finite number.
bool parse_value(std::string_view token, double& value) {
  token = strip_plus(token);
  const auto [end, ec] = std::from_chars(token.data(), token.data() + token.size(), value);
  return ec == std::errc() && end == token.data() + token.size() && std::isfinite(value);
}

}  // namespace

FrameSelection select_frames(std::vector<double> keys, const SceneOptions& options, const std::string& file) {
  std::sort(keys.begin(), keys.end());
  // Keys closer than a microsecond are one keyframe (exporters write float times, which do not all round alike).
  std::vector<double> unique;
  for (double k : keys)
    if (unique.empty() || k - unique.back() > 1e-6) unique.push_back(k);
  if (unique.empty()) throw Error(ErrorCode::InvalidInput, file + ": the animation has no keyframes");
  // The keyframes' own rate, when they are evenly spaced.
  double own_rate = 0;
  if (unique.size() >= 2) {
    const double step = (unique.back() - unique.front()) / static_cast<double>(unique.size() - 1);
    bool even = step > 0;
    for (size_t k = 1; k < unique.size() && even; ++k)
      even = std::abs(unique[k] - unique[k - 1] - step) <= 1e-4 * step;
    if (even) own_rate = 1.0 / step;
    // Keyframe times are stored as floats: snap a rate within 1e-5 of a whole one (24, 30, 60) or of an NTSC one
    // (24000/1001, 30000/1001) to it.
    for (const double nice : {std::round(own_rate), std::round(own_rate * 1.001) / 1.001})
      if (nice > 0 && std::abs(own_rate - nice) <= 1e-5 * nice) {
        own_rate = nice;
        break;
      }
  }
  if (!(options.frames_per_second >= 0) || !std::isfinite(options.frames_per_second))
    throw Error::about_options("{fps} must be a positive number (got " + std::to_string(options.frames_per_second) +
                               ")");
  FrameSelection out;
  const double rate = options.frames_per_second > 0 ? options.frames_per_second : own_rate;
  out.frames_per_second = rate;
  if (!options.frames.empty()) {
    // "A:B" or "A:B:STEP", frame numbers.
    std::vector<std::string_view> parts;
    std::string_view text = options.frames;
    for (size_t at; (at = text.find(':')) != std::string_view::npos; text.remove_prefix(at + 1))
      parts.push_back(text.substr(0, at));
    parts.push_back(text);
    double first = 0, last = 0, step = 1;
    if ((parts.size() != 2 && parts.size() != 3) || !parse_value(parts[0], first) || !parse_value(parts[1], last) ||
        (parts.size() == 3 && !parse_value(parts[2], step)) || !(step > 0) || last < first)
      throw Error::about_options("{frames} '" + options.frames +
                                 "' is not A:B or A:B:STEP with A <= B and STEP > 0 (frame numbers)");
    if (rate <= 0)
      throw Error::about_options("{frames} needs a frame rate: the keyframes of " + file +
                                 " are not evenly spaced, so give {fps}");
    if ((last - first) / step > 1e7) throw Error::about_options("{frames} '" + options.frames + "' has too many frames");
    for (double f = first; f <= last + 1e-9 * std::max(1.0, std::abs(last)); f = first + step * out.times.size())
      out.times.push_back(f / rate);
    if (out.times.back() < unique.front() - 1e-6 || out.times.front() > unique.back() + 1e-6)
      throw Error::about_options("{frames} '" + options.frames + "' lies outside the animation, which has frames " +
                                 std::to_string(unique.front() * rate) + " to " + std::to_string(unique.back() * rate));
  } else if (options.frames_per_second > 0) {
    const double span = unique.back() - unique.front();
    const long long count = static_cast<long long>(std::floor(span * rate + 1e-6)) + 1;
    if (count > 10000000) throw Error::about_options("{fps} gives too many frames");
    for (long long k = 0; k < count; ++k) out.times.push_back(unique.front() + k / rate);
  } else {
    out.times = unique;
  }
  for (size_t k = 0; k < out.times.size(); ++k) {
    char name[32];
    if (out.frames_per_second > 0)
      std::snprintf(name, sizeof name, "%04lld", std::llround(out.times[k] * out.frames_per_second));
    else
      std::snprintf(name, sizeof name, "sample_%04zu", k + 1);
    out.names.emplace_back(name);
  }
  // Two samples with the same frame number (a rate that rounds them together) would write the same pose file.
  for (size_t k = 1; k < out.names.size(); ++k)
    if (out.names[k] == out.names[k - 1]) {
      for (size_t j = 0; j < out.names.size(); ++j) {
        char name[32];
        std::snprintf(name, sizeof name, "sample_%04zu", j + 1);
        out.names[j] = name;
      }
      break;
    }
  return out;
}

int choose_take(const std::vector<std::string>& names, const std::string& take, const std::string& file) {
  auto listing = [&] {
    std::string s;
    for (size_t k = 0; k < names.size(); ++k)
      s += (k ? ", " : "") + std::to_string(k) + " '" + (names[k].empty() ? "(unnamed)" : names[k]) + "'";
    return s;
  };
  if (names.empty())
    throw Error(ErrorCode::InvalidInput,
                file + ": no animation in the file (hyperskin fits animations; a single mesh has nothing to fit)");
  if (take.empty()) {
    if (names.size() == 1) return 0;
    throw Error::about_options(file + ": " + std::to_string(names.size()) + " animations; choose one with {take}: " +
                               listing());
  }
  for (size_t k = 0; k < names.size(); ++k)
    if (names[k] == take) return static_cast<int>(k);
  int index = -1;
  const auto [end, ec] = std::from_chars(take.data(), take.data() + take.size(), index);
  if (ec == std::errc() && end == take.data() + take.size() && index >= 0 && index < static_cast<int>(names.size()))
    return index;
  throw Error::about_options("{take} '" + take + "': no such animation in " + file + ", which has " + listing());
}

bool is_wanted(const std::vector<std::string>& wanted, const std::string& name) {
  return wanted.empty() || std::find(wanted.begin(), wanted.end(), name) != wanted.end();
}

namespace {

/// The welded mesh: unique vertices (first occurrences, in order) and each original vertex's new index.
struct Welded {
  std::vector<int> unique;  // original index of each welded vertex
  std::vector<int> map;     // welded index of each original vertex
};

Welded weld(const EvaluatedMesh& m) {
  const Eigen::Index n = m.rest.rows(), rows = m.poses.rows();
  Welded w;
  w.map.resize(static_cast<size_t>(n));
  // Hash every vertex's whole trajectory; equal hashes are compared exactly.
  auto same = [&](Eigen::Index a, Eigen::Index b) {
    return m.rest.row(a) == m.rest.row(b) && (rows == 0 || m.poses.col(a) == m.poses.col(b));
  };
  std::unordered_map<std::uint64_t, std::vector<int>> buckets;
  for (Eigen::Index i = 0; i < n; ++i) {
    std::uint64_t h = 1469598103934665603ull;
    auto mix = [&](double v) {
      if (v == 0) v = 0;  // -0 and 0 are the same point
      std::uint64_t bits;
      std::memcpy(&bits, &v, 8);
      h = (h ^ bits) * 1099511628211ull;
    };
    for (int c = 0; c < 3; ++c) mix(m.rest(i, c));
    for (Eigen::Index r = 0; r < rows; ++r) mix(m.poses(r, i));
    std::vector<int>& bucket = buckets[h];
    int found = -1;
    for (int u : bucket)
      if (same(w.unique[u], i)) {
        found = u;
        break;
      }
    if (found < 0) {
      found = static_cast<int>(w.unique.size());
      w.unique.push_back(static_cast<int>(i));
      bucket.push_back(found);
    }
    w.map[static_cast<size_t>(i)] = found;
  }
  return w;
}

}  // namespace

Animation merge_meshes(std::vector<EvaluatedMesh>& meshes, const FrameSelection& frames, const std::string& file) {
  const int P = static_cast<int>(frames.times.size());
  for (const EvaluatedMesh& m : meshes)
    if (!m.rest.allFinite() || !m.poses.allFinite())
      throw Error(ErrorCode::InvalidInput, file + ": non-finite vertex positions (mesh '" + m.name + "')");
  std::vector<Welded> welded;
  Eigen::Index n = 0, f = 0, t = 0;
  bool uv = !meshes.empty();
  for (const EvaluatedMesh& m : meshes) {
    welded.push_back(weld(m));
    n += static_cast<Eigen::Index>(welded.back().unique.size());
    f += m.faces.rows();
    t += m.texcoords.rows();
    uv = uv && m.texcoords.rows() == m.rest.rows() && m.rest.rows() > 0;
  }
  if (n == 0) throw Error(ErrorCode::InvalidInput, file + ": no mesh vertices to read");
  if (n > (1 << 30) || f > (1 << 30)) throw Error(ErrorCode::InvalidInput, file + ": too many vertices or faces");
  Animation a;
  a.rest.resize(n, 3);
  a.poses.resize(3 * P, n);
  std::vector<int> corners, uv_corners;
  if (uv) a.texcoords.resize(t, 2);
  Eigen::Index at = 0, uv_at = 0;
  for (size_t k = 0; k < meshes.size(); ++k) {
    EvaluatedMesh& m = meshes[k];
    const Welded& w = welded[k];
    a.mesh_names.push_back(m.name);
    a.mesh_offsets.push_back(static_cast<int>(at));
    for (size_t u = 0; u < w.unique.size(); ++u) {
      a.rest.row(at + static_cast<Eigen::Index>(u)) = m.rest.row(w.unique[u]);
      a.poses.col(at + static_cast<Eigen::Index>(u)) = m.poses.col(w.unique[u]);
    }
    for (Eigen::Index face = 0; face < m.faces.rows(); ++face) {
      const int x = w.map[m.faces(face, 0)], y = w.map[m.faces(face, 1)], z = w.map[m.faces(face, 2)];
      if (x == y || y == z || x == z) continue;  // collapsed by welding
      corners.insert(corners.end(), {x + static_cast<int>(at), y + static_cast<int>(at), z + static_cast<int>(at)});
      if (uv)
        for (int c = 0; c < 3; ++c) uv_corners.push_back(m.faces(face, c) + static_cast<int>(uv_at));
    }
    if (uv) a.texcoords.middleRows(uv_at, m.texcoords.rows()) = m.texcoords;
    at += static_cast<Eigen::Index>(w.unique.size());
    uv_at += m.texcoords.rows();
    m = EvaluatedMesh{};  // free as we go
  }
  a.mesh_offsets.push_back(static_cast<int>(at));
  a.faces = Eigen::Map<const Eigen::Matrix<int, -1, 3, Eigen::RowMajor>>(
      corners.data(), static_cast<Eigen::Index>(corners.size() / 3), 3);
  if (uv)
    a.face_texcoords = Eigen::Map<const Eigen::Matrix<int, -1, 3, Eigen::RowMajor>>(
        uv_corners.data(), static_cast<Eigen::Index>(uv_corners.size() / 3), 3);
  a.times = frames.times;
  a.frames_per_second = frames.frames_per_second;
  a.pose_names = frames.names;
  return a;
}

}  // namespace hyperskin::io::detail
