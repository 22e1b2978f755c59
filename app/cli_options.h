#pragma once
/// @file cli_options.h
/// The declared options (options.h) as CLI11 flags: each option's flag is `--name` with '-' for '_' (and a short
/// alias for a few), its help is the declaration's with the default and the range, its group the declaration's.

#include <hyperskin/fit.h>

#include <CLI/CLI.hpp>
#include <string>
#include <vector>

namespace hyperskin::app {

/// The --help groups, in the order they are listed.
inline constexpr const char* kInputGroup = "Inputs";
inline constexpr const char* kBasicGroup = "Basics";
inline constexpr const char* kOutputGroup = "Outputs";
inline constexpr const char* kExistingRigGroup = "Existing rig (solve only one half)";
inline constexpr const char* kEngineGroup = "Game-engine rigs";
inline constexpr const char* kSolverGroup = "Solver (advanced)";

/// The CLI flag of a declared option's name: "--max-influences" for "max_influences".
std::string flag_of(std::string_view name);

/// Adds one declared option to a command as a flag bound to `value`, in `group` (its declaration's by default). The
/// help is the declaration's with the default and range: "Step 2: most iterations (default 300; in [0, 100000])";
/// a bool option is a flag that turns it the other way from its default (--name, or --no-name).
template <class T>
CLI::Option* add_declared(CLI::App* cmd, const OptionInfo& info, T* value, const std::string& group = "");

/// Every declared option of FitOptions as flags of the fit command, plus --preset.
class FitOptionFlags {
 public:
  /// Adds the options of one group (OptionGroup) to cmd, in declaration order, under the CLI group `cli_group`.
  void add_group(CLI::App* cmd, OptionGroup group, const std::string& cli_group);
  /// Shows `note` instead of an option's default in its help (for an option that must be given, or another instead).
  void without_default(std::string_view name, const std::string& note);
  /// Adds --preset to cmd.
  void add_preset(CLI::App* cmd, const std::string& cli_group);

  /// After parsing: the preset's options (the defaults without --preset) with every flag given applied on top.
  FitOptions options() const;
  /// Whether the option's flag was given.
  bool given(std::string_view name) const;
  /// The preset given, or "".
  const std::string& preset() const { return preset_; }

 private:
  FitOptions parsed_;                // where CLI11 writes the flags given
  std::vector<CLI::Option*> flags_;  // one per declared option added, in for_each_option order within its group
  std::vector<std::string> names_;   // their names
  std::string preset_;
};

}  // namespace hyperskin::app
