// Tests of the option declarations (options.h, fit.h): every option declared once, with a unique name, a default
// inside its range and a help line; validation names the option and its range; the presets.
#include <gtest/gtest.h>
#include <hyperskin/fit.h>

#include <cmath>
#include <set>

using namespace hyperskin;

namespace {

/// Runs f, expecting an Error::about_options that names `option`.
template <class F>
void expect_option_error(F&& f, const std::string& option) {
  try {
    f();
    ADD_FAILURE() << "no error for " << option;
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::InvalidArgument) << e.what();
    const auto names = e.options();
    EXPECT_NE(std::find(names.begin(), names.end(), option), names.end()) << e.what();
  }
}

}  // namespace

TEST(Options, EveryOptionHasAUniqueNameAHelpLineAndADefaultInItsRange) {
  std::set<std::string> names;
  int count = 0;
  const FitOptions defaults;
  for_each_option(defaults, [&](std::string_view, const OptionInfo& info, auto value) {
    ++count;
    EXPECT_FALSE(info.name.empty());
    EXPECT_TRUE(names.insert(std::string(info.name)).second) << "two options named " << info.name;
    EXPECT_FALSE(info.help.empty()) << info.name;
    EXPECT_EQ(info.help.find('\n'), std::string_view::npos) << info.name;
    EXPECT_TRUE(info.range.contains(static_cast<double>(*value))) << info.name << " = " << *value;
    EXPECT_EQ(find_option(info.name), &info) << info.name;
  });
  // FitOptions' own 2, Step 1's 2, Step 2's 12, Step 3's 7, the refinement's 11, the skeleton's 3.
  EXPECT_EQ(count, 37);
  EXPECT_EQ(find_option("no_such_option"), nullptr);
  EXPECT_NO_THROW(validate(defaults));
}

TEST(Options, EveryNumericOptionOutsideItsRangeIsRefusedByName) {
  // For each numeric option, a value just outside each finite end of its range (and NaN for doubles).
  const FitOptions defaults;
  for_each_option(defaults, [&](std::string_view, const OptionInfo& info, auto) {
    std::vector<double> bad;
    const OptionRange& r = info.range;
    if (std::isfinite(r.min)) bad.push_back(r.min_open ? r.min : r.min - 1);
    if (std::isfinite(r.max)) bad.push_back(r.max_open ? r.max : r.max + 1);
    for (double v : bad) {
      FitOptions o;
      bool numeric = false;
      for_each_option(o, [&](std::string_view, const OptionInfo& other, auto value) {
        using T = std::remove_pointer_t<decltype(value)>;
        if constexpr (!std::is_same_v<T, bool>) {
          if (other.name == info.name) *value = static_cast<T>(v), numeric = true;
        }
      });
      if (!numeric) continue;
      expect_option_error([&] { validate(o); }, std::string(info.name));
    }
  });
  FitOptions o;
  o.closest_flat.relative_tolerance = std::nan("");
  expect_option_error([&] { validate(o); }, "flat_tol");
}

TEST(Options, ErrorsSpellTheOptionsAsTheFrontEndDoes) {
  FitOptions o;
  o.refine.max_influences = -3;
  try {
    validate(o);
    FAIL();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "max_influences must be at least 0 (got -3)");
    EXPECT_EQ(e.spelled([](std::string_view n) { return "--" + std::string(n); }),
              "--max_influences must be at least 0 (got -3)");
  }
  // An error that is not about options is spelled as it is, braces and all.
  const Error plain(ErrorCode::Io, "{x}.obj: cannot open");
  EXPECT_EQ(plain.spelled([](std::string_view) { return std::string("?"); }), "{x}.obj: cannot open");
  EXPECT_TRUE(plain.options().empty());
}

TEST(Options, RefinementOnlyOptionsNeedRefinementPasses) {
  FitOptions o;
  o.refine.max_iterations = 0;
  EXPECT_NO_THROW(validate(o));
  o.refine.rigid = true;
  o.refine.solve_rest = true;
  try {
    validate(o);
    FAIL();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "rigid and solve_rest work inside the refinement, which refine_iters 0 turns off");
    EXPECT_EQ(e.options(), (std::vector<std::string>{"rigid", "solve_rest", "refine_iters"}));
  }
}

TEST(Options, PresetsAreValidAndUnknownOnesAreListed) {
  for (std::string_view name : preset_names()) EXPECT_NO_THROW(validate(fit_preset(name))) << name;
  const FitOptions paper = fit_preset("paper");
  EXPECT_EQ(paper.refine.max_iterations, 0);
  EXPECT_TRUE(paper.closest_flat.weight_by_min_singular);
  EXPECT_EQ(paper.closest_flat.lbfgs_memory, 0);
  EXPECT_EQ(paper.closest_flat.max_iterations, 2);
  EXPECT_EQ(paper.vertex_transforms.normal_weight, 0);
  try {
    fit_preset("fast");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("'fast' is unknown (the presets: default, paper)"), std::string::npos)
        << e.what();
  }
}
