// Validation of the options as a whole, and the presets (fit.h).
#include <hyperskin/fit.h>

#include <array>

namespace hyperskin {

void validate(const FitOptions& options) {
  validate_declared(options);
  validate_declared(options.vertex_transforms);
  validate_declared(options.closest_flat);
  validate_declared(options.simplex);
  validate(options.refine);
  validate_declared(options.skeleton);
  if (options.skeleton.skeleton && !options.refine.rigid)
    throw Error::about_options("{skeleton} needs {rigid}: a skeleton's bones rotate about their joints");
  if (options.skeleton.free_bone_lengths && !options.skeleton.skeleton)
    throw Error::about_options("{free_bone_lengths} is an option of {skeleton}, which is off");
}

const OptionInfo* find_option(std::string_view name) {
  const OptionInfo* found = nullptr;
  const FitOptions defaults;
  for_each_option(defaults, [&](std::string_view, const OptionInfo& info, auto) {
    if (info.name == name) found = &info;
  });
  return found;
}

namespace {
constexpr std::array<std::string_view, 2> kPresets = {"default", "paper"};
}  // namespace

std::span<const std::string_view> preset_names() { return kPresets; }

FitOptions fit_preset(std::string_view name) {
  FitOptions o;
  if (name == "default") return o;
  if (name == "paper") {
    o.vertex_transforms.normal_weight = 0;
    o.closest_flat.start_fraction = 0.5;
    o.closest_flat.subsample_vertices = 0;
    o.closest_flat.row_tolerance = 0;
    o.closest_flat.weight_by_min_singular = true;
    o.closest_flat.lbfgs_memory = 0;
    o.closest_flat.max_iterations = 2;
    o.refine.max_iterations = 0;
    return o;
  }
  std::string known;
  for (std::string_view p : kPresets) known += (known.empty() ? "" : ", ") + std::string(p);
  throw Error::about_options("{preset} '" + std::string(name) + "' is unknown (the presets: " + known + ")");
}

}  // namespace hyperskin
