#include <hyperskin/io/staging.h>
#include <hyperskin/types.h>
#include <unistd.h>

#include <algorithm>

namespace fs = std::filesystem;

namespace hyperskin::io {
namespace {

/// "<label> <target>" for messages (just the target without a label).
std::string named(const std::string& label, const std::string& target) {
  return label.empty() ? target : label + " " + target;
}

/// The hidden sibling that a target is written to first.
fs::path staging_path(const fs::path& parent, const fs::path& target) {
  return parent / ("." + fs::absolute(target).filename().string() + ".partial-" + std::to_string(getpid()));
}

}  // namespace

StagedDirectory::StagedDirectory(const std::string& target, bool force, const std::vector<std::string>& inputs,
                                 const std::string& label)
    : label_(label), target_(target) {
  if (target_.empty()) throw Error(ErrorCode::InvalidArgument, named(label, "") + ": no output directory given");
  // "rig/" names the directory rig: without this its parent would be rig itself, and the staging directory would go
  // inside the target, which commit() then cannot rename.
  while (!target_.has_filename() && target_.has_relative_path()) target_ = target_.parent_path();
  const std::string name = named(label, target);
  std::error_code ec;
  if (fs::exists(target_, ec)) {
    if (!fs::is_directory(target_, ec)) throw Error(ErrorCode::Io, name + ": exists and is not a directory");
    if (!fs::is_empty(target_, ec) && !force)
      throw Error(ErrorCode::Io, name + ": directory exists and is not empty (use --force to replace it)");
  }
  // Never replace a directory that holds an input.
  const fs::path canonical_target = fs::weakly_canonical(fs::absolute(target_), ec);
  for (const auto& in : inputs) {
    const fs::path p = fs::weakly_canonical(fs::absolute(in), ec);
    auto [t, q] = std::mismatch(canonical_target.begin(), canonical_target.end(), p.begin(), p.end());
    if (t == canonical_target.end()) throw Error(ErrorCode::InvalidArgument, name + ": would overwrite the input " + in);
  }
  const fs::path parent = fs::absolute(target_).parent_path();
  // The parent directories that do not exist yet are created now, and removed again if no output is committed.
  for (fs::path p = parent; !p.empty() && !fs::exists(p, ec) && !ec; p = p.parent_path()) {
    created_parent_ = p;
    if (p == p.root_path()) break;
  }
  fs::create_directories(parent, ec);
  staging_ = staging_path(parent, target_);
  fs::remove_all(staging_, ec);
  if (!fs::create_directory(staging_, ec)) {
    const std::string why = ec.message();
    remove_created_parents();
    throw Error(ErrorCode::Io, name + ": cannot create a directory in " + parent.string() + " (" + why + ")");
  }
}

StagedDirectory::~StagedDirectory() {
  std::error_code ec;
  if (committed_) return;
  fs::remove_all(staging_, ec);
  remove_created_parents();
}

std::string StagedDirectory::file(const std::string& name) const { return (staging_ / name).string(); }

std::string StagedDirectory::as_target(std::string message) const {
  const std::string staged = staging_.string(), target = target_.string();
  for (size_t at = message.find(staged); at != std::string::npos; at = message.find(staged, at + target.size()))
    message.replace(at, staged.size(), target);
  return message;
}

void StagedDirectory::commit() {
  std::error_code ec;
  fs::path old;
  const std::string name = named(label_, target_.string());
  if (fs::exists(target_, ec)) {
    old = staging_;
    old += ".old";
    fs::rename(target_, old, ec);
    if (ec) throw Error(ErrorCode::Io, name + ": cannot replace it (" + ec.message() + ")");
  }
  fs::rename(staging_, target_, ec);
  if (ec) {
    if (!old.empty()) fs::rename(old, target_, ec);
    throw Error(ErrorCode::Io, name + ": cannot move the result into place");
  }
  committed_ = true;
  if (!old.empty()) fs::remove_all(old, ec);
}

void StagedDirectory::remove_created_parents() const {
  if (created_parent_.empty()) return;
  std::error_code ec;
  for (fs::path p = staging_.parent_path(); fs::remove(p, ec) && p != created_parent_; p = p.parent_path()) {
  }
}

StagedFile::StagedFile(const std::string& label, const std::string& target, bool force,
                       const std::vector<std::string>& inputs, const std::vector<std::string>& companions)
    : target_(target), companions_(companions) {
  const std::string name = named(label, target);
  std::error_code ec;
  if (fs::is_directory(target_, ec)) throw Error(ErrorCode::Io, name + ": is a directory");
  const fs::path parent = fs::absolute(target_).parent_path();
  std::vector<fs::path> all = {target_};
  for (const std::string& c : companions) all.push_back(parent / c);
  for (const fs::path& f : all) {
    if (fs::exists(f, ec) && !force)
      throw Error(ErrorCode::Io, name + ": " + (f == target_ ? "exists" : f.string() + " exists") +
                                     " (use --force to replace it)");
    for (const auto& in : inputs)
      if (fs::equivalent(f, in, ec)) throw Error(ErrorCode::InvalidArgument, name + ": would overwrite the input " + in);
  }
  if (!fs::is_directory(parent, ec))
    throw Error(ErrorCode::Io, name + ": the directory " + parent.string() + " does not exist");
  staging_ = staging_path(parent, target_);
  fs::remove_all(staging_, ec);
  if (!fs::create_directory(staging_, ec))
    throw Error(ErrorCode::Io, name + ": cannot create a file in " + parent.string() + " (" + ec.message() + ")");
}

StagedFile::~StagedFile() {
  std::error_code ec;
  fs::remove_all(staging_, ec);
}

std::string StagedFile::as_target(std::string message) const {
  const std::string staged = staging_.string(), target = fs::absolute(target_).parent_path().string();
  for (size_t at = message.find(staged); at != std::string::npos; at = message.find(staged, at + target.size()))
    message.replace(at, staged.size(), target);
  return message;
}

void StagedFile::commit() {
  std::error_code ec;
  const fs::path parent = fs::absolute(target_).parent_path();
  for (const std::string& c : companions_) {
    if (!fs::exists(staging_ / c, ec)) continue;
    fs::rename(staging_ / c, parent / c, ec);
    if (ec) throw Error(ErrorCode::Io, (parent / c).string() + ": cannot move the result into place (" + ec.message() + ")");
  }
  fs::rename(staging_ / target_.filename(), target_, ec);
  if (ec) throw Error(ErrorCode::Io, target_.string() + ": cannot move the result into place (" + ec.message() + ")");
  committed_ = true;
  fs::remove_all(staging_, ec);
}

}  // namespace hyperskin::io
