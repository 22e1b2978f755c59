#pragma once
/// @file options.h
/// Declared options. Every field of an options struct (VertexTransformsOptions, ClosestFlatOptions, SimplexOptions,
/// RefineOptions, FitOptions) is declared once, beside its struct, with
///   - a name, unique over all options: the Python keyword, the key in report.json, and the CLI flag (`--name` with
///     '-' for '_');
///   - a group (how front ends sort the options), a range (for numbers), and one line of help.
/// The default is the field's own initialiser. validate_options() checks every range, and front ends generate their
/// flags, keywords and reports by walking the declarations (fit.h: for_each_option), so that nothing is typed twice.
/// A static_assert beside each struct checks that every field has a declaration.

#include <hyperskin/types.h>

#include <array>
#include <charconv>
#include <cmath>
#include <limits>
#include <string>
#include <string_view>
#include <utility>
#include <variant>

namespace hyperskin {

/// How front ends group the options (the CLI's --help sections).
enum class OptionGroup {
  basic,   ///< what most fits set
  engine,  ///< rigs for game engines: influences, rigidity, smoothness
  solver,  ///< the method's internals (advanced)
};

/// Allowed values of a numeric option: from min to max, each end included unless it is open. Infinite = unbounded.
struct OptionRange {
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
  bool min_open = false, max_open = false;

  constexpr bool contains(double v) const {
    return (min_open ? v > min : v >= min) && (max_open ? v < max : v <= max);
  }
};

/// [min, max] (max may be infinite).
constexpr OptionRange closed(double min, double max = std::numeric_limits<double>::infinity()) {
  return {min, max, false, false};
}
/// The numbers from min (included) up to max (excluded).
constexpr OptionRange right_open(double min, double max) { return {min, max, false, true}; }
/// The numbers between min and max, both excluded.
constexpr OptionRange open(double min, double max) { return {min, max, true, true}; }
/// Any value (for bool options).
constexpr OptionRange any_value() { return {}; }

/// What a declaration says about an option, whatever its type and struct.
struct OptionInfo {
  std::string_view name;  ///< unique over all options (see the file comment)
  OptionGroup group = OptionGroup::solver;
  OptionRange range;
  std::string_view help;  ///< one line
};

/// One option's declaration: its info, and the field of Options it describes.
template <class Options>
struct OptionDecl {
  OptionInfo info;
  std::variant<int Options::*, double Options::*, bool Options::*> field;
};

/// Declares field `field` of Options (see the file comment).
template <class Options, class T>
constexpr OptionDecl<Options> declare(std::string_view name, T Options::*field, OptionGroup group, OptionRange range,
                                      std::string_view help) {
  return {OptionInfo{name, group, range, help}, field};
}

/// A value as front ends show it: integers plainly, doubles in their shortest exact form ("0.05", "1e-12"), bools as
/// true/false, infinity as "inf".
inline std::string format_option_value(double v) {
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  char buffer[32];
  const auto end = std::to_chars(buffer, buffer + sizeof buffer, v).ptr;
  return std::string(buffer, end);
}
inline std::string format_option_value(int v) { return std::to_string(v); }
inline std::string format_option_value(bool v) { return v ? "true" : "false"; }

/// The range in words: "in [0, 100000]", "in (0, 1)", "at least 0" (empty for any value).
inline std::string describe_range(const OptionRange& r, bool integer) {
  auto num = [&](double v) { return integer && std::isfinite(v) ? std::to_string(static_cast<long long>(v))
                                                                 : format_option_value(v); };
  const bool low = std::isfinite(r.min), high = std::isfinite(r.max);
  if (low && high)
    return "in " + std::string(r.min_open ? "(" : "[") + num(r.min) + ", " + num(r.max) + (r.max_open ? ")" : "]");
  if (low) return (r.min_open ? "above " : "at least ") + num(r.min);
  if (high) return (r.max_open ? "below " : "at most ") + num(r.max);
  return "";
}

/// Throws Error::about_options naming the option if `value` is outside its declared range (or not finite).
template <class T>
void check_option(const OptionInfo& info, T value) {
  if constexpr (!std::is_same_v<T, bool>) {
    const double v = static_cast<double>(value);
    if (!std::isfinite(v) || !info.range.contains(v))
      throw Error::about_options("{" + std::string(info.name) + "} must be " +
                                 describe_range(info.range, std::is_integral_v<T>) + " (got " +
                                 format_option_value(value) + ")");
  }
}

/// Calls visit(info, value) for every declared option of `options`, in declaration order; value is a pointer to the
/// field (int*, double* or bool*; pointers to const for a const struct). Options is one of the options structs; its
/// declarations are found by declarations(std::type_identity<Options>).
template <class Options, class Visit>
void for_each_declared(Options& options, Visit&& visit) {
  using Plain = std::remove_const_t<Options>;
  for (const auto& decl : declarations(std::type_identity<Plain>{}))
    std::visit([&](auto field) { visit(decl.info, &(options.*field)); }, decl.field);
}

/// Checks every declared option of `options` against its range (check_option).
template <class Options>
void validate_declared(const Options& options) {
  for_each_declared(options, [](const OptionInfo& info, auto value) { check_option(info, *value); });
}

namespace detail {
/// Converts to anything: counts the fields of an aggregate by trying to brace-initialise it with more and more of
/// these (field_count below).
struct AnyField {
  template <class T>
  constexpr operator T() const;
};
}  // namespace detail

/// The number of fields of the aggregate T (for the static_asserts that every field is declared).
template <class T, class... Fields>
consteval std::size_t field_count() {
  if constexpr (requires { T{Fields{}..., detail::AnyField{}}; })
    return field_count<T, Fields..., detail::AnyField>();
  else
    return sizeof...(Fields);
}

}  // namespace hyperskin
