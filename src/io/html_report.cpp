// The HTML report: the page template and the viewer's script (detail/report_viewer.h) with one fit's data as JSON.
// The data's layout is what tools/report/src/viewer.js reads; the two change together.
#include <hyperskin/io/html_report.h>
#include <hyperskin/metrics.h>
#include <hyperskin/skinning.h>
#include <hyperskin/version.h>

#include <Eigen/LU>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <nlohmann/json.hpp>
#include <vector>

#include "detail/report_viewer.h"
#include "detail/text_file.h"

namespace hyperskin::io {
namespace {

using nlohmann::json;

/// Standard base64 (RFC 4648, with padding) of raw bytes: what the page's atob() reads.
std::string base64(const void* data, size_t size) {
  static constexpr char kAlphabet[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  const auto* bytes = static_cast<const unsigned char*>(data);
  std::string out;
  out.reserve((size + 2) / 3 * 4);
  for (size_t k = 0; k < size; k += 3) {
    const unsigned a = bytes[k], b = k + 1 < size ? bytes[k + 1] : 0, c = k + 2 < size ? bytes[k + 2] : 0;
    const unsigned triple = (a << 16) | (b << 8) | c;
    out += kAlphabet[(triple >> 18) & 63];
    out += kAlphabet[(triple >> 12) & 63];
    out += k + 1 < size ? kAlphabet[(triple >> 6) & 63] : '=';
    out += k + 2 < size ? kAlphabet[triple & 63] : '=';
  }
  return out;
}
template <typename T>
std::string base64(const std::vector<T>& values) {
  return base64(values.data(), values.size() * sizeof(T));
}

/// 16-bit quantisation of a value in [0, step · 65535] (step 0: everything is 0).
uint16_t quantise(double value, double step) {
  if (!(step > 0)) return 0;
  return static_cast<uint16_t>(std::clamp(std::lround(value / step), 0L, 65535L));
}

std::string html_escape(const std::string& text) {
  std::string out;
  for (const char c : text) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&#39;"; break;
      default: out += c;
    }
  }
  return out;
}

/// JSON that can sit inside a <script> element: every '<' (only ever inside strings) written as \u003c, so that no
/// "</script" or "<!--" can end or change the element.
std::string script_safe_json(const json& value) {
  const std::string text = value.dump(-1, ' ', false, json::error_handler_t::replace);
  std::string out;
  out.reserve(text.size());
  for (const char c : text) {
    if (c == '<') out += "\\u003c";
    else out += c;
  }
  return out;
}

/// The template with each "@NAME@" replaced, in one pass (so that a value holding a placeholder is left as it is).
std::string fill(const std::string& page, const std::vector<std::pair<std::string, const std::string*>>& values) {
  std::string out;
  size_t at = 0;
  while (at < page.size()) {
    size_t next = std::string::npos;
    const std::string* value = nullptr;
    size_t length = 0;
    for (const auto& [name, v] : values) {
      const size_t found = page.find("@" + name + "@", at);
      if (found < next) next = found, value = v, length = name.size() + 2;
    }
    if (next == std::string::npos) {
      out.append(page, at);
      break;
    }
    out.append(page, at, next - at);
    out += *value;
    at = next + length;
  }
  return out;
}

std::string format(const char* pattern, double value) {
  char text[64];
  std::snprintf(text, sizeof text, pattern, value);
  return text;
}

/// A value of report.json at a path of keys, or null.
const json& at_path(const json& root, std::initializer_list<const char*> keys) {
  static const json null;
  const json* node = &root;
  for (const char* key : keys) {
    if (!node->is_object() || !node->contains(key)) return null;
    node = &(*node)[key];
  }
  return *node;
}

std::vector<double> numbers(const json& value) {
  std::vector<double> out;
  if (value.is_array())
    for (const json& v : value)
      if (v.is_number()) out.push_back(v.get<double>());
  return out;
}

/// Whether every transform is a rotation and a translation (to 1e-6): then the page draws the handles as joints.
bool is_rigid(const Rig& rig) {
  for (int p = 0; p < rig.num_poses(); ++p)
    for (int j = 0; j < rig.num_handles(); ++j) {
      const Eigen::Matrix3d A = rig.transform(p, j).leftCols<3>();
      if ((A.transpose() * A - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-6 || A.determinant() < 0)
        return false;
    }
  return true;
}

}  // namespace

std::string html_report(const Animation& animation, const Rig& rig, const HtmlReportInfo& info) {
  const int n = animation.num_vertices(), P = animation.num_poses(), H = rig.num_handles();
  if (rig.num_vertices() != n || rig.num_poses() != P || rig.transforms.cols() != H)
    throw Error(ErrorCode::InvalidInput, "html_report: the rig has " + std::to_string(rig.num_vertices()) +
                                             " vertices and " + std::to_string(rig.num_poses()) +
                                             " poses, the animation " + std::to_string(n) + " and " +
                                             std::to_string(P));
  if (n == 0 || P == 0) throw Error(ErrorCode::InvalidInput, "html_report: the animation is empty");
  if (H > 65535) throw Error(ErrorCode::InvalidInput, "html_report: more than 65535 handles");
  json fit = json::object();
  if (!info.fit_report_json.empty()) {
    try {
      fit = json::parse(info.fit_report_json);
    } catch (const json::exception& e) {
      throw Error(ErrorCode::InvalidInput, std::string("fit_report_json: not JSON (") + e.what() + ")");
    }
  }

  const Eigen::MatrixXd& rest = rig.rest_or(animation.rest);
  const Eigen::MatrixXd reconstructed = skin(rest, rig);  // 3P by N
  const Metrics metrics = compare_animations(animation.rest, animation.poses, reconstructed);
  const double diagonal = metrics.diagonal;

  json data;
  data["vertices"] = n;
  data["poses"] = P;
  data["handles"] = H;
  data["diagonal"] = diagonal;
  const bool rigid = is_rigid(rig);
  data["rigid"] = rigid;

  // The input, quantised over its bounding box (all poses).
  Eigen::Vector3d low = animation.poses.col(0).head<3>(), high = low;
  for (int p = 0; p < P; ++p) {
    low = low.cwiseMin(animation.poses.middleRows(3 * p, 3).rowwise().minCoeff());
    high = high.cwiseMax(animation.poses.middleRows(3 * p, 3).rowwise().maxCoeff());
  }
  const Eigen::Vector3d step = (high - low) / 65535.0;
  std::vector<uint16_t> input(static_cast<size_t>(3) * n * P);
  for (int p = 0; p < P; ++p)
    for (int i = 0; i < n; ++i)
      for (int c = 0; c < 3; ++c)
        input[(static_cast<size_t>(p) * n + i) * 3 + c] = quantise(animation.poses(3 * p + c, i) - low[c], step[c]);
  data["input"] = base64(input);
  data["input_min"] = {low[0], low[1], low[2]};
  data["input_step"] = {step[0], step[1], step[2]};
  data["input_max"] = {high[0], high[1], high[2]};

  std::vector<float> rest32(static_cast<size_t>(3) * n);
  for (int i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) rest32[3 * i + c] = static_cast<float>(rest(i, c));
  data["rest"] = base64(rest32);
  std::vector<uint32_t> faces(static_cast<size_t>(3) * animation.faces.rows());
  for (Eigen::Index f = 0; f < animation.faces.rows(); ++f)
    for (int c = 0; c < 3; ++c) faces[3 * f + c] = static_cast<uint32_t>(animation.faces(f, c));
  data["faces"] = base64(faces);

  // The weights: each vertex's non-zero ones, in M slots (M = the most any vertex has).
  int M = 1;
  for (int i = 0; i < n; ++i) M = std::max(M, static_cast<int>((rig.weights.row(i).array() > 0).count()));
  std::vector<uint16_t> weight_index(static_cast<size_t>(M) * n, 0);
  std::vector<float> weight_value(static_cast<size_t>(M) * n, 0.0f);
  for (int i = 0; i < n; ++i) {
    int k = 0;
    for (int j = 0; j < H; ++j)
      if (rig.weights(i, j) > 0) {
        weight_index[static_cast<size_t>(M) * i + k] = static_cast<uint16_t>(j);
        weight_value[static_cast<size_t>(M) * i + k] = static_cast<float>(rig.weights(i, j));
        ++k;
      }
  }
  data["influences"] = M;
  data["weight_index"] = base64(weight_index);
  data["weight_value"] = base64(weight_value);

  std::vector<float> transforms(static_cast<size_t>(12) * H * P);
  for (int p = 0; p < P; ++p)
    for (int j = 0; j < H; ++j)
      for (int r = 0; r < 12; ++r)
        transforms[(static_cast<size_t>(p) * H + j) * 12 + r] = static_cast<float>(rig.transforms(12 * p + r, j));
  data["transforms"] = base64(transforms);

  // The handles' weighted centroids at rest (where the page draws them, carried by their transforms).
  std::vector<float> centres(static_cast<size_t>(3) * H);
  const Eigen::RowVector3d mean = rest.colwise().mean();
  for (int j = 0; j < H; ++j) {
    const double total = rig.weights.col(j).sum();
    const Eigen::RowVector3d c = total > 0 ? Eigen::RowVector3d(rig.weights.col(j).transpose() * rest / total) : mean;
    for (int k = 0; k < 3; ++k) centres[3 * j + k] = static_cast<float>(c[k]);
  }
  data["centres"] = base64(centres);

  // The error of each vertex in each pose (input units), quantised up to the largest; the colour scale ends at the
  // 99th percentile, so that a few bad vertices do not leave the rest of the mesh in one colour.
  std::vector<double> errors(static_cast<size_t>(n) * P);
  for (int p = 0; p < P; ++p)
    for (int i = 0; i < n; ++i)
      errors[static_cast<size_t>(p) * n + i] =
          (animation.poses.block<3, 1>(3 * p, i) - reconstructed.block<3, 1>(3 * p, i)).norm();
  const double error_max = *std::max_element(errors.begin(), errors.end());
  std::vector<double> sorted = errors;
  const size_t rank = std::min(sorted.size() - 1, static_cast<size_t>(0.99 * static_cast<double>(sorted.size())));
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(rank), sorted.end());
  const double error_scale = sorted[rank] > 0 ? sorted[rank] : error_max;
  std::vector<uint16_t> errors_q(errors.size());
  for (size_t k = 0; k < errors.size(); ++k) errors_q[k] = quantise(errors[k], error_max / 65535.0);
  data["errors"] = base64(errors_q);
  data["error_step"] = error_max / 65535.0;
  data["error_max"] = error_max;
  data["error_scale"] = error_scale;
  std::vector<float> vertex_rms(n);
  for (int i = 0; i < n; ++i) vertex_rms[i] = static_cast<float>(metrics.vertex_rms[i] * diagonal);
  data["vertex_rms"] = base64(vertex_rms);
  data["pose_e_rms"] = metrics.pose_e_rms;
  data["pose_names"] = animation.pose_names;
  data["frames_per_second"] = animation.frames_per_second;
  data["flat_history"] = numbers(at_path(fit, {"closest_flat", "e_rms_history"}));
  data["refine_history"] = numbers(at_path(fit, {"refine", "objective_history"}));

