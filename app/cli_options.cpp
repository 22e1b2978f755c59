#include "cli_options.h"

#include <algorithm>

namespace hyperskin::app {
namespace {

/// Short aliases of a few flags that users type often (-H as in the paper's H, -K as in Dem Bones' nnz).
std::string short_alias(std::string_view name) {
  if (name == "handles") return "-H,";
  if (name == "max_influences") return "-K,";
  return "";
}

const char* cli_group_of(OptionGroup group) {
  switch (group) {
    case OptionGroup::basic:
      return kBasicGroup;
    case OptionGroup::engine:
      return kEngineGroup;
    case OptionGroup::solver:
      return kSolverGroup;
  }
  return kSolverGroup;
}

/// Copies the option `name` from one FitOptions to another.
void copy_option(const FitOptions& from, FitOptions& to, const std::string& name) {
  for_each_option(to, [&](std::string_view section, const OptionInfo& info, auto target) {
    if (info.name != name) return;
    for_each_option(from, [&](std::string_view from_section, const OptionInfo& from_info, auto source) {
      if (from_section == section && from_info.name == name) {
        if constexpr (std::is_same_v<std::remove_cvref_t<decltype(*source)>, std::remove_cvref_t<decltype(*target)>>)
          *target = *source;
      }
    });
  });
}

}  // namespace

std::string flag_of(std::string_view name) {
  std::string flag = "--" + std::string(name);
  std::replace(flag.begin(), flag.end(), '_', '-');
  return flag;
}

template <class T>
std::string help_of(const OptionInfo& info, T default_value) {
  std::string help(info.help);
  if constexpr (std::is_same_v<T, bool>) return help;
  const std::string range = describe_range(info.range, std::is_integral_v<T>);
  return help + " (default " + format_option_value(default_value) + (range.empty() ? "" : "; " + range) + ")";
}

template <class T>
CLI::Option* add_declared(CLI::App* cmd, const OptionInfo& info, T* value, const std::string& group) {
  CLI::Option* flag;
  if constexpr (std::is_same_v<T, bool>) {
    // A bool option is a flag that turns it the other way from its default: --name, or --no-name.
    flag = *value ? cmd->add_flag("!" + flag_of("no_" + std::string(info.name)), *value, help_of(info, *value))
                  : cmd->add_flag(flag_of(info.name), *value, help_of(info, *value));
  } else {
    flag = cmd->add_option(short_alias(info.name) + flag_of(info.name), *value, help_of(info, *value));
  }
  flag->group(group.empty() ? cli_group_of(info.group) : group);
  return flag;
}

template CLI::Option* add_declared<int>(CLI::App*, const OptionInfo&, int*, const std::string&);

void FitOptionFlags::add_group(CLI::App* cmd, OptionGroup group, const std::string& cli_group) {
  for_each_option(parsed_, [&](std::string_view, const OptionInfo& info, auto value) {
    if (info.group != group) return;
    flags_.push_back(add_declared(cmd, info, value, cli_group));
    names_.emplace_back(info.name);
  });
}

bool FitOptionFlags::given(std::string_view name) const {
  for (size_t k = 0; k < flags_.size(); ++k)
    if (names_[k] == name) return flags_[k]->count() > 0;
  return false;
}

void FitOptionFlags::without_default(std::string_view name, const std::string& note) {
  for (size_t k = 0; k < flags_.size(); ++k)
    if (names_[k] == name) {
      const OptionInfo& info = *find_option(name);
      const std::string range = describe_range(info.range, true);
      flags_[k]->description(std::string(info.help) + " (" + note + (range.empty() ? "" : "; " + range) + ")");
    }
}

void FitOptionFlags::add_preset(CLI::App* cmd, const std::string& cli_group) {
  std::string names;
  for (std::string_view p : preset_names()) names += (names.empty() ? "" : ", ") + std::string(p);
  cmd->add_option("--preset", preset_,
                  "Start from a preset's options (the flags given still apply): " + names +
                      ". 'paper' is the authors' algorithm as the paper ran it (README)")
      ->group(cli_group);
}

FitOptions FitOptionFlags::options() const {
  FitOptions o = preset_.empty() ? FitOptions{} : fit_preset(preset_);
  for (size_t k = 0; k < flags_.size(); ++k)
    if (flags_[k]->count() > 0) copy_option(parsed_, o, names_[k]);
  return o;
}

}  // namespace hyperskin::app
