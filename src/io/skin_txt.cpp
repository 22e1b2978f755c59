#include <hyperskin/io/skin_txt.h>

#include <algorithm>
#include <charconv>
#include <climits>
#include <cmath>
#include <string_view>
#include <system_error>

#include "detail/text_file.h"

namespace hyperskin::io {

namespace {

using detail::parse_error;
using detail::parse_number;
using detail::pop_line;
using detail::quoted;
using detail::read_whole_file;
using detail::split;
using detail::strip_comment;
using detail::trim;
using detail::write_whole_file;

int parse_index(const std::string& path, long line, std::string_view token, const char* what) {
  int value = -1;
  const auto [end, ec] = std::from_chars(token.data(), token.data() + token.size(), value);
  if (ec != std::errc() || end != token.data() + token.size() || value < 0)
    parse_error(path, line, std::string("malformed ") + what + " " + quoted(token));
  return value;
}

/// The integer after "KEY=" in a section header such as "*BONEANIMATION, BONEINDEX=3, NFRAMES=10".
int header_value(const std::string& path, long line, std::string_view header, std::string_view key) {
  const std::size_t at = header.find(key);
  if (at == std::string_view::npos) parse_error(path, line, "missing " + std::string(key) + "= in section header");
  std::string_view rest = trim(header.substr(at + key.size()));
  if (rest.empty() || rest.front() != '=') parse_error(path, line, "missing '=' after " + std::string(key));
  rest = trim(rest.substr(1));
  const std::string_view digits = rest.substr(0, std::min(rest.find(','), rest.size()));
  return parse_index(path, line, trim(digits), key.data());
}

/// One *BONEANIMATION block: 12 numbers (a row-major 3x4 T) per frame.
struct BoneBlock {
  long line;
  int bone;
  int frames;
  std::vector<double> values;
};

/// One vertex line of *VERTEXWEIGHTS.
struct VertexLine {
  long line;
  int vertex;
  std::vector<std::pair<int, double>> weights;  // (bone, weight)
};

void append_number(std::string& out, double value) {
  char buffer[32];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);  // shortest form that reads back exactly
  out.append(buffer, result.ptr);
}

}  // namespace

void write_skin_txt(const std::string& path, const Rig& rig, const std::vector<std::string>& comment_lines,
                    double drop_below) {
  const Eigen::Index num_handles = rig.weights.cols();
  if (num_handles < 1) throw Error(ErrorCode::InvalidArgument, path + ": rig has no handles");
  if (rig.transforms.rows() % 12 != 0 || rig.transforms.cols() != num_handles)
    throw Error(ErrorCode::InvalidArgument, path + ": transforms must be 12P by " + std::to_string(num_handles) +
                                                ", got " + std::to_string(rig.transforms.rows()) + " by " +
                                                std::to_string(rig.transforms.cols()));
  if (!rig.weights.allFinite() || !rig.transforms.allFinite())
    throw Error(ErrorCode::InvalidArgument, path + ": rig has non-finite weights or transforms");
  const int num_poses = rig.num_poses();

  const std::string rule(60, '#');
  std::string out = rule + "\n";
  for (const std::string& comment : comment_lines) {
    // A comment with line breaks becomes several comment lines, so that it cannot break the file.
    std::string_view rest = comment;
    do {
      out += "# ";
      out += trim(pop_line(rest));
      out += '\n';
    } while (!rest.empty());
  }
  out += rule + "\n";

  for (Eigen::Index j = 0; j < num_handles; ++j) {
    out += "*BONEANIMATION, BONEINDEX=" + std::to_string(j) + ", NFRAMES=" + std::to_string(num_poses) + "\n";
    for (int p = 0; p < num_poses; ++p) {
      out += std::to_string(p);
      const Eigen::Matrix<double, 3, 4> t = rig.transform(p, static_cast<int>(j));
      for (int k = 0; k < 3; ++k)
        for (int c = 0; c < 4; ++c) {
          out += ' ';
          append_number(out, t(k, c));
        }
      out += " 0 0 0 1\n";
    }
  }

  out += "*VERTEXWEIGHTS, NVERTICES=" + std::to_string(rig.weights.rows()) + "  #(vtx0Based bone0 w0 bone1 w1 ... )\n";
  for (Eigen::Index i = 0; i < rig.weights.rows(); ++i) {
    out += std::to_string(i);
    out += ' ';
    for (Eigen::Index j = 0; j < num_handles; ++j) {
      const double w = rig.weights(i, j);
      if (std::abs(w) <= drop_below || w == 0.0) continue;
      out += ' ' + std::to_string(j) + ' ';
      append_number(out, w);
    }
    while (out.back() == ' ') out.pop_back();
    out += '\n';
  }
  write_whole_file(path, out);
}

