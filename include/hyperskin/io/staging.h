#pragma once
/// @file staging.h
/// Outputs that appear only when complete: files are written to a hidden sibling ("." + name + ".partial-PID") and
/// renamed into place by commit(). Destroying an uncommitted output removes what was written, so an error or Ctrl-C
/// never leaves a half-written result behind.

#include <filesystem>
#include <string>
#include <vector>

namespace hyperskin::io {

/// An output directory (for example a rig directory, io/rig.h).
class StagedDirectory {
 public:
  /// Checks the target now, so that a long computation does not end in an unusable one.
  /// @param[in] target  the directory to produce (a trailing '/' is allowed)
  /// @param[in] force   replace a target that exists and is not empty
  /// @param[in] inputs  files the target must not contain (it would replace them)
  /// @param[in] label   how messages name the target, e.g. "--out" (messages read "<label> <target>: ...")
  /// @throws Error(Io) if the target is not a directory, is not empty (without force), or its parent cannot be
  ///         created; Error(InvalidArgument) if it contains an input.
  StagedDirectory(const std::string& target, bool force, const std::vector<std::string>& inputs,
                  const std::string& label = "");
  ~StagedDirectory();
  StagedDirectory(const StagedDirectory&) = delete;
  StagedDirectory& operator=(const StagedDirectory&) = delete;

  /// The path of `name` inside the staging directory (where to write the target's file `name`).
  std::string file(const std::string& name) const;
  /// The staging directory itself.
  std::string path() const { return staging_.string(); }
  /// A message about a file in the staging directory, with the target's path instead.
  std::string as_target(std::string message) const;
  /// Moves the staging directory into place (replacing an existing target).
  /// @throws Error(Io) if it cannot.
  void commit();

 private:
  /// Removes the parent directories that the constructor created, from the innermost up, while they are empty.
  void remove_created_parents() const;

  std::string label_;
  std::filesystem::path target_, staging_;
  std::filesystem::path created_parent_;  ///< the outermost parent directory created by the constructor; or empty
  bool committed_ = false;
};

/// An output file (for example a .glb), with the files written beside it under their own names (a .gltf's .bin).
/// They are written into a hidden staging directory beside the target, under their final names.
class StagedFile {
 public:
  /// @param[in] label       how messages name the file, e.g. "--gltf"
  /// @param[in] companions  names of the other files written beside it (in its directory), e.g. "rig.bin"
  /// @throws Error(Io) if the target is a directory, it or a companion exists (without force) or their directory does
  ///         not exist; Error(InvalidArgument) if it or a companion is one of the inputs.
  StagedFile(const std::string& label, const std::string& target, bool force, const std::vector<std::string>& inputs,
             const std::vector<std::string>& companions = {});
  ~StagedFile();
  StagedFile(const StagedFile&) = delete;
  StagedFile& operator=(const StagedFile&) = delete;

  /// Where to write the file (its companions go beside it, in the same directory, under their names).
  std::string path() const { return (staging_ / target_.filename()).string(); }
  /// A message about a staged file, with the target's directory instead.
  std::string as_target(std::string message) const;
  /// Moves the file and its companions into place. @throws Error(Io) if it cannot.
  void commit();

 private:
  std::filesystem::path target_, staging_;
  std::vector<std::string> companions_;
  bool committed_ = false;
};

}  // namespace hyperskin::io
