#pragma once
/// @file dmat.h
/// libigl's ASCII DMAT matrices and the `.Tmat` handle-transform files of the ground-truth rigs (see
/// ../shared/data/README.md).

#include <Eigen/Core>
#include <string>
#include <string_view>
#include <vector>

namespace hyperskin::io {

/// Reads an ASCII DMAT file: first line `cols rows` (each at most INT_MAX), then cols·rows numbers in column-major
/// order.
/// @return rows by cols matrix.
/// @throws Error(Io) if unreadable; Error(InvalidInput) naming the file for a bad header, malformed or non-finite
///         numbers, or a count of numbers other than cols·rows.
Eigen::MatrixXd read_dmat(const std::string& path);

/// Parses the contents of a DMAT file held in memory, as read_dmat does (read_dmat reads the file and calls this).
/// @param[in] text  the file's bytes
/// @param[in] name  the file name that error messages start with
/// @throws Error(InvalidInput) as read_dmat does.
Eigen::MatrixXd parse_dmat(std::string_view text, const std::string& name);

/// Reads a `.Tmat` file: for each handle, 4 lines of 3 numbers: the 3x4 transform stored as its 4x3 transpose
/// (rows 1-3 are the columns of the linear part, row 4 the translation), so v' = [x y z 1] · B.
/// @return one 3x4 matrix per handle: T(k, c) = B(c, k), B the handle's 4x3 block.
/// @throws Error(Io) if unreadable; Error(InvalidInput) naming the file for a malformed number, no numbers at all, or
///         a count of numbers that is not a multiple of 12.
std::vector<Eigen::Matrix<double, 3, 4>> read_tmat(const std::string& path);

/// Parses the contents of a `.Tmat` file held in memory, as read_tmat does (read_tmat reads the file and calls this).
/// @param[in] text  the file's bytes
/// @param[in] name  the file name that error messages start with
/// @throws Error(InvalidInput) as read_tmat does.
std::vector<Eigen::Matrix<double, 3, 4>> parse_tmat(std::string_view text, const std::string& name);

}  // namespace hyperskin::io
