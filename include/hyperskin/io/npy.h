#pragma once
/// @file npy.h
/// NumPy .npy arrays (format versions 1.0 to 3.0): read as double, written as float64 little-endian C order.

#include <cstdint>
#include <string>
#include <string_view>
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

/// Reads a .npy file holding float64 or float32 ('<f8', '<f4') or little-endian integers ('<i8', '<i4', '<i2', '|i1',
/// '<u8', '<u4', '<u2', '|u1'; converted to double), C or Fortran order (Fortran is transposed to C).
/// @throws Error(Io) if unreadable; Error(InvalidInput) naming the file for a bad magic string, header, dtype or a
///         file shorter than its header says.
NpyArray read_npy(const std::string& path);

/// Parses the contents of a .npy file held in memory, as read_npy does (read_npy reads the file and calls this).
/// @param[in] bytes  the file's bytes
/// @param[in] name   the file name that error messages start with
/// @throws Error(InvalidInput) as read_npy does.
NpyArray parse_npy(std::string_view bytes, const std::string& name);

}  // namespace hyperskin::io
