// hyperskin_bench: end-to-end timings (reading the OBJ files included) and errors on the shared datasets, when
// ../shared/data exists, and on synthetic animations generated in code. Prints one markdown table.
//
//   build/bench/hyperskin_bench [--repeat 5] [--threads 2] [--only horse] [--synthetic] [--huge] [--scaling]
//                               [--compress]
//
// --compress adds a table of `hyperskin compress` (io/compress.h) on the shared animations at budgets of the
// paper's Table 3, and of decoding the file (parse_hsk and skinning the poses); `--only compress` runs only those.
//
// --scaling adds a table of total time as N, P and H each grow with the others fixed, with the fitted exponent
// (the slope of log time against log size between the smallest and the largest run).
#include <hyperskin/fit.h>
#include <hyperskin/io/compress.h>
#include <hyperskin/io/obj.h>
#include <hyperskin/metrics.h>
#include <hyperskin/skinning.h>
#include <hyperskin/synthetic.h>
#include <omp.h>
#include <sys/resource.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "malloc_tunables.h"

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace {

struct Workload {
  std::string name;
  int handles;
  std::function<hyperskin::Animation()> load;                  // timed: reading is part of the end-to-end time
  std::function<void(hyperskin::RefineOptions&)> refine = {};  // the rig's options (default: dense affine)
};

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

/// Returns the heap's free memory to the kernel (glibc's malloc keeps it: see malloc_tunables.h).
void release_free_memory() {
#if defined(__GLIBC__)
  malloc_trim(0);
#endif
}

double peak_rss_mib() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss / 1024.0;
}

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

/// compress at a budget (reading excluded), then decoding: parse the bytes and skin every pose.
void compress_table(const std::string& data, const std::string& only, int repeat) {
  struct Budget {
    const char* name;
    double bpvf;
  };
  std::printf("\n| workload | N | P | bpvf budget | actual bpvf | H | K | bits (w, t) | decoded E_RMS | compress s | "
              "decode s |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (const Budget& b : {Budget{"horse-gallop", 7.12}, Budget{"horse-gallop", 14.24}, Budget{"pcow", 2.89},
                          Budget{"pcow", 6.94}}) {
    const std::string dir = data + "/" + b.name;
    if (!std::filesystem::exists(dir + "/rest.obj")) continue;
    char label[64];
    std::snprintf(label, sizeof label, "compress %s %.2f", b.name, b.bpvf);
    if (!only.empty() && std::string(label).find(only) == std::string::npos) continue;
    const hyperskin::Animation a = hyperskin::io::read_obj_animation(dir + "/rest.obj", {dir + "/poses"});
    hyperskin::io::CompressOptions o;
    o.bpvf = b.bpvf;
    std::vector<double> encode, decode;
    hyperskin::io::CompressResult last;
    double decoded_e_rms = 0;
    for (int r = 0; r < repeat; ++r) {
      auto t0 = std::chrono::steady_clock::now();
      last = hyperskin::io::compress_animation(a, o);
      encode.push_back(seconds_since(t0));
      t0 = std::chrono::steady_clock::now();
      const hyperskin::io::HskFile file = hyperskin::io::parse_hsk(last.bytes, b.name);
      const Eigen::MatrixXd poses = hyperskin::skin(a.rest, file.rig());
      decode.push_back(seconds_since(t0));
      decoded_e_rms = hyperskin::compare_animations(a.rest, a.poses, poses).e_rms;
    }
    const hyperskin::io::CompressTrial& c = last.chosen;
    std::printf("| %s | %d | %d | %.2f | %.3f | %d | %d | %d, %d | %.4g | %.1f | %.3f |\n", label, a.num_vertices(),
                a.num_poses(), b.bpvf, c.bpvf, c.handles, c.influences, c.weight_bits, c.transform_bits, decoded_e_rms,
                median(encode), median(decode));
    std::fflush(stdout);
  }
}

}  // namespace

