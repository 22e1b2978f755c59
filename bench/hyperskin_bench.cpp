// hyperskin_bench: end-to-end timings (reading the OBJ files included) and errors on the shared datasets, when
// ../shared/data exists, and on synthetic animations generated in code. Prints one markdown table.
//
//   build/bench/hyperskin_bench [--repeat 5] [--threads 2] [--only horse] [--synthetic] [--huge] [--scaling]
//                               [--compress] [--exact-rigs 300 [--seed 3] [--exact-rigs-log FILE]]
//
// --exact-rigs N fits N random animations that are exactly linear blend skinning (random_exact_rig) with their true
// bone count, dense, rigid and (where every vertex has at most 4 influences) rigid with K = 4, and counts the fits
// above E_RMS 1e-3 (issue 17: exact rigs must come back exact); it runs only that. --exact-rigs-log writes each
// fit's E_RMS and seconds to FILE, to compare two builds fit by fit.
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
#include <fstream>
#include <functional>
#include <map>
#include <random>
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

/// One random animation that is exactly linear blend skinning, and how it was made.
struct ExactRig {
  hyperskin::Animation animation;
  hyperskin::Rig truth;
  bool rigid = true;  // every bone's transforms are rotations and translations
  std::string kind;
};

/// A random exact rig of one of four kinds: a tube of 2–8 bones; the same tube with its rest shape warped (and
/// skinned again with the same rig); 2–4 tubes of 1–3 bones each side by side (one mesh of several pieces); or the
/// 6-bone character of make_synthetic_character. 4 to 40 poses, bone rotations up to 0.05–1.5 radians, dense or cut-off
/// weights, a third of the tubes with affine (not rigid) bones; a quarter of them with one bone that moves in 2 poses
/// only (the identity elsewhere); and units from 0.01 to 100.
ExactRig random_exact_rig(std::mt19937& rng) {
  auto pick = [&](std::vector<double> values) { return values[rng() % values.size()]; };
  const int kind = static_cast<int>(rng() % 4);
  const int P = static_cast<int>(pick({4, 6, 10, 20, 40}));
  const double angle = pick({0.05, 0.3, 0.6, 1.5}), cutoff = pick({0.0, 0.05, 0.1, 0.2});
  bool affine = rng() % 3 == 0;
  const double scale = pick({1.0, 1.0, 0.01, 100.0});
  ExactRig out;
  char text[160];
  if (kind == 2) {
    hyperskin::SyntheticCharacterOptions co;
    co.poses = P;
    co.max_angle = angle;
    co.seed = rng();
    const hyperskin::SyntheticAnimation s = hyperskin::make_synthetic_character(co);
    out.animation = s.animation;
    out.truth = s.truth;
    affine = false;
    std::snprintf(text, sizeof text, "character, P=%d, angle %.2f", P, angle);
  } else if (kind == 1) {
    // The pieces 3 apart along y, each skinned by its own bones (their transforms act on the shifted rest shape).
    const int pieces = 2 + static_cast<int>(rng() % 3);
    std::vector<hyperskin::SyntheticAnimation> parts;
    int n = 0, faces = 0, H = 0;
    for (int k = 0; k < pieces; ++k) {
      hyperskin::SyntheticOptions so;
      so.handles = 1 + static_cast<int>(rng() % 3);
      so.poses = P;
      so.rings = 8 + static_cast<int>(rng() % 20);
      so.segments = 12;
      so.affine = affine ? 0.1 : 0.0;
      so.max_angle = angle;
      so.weight_cutoff = cutoff;
      so.seed = rng();
      parts.push_back(hyperskin::make_synthetic_animation(so));
      n += parts.back().animation.num_vertices();
      faces += static_cast<int>(parts.back().animation.faces.rows());
      H += so.handles;
    }
    hyperskin::Animation& a = out.animation;
    a.rest.resize(n, 3);
    a.faces.resize(faces, 3);
    out.truth.weights = Eigen::MatrixXd::Zero(n, H);
    out.truth.transforms.resize(12 * P, H);
    int at = 0, face_at = 0, handle_at = 0;
    for (size_t k = 0; k < parts.size(); ++k) {
      const hyperskin::Animation& part = parts[k].animation;
      const int m = part.num_vertices(), h = parts[k].truth.num_handles();
      a.rest.middleRows(at, m) = part.rest;
      a.rest.middleRows(at, m).col(1).array() += 3.0 * static_cast<double>(k);
      a.faces.middleRows(face_at, part.faces.rows()) = part.faces.array() + at;
      out.truth.weights.block(at, handle_at, m, h) = parts[k].truth.weights;
      out.truth.transforms.middleCols(handle_at, h) = parts[k].truth.transforms;
      at += m, face_at += static_cast<int>(part.faces.rows()), handle_at += h;
    }
    a.poses = hyperskin::skin(a.rest, out.truth);
    std::snprintf(text, sizeof text, "%d pieces, H=%d, P=%d, angle %.2f, cutoff %.2f%s", pieces, H, P, angle, cutoff,
                  affine ? ", affine" : "");
  } else {
    hyperskin::SyntheticOptions so;
    so.handles = 2 + static_cast<int>(rng() % 7);
    so.poses = P;
    so.rings = 16 + static_cast<int>(rng() % 40);
    so.segments = 8 + static_cast<int>(rng() % 16);
    so.affine = affine ? 0.1 : 0.0;
    so.max_angle = angle;
    so.weight_cutoff = cutoff;
    so.seed = rng();
    const hyperskin::SyntheticAnimation s = hyperskin::make_synthetic_animation(so);
    out.animation = s.animation;
    out.truth = s.truth;
    if (kind == 3) {  // another rest shape: the tube bent along a sine and its radius varied, skinned again
      const double a = std::uniform_real_distribution<>(0.5, 3.0)(rng), b = std::uniform_real_distribution<>(0.2, 2.0)(rng);
      Eigen::MatrixXd& rest = out.animation.rest;
      for (int i = 0; i < rest.rows(); ++i) {
        const double x = rest(i, 0);
        rest(i, 1) += b * std::sin(a * x);
        rest(i, 2) *= 1 + 0.5 * std::cos(x);
      }
      out.animation.poses = hyperskin::skin(rest, out.truth);
    }
    std::snprintf(text, sizeof text, "%s, H=%d, N=%d, P=%d, angle %.2f, cutoff %.2f%s", kind == 3 ? "warped tube" : "tube",
                  so.handles, out.animation.num_vertices(), P, angle, cutoff, affine ? ", affine" : "");
  }
  out.kind = text;
  if (rng() % 4 == 0) {  // one bone moves in 2 poses only
    const int j = static_cast<int>(rng() % out.truth.num_handles());
    for (int p = 0; p < P; ++p)
      if (p % std::max(1, P / 2) != 1) hyperskin::set_transform_at(out.truth.transforms, p, j, Eigen::Matrix3d::Identity());
    out.animation.poses = hyperskin::skin(out.animation.rest, out.truth);
    out.kind += ", a bone that moves in 2 poses";
  }
  out.animation.rest *= scale;
  out.animation.poses *= scale;
  if (scale != 1.0) {
    char units[32];
    std::snprintf(units, sizeof units, ", units ×%g", scale);
    out.kind += units;
  }
  out.rigid = !affine;
  return out;
}

