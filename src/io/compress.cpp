// Rate control for the .hsk file (compress.h): which handle count, sparsity and bit depths.
#include <hyperskin/io/compress.h>
#include <hyperskin/metrics.h>
#include <hyperskin/refine.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <numeric>
#include <optional>

namespace hyperskin::io {
namespace {

// zstd level for measuring sizes: fast. The file's stronger level is smaller; each handle count measures by how much
// on one candidate, and scales the fast sizes by that (the file's real size is checked at the end).
constexpr int kSearchLevel = 3;
constexpr int kWeightBits[] = {6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20};
constexpr int kTransformBits[] = {8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20};
constexpr int kFinestWeightBits = 20, kFinestTransformBits = 20;
constexpr int kSparsity[] = {0, 8, 4};  // K: 0 = the fit's dense weights
constexpr int kMeasuredPerList = 6;     // trials measured (not only predicted) per sparsity, at most

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

/// Each vertex's K largest weights, renormalised, then the best weights on at most K handles for the transforms.
Eigen::MatrixXd sparsified(const Animation& a, const Rig& rig, int K) {
  Eigen::MatrixXd w = rig.weights;
  const int H = static_cast<int>(w.cols());
  std::vector<int> order(H);
  for (Eigen::Index i = 0; i < w.rows(); ++i) {
    std::iota(order.begin(), order.end(), 0);
    std::partial_sort(order.begin(), order.begin() + K, order.end(), [&](int x, int y) { return w(i, x) > w(i, y); });
    for (int k = K; k < H; ++k) w(i, order[k]) = 0;
    const double sum = w.row(i).sum();
    if (sum > 0) w.row(i) /= sum;
    else w(i, order[0]) = 1;
  }
  solve_weights(a.rest, a.poses, rig.transforms, K, w);
  return w;
}

/// A candidate file, before its error is known: which weights, and the bit depths.
struct Option {
  int sparsity = 0;  // index into the handle count's weight candidates
  int weight_bits = 0, transform_bits = 0;
  size_t bytes = 0;      // estimated (see kSearchLevel) until exact
  bool exact = false;    // bytes is the file's real size
  double predicted = 0;  // E_RMS predicted from the two quantisations' separate errors
  double e_rms = -1, kg = -1;
  int influences = 0;
};

/// Everything about one handle count: the fit, its weight candidates, every option with its size and predicted error.
struct Level {
  int handles = 0;
  double seconds = 0;
  Rig fitted;
  std::vector<Eigen::MatrixXd> weights;     // per sparsity
  std::vector<Eigen::MatrixXd> transforms;  // per sparsity: the transforms that go with them (before quantising)
  std::vector<int> sparsity;             // K of each (0 = dense)
  std::vector<Option> options;
  // Per sparsity and weight bits: the quantised weights, and the transforms solved for them (before quantising).
  std::vector<std::map<int, QuantizedWeights>> quantized;
  std::vector<std::map<int, Eigen::MatrixXd>> quantized_transforms;
};

class Search {
 public:
  Search(const Animation& a, const CompressOptions& o, const ProgressCallback& progress)
      : a_(a), o_(o), progress_(progress) {
    fixed_bytes_ = hsk_fixed_size(a.pose_names, o.level);
  }

  /// Fits H handles and prices every option (sizes, predicted errors).
  Level& level(int H) {
    if (auto it = levels_.find(H); it != levels_.end()) return it->second;
    Level& L = levels_[H];
    L.handles = H;
    const auto started = std::chrono::steady_clock::now();
    FitOptions fit_options = o_.fit;
    fit_options.handles = H;
    ProgressCallback quiet;  // the fit's events, as live progress only
    if (progress_)
      quiet = [this, H](const Progress& e) {
        Progress forwarded = e;
        forwarded.stage_done = false;
        forwarded.message = "H=" + std::to_string(H) + ": " + e.message;
        return progress_(forwarded);
      };
    FitResult fitted = fit(a_, fit_options, quiet);
    if (fitted.stopped_early) throw Stopped{};
    for (const std::string& w : fitted.warnings)
      if (std::find(warnings.begin(), warnings.end(), w) == warnings.end()) warnings.push_back(w);
    L.fitted = fitted.rig;
    const int Hfit = L.fitted.num_handles();
    for (const int K : kSparsity) {
      if (K != 0 && K >= Hfit) continue;
      L.sparsity.push_back(K);
      L.weights.push_back(K == 0 ? L.fitted.weights : sparsified(a_, L.fitted, K));
      L.transforms.push_back(K == 0 ? L.fitted.transforms : solve_transforms(a_.rest, a_.poses, L.weights.back()));
    }
    for (size_t s = 0; s < L.weights.size(); ++s) price(L, static_cast<int>(s));
    L.seconds = seconds_since(started);
    return L;
  }

