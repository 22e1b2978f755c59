// io/html_report.h: the page's structure (self-contained, escaped) and the data in it, decoded as the viewer decodes
// it, against the animation and the rig. (The page in a real browser: tools/report/test/report_test.mjs.)
#include <gtest/gtest.h>
#include <hyperskin/fit.h>
#include <hyperskin/io/html_report.h>
#include <hyperskin/io/report.h>
#include <hyperskin/metrics.h>
#include <hyperskin/skinning.h>
#include <hyperskin/synthetic.h>

#include <cstring>
#include <nlohmann/json.hpp>

#include "test_util.h"

namespace hyperskin {
namespace {

using nlohmann::json;

/// The JSON in the page's <script type="application/json" id="hyperskin-data"> element.
json page_data(const std::string& page) {
  const std::string open = "<script type=\"application/json\" id=\"hyperskin-data\">";
  const size_t begin = page.find(open);
  EXPECT_NE(begin, std::string::npos);
  const size_t end = page.find("</script>", begin);
  return json::parse(page.substr(begin + open.size(), end - begin - open.size()));
}

/// base64 (RFC 4648) back to values of type T.
template <typename T>
std::vector<T> decode(const std::string& text) {
  std::string bytes;
  unsigned buffer = 0;
  int bits = 0;
  for (const char c : text) {
    const char* at = std::strchr("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/", c);
    if (c == '=' || at == nullptr) break;
    buffer = (buffer << 6) | static_cast<unsigned>(at - "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/");
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      bytes += static_cast<char>((buffer >> bits) & 0xff);
    }
  }
  std::vector<T> values(bytes.size() / sizeof(T));
  std::memcpy(values.data(), bytes.data(), values.size() * sizeof(T));
  return values;
}

SyntheticAnimation tube(double affine = 0.1) {
  SyntheticOptions o;
  o.handles = 3;
  o.poses = 4;
  o.rings = 8;
  o.segments = 6;
  o.affine = affine;
  o.weight_cutoff = 0.1;
  o.noise = 1e-3;  // so that there is an error to show
  return make_synthetic_animation(o);
}

TEST(HtmlReport, ThePageIsSelfContained) {
  if (!io::html_report_available()) GTEST_SKIP() << "built without the viewer (HYPERSKIN_REPORT_VIEWER=OFF)";
  const SyntheticAnimation s = tube();
  const std::string page = io::html_report(s.animation, s.truth);
  EXPECT_EQ(page.rfind("<!doctype html>", 0), 0u);
  // Nothing for the browser to fetch: no external scripts, style sheets, images or imports.
  for (const char* needle : {"<script src", "<link", "@import", "<img", "<iframe"})
    EXPECT_EQ(page.find(needle), std::string::npos) << needle;
  // Every placeholder filled.
  for (const char* placeholder : {"@TITLE@", "@DATA@", "@SCRIPT@"})
    EXPECT_EQ(page.find(placeholder), std::string::npos) << placeholder;
  EXPECT_NE(page.find("three.js"), std::string::npos) << "three.js's licence notice is kept";
}

TEST(HtmlReport, TheDataDecodesToTheAnimationAndTheRig) {
  if (!io::html_report_available()) GTEST_SKIP() << "built without the viewer";
  const SyntheticAnimation s = tube();
  const Animation& a = s.animation;
  const Rig& rig = s.truth;
  const int n = a.num_vertices(), P = a.num_poses(), H = rig.num_handles();
  const json data = page_data(io::html_report(a, rig));
  EXPECT_EQ(data["vertices"], n);
  EXPECT_EQ(data["poses"], P);
  EXPECT_EQ(data["handles"], H);
  EXPECT_FALSE(data["rigid"].get<bool>());
  const double d = bounding_box_diagonal(a.rest);
  EXPECT_DOUBLE_EQ(data["diagonal"].get<double>(), d);

  // The input, within half a quantisation step.
  const auto input = decode<uint16_t>(data["input"]);
  ASSERT_EQ(input.size(), static_cast<size_t>(3 * n * P));
  double worst_input = 0;
  for (int p = 0; p < P; ++p)
    for (int i = 0; i < n; ++i)
      for (int c = 0; c < 3; ++c) {
        const double step = data["input_step"][c], low = data["input_min"][c];
        const double value = low + input[(static_cast<size_t>(p) * n + i) * 3 + c] * step;
        worst_input = std::max(worst_input, std::abs(value - a.poses(3 * p + c, i)) / std::max(step, 1e-300));
      }
  EXPECT_LE(worst_input, 0.5 + 1e-6);

  // The page's skinning of its rest, weights and transforms: the rig's reconstruction to float precision.
  const auto rest = decode<float>(data["rest"]);
  const auto index = decode<uint16_t>(data["weight_index"]);
  const auto weight = decode<float>(data["weight_value"]);
  const auto transforms = decode<float>(data["transforms"]);
  const int M = data["influences"];
  ASSERT_EQ(rest.size(), static_cast<size_t>(3 * n));
  ASSERT_EQ(index.size(), static_cast<size_t>(M * n));
  ASSERT_EQ(transforms.size(), static_cast<size_t>(12 * H * P));
  EXPECT_LE(M, 2) << "only the non-zero weights are stored (the tube's have at most 2 per vertex)";
  double worst = 0;
  for (int p = 0; p < P; ++p)
    for (int i = 0; i < n; ++i) {
      Eigen::Vector3d v = Eigen::Vector3d::Zero(), expected = Eigen::Vector3d::Zero();
      for (int k = 0; k < M; ++k) {
        const float w = weight[M * i + k];
        const float* t = &transforms[(static_cast<size_t>(p) * H + index[M * i + k]) * 12];
        for (int r = 0; r < 3; ++r)
          v[r] += w * (t[4 * r] * rest[3 * i] + t[4 * r + 1] * rest[3 * i + 1] + t[4 * r + 2] * rest[3 * i + 2] +
                       t[4 * r + 3]);
      }
      const Eigen::Vector4d x(a.rest(i, 0), a.rest(i, 1), a.rest(i, 2), 1.0);
      for (int j = 0; j < H; ++j) expected += rig.weights(i, j) * rig.transform(p, j) * x;
      worst = std::max(worst, (v - expected).norm() / d);
    }
  EXPECT_LT(worst, 1e-6);

  // The errors: each vertex's distance in each pose, quantised up to the largest; the per-pose E_RMS as metrics.h.
  const Metrics m = compare_to_rig(a.rest, a.poses, rig);
  const auto errors = decode<uint16_t>(data["errors"]);
  ASSERT_EQ(errors.size(), static_cast<size_t>(n * P));
  const double step = data["error_step"];
  EXPECT_NEAR(data["error_max"].get<double>(), m.max_distance * d, 1e-12 * d);
  const Eigen::MatrixXd reconstructed = skin(a.rest, rig);
  for (int p = 0; p < P; ++p)
    for (int i = 0; i < n; ++i) {
      const double e = (a.poses.block<3, 1>(3 * p, i) - reconstructed.block<3, 1>(3 * p, i)).norm();
      ASSERT_NEAR(errors[static_cast<size_t>(p) * n + i] * step, e, 0.5 * step + 1e-15);
    }
  ASSERT_EQ(data["pose_e_rms"].size(), static_cast<size_t>(P));
  for (int p = 0; p < P; ++p) EXPECT_NEAR(data["pose_e_rms"][p].get<double>(), m.pose_e_rms[p], 1e-9 * m.pose_e_rms[p]);
  EXPECT_GT(data["error_scale"].get<double>(), 0);
  EXPECT_LE(data["error_scale"].get<double>(), data["error_max"].get<double>());
}

TEST(HtmlReport, ARigidRigIsDrawnWithJoints) {
  if (!io::html_report_available()) GTEST_SKIP() << "built without the viewer";
  const SyntheticAnimation s = tube(/*affine=*/0.0);
  EXPECT_TRUE(page_data(io::html_report(s.animation, s.truth))["rigid"].get<bool>());
}

TEST(HtmlReport, NamesAndTitlesCannotBreakOutOfThePage) {
  if (!io::html_report_available()) GTEST_SKIP() << "built without the viewer";
  SyntheticAnimation s = tube();
  const std::string evil = "</script><script>alert(1)</script><!--";
  s.animation.pose_names[0] = evil;
  io::HtmlReportInfo info;
  info.title = "<b>horse & \"cow\"</b>";
  info.warnings = {evil};
  const std::string page = io::html_report(s.animation, s.truth, info);
  EXPECT_EQ(page.find("alert(1)</script>"), std::string::npos);
  EXPECT_NE(page.find("&lt;b&gt;horse &amp; &quot;cow&quot;&lt;/b&gt;"), std::string::npos);
  const json data = page_data(page);  // the first </script> is still the data's own end
  EXPECT_EQ(data["pose_names"][0], evil);
  EXPECT_EQ(data["warnings"][0], evil);
}

TEST(HtmlReport, TheFitsReportAddsItsDetails) {
  if (!io::html_report_available()) GTEST_SKIP() << "built without the viewer";
  const SyntheticAnimation s = tube();
  FitOptions options;
  options.handles = 3;
  const FitResult result = fit(s.animation, options);
  io::RunInfo run;
  run.command_line = "hyperskin fit poses -H 3 -o rig";
  io::HtmlReportInfo info;
  info.fit_report_json = io::fit_report_json(s.animation, options, result, run);
  const json data = page_data(io::html_report(s.animation, result.rig, info));
  EXPECT_EQ(data["flat_history"].size(), result.flat_history.size());
  EXPECT_EQ(data["refine_history"].size(), result.refine_history.size());
  bool command = false, seconds = false;
  for (const json& row : data["summary"]) {
    command |= row[0] == "command line" && row[1] == run.command_line;
    seconds |= row[0] == "seconds" && row[1].get<std::string>().find("closest_flat") != std::string::npos;
  }
  EXPECT_TRUE(command);
  EXPECT_TRUE(seconds);
}

TEST(HtmlReport, BadArgumentsAreErrors) {
  if (!io::html_report_available()) GTEST_SKIP() << "built without the viewer";
  const SyntheticAnimation s = tube();
  Rig fewer = s.truth;
  fewer.weights.conservativeResize(fewer.weights.rows() - 1, Eigen::NoChange);
  test::expect_error([&] { io::html_report(s.animation, fewer); }, ErrorCode::InvalidInput, {"vertices"});
  io::HtmlReportInfo info;
  info.fit_report_json = "{ not json";
  test::expect_error([&] { io::html_report(s.animation, s.truth, info); }, ErrorCode::InvalidInput,
                     {"fit_report_json", "not JSON"});
}

TEST(HtmlReport, AReportJsonThatIsNotJsonIsNamed) {
  test::TempDir dir;
  test::write_file(dir.file("report.json"), "[1, 2");
  test::expect_error([&] { io::read_fit_report_json(dir.file("report.json")); }, ErrorCode::InvalidInput,
                     {"report.json", "not JSON"});
  test::write_file(dir.file("report.json"), "[1, 2]");
  test::expect_error([&] { io::read_fit_report_json(dir.file("report.json")); }, ErrorCode::InvalidInput,
                     {"not a JSON object"});
}

}  // namespace
}  // namespace hyperskin
