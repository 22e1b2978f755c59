#pragma once
/// @file skin_txt.h
/// The SSD "skin.txt" rig format of Le & Deng's SSDR, also written by the hyperskinning authors:
/// ```
/// ####...                                  (comment lines start with '#')
/// *BONEANIMATION, BONEINDEX=<j>, NFRAMES=<P>        one block per handle j = 0..H-1
/// <p> T00 T01 T02 T03 T10 T11 T12 T13 T20 T21 T22 T23 0 0 0 1    P lines: the 3x4 row-major, then 0 0 0 1
/// *VERTEXWEIGHTS, NVERTICES=<N>  #(vtx0Based bone0 w0 bone1 w1 ... )
/// <i>  <j> <w> <j> <w> ...                 one line per vertex (note the double space); we list non-zero weights
/// ```
/// Readers also accept (and ignore) an `*OBJFILENAME` section.

#include <hyperskin/types.h>

#include <string>
#include <string_view>
#include <vector>

namespace hyperskin::io {

/// Writes rig in skin.txt format. Weights with |w| <= drop_below are omitted from the weight lines (0 keeps all
/// non-zero ones). comment_lines are written (each prefixed by "# ") in the leading comment block.
/// @throws Error(Io) if the file cannot be written.
void write_skin_txt(const std::string& path, const Rig& rig, const std::vector<std::string>& comment_lines = {},
                    double drop_below = 0.0);

/// Reads a skin.txt file written by write_skin_txt, SSDR or the hyperskinning authors. Tokens may be separated by any
/// whitespace; '#' starts a comment; frame lines hold 13 or 17 numbers. H is the number of *BONEANIMATION blocks
/// (BONEINDEX 0..H-1, each once, all with the same NFRAMES = P); N is NVERTICES, and each vertex 0..N-1 has one line.
/// Weights a vertex line does not list are 0.
/// @throws Error(Io) if unreadable; Error(InvalidInput) naming the file and line for malformed content.
Rig read_skin_txt(const std::string& path);

/// Parses the contents of a skin.txt file held in memory, as read_skin_txt does (read_skin_txt reads the file and
/// calls this).
/// @param[in] text  the file's bytes
/// @param[in] name  the file name that error messages start with
/// @throws Error(InvalidInput) as read_skin_txt does.
Rig parse_skin_txt(std::string_view text, const std::string& name);

}  // namespace hyperskin::io
