// The glTF 2.0 reader of io/scene.h: a scene's meshes evaluated over one of its animations (skins, morph-target
// weights, node transforms), with tinygltf parsing the file.
#include <hyperskin/io/scene.h>
#include <tiny_gltf.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <functional>
#include <map>

#include "detail/scene_frames.h"
#include "detail/scene_readers.h"
#include "detail/text_file.h"

namespace hyperskin::io {
namespace {

using Matrix4 = Eigen::Matrix4d;

/// Images are not needed (and not decoded): tinygltf's callback that accepts every image as it is.
bool skip_image(tinygltf::Image*, const int, std::string*, std::string*, int, int, const unsigned char*, int, void*) {
  return true;
}

class GltfScene {
 public:
  GltfScene(tinygltf::Model model, std::string file) : model_(std::move(model)), file_(std::move(file)) {}

  Animation read(const SceneOptions& options, bool rest_only, std::vector<std::string>* warnings);

 private:
  [[noreturn]] void fail(const std::string& what) const { throw Error(ErrorCode::InvalidInput, file_ + ": " + what); }

  /// An accessor's values as doubles, one row per element (count by components); normalized integers mapped to
  /// [0, 1] (or [−1, 1]); sparse accessors applied.
  Eigen::MatrixXd accessor(int index, const std::string& what) const;

  /// The node's transform in its parent (default TRS or matrix), with the animated values at time t (if sampling).
  Matrix4 local(int node, const std::map<int, Eigen::Vector3d>& t, const std::map<int, Eigen::Quaterniond>& r,
                const std::map<int, Eigen::Vector3d>& s) const;

  /// Global transforms of every node, from the scene roots down.
  std::vector<Matrix4> globals(const std::vector<int>& roots, const std::map<int, Eigen::Vector3d>& t,
                               const std::map<int, Eigen::Quaterniond>& r,
                               const std::map<int, Eigen::Vector3d>& s) const;

