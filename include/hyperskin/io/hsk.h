#pragma once
/// @file hsk.h
/// The .hsk file: a rig stored compactly, to rebuild an animation from it and the rest mesh (which the file does not
/// hold: the decoder has it, as the paper's bits-per-vertex-per-frame formula also assumes). It holds the integers of
/// quantize.h's QuantizedWeights and QuantizedTransforms, as zigzag varints (the transforms delta-coded across the
/// poses), each of its three sections compressed by zstd. The README ("The .hsk file") documents it byte by byte.
///
/// Everything a decoder rebuilds is HskFile::rig(): the encoder measures its error on exactly that rig.

#include <hyperskin/quantize.h>

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace hyperskin::io {

inline constexpr int kHskVersion = 1;

/// What a .hsk file holds.
struct HskFile {
  QuantizedWeights weights;
  QuantizedTransforms transforms;
  std::vector<std::string> pose_names;  ///< P names (the decoder writes NAME.obj); each 1..255 bytes, no '/'
  /// The encoder's measurement of the decoded animation against its input (metrics.h), so that a decoder without
  /// the input can report it; −1 = not measured.
  float e_rms = -1, kg_error = -1;
  /// The rig a decoder rebuilds: weights.decoded(), transforms.decoded().
  Rig rig() const;
};

/// The file's bytes.
/// @param[in] level  zstd's compression level (1..22; the default is its strongest practical one)
/// @throws Error(InvalidArgument) if the parts' sizes disagree or a pose name is not valid.
std::string encode_hsk(const HskFile& file, int level = 19);

/// The size in bytes of each part of encode_hsk's output at a compression level: the header, checksum and pose names
/// together (fixed), and the two sections that the quantisation changes. total() = encode_hsk(...).size().
struct HskSize {
  size_t fixed = 0, transforms = 0, weights = 0;
  size_t total() const { return fixed + transforms + weights; }
};
size_t hsk_fixed_size(const std::vector<std::string>& pose_names, int level);
size_t hsk_transforms_size(const QuantizedTransforms& transforms, int level);
size_t hsk_weights_size(const QuantizedWeights& weights, int level);

/// Decodes a .hsk file's bytes.
/// @param[in] label        how messages name the input (its path)
/// @param[in] max_payload  the largest total of the sections' decompressed sizes to accept (a small file cannot ask
///                         for more memory than this)
/// @throws Error(InvalidInput) naming the label and what is wrong: not a .hsk file, another version, truncated, a
///         checksum that does not match, sizes that disagree, values out of range.
HskFile parse_hsk(std::string_view bytes, const std::string& label, size_t max_payload = size_t(1) << 31);

/// @throws as parse_hsk, and Error(Io) if the file cannot be read.
HskFile read_hsk(const std::string& path);
/// @throws as encode_hsk, and Error(Io) if the file cannot be written.
void write_hsk(const std::string& path, const HskFile& file, int level = 19);

}  // namespace hyperskin::io