  // The summary, as rows of (what, value).
  json summary = json::array();
  auto row = [&](const std::string& what, const std::string& value) { summary.push_back({what, value}); };
  const WeightStats ws = weight_stats(rig.weights);
  const VertexErrorStats vs = vertex_error_stats(metrics.vertex_rms);
  row("vertices (N)", std::to_string(n));
  row("faces", std::to_string(animation.faces.rows()));
  row("poses (P)", std::to_string(P));
  row("handles (H)", std::to_string(H));
  const json& max_influences = at_path(fit, {"parameters", "refine", "max_influences"});
  row("influences per vertex (K)", std::to_string(ws.max_nonzeros) + " at most, " + format("%.2f", ws.mean_nonzeros) +
                                       " on average" +
                                       (max_influences.is_number_integer() && max_influences.get<int64_t>() > 0
                                            ? " (limit " + std::to_string(max_influences.get<int64_t>()) + ")"
                                            : ""));
  row("transforms", rigid ? "rigid (rotations and translations)" : "affine");
  row("E_RMS", format("%.5g", metrics.e_rms));
  row("KG error", format("%.4g %%", metrics.kg_error));
  row("largest error", format("%.4g", metrics.max_distance * diagonal) + " (" +
                           format("%.3g %% of the diagonal", 100 * metrics.max_distance) + ")");
  row("RMS error", format("%.4g", metrics.rms_distance * diagonal) + " (" +
                       format("%.3g %% of the diagonal", 100 * metrics.rms_distance) + ")");
  row("per-vertex RMS error", "median " + format("%.3g", vs.median * diagonal) + ", 90% " +
                                  format("%.3g", vs.p90 * diagonal) + ", 99% " + format("%.3g", vs.p99 * diagonal) +
                                  ", max " + format("%.3g", vs.max * diagonal));
  row("rest diagonal", format("%.5g", diagonal));
  row("bits per vertex per frame", format("%.4g", bits_per_vertex_frame(n, P, H)));
  const json& seconds = at_path(fit, {"seconds"});
  if (seconds.is_object()) {
    std::string text;
    for (const char* step_name : {"read", "vertex_transforms", "closest_flat", "simplex", "refine", "write", "total"})
      if (seconds.contains(step_name) && seconds[step_name].is_number())
        text += std::string(text.empty() ? "" : ", ") + step_name + " " + format("%.3g", seconds[step_name].get<double>());
    row("seconds", text);
  }
  const json& threads = at_path(fit, {"threads_used"});
  if (threads.is_number_integer()) row("threads", std::to_string(threads.get<int64_t>()));
  const json& preset = at_path(fit, {"parameters", "preset"});
  if (preset.is_string()) row("preset", preset.get<std::string>());
  const json& command = at_path(fit, {"command_line"});
  if (command.is_string()) row("command line", command.get<std::string>());
  const json& version = at_path(fit, {"hyperskin_version"});
  row("made by", "hyperskin " + (version.is_string() ? version.get<std::string>() : std::string(HYPERSKIN_VERSION)));
  data["summary"] = summary;

  std::vector<std::string> warnings = info.warnings;
  const json& fit_warnings = at_path(fit, {"warnings"});
  if (fit_warnings.is_array())
    for (const json& w : fit_warnings)
      if (w.is_string()) warnings.push_back(w.get<std::string>());
  data["warnings"] = warnings;

  const std::string title = html_escape(info.title.empty() ? "hyperskin report" : info.title);
  const std::string data_text = script_safe_json(data);
  const std::string script = detail::report_viewer_script();
  return fill(detail::report_page_template(), {{"TITLE", &title}, {"DATA", &data_text}, {"SCRIPT", &script}});
}

bool html_report_available() { return detail::report_viewer_built(); }

void write_html_report(const std::string& path, const Animation& animation, const Rig& rig,
                       const HtmlReportInfo& info) {
  detail::write_whole_file(path, html_report(animation, rig, info));
}

}  // namespace hyperskin::io
