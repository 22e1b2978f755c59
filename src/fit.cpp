#include <hyperskin/fit.h>
#include <hyperskin/refine.h>

#include <Eigen/SVD>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <numeric>

namespace hyperskin {
namespace {

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

/// Maps 12P transforms fitted in normalised coordinates u = (x − c)/s back to the input's units:
/// T(x) = s·T_n((x − c)/s) + c, i.e. linear part L unchanged and translation t' = s·t + c − L·c.
void denormalize_transforms(Eigen::MatrixXd& transforms, const Eigen::Vector3d& centre, double scale) {
  const int P = static_cast<int>(transforms.rows() / 12);
  for (int j = 0; j < transforms.cols(); ++j)
    for (int p = 0; p < P; ++p)
      for (int k = 0; k < 3; ++k) {
        double* row = &transforms(12 * p + 4 * k, j);
        row[3] = scale * row[3] + centre(k) - (row[0] * centre(0) + row[1] * centre(1) + row[2] * centre(2));
      }
}

/// Warnings about legal but degenerate animations: the fit still runs, but the user should know.
/// handles: H (a rigid-body animation needs only one).
std::vector<std::string> describe_degenerate(const Animation& a, int handles) {
  std::vector<std::string> out;
  const int n = a.num_vertices(), P = a.num_poses();
  // stableNorm: a bounding box beyond 1e154 would overflow the squares of a plain norm.
  const double diag = (a.rest.colwise().maxCoeff() - a.rest.colwise().minCoeff()).stableNorm();
  const double tiny = 1e-9 * (diag > 0 ? diag : 1.0);
  if (P == 1) out.push_back("only 1 pose: the rig is fitted to that pose alone and may not generalise");
  bool moves = false;
  for (int p = 0; p < P && !moves; ++p)
    moves = ((a.poses.middleRows(3 * p, 3) - a.rest.transpose()).cwiseAbs().maxCoeff() > tiny);
  if (!moves) out.push_back("no pose differs from the rest pose (a static animation): one handle is enough");
  // A rigid-body animation: in every pose, one rotation + translation of the whole rest pose (Procrustes) reproduces
  // every vertex to 1e-5 of the diagonal (what 6 significant digits in an OBJ file allow).
  if (moves && handles > 1 && n >= 3 && diag > 0) {
    bool rigid = true;
    const Eigen::Vector3d rest_mean = a.rest.colwise().mean().transpose();
    const Eigen::Matrix3Xd x = (a.rest.transpose().colwise() - rest_mean) / diag;
    for (int p = 0; p < P && rigid; ++p) {
      const Eigen::Vector3d mean = a.poses.middleRows(3 * p, 3).rowwise().mean();
      const Eigen::Matrix3Xd y = (a.poses.middleRows(3 * p, 3).colwise() - mean) / diag;
      const Eigen::Matrix3d rot = nearest_rotation(y * x.transpose());
      rigid = (rot * x - y).colwise().norm().maxCoeff() <= 1e-5;
    }
    if (rigid)
      out.push_back(
          "every pose is one rigid motion of the rest pose (a rigid-body animation): one handle is enough "
          "(--handles 1)");
  }
  // Shape of the rest pose: the singular values of the centred positions.
  if (n >= 3 && diag > 0) {
    const Eigen::MatrixXd centred = a.rest.rowwise() - a.rest.colwise().mean();
    const Eigen::Vector3d sv = Eigen::JacobiSVD<Eigen::MatrixXd>(centred).singularValues();
    if (sv(1) <= 1e-9 * sv(0))
      out.push_back(
          "the rest pose is line-like (all vertices on one line): rotations about that line are undetermined");
    else if (sv(2) <= 1e-9 * sv(0))
      out.push_back("the rest pose is planar: transforms along its normal come from the virtual normal points only");
  }
  // Faces: none at all, vertices in no face, and connected pieces (union–find over the face edges).
  if (a.faces.rows() == 0) {
    out.push_back("no faces (a point cloud): every vertex's neighbourhood is its nearest neighbours");
  } else {
    std::vector<int> parent(n), used(n, 0);
    std::iota(parent.begin(), parent.end(), 0);
    auto root = [&](int i) {
      while (parent[i] != i) i = parent[i] = parent[parent[i]];
      return i;
    };
    for (int f = 0; f < a.faces.rows(); ++f)
      for (int c = 0; c < a.faces.cols(); ++c) {
        const int u = a.faces(f, c), v = a.faces(f, (c + 1) % a.faces.cols());
        if (u < 0 || v < 0 || u >= n || v >= n) continue;
        used[u] = used[v] = 1;
        parent[root(u)] = root(v);
      }
    int isolated = 0, pieces = 0;
    for (int i = 0; i < n; ++i) {
      if (!used[i])
        ++isolated;
      else if (root(i) == i)
        ++pieces;
    }
    if (isolated > 0)
      out.push_back(std::to_string(isolated) + " vertices belong to no face: their neighbourhoods are their nearest " +
                    "neighbours");
    if (pieces > 1) out.push_back("the mesh has " + std::to_string(pieces) + " separate pieces");
  }
  // Vertices that coincide with another in the rest pose and in every pose.
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  auto key = [&](int i) { return std::array<double, 3>{a.rest(i, 0), a.rest(i, 1), a.rest(i, 2)}; };
  std::sort(order.begin(), order.end(), [&](int x, int y) { return key(x) < key(y); });
  int duplicates = 0;
  for (int k = 1; k < n; ++k)
    if (key(order[k]) == key(order[k - 1]) && a.poses.col(order[k]) == a.poses.col(order[k - 1])) ++duplicates;
  if (duplicates > 0)
    out.push_back(std::to_string(duplicates) + " vertices duplicate another vertex in every pose (they get the same " +
                  "weights)");
  return out;
}

}  // namespace

FitResult fit(const Animation& animation, const FitOptions& options, const ProgressCallback& progress) {
  const int n = animation.num_vertices(), P = animation.num_poses(), H = options.handles;
  if (n == 0) throw Error(ErrorCode::InvalidInput, "the animation has no vertices");
  if (P == 0) throw Error(ErrorCode::InvalidInput, "the animation has no poses");
  if (animation.rest.cols() != 3 || animation.poses.cols() != n || animation.poses.rows() != 3 * P)
    throw Error(ErrorCode::InvalidInput, "the rest pose and the poses have different vertex counts");
  if (H < 1) throw Error(ErrorCode::InvalidArgument, "--handles must be at least 1 (got " + std::to_string(H) + ")");
  if (H > n)
    throw Error(ErrorCode::InvalidArgument,
                "--handles " + std::to_string(H) + " is more than the " + std::to_string(n) + " vertices");
  if (!animation.rest.allFinite() || !animation.poses.allFinite())
    throw Error(ErrorCode::InvalidInput, "the animation has NaN or infinite coordinates");

  const RefineOptions& r = options.refine;
  if (r.max_iterations == 0 && (r.rigid || r.max_influences > 0 || r.solve_rest))
    throw Error(ErrorCode::InvalidArgument,
                "--rigid, --max-influences and --solve-rest work inside the refinement; do not turn it off");

  FitResult result;
  result.warnings = describe_degenerate(animation, H);
  if (H > 3 * P + 1)
    result.warnings.push_back("--handles " + std::to_string(H) + " is more than the " + std::to_string(3 * P + 1) +
                              " handles that " + std::to_string(P) + " poses can tell apart (3P + 1); the extra " +
                              "handles are redundant. Try --handles " + std::to_string(3 * P + 1) + " or fewer.");

  bool stop = false;
  auto relay = [&](const Progress& event) {
    if (progress && !progress(event)) stop = true;
    return !stop;
  };

  // Normalise: centre on the rest bounding box, unit diagonal.
  const Eigen::Vector3d lo = animation.rest.colwise().minCoeff(), hi = animation.rest.colwise().maxCoeff();
  const Eigen::Vector3d centre = (lo + hi) / 2;
  const double diag = (hi - lo).stableNorm();
  const double scale = diag > 0 ? diag : 1.0;
  Animation unit;
  unit.rest = (animation.rest.rowwise() - centre.transpose()) / scale;
  unit.faces = animation.faces;
  unit.poses = (animation.poses - centre.replicate(P, n)) / scale;

  auto t = std::chrono::steady_clock::now();
  // With Step 2's coarse phase, Step 2 uses Step 1's transforms of the coarse vertices only.
  const std::vector<int> coarse = coarse_vertices(n, P, options.closest_flat.subsample_vertices, H);
  // (Step 1's 12P transforms per vertex are freed as soon as Step 2 is done with them.)
  VertexTransformsResult step1 = estimate_vertex_transforms(unit, options.vertex_transforms, coarse);
  result.seconds_vertex_transforms = seconds_since(t);
  relay(Progress{"vertex_transforms", "per-vertex transforms estimated", -1, -1.0, result.seconds_vertex_transforms});

  t = std::chrono::steady_clock::now();
  ClosestFlatResult step2 = fit_closest_flat(unit, step1.transforms, step1.errors, H, options.closest_flat, relay);
  step1 = {};
  result.seconds_closest_flat = seconds_since(t);
  result.flat_iterations = step2.iterations;
  result.flat_coarse_iterations = step2.coarse_iterations;
  result.start_fraction = step2.start_fraction;
  auto e_rms = [&](double squared) { return 1000.0 * std::sqrt(squared / (3.0 * n * P)) * 2.0; };  // unit diagonal
  for (double h : step2.history) result.flat_history.push_back(e_rms(h));
  result.flat_e_rms = e_rms(step2.squared_error);
  relay(Progress{"closest_flat", "flat fitted", step2.iterations, result.flat_e_rms, result.seconds_closest_flat});

  t = std::chrono::steady_clock::now();
  int sweeps = 0;
  auto count_sweeps = [&](const Progress& event) {
    sweeps = std::max(sweeps, event.iteration);
    return relay(event);
  };
  result.rig = simplex_rig(step2.flat, step2.coords, options.simplex, count_sweeps);
  step2.coords = Eigen::MatrixXd();  // (H by N; no longer needed)
  result.simplex_sweeps = sweeps;
  result.seconds_simplex = seconds_since(t);
  {
    Rig unrefined = result.rig;
    denormalize_transforms(unrefined.transforms, centre, scale);
    result.unrefined_metrics = compare_to_rig(animation.rest, animation.poses, unrefined);
  }
  relay(Progress{"simplex", "simplex found", sweeps, result.unrefined_metrics.e_rms, result.seconds_simplex});

  const RefineOptions& refine = options.refine;
  if (refine.max_iterations > 0 && !stop) {
    t = std::chrono::steady_clock::now();
    RefineResult refined = refine_rig(unit, result.rig, refine, relay);
    result.seconds_refine = seconds_since(t);
    result.refine_iterations = refined.iterations;
    for (double h : refined.history) result.refine_history.push_back(e_rms(h));
    for (double h : refined.placement_history) result.refine_placement_history.push_back(e_rms(h));
    const double refined_e_rms =
        compare_to_rig(unit.rest, unit.poses, refined.rig).e_rms;
    // The plain refinement cannot make the error worse; guard against rounding all the same.
    const bool unconstrained = !refine.rigid && refine.max_influences == 0 && refine.smoothness == 0;
    if (!unconstrained || refined_e_rms <= result.unrefined_metrics.e_rms) result.rig = std::move(refined.rig);
    relay(Progress{"refine", "rig refined", refined.iterations, refined_e_rms, result.seconds_refine});
  }
  result.stopped_early = stop || step2.stopped_early;

  if (!result.rig.weights.allFinite() || !result.rig.transforms.allFinite() || !result.rig.rest.allFinite())
    throw Error(ErrorCode::Numerical, "the solve produced non-finite values (please report this input)");
  denormalize_transforms(result.rig.transforms, centre, scale);
  if (result.rig.rest.size() > 0) result.rig.rest = (result.rig.rest * scale).rowwise() + centre.transpose();
  result.metrics = compare_to_rig(animation.rest, animation.poses, result.rig);
  return result;
}

}  // namespace hyperskin
