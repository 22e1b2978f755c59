#include <hyperskin/io/obj.h>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <climits>
#include <cmath>
#include <cstring>
#include <exception>
#include <filesystem>
#include <string_view>
#include <system_error>

#include "detail/text_file.h"

namespace hyperskin::io {

namespace {

namespace fs = std::filesystem;

using detail::is_blank;
using detail::parse_error;
using detail::pop_line;
using detail::quoted;
using detail::read_whole_file;
using detail::strip_comment;
using detail::strip_plus;
using detail::write_whole_file;

using RowMajorX3d = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
using RowMajorX3i = Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor>;

/// Pops the next whitespace-separated token off the front of line; empty when none is left.
std::string_view next_token(std::string_view& line) {
  std::size_t begin = 0;
  while (begin < line.size() && is_blank(line[begin])) ++begin;
  std::size_t end = begin;
  while (end < line.size() && !is_blank(line[end])) ++end;
  const std::string_view token = line.substr(begin, end - begin);
  line.remove_prefix(end);
  return token;
}

/// Parses a whole token as a double; the error code tells malformed from out of range.
std::errc parse_double(std::string_view token, double& value) {
  token = strip_plus(token);
  const auto [end, ec] = std::from_chars(token.data(), token.data() + token.size(), value);
  if (ec == std::errc() && end != token.data() + token.size()) return std::errc::invalid_argument;
  return ec;
}

/// A positive face index beyond the vertices read so far; legal if the file defines enough vertices later.
struct ForwardReference {
  long line;
  long long index;
};

/// Turns a 1-based (or negative, relative) OBJ face index (`part`, the vertex part of the face token `token`) into a
/// 0-based one. Positive indices past the vertices read so far are recorded in forward_refs and checked once the final
/// vertex count is known.
int resolve_index(const std::string& path, long line, std::string_view token, std::string_view part,
                  int num_vertices_so_far, std::vector<ForwardReference>& forward_refs) {
  part = strip_plus(part);
  long long index = 0;
  const auto [end, ec] = std::from_chars(part.data(), part.data() + part.size(), index);
  if (ec == std::errc::result_out_of_range || (ec == std::errc() && (index > INT_MAX || index < -INT_MAX)))
    parse_error(path, line, "face index " + quoted(token) + " out of range");
  if (ec != std::errc() || end != part.data() + part.size() || part.empty())
    parse_error(path, line, "malformed face index " + quoted(token) + " in 'f' line");
  if (index == 0) parse_error(path, line, "face index 0 (OBJ indices start at 1)");
  if (index < 0) {
    const long long resolved = num_vertices_so_far + index;
    if (resolved < 0)
      parse_error(path, line,
                  "face index " + std::to_string(index) + " points before the first vertex (" +
                      std::to_string(num_vertices_so_far) + " vertices so far)");
    return static_cast<int>(resolved);
  }
  if (index > num_vertices_so_far) forward_refs.push_back({line, index});
  return static_cast<int>(index - 1);
}

/// Appends value formatted like printf's %.9g.
void append_g9(std::string& out, double value) {
  char buffer[40];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, value, std::chars_format::general, 9);
  out.append(buffer, result.ptr);
}

void append_int(std::string& out, long long value) {
  char buffer[24];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
  out.append(buffer, result.ptr);
}

bool iequals(std::string_view a, std::string_view b) {
  return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](char x, char y) {
           return std::tolower(static_cast<unsigned char>(x)) == std::tolower(static_cast<unsigned char>(y));
         });
}

bool is_digit(char ch) { return ch >= '0' && ch <= '9'; }

}  // namespace

ObjMesh read_obj(const std::string& path) { return parse_obj(read_whole_file(path), path); }

