// The Assimp reader of io/scene.h (FBX, Collada, DirectX .x and the other formats Assimp opens): a scene's meshes
// evaluated over one of its animations (bones, node animation, morph weights), with Assimp parsing the file.
#include <assimp/anim.h>
#include <assimp/mesh.h>
#include <assimp/postprocess.h>
#include <assimp/scene.h>
#include <hyperskin/io/scene.h>

#include <Eigen/Geometry>
#include <assimp/Importer.hpp>
#include <map>

#include "detail/scene_frames.h"
#include "detail/scene_readers.h"
#include "detail/text_file.h"

namespace hyperskin::io {
namespace {

using Matrix4 = Eigen::Matrix4d;

Matrix4 to_eigen(const aiMatrix4x4& m) {
  Matrix4 out;
  out << m.a1, m.a2, m.a3, m.a4, m.b1, m.b2, m.b3, m.b4, m.c1, m.c2, m.c3, m.c4, m.d1, m.d2, m.d3, m.d4;
  return out;
}

class AssimpScene {
 public:
  AssimpScene(const aiScene* scene, std::string file) : scene_(scene), file_(std::move(file)) {}

  Animation read(const SceneOptions& options, bool rest_only, std::vector<std::string>* warnings);

 private:
  [[noreturn]] void fail(const std::string& what) const { throw Error(ErrorCode::InvalidInput, file_ + ": " + what); }

