#pragma once
/// @file obj.h
/// Wavefront OBJ meshes and pose folders.

#include <hyperskin/types.h>

#include <string>
#include <string_view>
#include <vector>

namespace hyperskin::io {

/// A triangle mesh read from an OBJ file.
struct ObjMesh {
  Eigen::MatrixXd vertices;        ///< n by 3 positions (`v` lines)
  Eigen::MatrixXi faces;           ///< f by 3 triangles, 0-based (polygons are fan-triangulated)
  Eigen::MatrixXd texcoords;       ///< t by 2 (`vt` lines: u, v), or empty when not every face corner has one
  Eigen::MatrixXi face_texcoords;  ///< f by 3: each face corner's row of texcoords (`f a/b`), or empty
};

/// Reads an OBJ file. Accepts `v`, `vt`, `vn`, `f` with `a`, `a/b`, `a//c`, `a/b/c` and negative (relative) indices,
/// polygons (fan-triangulated), comments, CRLF line ends and a UTF-8 byte order mark; ignores every other statement.
/// @throws Error(Io) if the file cannot be read; Error(InvalidInput) naming the file and line for a malformed number,
///         a face index out of range or zero, a face with fewer than 3 vertices, NaN/infinite coordinates, a file
///         with no vertices (said to be HTML or XML when it starts with '<'), or binary data (NUL bytes).
ObjMesh read_obj(const std::string& path);

/// Parses the contents of an OBJ file held in memory, as read_obj does (read_obj reads the file and calls this).
/// @param[in] text  the file's bytes
/// @param[in] name  the file name that error messages start with
/// @throws Error(InvalidInput) as read_obj does.
ObjMesh parse_obj(std::string_view text, const std::string& name);

/// Writes `v` (and `vt`) and `f` lines (1-based), numbers with 9 significant digits.
/// @param[in] vertices        n by 3
/// @param[in] faces           f by 3, 0-based (may be empty)
/// @param[in] texcoords       t by 2, or empty
/// @param[in] face_texcoords  f by 3 rows of texcoords (`f a/b`), or empty
/// @throws Error(InvalidArgument) for sizes that disagree; Error(Io) if the file cannot be written.
void write_obj(const std::string& path, const Eigen::MatrixXd& vertices, const Eigen::MatrixXi& faces,
               const Eigen::MatrixXd& texcoords = {}, const Eigen::MatrixXi& face_texcoords = {});

/// True if a comes before b in natural (numeric-aware) order: "2.obj" < "10.obj", "a2" < "a10", "0001" < "0002".
bool natural_less(const std::string& a, const std::string& b);

/// The `.obj` files (case-insensitive extension) directly inside dir, as full paths, in natural order of their names.
/// @throws Error(Io) if dir is not a readable directory; Error(InvalidInput) if it holds no `.obj` file, or an entry
///         named `*.obj` that is not a regular file (a directory, a broken link).
std::vector<std::string> list_obj_files(const std::string& dir);

/// Reads an animation. Each entry of pose_args is an OBJ file or a directory of OBJ files (expanded with
/// list_obj_files, in place). If rest_path is empty the first pose is the rest pose and is not counted as a pose.
/// Faces (and texture coordinates) come from the rest mesh. pose_names are the file stems. The pose files are parsed in parallel (OpenMP).
/// @param[out] warnings  optional; gets one line each, naming the first such pose, if poses have faces that differ
///                       from the rest pose's (they are ignored) or positions identical to the rest pose's
/// @throws Error naming the file: unreadable, a vertex count different from the rest pose's, no poses at all.
Animation read_obj_animation(const std::string& rest_path, const std::vector<std::string>& pose_args,
                         std::vector<std::string>* warnings = nullptr);

}  // namespace hyperskin::io
