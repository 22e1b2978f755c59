#include <hyperskin/io/report.h>
#include <hyperskin/version.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "detail/text_file.h"

namespace hyperskin::io {
namespace {

using nlohmann::json;

json metrics_object(const Metrics& m, const Rig& rig, int n, int P) {
  const WeightStats w = weight_stats(rig.weights);
  const VertexErrorStats v = vertex_error_stats(m.vertex_rms);
  return {{"e_rms", m.e_rms},
          {"pose_e_rms", m.pose_e_rms},
          {"vertex_rms_over_diagonal",
           {{"mean", v.mean}, {"median", v.median}, {"p90", v.p90}, {"p99", v.p99}, {"max", v.max}}},
          {"kg_error", m.kg_error},
          {"max_distance_over_diagonal", m.max_distance},
          {"mean_distance_over_diagonal", m.mean_distance},
          {"rms_distance_over_diagonal", m.rms_distance},
          {"rest_diagonal", m.diagonal},
          {"handles", rig.num_handles()},
          {"bpvf", bits_per_vertex_frame(n, P, rig.num_handles())},
          {"weights",
           {{"min", w.min},
            {"max", w.max},
            {"max_row_sum_error", w.max_row_sum_error},
            {"mean_nonzeros", w.mean_nonzeros},
            {"max_nonzeros", w.max_nonzeros},
            {"mean_above_0.1", w.mean_above_tenth}}}};
}

/// Every declared option (options.h), under its section, as the fit ran with it (effective_options).
json parameters_object(const FitOptions& given) {
  json out = json::object();
  const FitOptions options = effective_options(given);
  for_each_option(options, [&](std::string_view section, const OptionInfo& info, auto value) {
    json& place = section.empty() ? out : out[std::string(section)];
    place[std::string(info.name)] = *value;
  });
  return out;
}

}  // namespace

std::string metrics_json(const Metrics& metrics, const Rig& rig, int vertices, int poses) {
  return metrics_object(metrics, rig, vertices, poses).dump(2);
}

std::string fit_report_json(const Animation& animation, const FitOptions& options, const FitResult& result,
                            const RunInfo& run) {
  const int n = animation.num_vertices(), P = animation.num_poses();
  const Rig& rig = result.rig;
  json inputs = {{"vertices", n}, {"faces", animation.faces.rows()}, {"pose_count", P}};
  if (!run.rest.empty()) inputs["rest"] = run.rest;
  if (!run.poses.empty()) inputs["poses"] = run.poses;
  if (!animation.pose_names.empty()) {
    inputs["first_pose"] = animation.pose_names.front();
    inputs["last_pose"] = animation.pose_names.back();
  }
  if (animation.frames_per_second > 0) inputs["frames_per_second"] = animation.frames_per_second;
  if (!animation.times.empty()) inputs["times"] = animation.times;
  if (!animation.mesh_names.empty()) {
    json meshes = json::array();
    for (size_t k = 0; k < animation.mesh_names.size() && k + 1 < animation.mesh_offsets.size(); ++k)
      meshes.push_back({{"name", animation.mesh_names[k]},
                        {"first_vertex", animation.mesh_offsets[k]},
                        {"vertices", animation.mesh_offsets[k + 1] - animation.mesh_offsets[k]}});
    inputs["meshes"] = meshes;
  }
  if (animation.texcoords.rows() > 0) inputs["texture_coordinates"] = animation.texcoords.rows();
  json parameters = parameters_object(options);
  if (!run.preset.empty()) parameters["preset"] = run.preset;
  if (run.time_limit > 0) parameters["time_limit"] = run.time_limit;
  json seconds = {{"vertex_transforms", result.seconds_vertex_transforms},
                  {"closest_flat", result.seconds_closest_flat},
                  {"simplex", result.seconds_simplex},
                  {"refine", result.seconds_refine}};
  if (rig.has_skeleton()) seconds["skeleton"] = result.seconds_skeleton;
  if (run.seconds_read > 0) seconds["read"] = run.seconds_read;
  if (run.seconds_write > 0) seconds["write"] = run.seconds_write;
  if (run.seconds_total > 0) seconds["total"] = run.seconds_total;
  json report = {
      {"hyperskin_version", HYPERSKIN_VERSION},
      {"inputs", inputs},
      {"parameters", parameters},
      {"threads_used", options.threads > 0 ? options.threads : omp_get_max_threads()},
      {"seconds", seconds},
      {"closest_flat",
       {{"iterations", result.flat_iterations},
        {"coarse_iterations", result.flat_coarse_iterations},
        {"newton_steps", result.flat_newton_steps},
        {"start_fraction_used", result.start_fraction},
        {"start_used", result.start},
        {"rows", result.flat_rows},
        {"left_out_e_rms", result.flat_left_out_e_rms},
        {"e_rms", result.flat_e_rms},
        {"e_rms_history", result.flat_history}}},
      {"simplex", {{"sweeps", result.simplex_sweeps}}},
      {"refine",
       {{"iterations", result.refine_iterations},
        {"e_rms_before", result.unrefined_metrics.e_rms},
        {"e_rms_after", result.metrics.e_rms},
        {"solved_rest", rig.rest.size() > 0},
        {"objective_history", result.refine_history},
        {"placement_objective_history", result.refine_placement_history},
        {"newton_objective_history", result.refine_newton_history}}},
      {"stopped_early", result.stopped_early},
      {"warnings", result.warnings},
      {"metrics", metrics_object(result.metrics, rig, n, P)}};
  if (result.fewer_handles > 0)  // (only where it applies, as handle_search and skeleton)
    report["closest_flat"]["fewer_handles"] = {{"handles", result.fewer_handles},
                                               {"e_rms", result.fewer_handles_e_rms}};
  if (result.exact_handles > 0) report["refine"]["exact_handles"] = result.exact_handles;  // (only where it applies)
  if (!result.refit_without_extra_starts.empty())  // (only where it applies)
    report["closest_flat"]["refit_without_extra_starts"] = result.refit_without_extra_starts;
  if (!result.rigid_retry.empty()) report["refine"]["rigid_retry"] = result.rigid_retry;  // (only where it applies)
  if (!result.extra_handle_retry.empty()) report["refine"]["extra_handle_retry"] = result.extra_handle_retry;
  if (!result.affine_retry.empty()) report["refine"]["affine_retry"] = result.affine_retry;
  if (!run.command_line.empty()) report["command_line"] = run.command_line;
  if (run.target_error > 0) {
    json steps = json::array();
    for (const HandleSearchStep& s : run.handle_search)
      steps.push_back({{"handles", s.handles}, {"e_rms", s.e_rms}, {"seconds", s.seconds}});
    report["handle_search"] = {{"target_error", run.target_error}, {"fits", steps}, {"chosen_handles", rig.num_handles()}};
  }
  if (!animation.clip_names.empty() && animation.clip_offsets.size() == animation.clip_names.size() + 1) {
    // Each clip's pose range and E_RMS (the RMS of its poses' E_RMS, which share one normalisation).
    json clips = json::array();
    const std::vector<double>& pose_e_rms = result.metrics.pose_e_rms;
    for (size_t k = 0; k < animation.clip_names.size(); ++k) {
      const int first = animation.clip_offsets[k], count = animation.clip_offsets[k + 1] - first;
      double sum = 0;
      for (int p = first; p < first + count && p < static_cast<int>(pose_e_rms.size()); ++p)
        sum += pose_e_rms[p] * pose_e_rms[p];
      clips.push_back({{"name", animation.clip_names[k]},
                       {"first_pose", first},
                       {"poses", count},
                       {"e_rms", count > 0 ? std::sqrt(sum / count) : 0.0}});
    }
    report["clips"] = clips;
  }
  if (rig.has_skeleton()) {
    // The skeleton: each bone's parent, joint and joint drift; its error next to the free rigid rig's.
    json bones = json::array();
    for (int j = 0; j < rig.num_handles(); ++j) {
      json bone = {{"handle", j},
                   {"parent", rig.parents[j]},
                   {"joint", {rig.joints(j, 0), rig.joints(j, 1), rig.joints(j, 2)}}};
      if (j < static_cast<int>(result.joint_drift.size())) bone["joint_drift"] = result.joint_drift[j];
      bones.push_back(bone);
    }
    report["skeleton"] = {{"bones", bones},
                          {"roots", std::count(rig.parents.begin(), rig.parents.end(), -1)},
                          {"fixed_bone_lengths", !options.skeleton.free_bone_lengths},
                          {"passes", result.skeleton_passes},
                          {"rigid_e_rms", result.rigid_metrics.e_rms},
                          {"e_rms", result.metrics.e_rms}};
  }
  if (!run.kept_half.empty()) {
    report["existing_rig"] = {{"kept", run.kept_half},
                              {"file", run.kept_from},
                              {"solved", run.kept_half == "weights"          ? "transforms"
                                         : run.locked_handles.empty()        ? "weights"
                                                                             : "weights and the unlocked transforms"},
                              {"sweeps", result.refine_iterations}};
    if (!run.locked_handles.empty()) report["existing_rig"]["locked_handles"] = run.locked_handles;
  }
  if (!run.outputs.empty()) report["outputs"] = run.outputs;
  if (!run.gltf.empty()) {
    json gltf = {{"file", run.gltf},
                 {"min_weight", run.gltf_min_weight},
                 {"pruned_weights", run.gltf_pruned_weights},
                 {"root_joint", run.gltf_root_joint},
                 {"metrics", metrics_object(run.gltf_metrics, rig, n, P)}};
    if (run.frames_per_second > 0) gltf["frames_per_second"] = run.frames_per_second;
    report["gltf"] = gltf;
  }
  return report.dump(2) + "\n";
}

std::string read_fit_report_json(const std::string& path) {
  std::string text = detail::read_whole_file(path);
  json value;
  try {
    value = json::parse(text);
  } catch (const json::exception& e) {
    throw Error(ErrorCode::InvalidInput, path + ": not JSON (" + e.what() + ")");
  }
  if (!value.is_object()) throw Error(ErrorCode::InvalidInput, path + ": not a JSON object");
  return text;
}

}  // namespace hyperskin::io