  const aiScene* scene_;
  std::string file_;
};

Animation AssimpScene::read(const SceneOptions& options, bool rest_only, std::vector<std::string>* warnings) {
  // The animation and its sample times (seconds = ticks / ticks per second; Assimp's default is 25).
  const aiAnimation* anim = nullptr;
  double ticks_per_second = 25;
  detail::FrameSelection frames;
  if (!rest_only) {
    std::vector<std::string> names;
    for (unsigned k = 0; k < scene_->mNumAnimations; ++k) names.emplace_back(scene_->mAnimations[k]->mName.C_Str());
    if (names.empty())
      for (unsigned m = 0; m < scene_->mNumMeshes; ++m)
        if (scene_->mMeshes[m]->mNumAnimMeshes > 0)
          fail("no animation that Assimp can read, though the file has blend shapes (Assimp 5.2 does not read the "
               "animation of FBX blend shapes: export glTF, or a point cache, instead)");
    anim = scene_->mAnimations[detail::choose_take(names, options.take, file_)];
    if (anim->mTicksPerSecond > 0) ticks_per_second = anim->mTicksPerSecond;
    std::vector<double> keys;
    for (unsigned c = 0; c < anim->mNumChannels; ++c) {
      const aiNodeAnim* ch = anim->mChannels[c];
      for (unsigned k = 0; k < ch->mNumPositionKeys; ++k) keys.push_back(ch->mPositionKeys[k].mTime / ticks_per_second);
      for (unsigned k = 0; k < ch->mNumRotationKeys; ++k) keys.push_back(ch->mRotationKeys[k].mTime / ticks_per_second);
      for (unsigned k = 0; k < ch->mNumScalingKeys; ++k) keys.push_back(ch->mScalingKeys[k].mTime / ticks_per_second);
    }
    for (unsigned c = 0; c < anim->mNumMorphMeshChannels; ++c) {
      const aiMeshMorphAnim* ch = anim->mMorphMeshChannels[c];
      for (unsigned k = 0; k < ch->mNumKeys; ++k) keys.push_back(ch->mKeys[k].mTime / ticks_per_second);
    }
    if (keys.empty()) fail("animation '" + std::string(anim->mName.C_Str()) + "' animates nothing");
    for (double k : keys)
      if (!std::isfinite(k)) fail("non-finite keyframe times");
    frames = detail::select_frames(keys, options, file_);
  }
  std::map<std::string, const aiNodeAnim*> node_channels;
  std::map<std::string, const aiMeshMorphAnim*> morph_channels;
  if (anim) {
    for (unsigned c = 0; c < anim->mNumChannels; ++c) node_channels[anim->mChannels[c]->mNodeName.C_Str()] = anim->mChannels[c];
    for (unsigned c = 0; c < anim->mNumMorphMeshChannels; ++c)
      morph_channels[anim->mMorphMeshChannels[c]->mName.C_Str()] = anim->mMorphMeshChannels[c];
  }

  // The nodes by name, and the mesh instances in depth-first order.
  std::map<std::string, const aiNode*> by_name;
  struct Instance {
    const aiNode* node;
    unsigned mesh;
  };
  std::vector<Instance> instances;
  {
    std::vector<const aiNode*> stack = {scene_->mRootNode};
    int visited = 0;
    while (!stack.empty()) {
      const aiNode* node = stack.back();
      stack.pop_back();
      if (!node) continue;
      if (++visited > 10000000) fail("the scene graph is too large");
      by_name[node->mName.C_Str()] = node;
      for (unsigned k = 0; k < node->mNumMeshes; ++k) {
        const unsigned m = node->mMeshes[k];
        if (m >= scene_->mNumMeshes) fail("a node refers to a mesh that does not exist");
        const aiMesh* mesh = scene_->mMeshes[m];
        if (!(mesh->mPrimitiveTypes & (aiPrimitiveType_TRIANGLE | aiPrimitiveType_POINT))) {
          if (warnings) warnings->push_back(file_ + ": mesh '" + std::string(mesh->mName.C_Str()) + "' has no triangles; skipped");
          continue;
        }
        if (detail::is_wanted(options.meshes, node->mName.C_Str()) || detail::is_wanted(options.meshes, mesh->mName.C_Str()))
          instances.push_back({node, m});
      }
      for (unsigned c = node->mNumChildren; c-- > 0;) stack.push_back(node->mChildren[c]);
    }
  }
  if (instances.empty())
    throw options.meshes.empty() ? Error(ErrorCode::InvalidInput, file_ + ": no meshes in the scene")
                                 : Error::about_options(file_ + ": none of the meshes that {mesh} names is in the scene");

  // Global transforms of every node at time t (or without the animation, t < 0 with rest).
  auto local = [&](const aiNode* node, double seconds, bool animated) -> Matrix4 {
    if (!animated) return to_eigen(node->mTransformation);
    const auto it = node_channels.find(node->mName.C_Str());
    if (it == node_channels.end()) return to_eigen(node->mTransformation);
    const aiNodeAnim* ch = it->second;
    const double t = seconds * ticks_per_second;
    // A channel without keys of one kind keeps the node's own value of that kind.
    aiVector3D scaling, position;
    aiQuaternion rotation;
    node->mTransformation.Decompose(scaling, rotation, position);
    Eigen::Vector3d p(position.x, position.y, position.z), s(scaling.x, scaling.y, scaling.z);
    Eigen::Quaterniond q(rotation.w, rotation.x, rotation.y, rotation.z);
    auto vec_keys = [&](const aiVectorKey* keys, unsigned count, Eigen::Vector3d& value) {
      if (count == 0) return;
      std::vector<double> times;
      std::vector<Eigen::Vector3d> values;
      for (unsigned k = 0; k < count; ++k) {
        times.push_back(keys[k].mTime);
        values.emplace_back(keys[k].mValue.x, keys[k].mValue.y, keys[k].mValue.z);
      }
      value = detail::sample_keys(times, values, t, false,
                                  [](const Eigen::Vector3d& a, const Eigen::Vector3d& b, double u) { return a + u * (b - a); });
    };
    vec_keys(ch->mPositionKeys, ch->mNumPositionKeys, p);
    vec_keys(ch->mScalingKeys, ch->mNumScalingKeys, s);
    if (ch->mNumRotationKeys > 0) {
      std::vector<double> times;
      std::vector<Eigen::Quaterniond> values;
      for (unsigned k = 0; k < ch->mNumRotationKeys; ++k) {
        const aiQuaternion& r = ch->mRotationKeys[k].mValue;
        times.push_back(ch->mRotationKeys[k].mTime);
        values.emplace_back(Eigen::Quaterniond(r.w, r.x, r.y, r.z).normalized());
      }
      q = detail::sample_keys(times, values, t, false, detail::slerp_short);
    }
    Matrix4 m = Matrix4::Identity();
    m.topLeftCorner<3, 3>() = q.normalized().toRotationMatrix() * s.asDiagonal();
    m.topRightCorner<3, 1>() = p;
    return m;
  };
  // Bones at bind time: G_bind(bone) = G(mesh node) · offset⁻¹ (the offset takes mesh space to the bone's space at
  // bind time), with the mesh node's own transform. A file's default node transforms may hold a pose of the
  // animation rather than the rest pose; the bind pose is what the skin was made in.
  std::map<const aiNode*, Matrix4> bind;
  auto globals = [&](double seconds, bool animated) {
    std::map<const aiNode*, Matrix4> g;
    std::vector<std::pair<const aiNode*, Matrix4>> stack = {{scene_->mRootNode, Matrix4::Identity()}};
    while (!stack.empty()) {
      auto [node, parent] = stack.back();
      stack.pop_back();
      if (!node) continue;
      const auto b = animated ? bind.end() : bind.find(node);
      const Matrix4 here = b != bind.end() ? b->second : Matrix4(parent * local(node, seconds, animated));
      g[node] = here;
      for (unsigned c = 0; c < node->mNumChildren; ++c) stack.emplace_back(node->mChildren[c], here);
    }
    return g;
  };
  {
    const auto defaults = globals(0, false);  // bind is still empty: the default transforms
    for (const Instance& instance : instances) {
      const aiMesh* mesh = scene_->mMeshes[instance.mesh];
      for (unsigned b = 0; b < mesh->mNumBones; ++b) {
        const auto node = by_name.find(mesh->mBones[b]->mName.C_Str());
        if (node == by_name.end() || bind.count(node->second)) continue;
        const Matrix4 offset = to_eigen(mesh->mBones[b]->mOffsetMatrix);
        if (std::abs(offset.determinant()) < 1e-300) fail("bone '" + std::string(node->first) + "' has a singular offset matrix");
        bind[node->second] = defaults.at(instance.node) * offset.inverse();
      }
    }
  }

  // The evaluated meshes.
  const int P = static_cast<int>(frames.times.size());
  std::vector<detail::EvaluatedMesh> out(instances.size());
  for (size_t k = 0; k < instances.size(); ++k) {
    const aiMesh* mesh = scene_->mMeshes[instances[k].mesh];
    const unsigned n = mesh->mNumVertices;
    if (!mesh->mVertices || n == 0) fail("mesh '" + std::string(mesh->mName.C_Str()) + "' has no vertices");
    detail::EvaluatedMesh& e = out[k];
    e.name = instances[k].node->mName.length > 0 ? instances[k].node->mName.C_Str() : mesh->mName.C_Str();
    e.rest.resize(n, 3);
    e.poses.resize(3 * P, n);
    std::vector<int> corners;
    for (unsigned f = 0; f < mesh->mNumFaces; ++f) {
      const aiFace& face = mesh->mFaces[f];
      if (face.mNumIndices != 3) continue;  // points (and lines, which Triangulate leaves) carry no faces
      for (int c = 0; c < 3; ++c) {
        if (face.mIndices[c] >= n) fail("a face of mesh '" + e.name + "' indexes past its vertices");
        corners.push_back(static_cast<int>(face.mIndices[c]));
      }
    }
    e.faces = Eigen::Map<const Eigen::Matrix<int, -1, 3, Eigen::RowMajor>>(
        corners.data(), static_cast<Eigen::Index>(corners.size() / 3), 3);
    if (mesh->mTextureCoords[0]) {
      e.texcoords.resize(n, 2);
      for (unsigned i = 0; i < n; ++i)
        e.texcoords.row(i) << mesh->mTextureCoords[0][i].x, mesh->mTextureCoords[0][i].y;  // v up, as in OBJ
    }
  }

  auto evaluate = [&](int column, double seconds) {
    const bool animated = column >= 0;
    const auto g = globals(seconds, animated);
    for (size_t k = 0; k < instances.size(); ++k) {
      const aiMesh* mesh = scene_->mMeshes[instances[k].mesh];
      const unsigned n = mesh->mNumVertices;
      detail::EvaluatedMesh& e = out[k];
      // Morphed positions: base + Σ w (target − base), with the channel's weights at this time, else the defaults.
      Eigen::MatrixXd p(n, 3);
      for (unsigned i = 0; i < n; ++i) p.row(i) << mesh->mVertices[i].x, mesh->mVertices[i].y, mesh->mVertices[i].z;
      if (mesh->mNumAnimMeshes > 0) {
        std::vector<double> weights(mesh->mNumAnimMeshes, 0.0);
        for (unsigned m = 0; m < mesh->mNumAnimMeshes; ++m) weights[m] = mesh->mAnimMeshes[m]->mWeight;
        const auto ch = morph_channels.find(mesh->mName.C_Str());
        if (animated && ch != morph_channels.end() && ch->second->mNumKeys > 0) {
          const aiMeshMorphAnim* morph = ch->second;
          // The key at or before the time, blended linearly with the next (weights of targets a key does not list
          // are 0 in it).
          std::vector<double> times;
          std::vector<std::vector<double>> values;
          for (unsigned key = 0; key < morph->mNumKeys; ++key) {
            times.push_back(morph->mKeys[key].mTime / ticks_per_second);
            std::vector<double> w(mesh->mNumAnimMeshes, 0.0);
            for (unsigned v = 0; v < morph->mKeys[key].mNumValuesAndWeights; ++v)
              if (morph->mKeys[key].mValues[v] < w.size()) w[morph->mKeys[key].mValues[v]] = morph->mKeys[key].mWeights[v];
            values.push_back(std::move(w));
          }
          weights = detail::sample_keys(times, values, seconds, false,
                                        [](const std::vector<double>& a, const std::vector<double>& b, double u) {
                                          std::vector<double> r(a.size());
                                          for (size_t x = 0; x < a.size(); ++x) r[x] = a[x] + u * (b[x] - a[x]);
                                          return r;
                                        });
        }
        const Eigen::MatrixXd base = p;
        for (unsigned m = 0; m < mesh->mNumAnimMeshes; ++m) {
          const aiAnimMesh* target = mesh->mAnimMeshes[m];
          if (weights[m] == 0 || !target->mVertices || target->mNumVertices != n) continue;
          for (unsigned i = 0; i < n; ++i)
            p.row(i) += weights[m] * (Eigen::RowVector3d(target->mVertices[i].x, target->mVertices[i].y,
                                                         target->mVertices[i].z) - base.row(i));
        }
      }
      Eigen::MatrixXd world(n, 3);
      // The rest pose is the bind pose: a skinned mesh in its node's place, without the bones (at bind time every
      // bone's global transform times its offset matrix is the mesh node's); anything attached to a bone where the
      // bone is at bind time (`bind` above).
      if (animated && mesh->mNumBones > 0) {
        // Σ_b w_b · G(bone) · offset_b · v (the offset takes mesh space to the bone's space at bind time).
        Eigen::MatrixXd sum = Eigen::MatrixXd::Zero(n, 3);
        Eigen::VectorXd total = Eigen::VectorXd::Zero(n);
        for (unsigned b = 0; b < mesh->mNumBones; ++b) {
          const aiBone* bone = mesh->mBones[b];
          const auto node = by_name.find(bone->mName.C_Str());
          if (node == by_name.end()) fail("bone '" + std::string(bone->mName.C_Str()) + "' has no node");
          const Matrix4 m = g.at(node->second) * to_eigen(bone->mOffsetMatrix);
          for (unsigned w = 0; w < bone->mNumWeights; ++w) {
            const unsigned i = bone->mWeights[w].mVertexId;
            if (i >= n) fail("bone '" + std::string(bone->mName.C_Str()) + "' weighs a vertex that does not exist");
            const double weight = bone->mWeights[w].mWeight;
            sum.row(i) += weight * (m.topLeftCorner<3, 3>() * p.row(i).transpose() + m.topRightCorner<3, 1>()).transpose();
            total(i) += weight;
          }
        }
        const Matrix4 own = g.at(instances[k].node);
        for (unsigned i = 0; i < n; ++i)
          world.row(i) = total(i) > 0 ? Eigen::RowVector3d(sum.row(i) / total(i))
                                      : Eigen::RowVector3d((own.topLeftCorner<3, 3>() * p.row(i).transpose() +
                                                            own.topRightCorner<3, 1>()).transpose());
      } else {
        const Matrix4 own = g.at(instances[k].node);
        world = ((p * own.topLeftCorner<3, 3>().transpose()).rowwise() + own.topRightCorner<3, 1>().transpose());
      }
      if (column < 0)
        e.rest = world;
      else
        e.poses.middleRows(3 * column, 3) = world.transpose();
    }
  };
  evaluate(-1, 0);
  for (int p = 0; p < P; ++p) evaluate(p, frames.times[p]);
  return detail::merge_meshes(out, frames, file_);
}

constexpr unsigned kImportFlags = aiProcess_Triangulate | aiProcess_JoinIdenticalVertices | aiProcess_SortByPType;

Animation load(const aiScene* scene, const Assimp::Importer& importer, const std::string& name,
               const SceneOptions& options, bool rest_only, std::vector<std::string>* warnings) {
  if (!scene) {
    std::string why = importer.GetErrorString();
    if (why.empty()) why = "Assimp cannot read it";
    std::replace(why.begin(), why.end(), '\n', ' ');
    throw Error(ErrorCode::InvalidInput, name + ": " + why);
  }
  if (!scene->mRootNode) throw Error(ErrorCode::InvalidInput, name + ": the scene has no nodes");
  return AssimpScene(scene, name).read(options, rest_only, warnings);
}

}  // namespace

namespace detail {

bool assimp_reads(const std::string& extension) {
  Assimp::Importer importer;
  return importer.IsExtensionSupported(extension);
}

Animation read_assimp_scene(const std::string& path, const SceneOptions& options, bool rest_only,
                            std::vector<std::string>* warnings) {
  check_readable(path);  // Assimp says only "Unable to open file": name the problem as the other readers do
  Assimp::Importer importer;
  const aiScene* scene = importer.ReadFile(path, kImportFlags);
  return load(scene, importer, path, options, rest_only, warnings);
}

}  // namespace detail

Animation parse_assimp_scene(std::string_view bytes, const std::string& hint, const std::string& name,
                             const SceneOptions& options, std::vector<std::string>* warnings) {
  Assimp::Importer importer;
  const aiScene* scene = importer.ReadFileFromMemory(bytes.data(), bytes.size(), kImportFlags, hint.c_str());
  return load(scene, importer, name, options, false, warnings);
}

}  // namespace hyperskin::io