int main(int argc, char** argv) {
  hyperskin::app::use_malloc_tunables(argv);  // as the CLI does (malloc_tunables.h)
  CLI::App cli{"hyperskin benchmark: end-to-end time and error per workload (median of --repeat runs)"};
  int repeat = 1, threads = 0;
  std::string only;
  bool synthetic = false, huge = false, scaling = false, compress = false;
  cli.add_option("--repeat", repeat, "Runs per workload; the table shows medians")->capture_default_str();
  cli.add_option("--threads", threads, "Threads (0 = all cores)")->capture_default_str();
  cli.add_option("--only", only, "Run only workloads whose name contains this");
  cli.add_flag("--synthetic", synthetic, "Also run the large synthetic workloads");
  cli.add_flag("--huge", huge,
               "Also run the huge synthetic workload (200000 x 100 x 40; about 15-20 s and 1.2 GB on 2 threads)");
  cli.add_flag("--scaling", scaling, "Also print how the total time grows with N, P and H");
  cli.add_flag("--compress", compress,
               "Also time compress (at budgets of the paper's Table 3) and decoding on the shared animations");
  CLI11_PARSE(cli, argc, argv);
  if (threads > 0) omp_set_num_threads(threads);

  const std::string data = HYPERSKIN_DATA_DIR;
  std::vector<Workload> workloads;
  auto dataset = [&](const std::string& name, int handles, const std::string& variant = "",
                     std::function<void(hyperskin::RefineOptions&)> refine = {}) {
    const std::string dir = data + "/" + name;
    if (!std::filesystem::exists(dir + "/rest.obj")) return;
    workloads.push_back({name + " H=" + std::to_string(handles) + variant, handles,
                         [dir] { return hyperskin::io::read_obj_animation(dir + "/rest.obj", {dir + "/poses"}); }, refine});
  };
  auto rigid4 = [](hyperskin::RefineOptions& r) {
    r.rigid = true;
    r.max_influences = 4;
  };
  dataset("cylinder", 4);
  dataset("horse-gallop", 10);
  dataset("horse-gallop", 30);
  dataset("cat-poses", 25);
  dataset("pcow", 18);
  dataset("horse-gallop", 30, " --solve-rest", [](hyperskin::RefineOptions& r) { r.solve_rest = true; });
  dataset("horse-gallop", 30, " --rigid -K 4", rigid4);
  dataset("pcow", 18, " --rigid -K 4", rigid4);
  auto tube = [&](const std::string& name, int rings, int segments, int poses, int handles) {
    workloads.push_back({name, handles, [=] {
                           hyperskin::SyntheticOptions o;
                           o.rings = rings;
                           o.segments = segments;
                           o.poses = poses;
                           o.handles = handles;
                           o.noise = 1e-4;  // a little non-LBS motion, so that every step does real work
                           return hyperskin::make_synthetic_animation(o).animation;
                         }});
  };
  tube("synthetic tube 2400x12", 100, 24, 12, 6);
  if (synthetic) {
    tube("synthetic 42000x48", 700, 60, 48, 25);
    tube("synthetic 10000x175", 250, 40, 175, 40);
  }
  if (huge) tube("synthetic huge 200000x100", 2000, 100, 100, 40);

  std::printf(
      "| workload | N | P | H | read s | step 1 s | step 2 s | step 3 s | refine s | total s | flat iters | "
      "peak RSS MiB | E_RMS |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (const Workload& w : workloads) {
    if (!only.empty() && w.name.find(only) == std::string::npos) continue;
    std::vector<double> read, s1, s2, s3, s4, total;
    hyperskin::FitResult last;
    int n = 0, P = 0;
    for (int r = 0; r < repeat; ++r) {
      // Each run as in a fresh CLI process: the last run's result freed first, and the memory that malloc keeps
      // (malloc_tunables.h) handed back, so that a run's peak does not include the ones before it.
      last = hyperskin::FitResult();
      release_free_memory();
      const auto t0 = std::chrono::steady_clock::now();
      const hyperskin::Animation a = w.load();
      const double t_read = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      hyperskin::FitOptions o;
      o.handles = w.handles;
      if (w.refine) w.refine(o.refine);
      last = hyperskin::fit(a, o);
      total.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      read.push_back(t_read);
      s1.push_back(last.seconds_vertex_transforms);
      s2.push_back(last.seconds_closest_flat);
      s3.push_back(last.seconds_simplex);
      s4.push_back(last.seconds_refine);
      n = a.num_vertices();
      P = a.num_poses();
    }
    std::printf("| %s | %d | %d | %d | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f | %d | %.0f | %.4g |\n", w.name.c_str(),
                n, P, w.handles, median(read), median(s1), median(s2), median(s3), median(s4), median(total),
                last.flat_iterations, peak_rss_mib(), last.metrics.e_rms);
    std::fflush(stdout);
  }
  std::printf("\n%d thread(s), median of %d run(s); peak RSS is the process's high-water mark so far.\n",
              omp_get_max_threads(), repeat);
  if (compress) compress_table(data, only, repeat);
  if (!scaling) return 0;

  // Scaling: one parameter grows, the others stay at N = 4800 (200 rings × 24), P = 20, H = 10.
  auto timed_fit = [&](int rings, int segments, int poses, int handles, double& e_rms) {
    std::vector<double> t;
    for (int r = 0; r < repeat; ++r) {
      hyperskin::SyntheticOptions so;
      so.rings = rings;
      so.segments = segments;
      so.poses = poses;
      so.handles = handles;
      so.noise = 1e-4;
      const hyperskin::Animation a = hyperskin::make_synthetic_animation(so).animation;
      hyperskin::FitOptions o;
      o.handles = handles;
      const auto t0 = std::chrono::steady_clock::now();
      e_rms = hyperskin::fit(a, o).metrics.e_rms;
      t.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
    return median(t);
  };
  struct Axis {
    const char* name;
    std::vector<int> values;
  };
  std::printf("\n| grows | value | N | P | H | fit s (no reading) | E_RMS |\n|---|---|---|---|---|---|---|\n");
  std::vector<std::string> exponents;
  for (const Axis& axis :
       {Axis{"N", {1200, 4800, 19200, 76800}}, Axis{"P", {10, 40, 160}}, Axis{"H", {5, 10, 20, 40}}}) {
    std::vector<double> sizes, times;
    for (int v : axis.values) {
      int rings = 200, segments = 24, poses = 20, handles = 10;
      if (axis.name[0] == 'N') rings = v / segments;
      if (axis.name[0] == 'P') poses = v;
      if (axis.name[0] == 'H') handles = v;
      double e = 0;
      const double secs = timed_fit(rings, segments, poses, handles, e);
      std::printf("| %s | %d | %d | %d | %d | %.2f | %.3g |\n", axis.name, v, rings * segments, poses, handles, secs,
                  e);
      std::fflush(stdout);
      sizes.push_back(v);
      times.push_back(secs);
    }
    const double slope = std::log(times.back() / times.front()) / std::log(sizes.back() / sizes.front());
    char line[96];
    std::snprintf(line, sizeof line, "time ∝ %s^%.2f", axis.name, slope);
    exponents.emplace_back(line);
  }
  std::printf("\nMeasured exponents:");
  for (const auto& e : exponents) std::printf("  %s", e.c_str());
  std::printf("\n");
  return 0;
}