  /// The quantised file of an option (what the decoder rebuilds is file.rig()).
  HskFile file(const Level& L, const Option& option) const {
    HskFile f;
    f.weights = L.quantized[option.sparsity].at(option.weight_bits);
    f.transforms = quantize_transforms(L.quantized_transforms[option.sparsity].at(option.weight_bits), option.transform_bits);
    f.pose_names = a_.pose_names;
    return f;
  }

  /// Measures an option's error (once).
  void measure(const Level& L, Option& option) const {
    if (option.e_rms >= 0) return;
    const Metrics m = compare_to_rig(a_.rest, a_.poses, file(L, option).rig());
    option.e_rms = m.e_rms;
    option.kg = m.kg_error;
  }

  CompressTrial trial(const Level& L, const Option& option) const {
    CompressTrial t;
    t.handles = L.fitted.num_handles();
    t.influences = option.influences;
    t.weight_bits = option.weight_bits;
    t.transform_bits = option.transform_bits;
    t.bytes = option.bytes;
    t.bpvf = bpvf(option.bytes);
    t.e_rms = option.e_rms;
    t.kg_error = option.kg;
    t.seconds = L.seconds;
    return t;
  }

  double bpvf(size_t bytes) const { return 8.0 * bytes / (double(a_.num_vertices()) * a_.num_poses()); }

  struct Stopped {};
  std::vector<std::string> warnings;

 private:
  /// Sizes of every bit-depth pair for one weight candidate, and their errors predicted from the error of each
  /// quantisation alone (E² ≈ E_w² + E_t² − E_0², E_0 with both at their finest).
  void price(Level& L, int s) {
    const Eigen::MatrixXd& w = L.weights[s];
    std::map<int, double> weight_error, transform_error;
    std::map<int, QuantizedWeights>& quantized = L.quantized.emplace_back();
    std::map<int, Eigen::MatrixXd>& transforms = L.quantized_transforms.emplace_back();
    for (const int bw : kWeightBits) {
      quantized[bw] = quantize_weights(w, bw, a_.rest, L.transforms[s]);
      transforms[bw] = solve_transforms(a_.rest, a_.poses, quantized[bw].decoded());
    }
    auto error = [&](int bw, int bt) {
      Rig r;
      r.weights = quantized[bw].decoded();
      r.transforms = quantize_transforms(transforms[bw], bt).decoded();
      return compare_to_rig(a_.rest, a_.poses, r).e_rms;
    };
    for (const int bw : kWeightBits) weight_error[bw] = error(bw, kFinestTransformBits);
    for (const int bt : kTransformBits) transform_error[bt] = error(kFinestWeightBits, bt);
    const double e0 = weight_error[kFinestWeightBits];
    // How much smaller the file's level makes each section, measured at middle bit depths.
    const int bw_mid = kWeightBits[std::size(kWeightBits) / 2], bt_mid = kTransformBits[std::size(kTransformBits) / 2];
    const QuantizedTransforms t_mid = quantize_transforms(transforms[bw_mid], bt_mid);
    const double weight_ratio = double(hsk_weights_size(quantized[bw_mid], o_.level)) /
                                double(hsk_weights_size(quantized[bw_mid], kSearchLevel));
    const double transform_ratio =
        double(hsk_transforms_size(t_mid, o_.level)) / double(hsk_transforms_size(t_mid, kSearchLevel));
    for (const int bw : kWeightBits) {
      const double weight_bytes = weight_ratio * double(hsk_weights_size(quantized[bw], kSearchLevel));
      const int influences = quantized[bw].max_influences();
      for (const int bt : kTransformBits) {
        Option option;
        option.sparsity = s;
        option.weight_bits = bw;
        option.transform_bits = bt;
        option.influences = influences;
        const double transform_bytes =
            transform_ratio * double(hsk_transforms_size(quantize_transforms(transforms[bw], bt), kSearchLevel));
        option.bytes = fixed_bytes_ + static_cast<size_t>(std::ceil(weight_bytes + transform_bytes));
        const double ew = weight_error[bw], et = transform_error[bt];
        option.predicted = std::sqrt(std::max(0.0, ew * ew + et * et - e0 * e0));
        if (bt == kFinestTransformBits) option.e_rms = ew;  // measured already (KG comes with measure())
        L.options.push_back(option);
      }
    }
  }

