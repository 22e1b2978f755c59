// Which reader takes which input (io/animation.h), and the numpy and point-cache animations.
#include <hyperskin/io/animation.h>
#include <hyperskin/metrics.h>
#include <hyperskin/io/npy.h>
#include <hyperskin/io/obj.h>
#include <hyperskin/io/point_cache.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <filesystem>

#include "detail/text_file.h"

namespace hyperskin::io {
namespace {

namespace fs = std::filesystem;

enum class Kind { obj, scene, pc2, mdd, npy };

Kind kind_of(const std::string& path) {
  std::error_code ec;
  if (fs::is_directory(path, ec)) return Kind::obj;
  detail::check_readable(path);  // a missing file is named as such, whatever its extension
  const std::string ext = detail::extension_of(path);
  if (ext == ".pc2") return Kind::pc2;
  if (ext == ".mdd") return Kind::mdd;
  if (ext == ".npy") return Kind::npy;
  if (ext == ".obj") return Kind::obj;
  if (is_scene_file(path)) return Kind::scene;
  throw Error(ErrorCode::InvalidInput,
              path + ": not a format hyperskin reads (OBJ files or folders, .pc2, .mdd, .npy, glTF, FBX, Collada, "
                     "DirectX and the other scene formats of Assimp)");
}

/// The rest mesh of a point cache or of numpy poses: positions, faces and texture coordinates (no poses).
Animation read_rest_mesh(const AnimationSource& source) {
  const std::string& path = source.rest;
  Animation rest;
  switch (kind_of(path)) {
    case Kind::obj: {
      ObjMesh mesh = read_obj(path);
      rest.rest = std::move(mesh.vertices);
      rest.faces = std::move(mesh.faces);
      rest.texcoords = std::move(mesh.texcoords);
      rest.face_texcoords = std::move(mesh.face_texcoords);
      break;
    }
    case Kind::scene: {
      SceneOptions mesh_only;
      mesh_only.meshes = source.scene.meshes;
      rest = read_scene_rest(path, mesh_only);
      break;
    }
    case Kind::npy: {
      const NpyArray a = read_npy(path);
      if (a.shape.size() != 2 || a.shape[1] != 3 || a.shape[0] < 1)
        throw Error(ErrorCode::InvalidInput, path + ": a rest pose must be an N by 3 array");
      rest.rest = Eigen::Map<const Eigen::Matrix<double, -1, 3, Eigen::RowMajor>>(a.data.data(), a.shape[0], 3);
      if (!rest.rest.allFinite()) throw Error(ErrorCode::InvalidInput, path + ": NaN or infinite positions");
      break;
    }
    default:
      throw Error(ErrorCode::InvalidInput, path + ": a rest pose must be an OBJ, a scene file or an N by 3 .npy");
  }
  rest.poses.resize(0, rest.rest.rows());
  return rest;
}

/// F by 3 faces from a .npy file, checked against N vertices.
Eigen::MatrixXi read_faces(const std::string& path, Eigen::Index vertices) {
  const NpyArray a = read_npy(path);
  if (a.shape.size() != 2 || a.shape[1] != 3)
    throw Error(ErrorCode::InvalidInput, path + ": faces must be an F by 3 array");
  Eigen::MatrixXi faces(a.shape[0], 3);
  for (std::int64_t f = 0; f < a.shape[0]; ++f)
    for (int c = 0; c < 3; ++c) {
      const double v = a.data[3 * f + c];
      if (!(v >= 0 && v < static_cast<double>(vertices) && v == std::floor(v)))
        throw Error(ErrorCode::InvalidInput, path + ": face " + std::to_string(f) + " has an index that is not one of the " +
                                                 std::to_string(vertices) + " vertices (0-based)");
      faces(f, c) = static_cast<int>(v);
    }
  return faces;
}

/// Gives the poses their times from the frame rate, if one is known.
void set_times(Animation& a, double fps) {
  if (fps <= 0) return;
  a.frames_per_second = fps;
  a.times.clear();
  for (int p = 0; p < a.num_poses(); ++p) a.times.push_back(p / fps);
}

/// Names "0001", "0002", ... (or the given frame numbers).
std::vector<std::string> frame_names(int count, const std::vector<double>& frames = {}) {
  std::vector<std::string> names;
  for (int p = 0; p < count; ++p) {
    char name[32];
    std::snprintf(name, sizeof name, "%04lld",
                  frames.empty() ? static_cast<long long>(p + 1) : std::llround(frames[static_cast<size_t>(p)]));
    names.emplace_back(name);
  }
  return names;
}

/// The rest pose of a cache or of numpy poses, checked against the poses' vertex count.
Animation with_rest(const AnimationSource& source, Eigen::MatrixXd poses, const std::string& input) {
  Animation a = read_rest_mesh(source);
  if (a.rest.rows() != poses.cols())
    throw Error(ErrorCode::InvalidInput, input + ": " + std::to_string(poses.cols()) + " points, but the rest pose " +
                                             source.rest + " has " + std::to_string(a.rest.rows()) + " vertices");
  a.poses = std::move(poses);
  return a;
}

}  // namespace

Animation read_animation(const std::vector<std::string>& inputs, const AnimationSource& source,
                         std::vector<std::string>* warnings) {
  if (inputs.empty()) throw Error(ErrorCode::InvalidInput, "no input given");
  std::vector<Kind> kinds;
  for (const std::string& in : inputs) kinds.push_back(kind_of(in));
  const Kind kind = kinds.front();
  if (kinds.size() > 1)
    for (size_t k = 0; k < inputs.size(); ++k)
      if (kinds[k] != Kind::obj || kind != Kind::obj)
        throw Error(ErrorCode::InvalidInput, inputs[k] + ": a scene file, point cache or .npy must be the only input "
                                                         "(several inputs are OBJ files or folders)");
  const SceneOptions& scene = source.scene;
  const bool scene_rest = !source.rest.empty() && kind_of(source.rest) == Kind::scene;
  if (kind != Kind::scene && (!scene.take.empty() || !scene.frames.empty() || (!scene.meshes.empty() && !scene_rest)))
    throw Error::about_options(std::string(!scene.take.empty() ? "{take}" : !scene.frames.empty() ? "{frames}" : "{mesh}") +
                               " applies to scene files (FBX, glTF, Collada, ...), not to " + inputs.front());
  if (!source.faces.empty() && kind != Kind::npy)
    throw Error::about_options("{faces} applies to .npy poses or rest poses, not to " + inputs.front());
  if (!(scene.frames_per_second >= 0) || !std::isfinite(scene.frames_per_second))
    throw Error::about_options("{fps} must be a positive number");

  Animation a;
  switch (kind) {
    case Kind::obj:
      if (!source.rest.empty() && kind_of(source.rest) != Kind::obj)
        throw Error(ErrorCode::InvalidInput, source.rest + ": OBJ poses need an OBJ rest pose");
      a = read_obj_animation(source.rest, inputs, warnings);
      set_times(a, scene.frames_per_second);
      return a;
    case Kind::scene: {
      a = read_scene(inputs.front(), scene, warnings);
      if (!source.rest.empty()) {
        Animation rest = read_rest_mesh(source);
        if (rest.rest.rows() != a.rest.rows())
          throw Error(ErrorCode::InvalidInput, inputs.front() + ": " + std::to_string(a.rest.rows()) +
                                                   " vertices, but the rest pose " + source.rest + " has " +
                                                   std::to_string(rest.rest.rows()));
        a.rest = std::move(rest.rest);
      }
      return a;
    }
    case Kind::pc2:
    case Kind::mdd: {
      if (source.rest.empty())
        throw Error::about_options(inputs.front() +
                                   ": a point cache holds no faces; give the mesh it animates with {rest} (an OBJ or a "
                                   "scene file)");
      PointCache cache = kind == Kind::pc2 ? read_pc2(inputs.front()) : read_mdd(inputs.front());
      a = with_rest(source, std::move(cache.poses), inputs.front());
      a.pose_names = frame_names(a.num_poses(), cache.frames);
      if (!cache.times.empty()) {
        a.times = cache.times;
        // The frame rate, when the times are evenly spaced.
        const int P = a.num_poses();
        if (P >= 2) {
          const double step = (a.times.back() - a.times.front()) / (P - 1);
          bool even = step > 0;
          for (int p = 1; p < P && even; ++p) even = std::abs(a.times[p] - a.times[p - 1] - step) <= 1e-4 * step;
          if (even) a.frames_per_second = 1.0 / step;
        }
      }
      if (scene.frames_per_second > 0) set_times(a, scene.frames_per_second);
      return a;
    }
    case Kind::npy: {
      const NpyArray array = read_npy(inputs.front());
      if (array.shape.size() != 3 || array.shape[2] != 3 || array.shape[0] < 1 || array.shape[1] < 1)
        throw Error(ErrorCode::InvalidInput, inputs.front() + ": poses must be a P by N by 3 array (frame, vertex, xyz)");
      const std::int64_t P = array.shape[0], n = array.shape[1];
      if (P > (1 << 28) || n > (1 << 28)) throw Error(ErrorCode::InvalidInput, inputs.front() + ": too large");
      Eigen::MatrixXd poses(3 * P, n);
      for (std::int64_t p = 0; p < P; ++p)
        for (std::int64_t i = 0; i < n; ++i)
          for (int c = 0; c < 3; ++c) poses(3 * p + c, i) = array.data[(p * n + i) * 3 + c];
      if (!poses.allFinite()) throw Error(ErrorCode::InvalidInput, inputs.front() + ": NaN or infinite positions");
      if (!source.rest.empty()) {
        a = with_rest(source, std::move(poses), inputs.front());
      } else {
        // As with OBJ files: the first pose is the rest pose.
        if (P < 2) throw Error(ErrorCode::InvalidInput, inputs.front() + ": one pose only, and no rest pose (--rest)");
        a.rest = poses.topRows(3).transpose();
        a.poses = poses.bottomRows(3 * (P - 1));
      }
      if (!source.faces.empty()) a.faces = read_faces(source.faces, a.rest.rows());
      a.pose_names = frame_names(a.num_poses());
      set_times(a, scene.frames_per_second);
      return a;
    }
  }
  return a;
}

}  // namespace hyperskin::io