ObjMesh parse_obj(std::string_view text, const std::string& path) {
  if (text.find('\0') != std::string_view::npos)
    throw Error(ErrorCode::InvalidInput, path + ": not an OBJ file (binary data)");
  // A UTF-8 byte order mark (some Windows editors write one) would otherwise hide the first line's keyword.
  if (text.starts_with("\xEF\xBB\xBF")) text.remove_prefix(3);

  std::vector<double> coords;    // x y z per vertex
  std::vector<double> uvs;       // u v per texture coordinate
  std::vector<int> corners;      // 3 per triangle, 0-based
  std::vector<int> uv_corners;   // the same corners' texture coordinates, while every corner has one
  std::vector<int> polygon, polygon_uv;  // the current face's vertices and texture coordinates, reused
  std::vector<ForwardReference> forward_refs, forward_uv_refs;
  int num_vertices = 0, num_uvs = 0;
  bool every_corner_has_uv = true;
  // Every line holds at most one vertex or (usually) one triangle: reserving for that avoids regrowing the buffers.
  const std::size_t num_lines = static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n')) + 1;
  coords.reserve(3 * num_lines);
  corners.reserve(3 * num_lines);

  std::string_view rest = text;
  long line_no = 0;
  while (!rest.empty()) {
    ++line_no;
    std::string_view line = strip_comment(pop_line(rest));

    const std::string_view keyword = next_token(line);
    if (keyword == "v") {
      if (num_vertices == INT_MAX) parse_error(path, line_no, "too many vertices");
      // Only x y z matter: a 4th number (w) or vertex colours after them are ignored.
      for (int axis = 0; axis < 3; ++axis) {
        const std::string_view token = next_token(line);
        if (token.empty()) parse_error(path, line_no, "'v' line has fewer than 3 coordinates");
        double value = 0.0;
        const std::errc ec = parse_double(token, value);
        if (ec == std::errc::result_out_of_range)
          parse_error(path, line_no, "number " + quoted(token) + " out of range in 'v' line");
        if (ec != std::errc()) parse_error(path, line_no, "malformed number " + quoted(token) + " in 'v' line");
        if (!std::isfinite(value)) parse_error(path, line_no, "non-finite coordinate " + quoted(token));
        coords.push_back(value);
      }
      ++num_vertices;
    } else if (keyword == "vt") {
      if (num_uvs == INT_MAX) parse_error(path, line_no, "too many texture coordinates");
      // u and v (a missing v is 0); a 3rd number (w) is ignored.
      for (int axis = 0; axis < 2; ++axis) {
        const std::string_view token = next_token(line);
        double value = 0.0;
        if (token.empty() && axis == 0) parse_error(path, line_no, "'vt' line without coordinates");
        if (!token.empty() && (parse_double(token, value) != std::errc() || !std::isfinite(value)))
          parse_error(path, line_no, "malformed number " + quoted(token) + " in 'vt' line");
        uvs.push_back(value);
      }
      ++num_uvs;
    } else if (keyword == "f") {
      polygon.clear();
      polygon_uv.clear();
      for (std::string_view token = next_token(line); !token.empty(); token = next_token(line)) {
        const std::size_t slash = token.find('/');
        polygon.push_back(
            resolve_index(path, line_no, token, token.substr(0, slash), num_vertices, forward_refs));
        // a/b or a/b/c: b is the texture coordinate (empty in a//c).
        const std::string_view uv = slash == std::string_view::npos ? std::string_view()
                                                                     : token.substr(slash + 1, token.find('/', slash + 1) - slash - 1);
        // Texture indices are optional data: one that is malformed or points nowhere drops the texture coordinates
        // (some exporters write `f a/b` without `vt` lines), it does not reject the mesh.
        long long t = 0;
        const std::string_view digits = strip_plus(uv);
        const auto [t_end, t_ec] = std::from_chars(digits.data(), digits.data() + digits.size(), t);
        if (uv.empty() || t_ec != std::errc() || t_end != digits.data() + digits.size() || t == 0 ||
            t > INT_MAX || t < -static_cast<long long>(num_uvs)) {
          every_corner_has_uv = false;
        } else {
          polygon_uv.push_back(t < 0 ? static_cast<int>(num_uvs + t) : static_cast<int>(t - 1));
          if (t > num_uvs) forward_uv_refs.push_back({line_no, t});
        }
      }
      if (polygon.size() < 3)
        parse_error(path, line_no, "face with " + std::to_string(polygon.size()) + " vertices (need at least 3)");
      // Fan triangulation: (0, k, k+1).
      for (std::size_t k = 1; k + 1 < polygon.size(); ++k) {
        corners.push_back(polygon[0]);
        corners.push_back(polygon[k]);
        corners.push_back(polygon[k + 1]);
        if (every_corner_has_uv) uv_corners.insert(uv_corners.end(), {polygon_uv[0], polygon_uv[k], polygon_uv[k + 1]});
      }
    }
    // Everything else (vn, o, g, s, usemtl, mtllib, l, p, ...) carries nothing we use.
  }

  if (num_vertices == 0) {
    // No OBJ statement starts with '<': a web page or an XML file (an HTML error page saved instead of the mesh).
    const std::size_t first = text.find_first_not_of(" \t\r\n\v\f");
    if (first != std::string_view::npos && text[first] == '<') {
      const std::string_view line = text.substr(first, text.find('\n', first) - first);
      throw Error(ErrorCode::InvalidInput,
                  path + ": not an OBJ file (it starts like HTML or XML: " + quoted(detail::trim(line)) + ")");
    }
    throw Error(ErrorCode::InvalidInput, path + ": no vertices");
  }
  for (const ForwardReference& ref : forward_refs) {
    if (ref.index > num_vertices)
      parse_error(path, ref.line,
                  "face index " + std::to_string(ref.index) + " out of range (the file has " +
                      std::to_string(num_vertices) + " vertices)");
  }
  for (const ForwardReference& ref : forward_uv_refs)
    if (ref.index > num_uvs) every_corner_has_uv = false;

  ObjMesh mesh;
  mesh.vertices = Eigen::Map<const RowMajorX3d>(coords.data(), num_vertices, 3);
  mesh.faces = Eigen::Map<const RowMajorX3i>(corners.data(), static_cast<Eigen::Index>(corners.size() / 3), 3);
  // Texture coordinates only when every face corner has one (a partial set could not be exported).
  if (every_corner_has_uv && num_uvs > 0 && !corners.empty()) {
    using RowMajorX2d = Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor>;
    mesh.texcoords = Eigen::Map<const RowMajorX2d>(uvs.data(), num_uvs, 2);
    mesh.face_texcoords =
        Eigen::Map<const RowMajorX3i>(uv_corners.data(), static_cast<Eigen::Index>(uv_corners.size() / 3), 3);
  }
  return mesh;
}