/// --exact-rigs: `count` random exact rigs from `seed`, each fitted with its true bone count; with a `log`, one
/// line per fit there ("index mode e_rms seconds"), to compare two builds fit by fit.
void exact_rigs_table(int count, unsigned seed, std::ostream* log) {
  struct Tally {
    int fits = 0, missed = 0, few_poses = 0, few_poses_missed = 0;
  };
  std::map<std::string, Tally> tally;
  std::vector<std::string> misses;
  std::vector<std::pair<double, std::string>> times;  // seconds of each fit, and which
  for (int t = 0; t < count; ++t) {
    std::mt19937 rng(seed * 1000 + static_cast<unsigned>(t));
    const ExactRig e = random_exact_rig(rng);
    const int H = e.truth.num_handles(), P = e.animation.num_poses();
    int influences = 0;
    for (int i = 0; i < e.truth.weights.rows(); ++i)
      influences = std::max(influences, static_cast<int>((e.truth.weights.row(i).array() > 0).count()));
    struct Mode {
      const char* name;
      bool rigid;
      int k;
    };
    std::vector<Mode> modes = {{"dense", false, 0}};
    if (e.rigid) modes.push_back({"--rigid", true, 0});
    if (e.rigid && influences <= 4 && H > 4) modes.push_back({"--rigid -K 4", true, 4});
    for (const Mode& m : modes) {
      hyperskin::FitOptions o;
      o.handles = H;
      o.refine.rigid = m.rigid;
      o.refine.max_influences = m.k;
      double e_rms = std::numeric_limits<double>::infinity();
      const auto started = std::chrono::steady_clock::now();
      try {
        e_rms = hyperskin::fit(e.animation, o).metrics.e_rms;
      } catch (const std::exception&) {  // (counts as a miss)
      }
      times.emplace_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count(),
                         "#" + std::to_string(t) + " " + m.name);
      if (log) *log << t << ' ' << m.name << ' ' << e_rms << ' ' << times.back().first << '\n';
      const bool missed = !(e_rms < 1e-3);
      Tally& c = tally[m.name];
      ++c.fits, c.missed += missed;
      if (P <= 6) ++c.few_poses, c.few_poses_missed += missed;
      if (missed) {
        char line[320];
        std::snprintf(line, sizeof line, "- #%d %s: E_RMS %.3g (%s)", t, m.name, e_rms, e.kind.c_str());
        misses.emplace_back(line);
      }
    }
  }
  std::printf("| fit | exact rigs fitted | above E_RMS 1e-3 | of them with 4 or 6 poses |\n|---|---|---|---|\n");
  for (const auto& [name, c] : tally)
    std::printf("| %s | %d | %d | %d of %d |\n", name.c_str(), c.fits, c.missed, c.few_poses_missed, c.few_poses);
  std::printf("\n%d random exact rigs from seed %u (%d thread(s)); the fits above E_RMS 1e-3:\n", count, seed,
              omp_get_max_threads());
  for (const std::string& m : misses) std::printf("%s\n", m.c_str());
  double total = 0;
  for (const auto& [seconds, name] : times) total += seconds;
  std::sort(times.rbegin(), times.rend());
  std::printf("\nThe %zu fits took %.1f s; the slowest:", times.size(), total);
  for (size_t k = 0; k < std::min<size_t>(5, times.size()); ++k)
    std::printf("%s %s %.2f s", k ? "," : "", times[k].second.c_str(), times[k].first);
  std::printf("\n");
}

}  // namespace