namespace hyperskin::io {

Animation read_clips(const std::vector<std::string>& paths, const AnimationSource& source,
                     std::vector<std::string>* warnings) {
  if (paths.size() < 2) throw Error(ErrorCode::InvalidArgument, "several clips need at least two paths");
  Animation all;
  std::vector<Animation> clips;
  for (const std::string& path : paths) {
    // The clip's name: its file's stem, or its folder's name (a trailing separator ignored).
    fs::path p(path);
    if (p.filename().empty()) p = p.parent_path();
    std::string name = fs::is_directory(p) ? p.filename().string() : p.stem().string();
    if (name.empty()) name = "clip";
    const std::string base = name;
    for (int k = 2; std::find(all.clip_names.begin(), all.clip_names.end(), name) != all.clip_names.end(); ++k)
      name = base + "_" + std::to_string(k);
    std::vector<std::string> clip_warnings;
    clips.push_back(read_animation({path}, source, &clip_warnings));
    if (warnings)
      for (const std::string& w : clip_warnings) warnings->push_back("clip " + name + ": " + w);
    all.clip_names.push_back(name);
  }
  const Animation& first = clips.front();
  const double diagonal = bounding_box_diagonal(first.rest);
  int poses = 0;
  for (size_t k = 0; k < clips.size(); ++k) {
    const Animation& c = clips[k];
    if (c.num_vertices() != first.num_vertices())
      throw Error(ErrorCode::InvalidInput, "clip " + all.clip_names[k] + " (" + paths[k] + "): " +
                                               std::to_string(c.num_vertices()) + " vertices, but clip " +
                                               all.clip_names[0] + " has " + std::to_string(first.num_vertices()));
    if ((c.rest - first.rest).cwiseAbs().maxCoeff() > 1e-9 * (diagonal > 0 ? diagonal : 1.0))
      throw Error(ErrorCode::InvalidInput, "clip " + all.clip_names[k] + " (" + paths[k] + "): its rest pose differs from clip " +
                                               all.clip_names[0] + "'s (the clips share one skin: give the rest pose "
                                               "with --rest)");
    poses += c.num_poses();
  }
  all.rest = first.rest;
  all.faces = first.faces;
  all.texcoords = first.texcoords;
  all.face_texcoords = first.face_texcoords;
  all.mesh_names = first.mesh_names;
  all.mesh_offsets = first.mesh_offsets;
  all.frames_per_second = first.frames_per_second;
  all.poses.resize(3 * poses, first.num_vertices());
  const bool timed = std::all_of(clips.begin(), clips.end(), [](const Animation& c) { return !c.times.empty(); });
  all.clip_offsets.push_back(0);
  for (size_t k = 0; k < clips.size(); ++k) {
    const Animation& c = clips[k];
    all.poses.middleRows(3 * all.clip_offsets.back(), 3 * c.num_poses()) = c.poses;
    for (const std::string& pose : c.pose_names) all.pose_names.push_back(all.clip_names[k] + "/" + pose);
    if (timed) all.times.insert(all.times.end(), c.times.begin(), c.times.end());
    all.clip_offsets.push_back(all.clip_offsets.back() + c.num_poses());
  }
  return all;
}

}  // namespace hyperskin::io