  const Animation& a_;
  const CompressOptions& o_;
  const ProgressCallback& progress_;
  size_t fixed_bytes_ = 0;
  std::map<int, Level> levels_;
};

/// The best option of a level: within the budget the most accurate (measuring the best predicted few), or for a
/// target error the smallest that meets it. Returns nothing if none qualifies.
std::optional<size_t> best_option(Search& search, Level& L, size_t budget, double target) {
  std::vector<size_t> order(L.options.size());
  std::iota(order.begin(), order.end(), 0);
  std::optional<size_t> best;
  if (budget > 0) {
    std::erase_if(order, [&](size_t k) { return L.options[k].bytes > budget; });
    std::sort(order.begin(), order.end(), [&](size_t x, size_t y) { return L.options[x].predicted < L.options[y].predicted; });
    for (size_t k = 0; k < order.size() && k < static_cast<size_t>(kMeasuredPerList); ++k) {
      Option& option = L.options[order[k]];
      option.e_rms = -1;  // measure KG too
      search.measure(L, option);
      if (!best || option.e_rms < L.options[*best].e_rms) best = order[k];
    }
  } else {
    std::sort(order.begin(), order.end(), [&](size_t x, size_t y) { return L.options[x].bytes < L.options[y].bytes; });
    int measured = 0;
    for (const size_t k : order) {
      Option& option = L.options[k];
      if (option.predicted > 1.05 * target) continue;
      option.e_rms = -1;
      search.measure(L, option);
      if (option.e_rms <= target) return k;
      if (++measured >= 3 * kMeasuredPerList) break;
    }
  }
  return best;
}

}  // namespace

std::vector<bool> pareto_front(const std::vector<CompressTrial>& trials) {
  std::vector<bool> front(trials.size(), true);
  for (size_t a = 0; a < trials.size(); ++a)
    for (size_t b = 0; b < trials.size() && front[a]; ++b)
      if (b != a && trials[b].e_rms >= 0 && trials[a].e_rms >= 0 && trials[b].bytes <= trials[a].bytes &&
          trials[b].e_rms <= trials[a].e_rms && (trials[b].bytes < trials[a].bytes || trials[b].e_rms < trials[a].e_rms))
        front[a] = false;
  for (size_t a = 0; a < trials.size(); ++a)
    if (trials[a].e_rms < 0) front[a] = false;
  return front;
}

CompressResult compress_animation(const Animation& animation, const CompressOptions& options,
                                  const ProgressCallback& progress) {
  const bool by_budget = options.bpvf > 0, by_error = options.target_error > 0;
  if (by_budget == by_error || options.bpvf < 0 || options.target_error < 0)
    throw Error(ErrorCode::InvalidArgument, "compress: give exactly one of a budget (bpvf > 0) and a target error (> 0)");
  const int n = animation.num_vertices(), P = animation.num_poses();
  const int h_max = options.max_handles > 0 ? options.max_handles : std::min({3 * P + 1, n, 256});
  const size_t budget = by_budget ? static_cast<size_t>(std::floor(options.bpvf * n * P / 8.0)) : 0;
  Search search(animation, options, progress);
  CompressResult result;

  // Which handle count gave which option (the best of that count), in the order tried.
  struct Tried {
    int handles;
    std::optional<size_t> option;
  };
  std::vector<Tried> tried;
  auto attempt = [&](int H) -> Level& {
    H = std::clamp(H, 1, h_max);
    Level& L = search.level(H);
    const std::optional<size_t> best = best_option(search, L, budget, options.target_error);
    tried.push_back({H, best});
    if (progress) {
      Progress e;
      e.stage = "compress";
      e.stage_done = true;
      e.seconds = L.seconds;
      if (best) {
        const Option& o = L.options[*best];
        e.error = o.e_rms;
        char text[200];
        std::snprintf(text, sizeof text, "H=%d: %.3g bpvf (K %d, %d-bit weights, %d-bit transforms)",
                      L.fitted.num_handles(), search.bpvf(o.bytes), o.influences, o.weight_bits, o.transform_bits);
        e.message = text;
      } else {
        e.message = "H=" + std::to_string(H) + ": " + (by_budget ? "nothing fits the budget" : "does not reach the target");
      }
      if (!progress(e)) throw Search::Stopped{};
    }
    return L;
  };
  auto error_of = [&](int H) {
    Level& L = search.level(std::clamp(H, 1, h_max));
    for (const Tried& t : tried)
      if (t.handles == std::clamp(H, 1, h_max) && t.option) return L.options[*t.option].e_rms;
    return std::numeric_limits<double>::infinity();
  };
  const auto up = [&](int H) { return std::min(h_max, std::max(H + 1, static_cast<int>(std::lround(H * 1.5)))); };
  const auto down = [&](int H) { return std::max(1, std::min(H - 1, static_cast<int>(std::lround(H / 1.5)))); };

  try {
    if (by_budget) {
      // A first guess from the budget: dense weights of about 10 bits each after coding, and transform entries of
      // about 20 bits (what the best files of the shared animations hold); the search below corrects it.
      const double budget_bytes = static_cast<double>(budget);
      int H = static_cast<int>(std::clamp(budget_bytes / (1.25 * n + 2.5 * 12.0 * P), 2.0, double(h_max)));
      attempt(H);
      while (!std::isfinite(error_of(H)) && H > 1) attempt(H = down(H));
      if (std::isfinite(error_of(H))) {
        // Down while it gains (fewer handles fit faster); if the first step down loses, up while that gains.
        int best = H;
        bool went_down = false;
        while (best > 1) {
          const int next = down(best);
          attempt(next);
          if (error_of(next) < 0.99 * error_of(best)) best = next, went_down = true;
          else break;
        }
        while (!went_down && best < h_max) {
          const int next = up(best);
          attempt(next);
          if (error_of(next) < 0.99 * error_of(best)) best = next;
          else break;
        }
        // The error is not smooth in H (the bit depths change in steps): the midpoints to the nearest counts tried
        // on either side, once.
        int below = 0, above = 0;
        for (const Tried& t : tried) {
          if (t.handles < best) below = std::max(below, t.handles);
          if (t.handles > best) above = above == 0 ? t.handles : std::min(above, t.handles);
        }
        const int center = best;
        for (const int mid : {below > 0 ? (below + center) / 2 : 0, above > 0 ? (center + above + 1) / 2 : 0}) {
          if (mid <= 0 || mid == center || mid == below || mid == above) continue;
          attempt(mid);
          if (error_of(mid) < error_of(best)) best = mid;
        }
      }
    } else {
      // Doubling until the target is met, then bisection for the smallest H that meets it; a larger H with coarser
      // quantisation can be smaller still, so one step up is tried too.
      int lo = 0, H = std::min(4, h_max);
      for (;;) {
        attempt(H);
        if (std::isfinite(error_of(H)) || H == h_max) break;
        lo = H;
        H = std::min(h_max, 2 * H);
      }
      if (std::isfinite(error_of(H))) {
        int hi = H;
        while (hi - lo > 1 && hi - lo > hi / 8) {
          const int mid = (lo + hi) / 2;
          attempt(mid);
          (std::isfinite(error_of(mid)) ? hi : lo) = mid;
        }
        if (hi < h_max) attempt(up(hi));
      }
    }
  } catch (const Search::Stopped&) {
    result.warnings.push_back("stopped: the file is the best found so far");
  }

  // The winner: the most accurate within the budget, or the smallest that meets the target; failing that, the
  // closest: the smallest option measured (budget) or the most accurate one (target).
  Level* winner_level = nullptr;
  Option* winner = nullptr;
  for (;;) {
    winner_level = nullptr;
    winner = nullptr;
    for (const Tried& t : tried) {
      if (!t.option) continue;
      Level& L = search.level(t.handles);
      Option& o = L.options[*t.option];
      const bool better = !winner || (by_budget ? o.e_rms < winner->e_rms : o.bytes < winner->bytes);
      if (better) winner = &o, winner_level = &L;
    }
    if (!winner) break;
    result.file = search.file(*winner_level, *winner);
    result.metrics = compare_to_rig(animation.rest, animation.poses, result.file.rig());
    result.file.e_rms = static_cast<float>(result.metrics.e_rms);
    result.file.kg_error = static_cast<float>(result.metrics.kg_error);
    std::string fast = encode_hsk(result.file, kSearchLevel);
    result.bytes = encode_hsk(result.file, options.level);
    if (result.bytes.size() > fast.size()) result.bytes = std::move(fast);
    if (winner->exact) break;
    // Its size was an estimate: now that it is known, choose again (over the budget, the level picks another).
    winner->bytes = result.bytes.size();
    winner->exact = true;
    if (by_budget && winner->bytes > budget) {
      const size_t index = static_cast<size_t>(winner - winner_level->options.data());
      for (Tried& t : tried)
        if (t.option == index && &search.level(t.handles) == winner_level)
          t.option = best_option(search, *winner_level, budget, options.target_error);
    }
  }
  if (!winner) {
    for (const Tried& t : tried) {
      Level& L = search.level(t.handles);
      for (Option& o : L.options) {
        const bool better = !winner || (by_budget ? o.bytes < winner->bytes : o.predicted < winner->predicted);
        if (better) winner = &o, winner_level = &L;
      }
    }
    if (!winner) throw Error(ErrorCode::Numerical, "compress: stopped before any rig was made");
    winner->e_rms = -1;
    search.measure(*winner_level, *winner);
    char text[300];
    if (by_budget)
      std::snprintf(text, sizeof text,
                    "a budget of %g bpvf is too small for this animation: the smallest file found takes about %.3g "
                    "bpvf (H %d, %d-bit weights, %d-bit transforms; E_RMS %.4g)",
                    options.bpvf, search.bpvf(winner->bytes), winner_level->fitted.num_handles(), winner->weight_bits,
                    winner->transform_bits, winner->e_rms);
    else
      std::snprintf(text, sizeof text,
                    "the target E_RMS %g is not reached with up to %d handles: the most accurate file found has E_RMS "
                    "%.4g at about %.3g bpvf (H %d)",
                    options.target_error, h_max, winner->e_rms, search.bpvf(winner->bytes),
                    winner_level->fitted.num_handles());
    throw Error(ErrorCode::InvalidArgument, text);
  }
  for (const Tried& t : tried) {
    Level& L = search.level(t.handles);
    for (const Option& o : L.options)
      if (o.e_rms >= 0 && o.kg >= 0) result.trials.push_back(search.trial(L, o));
  }

  result.chosen = search.trial(*winner_level, *winner);
  result.chosen.bytes = result.bytes.size();
  result.chosen.bpvf = search.bpvf(result.bytes.size());
  result.chosen.e_rms = result.metrics.e_rms;
  result.chosen.kg_error = result.metrics.kg_error;
  result.warnings.insert(result.warnings.begin(), search.warnings.begin(), search.warnings.end());
  return result;
}

std::vector<CompressTrial> rate_distortion_sweep(const Animation& animation, const std::vector<int>& handle_counts,
                                                 const FitOptions& fit_options, const ProgressCallback& progress) {
  CompressOptions options;
  options.fit = fit_options;
  Search search(animation, options, progress);
  std::vector<CompressTrial> out;
  for (const int H : handle_counts) {
    Level& L = search.level(H);
    // Measure the options on the front of (size, predicted error).
    std::vector<CompressTrial> predicted;
    for (const Option& o : L.options) {
      CompressTrial t = search.trial(L, o);
      t.e_rms = o.predicted;
      predicted.push_back(t);
    }
    const std::vector<bool> front = pareto_front(predicted);
    for (size_t k = 0; k < L.options.size(); ++k)
      if (front[k]) {
        L.options[k].e_rms = -1;
        search.measure(L, L.options[k]);
        L.options[k].bytes = encode_hsk(search.file(L, L.options[k]), options.level).size();  // the real size
        out.push_back(search.trial(L, L.options[k]));
      }
    if (progress) {
      Progress e;
      e.stage = "compress";
      e.stage_done = true;
      e.seconds = L.seconds;
      e.message = "H=" + std::to_string(L.fitted.num_handles()) + ": " + std::to_string(std::count(front.begin(), front.end(), true)) + " points";
      if (!progress(e)) break;
    }
  }
  return out;
}

}  // namespace hyperskin::io