int main(int argc, char** argv) {
  hyperskin::app::use_malloc_tunables(argv);  // as the CLI does (malloc_tunables.h)
  CLI::App cli{"hyperskin benchmark: end-to-end time and error per workload (median of --repeat runs)"};
  int repeat = 1, threads = 0, exact_rigs = 0;
  unsigned seed = 1;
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
  cli.add_option("--exact-rigs", exact_rigs,
                 "Only fit this many random exact rigs with their true bone count and count those above E_RMS 1e-3");
  cli.add_option("--seed", seed, "The random exact rigs' seed")->capture_default_str();
  std::string exact_rigs_log;
  cli.add_option("--exact-rigs-log", exact_rigs_log,
                 "With --exact-rigs: also write one line per fit to this file (index, mode, E_RMS, seconds)");
  CLI11_PARSE(cli, argc, argv);
  if (threads > 0) omp_set_num_threads(threads);
  if (exact_rigs > 0) {
    std::ofstream log;
    if (!exact_rigs_log.empty()) {
      log.open(exact_rigs_log);
      if (!log) {
        std::fprintf(stderr, "hyperskin_bench: --exact-rigs-log %s: cannot open for writing\n", exact_rigs_log.c_str());
        return 4;
      }
    }
    exact_rigs_table(exact_rigs, seed, exact_rigs_log.empty() ? nullptr : &log);
    return 0;
  }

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
