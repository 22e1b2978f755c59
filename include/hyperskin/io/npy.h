#pragma once
/// @file npy.h
/// NumPy .npy arrays (format version 1.0): float64, little-endian, C order.

#include <cstdint>
#include <string>
#include <vector>

namespace hyperskin::io {

/// An array read from a .npy file, converted to double, in C (row-major) order.
struct NpyArray {
  std::vector<std::int64_t> shape;
  std::vector<double> data;  ///< product(shape) values, row-major
};

/// Writes data (row-major, product(shape) values) as a float64 little-endian C-order .npy file.
/// @throws Error(Io) if the file cannot be written.
void write_npy(const std::string& path, const std::vector<std::int64_t>& shape, const double* data);

/// Reads a .npy file holding float64 or float32 ('<f8', '<f4'), C or Fortran order (Fortran is transposed to C).
/// @throws Error(Io) if unreadable; Error(InvalidInput) naming the file for a bad magic string, header, dtype or a
///         file shorter than its header says.
NpyArray read_npy(const std::string& path);

}  // namespace hyperskin::io
