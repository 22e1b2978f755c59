// hyperskin eval: a rig (fitted, or a known one) measured against an animation.
#include <hyperskin/io/animation.h>
#include <hyperskin/io/npy.h>
#include <hyperskin/io/staging.h>
#include <hyperskin/io/report.h>
#include <hyperskin/io/rig.h>
#include <hyperskin/metrics.h>

#include <algorithm>
#include <cstdio>

#include "command_util.h"
#include "commands.h"

namespace hyperskin::app {

Rig read_rig_for(const std::string& path, const Animation& animation) {
  const int n = animation.num_vertices(), P = animation.num_poses();
  Rig rig = io::read_rig(path, animation.pose_names);
  if (rig.num_vertices() != n)
    throw Error(ErrorCode::InvalidInput, path + ": the rig has " + std::to_string(rig.num_vertices()) +
                                             " vertices, the animation " + std::to_string(n));
  if (rig.num_poses() != P)
    throw Error(ErrorCode::InvalidInput, path + ": the rig has " + std::to_string(rig.num_poses()) +
                                             " poses, the animation " + std::to_string(P));
  return rig;
}

int run_eval(const EvalArgs& args, const CommonArgs& common) {
  return run_guarded([&] {
    set_threads(common.threads);
    const Animation animation = io::read_animation(args.input.inputs, args.input.source);
    const int n = animation.num_vertices(), P = animation.num_poses();
    const Rig rig = read_rig_for(args.rig, animation);
    const int H = rig.num_handles();
    const Metrics m = compare_to_rig(animation.rest, animation.poses, rig);
    if (!args.per_vertex.empty()) {
      io::StagedFile out("--per-vertex", args.per_vertex, /*force=*/true, input_files(args.input));
      const Eigen::VectorXd distances = m.vertex_rms * m.diagonal;
      io::write_npy(out.path(), {n}, distances.data());
      out.commit();
    }
    if (args.json) {
      std::printf("%s\n", io::metrics_json(m, rig, n, P).c_str());
      return static_cast<int>(kOk);
    }
    const WeightStats ws = weight_stats(rig.weights);
    std::printf("vertices %d  poses %d  handles %d\n", n, P, H);
    std::printf("E_RMS            %.6g\n", m.e_rms);
    std::printf("KG error         %.6g %%\n", m.kg_error);
    std::printf("RMS distance     %.6g  (%.6g · diagonal)\n", m.rms_distance * m.diagonal, m.rms_distance);
    std::printf("max distance     %.6g  (%.6g · diagonal)\n", m.max_distance * m.diagonal, m.max_distance);
    const VertexErrorStats v = vertex_error_stats(m.vertex_rms);
    std::printf("vertex RMS       median %.6g  90%% %.6g  99%% %.6g  max %.6g (· diagonal)\n", v.median, v.p90, v.p99,
                v.max);
    const auto worst = std::max_element(m.pose_e_rms.begin(), m.pose_e_rms.end()) - m.pose_e_rms.begin();
    std::printf("worst pose       %s (E_RMS %.6g)\n", animation.pose_names[worst].c_str(), m.pose_e_rms[worst]);
    std::printf("mean distance    %.6g  (%.6g · diagonal)\n", m.mean_distance * m.diagonal, m.mean_distance);
    std::printf("diagonal         %.6g\n", m.diagonal);
    std::printf("bpvf             %.6g\n", bits_per_vertex_frame(n, P, H));
    std::printf("weights          min %.3g  max %.3g  |row sum − 1| ≤ %.3g  non-zeros/vertex %.2f (max %d)\n", ws.min,
                ws.max, ws.max_row_sum_error, ws.mean_nonzeros, ws.max_nonzeros);
    return static_cast<int>(kOk);
  });
}

}  // namespace hyperskin::app