  tinygltf::Model model_;
  std::string file_;
};

Eigen::MatrixXd GltfScene::accessor(int index, const std::string& what) const {
  if (index < 0 || index >= static_cast<int>(model_.accessors.size()))
    fail(what + ": accessor " + std::to_string(index) + " does not exist");
  const tinygltf::Accessor& a = model_.accessors[index];
  const int components = tinygltf::GetNumComponentsInType(static_cast<uint32_t>(a.type));
  const int size = tinygltf::GetComponentSizeInBytes(static_cast<uint32_t>(a.componentType));
  if (components <= 0 || size <= 0) fail(what + ": accessor " + std::to_string(index) + " has an unknown type");
  if (a.count > (1u << 28)) fail(what + ": accessor " + std::to_string(index) + " has too many elements");
  Eigen::MatrixXd out = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(a.count), components);
  // Reads `count` elements of `type` from a buffer view into rows of out (or into the rows `rows` lists).
  auto read_view = [&](int view_index, size_t offset, int component_type, size_t count, int stride_override,
                       const std::function<void(size_t, int, double)>& store) {
    if (view_index < 0 || view_index >= static_cast<int>(model_.bufferViews.size()))
      fail(what + ": buffer view " + std::to_string(view_index) + " does not exist");
    const tinygltf::BufferView& view = model_.bufferViews[view_index];
    if (view.buffer < 0 || view.buffer >= static_cast<int>(model_.buffers.size()))
      fail(what + ": buffer " + std::to_string(view.buffer) + " does not exist");
    const std::vector<unsigned char>& data = model_.buffers[view.buffer].data;
    const int csize = tinygltf::GetComponentSizeInBytes(static_cast<uint32_t>(component_type));
    if (csize <= 0) fail(what + ": unknown component type " + std::to_string(component_type));
    const size_t element = static_cast<size_t>(csize) * stride_override;
    const size_t stride = view.byteStride > 0 ? view.byteStride : element;
    if (count == 0) return;
    const size_t begin = view.byteOffset + offset, need = stride * (count - 1) + element;
    if (view.byteOffset > data.size() || view.byteLength > data.size() - view.byteOffset || offset > view.byteLength ||
        need > view.byteLength - offset || begin + need > data.size())
      fail(what + ": accessor " + std::to_string(index) + " reads past the end of its buffer");
    for (size_t k = 0; k < count; ++k)
      for (int c = 0; c < stride_override; ++c) {
        const unsigned char* p = data.data() + begin + k * stride + static_cast<size_t>(c) * csize;
        double v = 0;
        switch (component_type) {
          case TINYGLTF_COMPONENT_TYPE_FLOAT: {
            float f;
            std::memcpy(&f, p, 4);
            v = f;
            break;
          }
          case TINYGLTF_COMPONENT_TYPE_DOUBLE: {
            std::memcpy(&v, p, 8);
            break;
          }
          case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE:
            v = a.normalized && stride_override == components ? *p / 255.0 : *p;
            break;
          case TINYGLTF_COMPONENT_TYPE_BYTE: {
            const double b = static_cast<signed char>(*p);
            v = a.normalized && stride_override == components ? std::max(b / 127.0, -1.0) : b;
            break;
          }
          case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: {
            std::uint16_t u;
            std::memcpy(&u, p, 2);
            v = a.normalized && stride_override == components ? u / 65535.0 : u;
            break;
          }
          case TINYGLTF_COMPONENT_TYPE_SHORT: {
            std::int16_t u;
            std::memcpy(&u, p, 2);
            v = a.normalized && stride_override == components ? std::max(u / 32767.0, -1.0) : u;
            break;
          }
          case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT: {
            std::uint32_t u;
            std::memcpy(&u, p, 4);
            v = u;
            break;
          }
          case TINYGLTF_COMPONENT_TYPE_INT: {
            std::int32_t u;
            std::memcpy(&u, p, 4);
            v = u;
            break;
          }
          default:
            fail(what + ": unknown component type " + std::to_string(component_type));
        }
        store(k, c, v);
      }
  };
  if (a.bufferView >= 0)
    read_view(a.bufferView, a.byteOffset, a.componentType, a.count, components,
              [&](size_t k, int c, double v) { out(static_cast<Eigen::Index>(k), c) = v; });
  if (a.sparse.isSparse) {
    if (a.sparse.count < 0 || static_cast<size_t>(a.sparse.count) > a.count)
      fail(what + ": sparse accessor " + std::to_string(index) + " has more entries than elements");
    std::vector<size_t> rows(static_cast<size_t>(a.sparse.count));
    read_view(a.sparse.indices.bufferView, static_cast<size_t>(std::max(a.sparse.indices.byteOffset, 0)),
              a.sparse.indices.componentType, rows.size(), 1, [&](size_t k, int, double v) {
                if (!(v >= 0 && v < static_cast<double>(a.count)))
                  fail(what + ": sparse accessor " + std::to_string(index) + " has an index out of range");
                rows[k] = static_cast<size_t>(v);
              });
    read_view(a.sparse.values.bufferView, static_cast<size_t>(std::max(a.sparse.values.byteOffset, 0)),
              a.componentType, rows.size(), components,
              [&](size_t k, int c, double v) { out(static_cast<Eigen::Index>(rows[k]), c) = v; });
  }
  if (!out.allFinite()) fail(what + ": accessor " + std::to_string(index) + " holds NaN or infinite values");
  return out;
}

Matrix4 GltfScene::local(int index, const std::map<int, Eigen::Vector3d>& t,
                         const std::map<int, Eigen::Quaterniond>& r, const std::map<int, Eigen::Vector3d>& s) const {
  const tinygltf::Node& node = model_.nodes[index];
  const bool animated = t.count(index) || r.count(index) || s.count(index);
  if (node.matrix.size() == 16 && !animated) {
    Matrix4 m;
    for (int k = 0; k < 16; ++k) m(k % 4, k / 4) = node.matrix[k];  // column-major
    return m;
  }
  Eigen::Vector3d translation = Eigen::Vector3d::Zero(), scale = Eigen::Vector3d::Ones();
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
  if (node.translation.size() == 3) translation = Eigen::Vector3d(node.translation.data());
  if (node.scale.size() == 3) scale = Eigen::Vector3d(node.scale.data());
  if (node.rotation.size() == 4)
    rotation = Eigen::Quaterniond(node.rotation[3], node.rotation[0], node.rotation[1], node.rotation[2]);
  if (auto it = t.find(index); it != t.end()) translation = it->second;
  if (auto it = r.find(index); it != r.end()) rotation = it->second;
  if (auto it = s.find(index); it != s.end()) scale = it->second;
  if (rotation.norm() > 0) rotation.normalize();
  Matrix4 m = Matrix4::Identity();
  m.topLeftCorner<3, 3>() = rotation.toRotationMatrix() * scale.asDiagonal();
  m.topRightCorner<3, 1>() = translation;
  return m;
}

std::vector<Matrix4> GltfScene::globals(const std::vector<int>& roots, const std::map<int, Eigen::Vector3d>& t,
                                        const std::map<int, Eigen::Quaterniond>& r,
                                        const std::map<int, Eigen::Vector3d>& s) const {
  const int count = static_cast<int>(model_.nodes.size());
  std::vector<Matrix4> g(count, Matrix4::Identity());
  std::vector<char> seen(count, 0);
  std::vector<std::pair<int, Matrix4>> stack;
  for (int root : roots) stack.emplace_back(root, Matrix4::Identity());
  while (!stack.empty()) {
    const auto [node, parent] = stack.back();
    stack.pop_back();
    if (node < 0 || node >= count) fail("node " + std::to_string(node) + " does not exist");
    if (seen[node]) fail("node " + std::to_string(node) + " appears twice in the scene graph (a cycle?)");
    seen[node] = 1;
    g[node] = parent * local(node, t, r, s);
    for (int child : model_.nodes[node].children) stack.emplace_back(child, g[node]);
  }
  return g;
}

Animation GltfScene::read(const SceneOptions& options, bool rest_only, std::vector<std::string>* warnings) {
  // The animation and its sample times.
  std::vector<std::string> names;
  for (const tinygltf::Animation& a : model_.animations) names.push_back(a.name);
  const tinygltf::Animation no_animation;
  const tinygltf::Animation& anim = rest_only ? no_animation : model_.animations[detail::choose_take(names, options.take, file_)];
  struct Channel {
    int node;
    std::string path;
    std::vector<double> times;
    Eigen::MatrixXd values;  // one row per key (three per key for CUBICSPLINE: in-tangent, value, out-tangent)
    std::string interpolation;
  };
  std::vector<Channel> channels;
  std::vector<double> keys;
  for (const tinygltf::AnimationChannel& c : anim.channels) {
    if (c.target_node < 0 || c.target_node >= static_cast<int>(model_.nodes.size())) continue;
    if (c.sampler < 0 || c.sampler >= static_cast<int>(anim.samplers.size()))
      fail("animation '" + anim.name + "': sampler " + std::to_string(c.sampler) + " does not exist");
    const tinygltf::AnimationSampler& sampler = anim.samplers[c.sampler];
    Channel ch{c.target_node, c.target_path, {}, accessor(sampler.output, "animation output"),
               sampler.interpolation.empty() ? "LINEAR" : sampler.interpolation};
    const Eigen::MatrixXd input = accessor(sampler.input, "animation input");
    for (Eigen::Index k = 0; k < input.rows(); ++k) ch.times.push_back(input(k, 0));
    if (!std::is_sorted(ch.times.begin(), ch.times.end())) fail("animation input times are not increasing");
    const size_t per_key = ch.interpolation == "CUBICSPLINE" ? 3 : 1;
    if (ch.times.empty()) continue;
    if (ch.path == "weights") {
      // All morph weights of a key in one column block: values has keys·targets rows of 1 component.
      const size_t targets = ch.values.rows() / (per_key * ch.times.size());
      if (targets == 0 || targets * per_key * ch.times.size() != static_cast<size_t>(ch.values.rows()))
        fail("animation '" + anim.name + "': morph weights do not match the keyframes");
      Eigen::MatrixXd reshaped(static_cast<Eigen::Index>(per_key * ch.times.size()), static_cast<Eigen::Index>(targets));
      for (Eigen::Index k = 0; k < reshaped.rows(); ++k)
        for (Eigen::Index m = 0; m < reshaped.cols(); ++m) reshaped(k, m) = ch.values(k * reshaped.cols() + m, 0);
      ch.values = std::move(reshaped);
    } else if (static_cast<size_t>(ch.values.rows()) != per_key * ch.times.size()) {
      fail("animation '" + anim.name + "': " + ch.path + " values do not match the keyframes");
    }
    if ((ch.path == "translation" || ch.path == "scale") && ch.values.cols() != 3)
      fail("animation '" + anim.name + "': " + ch.path + " values are not 3-vectors");
    if (ch.path == "rotation" && ch.values.cols() != 4)
      fail("animation '" + anim.name + "': rotation values are not quaternions");
    keys.insert(keys.end(), ch.times.begin(), ch.times.end());
    channels.push_back(std::move(ch));
  }
  if (channels.empty() && !rest_only) fail("animation '" + anim.name + "' animates nothing");
  const detail::FrameSelection frames = rest_only ? detail::FrameSelection{} : detail::select_frames(keys, options, file_);

  // One channel's value at time t (a row).
  auto value_at = [&](const Channel& ch, double t) -> Eigen::RowVectorXd {
    const auto& times = ch.times;
    const size_t n = times.size();
    const bool cubic = ch.interpolation == "CUBICSPLINE";
    auto key = [&](size_t k) -> Eigen::RowVectorXd { return ch.values.row(cubic ? 3 * k + 1 : k); };
    if (t <= times.front()) return key(0);
    if (t >= times.back()) return key(n - 1);
    const size_t k = static_cast<size_t>(std::upper_bound(times.begin(), times.end(), t) - times.begin()) - 1;
    const double dt = times[k + 1] - times[k], s = dt > 0 ? (t - times[k]) / dt : 0;
    if (ch.interpolation == "STEP" || dt <= 0) return key(k);
    if (cubic) {
      const double s2 = s * s, s3 = s2 * s;
      Eigen::RowVectorXd v = (2 * s3 - 3 * s2 + 1) * key(k) + (s3 - 2 * s2 + s) * dt * ch.values.row(3 * k + 2) +
                             (-2 * s3 + 3 * s2) * key(k + 1) + (s3 - s2) * dt * ch.values.row(3 * (k + 1));
      if (ch.path == "rotation") v.normalize();
      return v;
    }
    if (ch.path == "rotation") {
      const Eigen::RowVectorXd a = key(k), b = key(k + 1);
      const Eigen::Quaterniond qa(a(3), a(0), a(1), a(2)), qb(b(3), b(0), b(1), b(2));
      const Eigen::Quaterniond q = detail::slerp_short(qa.normalized(), qb.normalized(), s);
      return Eigen::RowVector4d(q.x(), q.y(), q.z(), q.w());
    }
    return (1 - s) * key(k) + s * key(k + 1);
  };

  // The nodes with meshes in the scene, in depth-first order.
  std::vector<int> roots;
  if (!model_.scenes.empty()) {
    const int scene = model_.defaultScene >= 0 && model_.defaultScene < static_cast<int>(model_.scenes.size())
                          ? model_.defaultScene
                          : 0;
    roots = model_.scenes[scene].nodes;
  } else {
    std::vector<char> child(model_.nodes.size(), 0);
    for (const tinygltf::Node& n : model_.nodes)
      for (int c : n.children)
        if (c >= 0 && c < static_cast<int>(child.size())) child[c] = 1;
    for (size_t k = 0; k < child.size(); ++k)
      if (!child[k]) roots.push_back(static_cast<int>(k));
  }
  std::vector<int> mesh_nodes;
  {
    std::vector<int> stack(roots.rbegin(), roots.rend());
    std::vector<char> seen(model_.nodes.size(), 0);
    while (!stack.empty()) {
      const int node = stack.back();
      stack.pop_back();
      if (node < 0 || node >= static_cast<int>(model_.nodes.size())) fail("node " + std::to_string(node) + " does not exist");
      if (seen[node]) fail("node " + std::to_string(node) + " appears twice in the scene graph (a cycle?)");
      seen[node] = 1;
      const tinygltf::Node& n = model_.nodes[node];
      if (n.mesh >= 0) {
        if (n.mesh >= static_cast<int>(model_.meshes.size())) fail("mesh " + std::to_string(n.mesh) + " does not exist");
        const std::string& mesh_name = model_.meshes[n.mesh].name;
        if (detail::is_wanted(options.meshes, n.name) || detail::is_wanted(options.meshes, mesh_name))
          mesh_nodes.push_back(node);
      }
      for (auto c = n.children.rbegin(); c != n.children.rend(); ++c) stack.push_back(*c);
    }
  }
  if (mesh_nodes.empty()) {
    if (options.meshes.empty()) fail("no meshes in the scene");
    throw Error::about_options(file_ + ": none of the meshes that {mesh} names is in the scene");
  }

  // Each mesh's primitives: base positions, faces, texcoords, morph deltas, skin influences.
  struct Piece {
    Eigen::MatrixXd base;                 // n by 3
    std::vector<Eigen::MatrixXd> deltas;  // per morph target, n by 3
    Eigen::MatrixXi faces;
    Eigen::MatrixXd texcoords;
    Eigen::MatrixXd joints, weights;  // n by 4k (skinned only)
  };
  struct MeshNode {
    int node;
    std::vector<Piece> pieces;
    std::vector<double> default_weights;
  };
  std::vector<MeshNode> nodes;
  for (int node : mesh_nodes) {
    const tinygltf::Node& n = model_.nodes[node];
    const tinygltf::Mesh& mesh = model_.meshes[n.mesh];
    MeshNode m{node, {}, n.weights.empty() ? mesh.weights : n.weights};
    for (const tinygltf::Primitive& prim : mesh.primitives) {
      const auto pos = prim.attributes.find("POSITION");
      if (pos == prim.attributes.end()) {
        if (warnings) warnings->push_back(file_ + ": a primitive of mesh '" + mesh.name + "' has no positions; skipped");
        continue;
      }
      Piece piece;
      piece.base = accessor(pos->second, "POSITION");
      if (piece.base.cols() != 3) fail("POSITION of mesh '" + mesh.name + "' is not 3-vectors");
      const Eigen::Index count = piece.base.rows();
      std::vector<int> index;
      if (prim.indices >= 0) {
        const Eigen::MatrixXd ix = accessor(prim.indices, "indices");
        for (Eigen::Index k = 0; k < ix.rows(); ++k) {
          if (!(ix(k, 0) >= 0 && ix(k, 0) < count)) fail("an index of mesh '" + mesh.name + "' is out of range");
          index.push_back(static_cast<int>(ix(k, 0)));
        }
      } else {
        for (Eigen::Index k = 0; k < count; ++k) index.push_back(static_cast<int>(k));
      }
      std::vector<int> corners;
      const int mode = prim.mode < 0 ? TINYGLTF_MODE_TRIANGLES : prim.mode;
      if (mode == TINYGLTF_MODE_TRIANGLES) {
        corners.assign(index.begin(), index.begin() + index.size() / 3 * 3);
      } else if (mode == TINYGLTF_MODE_TRIANGLE_STRIP) {
        for (size_t k = 2; k < index.size(); ++k)
          corners.insert(corners.end(), k % 2 ? std::initializer_list<int>{index[k - 1], index[k - 2], index[k]}
                                              : std::initializer_list<int>{index[k - 2], index[k - 1], index[k]});
      } else if (mode == TINYGLTF_MODE_TRIANGLE_FAN) {
        for (size_t k = 2; k < index.size(); ++k) corners.insert(corners.end(), {index[0], index[k - 1], index[k]});
      } else if (warnings && mode != TINYGLTF_MODE_POINTS) {
        warnings->push_back(file_ + ": mesh '" + mesh.name + "' has lines; its vertices are read without faces");
      }
      piece.faces = Eigen::Map<const Eigen::Matrix<int, -1, 3, Eigen::RowMajor>>(
          corners.data(), static_cast<Eigen::Index>(corners.size() / 3), 3);
      if (const auto uv = prim.attributes.find("TEXCOORD_0"); uv != prim.attributes.end()) {
        piece.texcoords = accessor(uv->second, "TEXCOORD_0");
        if (piece.texcoords.rows() != count || piece.texcoords.cols() != 2) {
          piece.texcoords.resize(0, 2);
        } else {
          piece.texcoords.col(1) = (1.0 - piece.texcoords.col(1).array()).matrix();  // glTF's v is down
        }
      }
      for (const auto& target : prim.targets) {
        const auto dp = target.find("POSITION");
        Eigen::MatrixXd delta = Eigen::MatrixXd::Zero(count, 3);
        if (dp != target.end()) delta = accessor(dp->second, "morph target POSITION");
        if (delta.rows() != count || delta.cols() != 3) fail("a morph target of mesh '" + mesh.name + "' has the wrong size");
        piece.deltas.push_back(std::move(delta));
      }
      if (n.skin >= 0) {
        for (int set = 0;; ++set) {
          const auto j = prim.attributes.find("JOINTS_" + std::to_string(set));
          const auto w = prim.attributes.find("WEIGHTS_" + std::to_string(set));
          if (j == prim.attributes.end() || w == prim.attributes.end()) break;
          const Eigen::MatrixXd js = accessor(j->second, "JOINTS"), ws = accessor(w->second, "WEIGHTS");
          if (js.rows() != count || ws.rows() != count || js.cols() != 4 || ws.cols() != 4)
            fail("JOINTS/WEIGHTS of mesh '" + mesh.name + "' have the wrong size");
          piece.joints.conservativeResize(count, piece.joints.cols() + 4);
          piece.weights.conservativeResize(count, piece.weights.cols() + 4);
          piece.joints.rightCols(4) = js;
          piece.weights.rightCols(4) = ws;
        }
      }
      m.pieces.push_back(std::move(piece));
    }
    nodes.push_back(std::move(m));
  }

  // Skins: joints and inverse bind matrices.
  std::vector<std::vector<Matrix4>> inverse_binds(model_.skins.size());
  for (size_t k = 0; k < model_.skins.size(); ++k) {
    const tinygltf::Skin& skin = model_.skins[k];
    for (int joint : skin.joints)
      if (joint < 0 || joint >= static_cast<int>(model_.nodes.size()))
        fail("skin '" + skin.name + "' has a joint that does not exist");
    inverse_binds[k].assign(skin.joints.size(), Matrix4::Identity());
    if (skin.inverseBindMatrices >= 0) {
      const Eigen::MatrixXd m = accessor(skin.inverseBindMatrices, "inverseBindMatrices");
      if (m.rows() != static_cast<Eigen::Index>(skin.joints.size()) || m.cols() != 16)
        fail("skin '" + skin.name + "' has the wrong number of inverse bind matrices");
      for (Eigen::Index j = 0; j < m.rows(); ++j)
        for (int e = 0; e < 16; ++e) inverse_binds[k][j](e % 4, e / 4) = m(j, e);
    }
  }

  // Evaluates every mesh node at one state of the animation: into column `column` of each mesh's poses (3 rows), or
  // into its rest (column −1).
  std::vector<detail::EvaluatedMesh> out(nodes.size());
  const int P = static_cast<int>(frames.times.size());
  for (size_t m = 0; m < nodes.size(); ++m) {
    Eigen::Index n = 0, f = 0;
    for (const Piece& piece : nodes[m].pieces) n += piece.base.rows(), f += piece.faces.rows();
    const tinygltf::Node& node = model_.nodes[nodes[m].node];
    out[m].name = node.name.empty() ? model_.meshes[node.mesh].name : node.name;
    out[m].rest.resize(n, 3);
    out[m].poses.resize(3 * P, n);
    out[m].faces.resize(f, 3);
    bool uv = n > 0;
    for (const Piece& piece : nodes[m].pieces) uv = uv && piece.texcoords.rows() == piece.base.rows();
    if (uv) out[m].texcoords.resize(n, 2);
    Eigen::Index at = 0, face_at = 0;
    for (const Piece& piece : nodes[m].pieces) {
      out[m].faces.middleRows(face_at, piece.faces.rows()) = piece.faces.array() + static_cast<int>(at);
      if (uv) out[m].texcoords.middleRows(at, piece.base.rows()) = piece.texcoords;
      at += piece.base.rows();
      face_at += piece.faces.rows();
    }
  }
  auto evaluate = [&](int column, double t) {
    std::map<int, Eigen::Vector3d> translation, scale;
    std::map<int, Eigen::Quaterniond> rotation;
    std::map<int, std::vector<double>> morph;
    if (column >= 0)
      for (const Channel& ch : channels) {
        const Eigen::RowVectorXd v = value_at(ch, t);
        if (ch.path == "translation") translation[ch.node] = v.transpose();
        if (ch.path == "scale") scale[ch.node] = v.transpose();
        if (ch.path == "rotation") rotation[ch.node] = Eigen::Quaterniond(v(3), v(0), v(1), v(2));
        if (ch.path == "weights") morph[ch.node] = std::vector<double>(v.data(), v.data() + v.size());
      }
    const std::vector<Matrix4> g = globals(roots, translation, rotation, scale);
    for (size_t m = 0; m < nodes.size(); ++m) {
      const MeshNode& mn = nodes[m];
      const tinygltf::Node& node = model_.nodes[mn.node];
      std::vector<double> weights = mn.default_weights;
      if (auto it = morph.find(mn.node); it != morph.end()) weights = it->second;
      // The skin's joint matrices G_joint · B⁻¹ (the node's own transform does not apply to a skinned mesh).
      std::vector<Matrix4> joint_matrices;
      const bool skinned = node.skin >= 0 && node.skin < static_cast<int>(model_.skins.size());
      if (skinned) {
        const tinygltf::Skin& skin = model_.skins[node.skin];
        for (size_t j = 0; j < skin.joints.size(); ++j) joint_matrices.push_back(g[skin.joints[j]] * inverse_binds[node.skin][j]);
      }
      Eigen::Index at = 0;
      for (const Piece& piece : mn.pieces) {
        Eigen::MatrixXd p = piece.base;
        for (size_t k = 0; k < piece.deltas.size() && k < weights.size(); ++k)
          if (weights[k] != 0) p += weights[k] * piece.deltas[k];
        for (Eigen::Index i = 0; i < p.rows(); ++i) {
          const Eigen::Vector4d v(p(i, 0), p(i, 1), p(i, 2), 1.0);
          Eigen::Vector4d x;
          if (skinned && piece.joints.cols() > 0) {
            x.setZero();
            double total = 0;
            for (Eigen::Index k = 0; k < piece.joints.cols(); ++k) {
              const double w = piece.weights(i, k);
              if (w == 0) continue;
              const double j = piece.joints(i, k);
              if (!(j >= 0 && j < static_cast<double>(joint_matrices.size())))
                fail("a joint index of mesh '" + out[m].name + "' is out of range");
              x += w * (joint_matrices[static_cast<size_t>(j)] * v);
              total += w;
            }
            if (total > 0) x /= total;  // exporters store weights rounded; glTF asks for them normalised
            else x = g[mn.node] * v;
          } else {
            x = g[mn.node] * v;
          }
          if (column < 0)
            out[m].rest.row(at + i) = x.head<3>().transpose();
          else
            out[m].poses.block<3, 1>(3 * column, at + i) = x.head<3>();
        }
        at += p.rows();
      }
    }
  };
  evaluate(-1, 0);
  for (int p = 0; p < P; ++p) evaluate(p, frames.times[p]);
  return detail::merge_meshes(out, frames, file_);
}

Animation load(const std::string& name, bool binary, std::string_view bytes, const std::string& base_dir,
               const SceneOptions& options, bool rest_only, std::vector<std::string>* warnings) {
  tinygltf::TinyGLTF loader;
  loader.SetImageLoader(skip_image, nullptr);
  tinygltf::Model model;
  std::string err, warn;
  if (bytes.size() > 0xFFFFFFFFull) throw Error(ErrorCode::InvalidInput, name + ": the file is too large for glTF");
  const bool ok =
      binary ? loader.LoadBinaryFromMemory(&model, &err, &warn, reinterpret_cast<const unsigned char*>(bytes.data()),
                                           static_cast<unsigned int>(bytes.size()), base_dir)
             : loader.LoadASCIIFromString(&model, &err, &warn, bytes.data(), static_cast<unsigned int>(bytes.size()),
                                          base_dir);
  if (!ok) {
    std::string why = detail::trim(err).empty() ? std::string("not a glTF file") : std::string(detail::trim(err));
    std::replace(why.begin(), why.end(), '\n', ' ');
    throw Error(ErrorCode::InvalidInput, name + ": " + why);
  }
  return GltfScene(std::move(model), name).read(options, rest_only, warnings);
}

}  // namespace

Animation parse_gltf_scene(std::string_view bytes, const std::string& name, const SceneOptions& options,
                           std::vector<std::string>* warnings) {
  return load(name, bytes.starts_with("glTF"), bytes, "", options, false, warnings);
}

namespace detail {

Animation read_gltf_scene(const std::string& path, const SceneOptions& options, bool rest_only,
                          std::vector<std::string>* warnings) {
  const std::string bytes = read_whole_file(path);
  std::string dir = path.substr(0, path.find_last_of('/') + 1);
  if (dir.empty()) dir = "./";
  return load(path, std::string_view(bytes).starts_with("glTF"), bytes, dir, options, rest_only, warnings);
}

}  // namespace detail

}  // namespace hyperskin::io