void write_obj(const std::string& path, const Eigen::MatrixXd& vertices, const Eigen::MatrixXi& faces,
               const Eigen::MatrixXd& texcoords, const Eigen::MatrixXi& face_texcoords) {
  if (vertices.cols() != 3)
    throw Error(ErrorCode::InvalidArgument,
                path + ": vertices must be n by 3, got " + std::to_string(vertices.cols()) + " columns");
  if (faces.size() > 0 && faces.cols() != 3)
    throw Error(ErrorCode::InvalidArgument,
                path + ": faces must be f by 3, got " + std::to_string(faces.cols()) + " columns");
  if (!vertices.allFinite()) throw Error(ErrorCode::InvalidArgument, path + ": non-finite vertex coordinates");
  if (faces.size() > 0 && (faces.minCoeff() < 0 || faces.maxCoeff() >= vertices.rows()))
    throw Error(ErrorCode::InvalidArgument,
                path + ": face index out of range (" + std::to_string(vertices.rows()) + " vertices)");
  const bool uv = texcoords.rows() > 0 && face_texcoords.rows() == faces.rows() && faces.rows() > 0;
  if (uv && (texcoords.cols() != 2 || face_texcoords.cols() != 3 || face_texcoords.minCoeff() < 0 ||
             face_texcoords.maxCoeff() >= texcoords.rows() || !texcoords.allFinite()))
    throw Error(ErrorCode::InvalidArgument, path + ": texture coordinates that do not match the faces");

  std::string out;
  out.reserve(static_cast<std::size_t>(vertices.rows() * 48 + faces.rows() * 24));
  for (Eigen::Index i = 0; i < vertices.rows(); ++i) {
    out += 'v';
    for (int axis = 0; axis < 3; ++axis) {
      out += ' ';
      append_g9(out, vertices(i, axis));
    }
    out += '\n';
  }
  for (Eigen::Index t = 0; uv && t < texcoords.rows(); ++t) {
    out += "vt ";
    append_g9(out, texcoords(t, 0));
    out += ' ';
    append_g9(out, texcoords(t, 1));
    out += '\n';
  }
  for (Eigen::Index f = 0; f < faces.rows(); ++f) {
    out += 'f';
    for (int corner = 0; corner < 3; ++corner) {
      out += ' ';
      append_int(out, static_cast<long long>(faces(f, corner)) + 1);
      if (uv) {
        out += '/';
        append_int(out, static_cast<long long>(face_texcoords(f, corner)) + 1);
      }
    }
    out += '\n';
  }
  write_whole_file(path, out);
}

