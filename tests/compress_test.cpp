// io/compress.h: the budget is never exceeded and the target error is met, on synthetic animations; the file decodes
// to the error reported; too small a budget is an error; the sweep and fit_to_error.
#include <gtest/gtest.h>
#include <hyperskin/io/compress.h>
#include <hyperskin/metrics.h>
#include <hyperskin/synthetic.h>

#include "test_util.h"

namespace hyperskin {
namespace {

Animation tube(double noise = 1e-4) {
  SyntheticOptions o;
  o.handles = 3;
  o.poses = 8;
  o.rings = 16;
  o.segments = 8;
  o.noise = noise;
  return make_synthetic_animation(o).animation;
}

TEST(Compress, TheBudgetIsNeverExceededAndTheFileDecodesToTheReportedError) {
  const Animation a = tube();
  const int n = a.num_vertices(), P = a.num_poses();
  double previous = std::numeric_limits<double>::infinity();
  for (const double bpvf : {4.0, 8.0, 16.0}) {
    io::CompressOptions o;
    o.bpvf = bpvf;
    const io::CompressResult r = io::compress_animation(a, o);
    EXPECT_LE(8.0 * r.bytes.size() / (double(n) * P), bpvf) << bpvf;
    EXPECT_DOUBLE_EQ(r.chosen.bpvf, 8.0 * r.bytes.size() / (double(n) * P));
    const io::HskFile f = io::parse_hsk(r.bytes, "tube.hsk");
    const Metrics m = compare_to_rig(a.rest, a.poses, f.rig());
    EXPECT_DOUBLE_EQ(m.e_rms, r.metrics.e_rms);
    EXPECT_FLOAT_EQ(f.e_rms, static_cast<float>(m.e_rms));
    EXPECT_LE(r.metrics.e_rms, previous * 1.001) << "a larger budget should not be less accurate";
    previous = r.metrics.e_rms;
    EXPECT_FALSE(r.trials.empty());
  }
}

TEST(Compress, TheTargetErrorIsMetWithTheSmallestFileFound) {
  const Animation a = tube();
  for (const double target : {5.0, 0.5}) {
    io::CompressOptions o;
    o.target_error = target;
    const io::CompressResult r = io::compress_animation(a, o);
    EXPECT_LE(r.metrics.e_rms, target);
    // No measured trial that met the target is smaller than the file (the trials' sizes are estimates from a
    // faster zstd level, within a few per cent).
    for (const io::CompressTrial& t : r.trials) {
      if (t.e_rms <= target) {
        EXPECT_GE(double(t.bytes), 0.95 * double(r.chosen.bytes)) << t.handles;
      }
    }
  }
}

TEST(Compress, ImpossibleRequestsAreErrors) {
  const Animation a = tube();
  io::CompressOptions o;
  o.bpvf = 0.01;
  test::expect_error([&] { io::compress_animation(a, o); }, ErrorCode::InvalidArgument, {"too small", "bpvf"});
  o.bpvf = 0;
  test::expect_error([&] { io::compress_animation(a, o); }, ErrorCode::InvalidArgument, {"exactly one"});
  o.target_error = 1e-12;
  o.max_handles = 2;
  test::expect_error([&] { io::compress_animation(a, o); }, ErrorCode::InvalidArgument, {"not reached"});
}

TEST(Compress, TheSweepGivesAFront) {
  const Animation a = tube();
  const std::vector<io::CompressTrial> trials = io::rate_distortion_sweep(a, {2, 3, 4}, FitOptions{});
  ASSERT_FALSE(trials.empty());
  const std::vector<bool> front = io::pareto_front(trials);
  int on_front = 0;
  for (size_t k = 0; k < trials.size(); ++k) {
    EXPECT_GE(trials[k].e_rms, 0);
    on_front += front[k];
    for (size_t m = 0; m < trials.size() && front[k]; ++m)  // nothing on the front is dominated
      EXPECT_FALSE(trials[m].bytes < trials[k].bytes && trials[m].e_rms < trials[k].e_rms);
  }
  EXPECT_GE(on_front, 2);
}

TEST(FitToError, FindsTheFewestHandlesThatReachTheTarget) {
  SyntheticOptions o;
  o.handles = 3;
  o.poses = 8;
  o.rings = 16;
  o.segments = 8;
  const Animation a = make_synthetic_animation(o).animation;  // exact LBS with 3 bones
  std::vector<HandleSearchStep> steps;
  const FitResult r = fit_to_error(a, FitOptions{}, 1e-2, 0, &steps);
  EXPECT_LE(r.metrics.e_rms, 1e-2);
  const int H = r.rig.num_handles();
  EXPECT_LE(H, 3);
  // The count just below it was tried and missed.
  bool below_missed = H == 1;
  for (const HandleSearchStep& s : steps) below_missed |= s.handles == H - 1 && s.e_rms > 1e-2;
  EXPECT_TRUE(below_missed);
  test::expect_error([&] { fit_to_error(a, FitOptions{}, 0); }, ErrorCode::InvalidArgument, {"positive"});
}

}  // namespace
}  // namespace hyperskin
