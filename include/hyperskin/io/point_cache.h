#pragma once
/// @file point_cache.h
/// Point caches: every vertex's position in every frame, without faces (those come from a rest mesh).
///
/// PC2 (3ds Max, Blender; little-endian):
///   char[12] "POINTCACHE2\0", int32 version (1), int32 points N, float32 start frame, float32 sample rate (frames
///   between samples), int32 samples P, then P·N·3 float32 (x y z of every point, frame by frame).
/// MDD (LightWave, Maya, Houdini, Blender; big-endian):
///   int32 frames P, int32 points N, float32 times[P] (seconds), then P·N·3 float32.

#include <Eigen/Core>
#include <string>
#include <string_view>
#include <vector>

namespace hyperskin::io {

/// The frames of a point cache.
struct PointCache {
  Eigen::MatrixXd poses;           ///< 3P by N (the layout of Animation::poses)
  std::vector<double> frames;      ///< P frame numbers (PC2: start + k · rate), or empty (MDD)
  std::vector<double> times;       ///< P seconds (MDD), or empty (PC2 has no frame rate)
};

/// Reads a PC2 file. @throws Error(Io) if unreadable; Error(InvalidInput) naming the file for a bad signature or
/// version, counts that are negative or do not fit, a file shorter (or longer) than its header promises, a sample
/// rate that is not positive, or non-finite positions.
PointCache read_pc2(const std::string& path);
/// Parses the bytes of a PC2 file, as read_pc2 does; `name` starts every message.
PointCache parse_pc2(std::string_view bytes, const std::string& name);
/// Writes poses (3P by N) as PC2 with the given start frame and sample rate. @throws Error(Io).
void write_pc2(const std::string& path, const Eigen::MatrixXd& poses, double start_frame = 0, double sample_rate = 1);

/// Reads an MDD file. @throws as read_pc2, and for times that are not finite or decrease.
PointCache read_mdd(const std::string& path);
/// Parses the bytes of an MDD file, as read_mdd does.
PointCache parse_mdd(std::string_view bytes, const std::string& name);
/// Writes poses (3P by N) as MDD with P times in seconds. @throws Error(Io).
void write_mdd(const std::string& path, const Eigen::MatrixXd& poses, const std::vector<double>& times);

}  // namespace hyperskin::io