bool natural_less(const std::string& a, const std::string& b) {
  std::size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    if (is_digit(a[i]) && is_digit(b[j])) {
      // Compare digit runs by value: skip leading zeros, then the longer run is larger, then digit by digit.
      while (i < a.size() && a[i] == '0') ++i;
      while (j < b.size() && b[j] == '0') ++j;
      std::size_t end_a = i, end_b = j;
      while (end_a < a.size() && is_digit(a[end_a])) ++end_a;
      while (end_b < b.size() && is_digit(b[end_b])) ++end_b;
      if (end_a - i != end_b - j) return end_a - i < end_b - j;
      const int cmp = a.compare(i, end_a - i, b, j, end_b - j);
      if (cmp != 0) return cmp < 0;
      i = end_a;
      j = end_b;
    } else {
      if (a[i] != b[j]) return static_cast<unsigned char>(a[i]) < static_cast<unsigned char>(b[j]);
      ++i;
      ++j;
    }
  }
  if (i < a.size() || j < b.size()) return i == a.size();  // a proper prefix comes first
  // Equal in natural order ("01" vs "1"): shorter first, then plain order, so that the order is total.
  if (a.size() != b.size()) return a.size() < b.size();
  return a < b;
}

std::vector<std::string> list_obj_files(const std::string& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw Error(ErrorCode::Io, dir + ": not a directory");
  std::vector<fs::path> found;
  fs::directory_iterator it(dir, ec);
  if (ec) throw Error(ErrorCode::Io, dir + ": cannot list directory (" + ec.message() + ")");
  for (; it != fs::directory_iterator(); it.increment(ec)) {
    if (ec) break;
    if (!iequals(it->path().extension().string(), ".obj")) continue;
    // A .obj entry that is not a regular file (a directory, a broken link, a device) would silently drop a pose.
    std::error_code type_ec;
    if (!it->is_regular_file(type_ec))
      throw Error(ErrorCode::InvalidInput, it->path().string() + ": not a regular file (" +
                                               (it->is_directory(type_ec) ? "a directory" : "a broken link or special file") +
                                               " named like a pose)");
    found.push_back(it->path());
  }
  if (ec) throw Error(ErrorCode::Io, dir + ": cannot list directory (" + ec.message() + ")");
  if (found.empty()) throw Error(ErrorCode::InvalidInput, dir + ": no .obj files");

  std::sort(found.begin(), found.end(), [](const fs::path& x, const fs::path& y) {
    return natural_less(x.filename().string(), y.filename().string());
  });
  std::vector<std::string> paths;
  paths.reserve(found.size());
  for (const fs::path& p : found) paths.push_back(p.string());
  return paths;
}