Rig read_skin_txt(const std::string& path) { return parse_skin_txt(read_whole_file(path), path); }

Rig parse_skin_txt(std::string_view text, const std::string& path) {
  if (text.find('\0') != std::string_view::npos)
    throw Error(ErrorCode::InvalidInput, path + ": not a skin.txt file (binary data)");

  enum class Section { None, ObjFilename, BoneAnimation, VertexWeights };
  Section section = Section::None;
  std::vector<BoneBlock> blocks;
  std::vector<VertexLine> vertex_lines;
  long weights_line = 0;  // line of the *VERTEXWEIGHTS header, 0 while not seen
  int num_vertices = 0;

  // A block must hold exactly NFRAMES lines; called when the next section starts and at the end of the file.
  const auto check_block_complete = [&](long line) {
    if (section != Section::BoneAnimation) return;
    const BoneBlock& block = blocks.back();
    const std::size_t frames_read = block.values.size() / 12;
    if (frames_read != static_cast<std::size_t>(block.frames))
      parse_error(path, line,
                  "*BONEANIMATION BONEINDEX=" + std::to_string(block.bone) + " (line " + std::to_string(block.line) +
                      ") has " + std::to_string(frames_read) + " frame lines, NFRAMES says " +
                      std::to_string(block.frames));
  };

  std::string_view rest = text;
  long line_no = 0;
  while (!rest.empty()) {
    ++line_no;
    const std::string_view line = trim(strip_comment(pop_line(rest)));
    if (line.empty()) continue;

    if (line.front() == '*') {
      check_block_complete(line_no);
      const std::string_view keyword = line.substr(0, line.find_first_of(", :\t"));
      if (keyword == "*BONEANIMATION") {
        section = Section::BoneAnimation;
        blocks.push_back({line_no,
                          header_value(path, line_no, line, "BONEINDEX"),
                          header_value(path, line_no, line, "NFRAMES"),
                          {}});
      } else if (keyword == "*VERTEXWEIGHTS") {
        if (weights_line != 0)
          parse_error(path, line_no,
                      "second *VERTEXWEIGHTS section (first at line " + std::to_string(weights_line) + ")");
        section = Section::VertexWeights;
        weights_line = line_no;
        num_vertices = header_value(path, line_no, line, "NVERTICES");
      } else if (keyword == "*OBJFILENAME") {
        section = Section::ObjFilename;  // the mesh file name (on this line or the next); not needed
      } else {
        parse_error(path, line_no, "unknown section " + quoted(keyword));
      }
      continue;
    }

    switch (section) {
      case Section::None:
        parse_error(path, line_no, "data before the first section (expected *BONEANIMATION)");
      case Section::ObjFilename:
        break;
      case Section::BoneAnimation: {
        BoneBlock& block = blocks.back();
        if (block.values.size() / 12 == static_cast<std::size_t>(block.frames))
          parse_error(path, line_no, "more frame lines than NFRAMES=" + std::to_string(block.frames));
        // "<p> T00 ... T23 0 0 0 1": the frame number, the 3x4 row-major, then (optionally) the homogeneous row.
        const std::vector<std::string_view> tokens = split(line);
        if (tokens.size() != 13 && tokens.size() != 17)
          parse_error(path, line_no,
                      "frame line has " + std::to_string(tokens.size()) +
                          " numbers (expected the frame number and 12 or 16 matrix entries)");
        for (std::size_t t = 0; t < tokens.size(); ++t) {
          const double value = parse_number(path, line_no, tokens[t]);
          if (t >= 1 && t <= 12) block.values.push_back(value);
        }
        break;
      }
      case Section::VertexWeights: {
        // "<i>  <j> <w> <j> <w> ..."
        const std::vector<std::string_view> tokens = split(line);
        VertexLine entry{line_no, parse_index(path, line_no, tokens[0], "vertex index"), {}};
        if (entry.vertex >= num_vertices)
          parse_error(path, line_no,
                      "vertex index " + std::to_string(entry.vertex) +
                          " out of range (NVERTICES=" + std::to_string(num_vertices) + ")");
        if (tokens.size() % 2 != 1) parse_error(path, line_no, "weight line has a bone index without a weight");
        for (std::size_t t = 1; t + 1 < tokens.size(); t += 2)
          entry.weights.emplace_back(parse_index(path, line_no, tokens[t], "bone index"),
                                     parse_number(path, line_no, tokens[t + 1]));
        vertex_lines.push_back(std::move(entry));
        break;
      }
    }
  }
  check_block_complete(line_no);

  if (blocks.empty()) throw Error(ErrorCode::InvalidInput, path + ": no *BONEANIMATION section");
  if (weights_line == 0) throw Error(ErrorCode::InvalidInput, path + ": no *VERTEXWEIGHTS section");

  // The blocks must be BONEINDEX = 0 .. H-1, each once, with the same NFRAMES.
  std::stable_sort(blocks.begin(), blocks.end(),
                   [](const BoneBlock& a, const BoneBlock& b) { return a.bone < b.bone; });
  for (std::size_t j = 0; j < blocks.size(); ++j) {
    if (blocks[j].bone != static_cast<int>(j)) {
      if (j > 0 && blocks[j].bone == blocks[j - 1].bone)
        parse_error(path, blocks[j].line,
                    "duplicate BONEINDEX=" + std::to_string(blocks[j].bone) + " (also at line " +
                        std::to_string(blocks[j - 1].line) + ")");
      throw Error(ErrorCode::InvalidInput, path + ": no *BONEANIMATION block for BONEINDEX=" + std::to_string(j));
    }
    if (blocks[j].frames != blocks[0].frames)
      parse_error(path, blocks[j].line,
                  "NFRAMES=" + std::to_string(blocks[j].frames) + " differs from NFRAMES=" +
                      std::to_string(blocks[0].frames) + " at line " + std::to_string(blocks[0].line));
  }
  const int num_handles = static_cast<int>(blocks.size());
  const int num_poses = blocks[0].frames;

  // Every vertex has exactly one line (possibly listing no weights). Checking the count first also keeps a garbage
  // NVERTICES from allocating anything.
  if (vertex_lines.size() != static_cast<std::size_t>(num_vertices))
    parse_error(path, weights_line,
                "NVERTICES=" + std::to_string(num_vertices) + " but " + std::to_string(vertex_lines.size()) +
                    " vertex lines follow");
  Rig rig;
  rig.transforms.resize(12 * static_cast<Eigen::Index>(num_poses), num_handles);
  for (int j = 0; j < num_handles; ++j)
    rig.transforms.col(j) = Eigen::Map<const Eigen::VectorXd>(blocks[j].values.data(), 12 * num_poses);

  rig.weights = Eigen::MatrixXd::Zero(num_vertices, num_handles);
  std::vector<long> seen_at(num_vertices, 0);
  for (const VertexLine& entry : vertex_lines) {
    if (seen_at[entry.vertex] != 0)
      parse_error(path, entry.line,
                  "second weight line for vertex " + std::to_string(entry.vertex) + " (first at line " +
                      std::to_string(seen_at[entry.vertex]) + ")");
    seen_at[entry.vertex] = entry.line;
    for (const auto& [bone, weight] : entry.weights) {
      if (bone >= num_handles)
        parse_error(path, entry.line,
                    "bone index " + std::to_string(bone) + " out of range (" + std::to_string(num_handles) +
                        " *BONEANIMATION blocks)");
      rig.weights(entry.vertex, bone) = weight;
    }
  }
  return rig;
}

}  // namespace hyperskin::io