Animation read_obj_animation(const std::string& rest_path, const std::vector<std::string>& pose_args,
                         std::vector<std::string>* warnings) {
  std::vector<std::string> pose_files;
  for (const std::string& arg : pose_args) {
    std::error_code ec;
    if (fs::is_directory(arg, ec)) {
      const std::vector<std::string> listed = list_obj_files(arg);
      pose_files.insert(pose_files.end(), listed.begin(), listed.end());
    } else {
      pose_files.push_back(arg);  // a missing file is reported by read_obj, with its name
    }
  }

  std::string rest_file = rest_path;
  if (rest_file.empty()) {
    if (pose_files.empty()) throw Error(ErrorCode::InvalidInput, "no pose files given");
    rest_file = pose_files.front();
    pose_files.erase(pose_files.begin());
  }
  if (pose_files.empty())
    throw Error(ErrorCode::InvalidInput, "no poses: only the rest pose " + rest_file + " was given");
  if (pose_files.size() > static_cast<std::size_t>(INT_MAX / 3))
    throw Error(ErrorCode::InvalidInput, "too many pose files (" + std::to_string(pose_files.size()) + ")");

  ObjMesh rest = read_obj(rest_file);
  const Eigen::Index num_vertices = rest.vertices.rows();
  const int num_poses = static_cast<int>(pose_files.size());

  Animation animation;
  animation.rest = std::move(rest.vertices);
  animation.faces = std::move(rest.faces);
  animation.texcoords = std::move(rest.texcoords);
  animation.face_texcoords = std::move(rest.face_texcoords);
  animation.poses.resize(3 * num_poses, num_vertices);

  // Exceptions must not leave an OpenMP region: each pose keeps its own, and the first by pose index is rethrown so
  // that the message does not depend on thread timing.
  std::vector<std::exception_ptr> errors(pose_files.size());
  std::vector<char> other_faces(pose_files.size(), 0), same_as_rest(pose_files.size(), 0);
#pragma omp parallel for schedule(dynamic)
  for (int p = 0; p < num_poses; ++p) {
    try {
      const ObjMesh pose = read_obj(pose_files[p]);
      if (pose.vertices.rows() != num_vertices)
        throw Error(ErrorCode::InvalidInput, pose_files[p] + ": " + std::to_string(pose.vertices.rows()) +
                                                 " vertices, but the rest pose " + rest_file + " has " +
                                                 std::to_string(num_vertices));
      animation.poses.middleRows(3 * p, 3) = pose.vertices.transpose();
      // Compare sizes first: Eigen's != needs equal sizes (a pose with a different face count is simply different).
      other_faces[p] =
          pose.faces.rows() > 0 && (pose.faces.rows() != animation.faces.rows() || pose.faces != animation.faces);
      same_as_rest[p] = pose.vertices == animation.rest;
    } catch (...) {
      errors[p] = std::current_exception();
    }
  }
  for (const std::exception_ptr& error : errors)
    if (error) std::rethrow_exception(error);
  if (warnings) {
    auto report = [&](const std::vector<char>& flags, const std::string& what) {
      const auto first = std::find(flags.begin(), flags.end(), 1);
      if (first == flags.end()) return;
      const auto count = std::count(flags.begin(), flags.end(), 1);
      warnings->push_back(pose_files[first - flags.begin()] +
                          (count > 1 ? " (and " + std::to_string(count - 1) + " more poses)" : std::string()) + what);
    };
    report(other_faces, ": faces differ from the rest pose " + rest_file + "'s; using the rest pose's faces");
    report(same_as_rest, ": identical to the rest pose " + rest_file +
                             " (was the rest pose passed again among the poses?); it adds nothing to the fit");
  }

  animation.pose_names.reserve(pose_files.size());
  for (const std::string& file : pose_files) animation.pose_names.push_back(fs::path(file).stem().string());
  return animation;
}

}  // namespace hyperskin::io
