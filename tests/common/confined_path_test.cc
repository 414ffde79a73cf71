#include "core/common/confined_path.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>

#include "tests/testing/temp_dir.h"

namespace foresight::common {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using ::testing::Not;

// The message ResolveConfined throws for `name`, or "" when it resolves.
std::string ErrorOf(const std::string& name, const std::vector<fs::path>& roots) {
  try {
    static_cast<void>(ResolveConfined(name, roots, "octree file", "the scenes directory"));
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(ResolveConfined, FindsFilesInsideTheRootsInOrder) {
  testing::TempDir first, second;
  second.Write("maps/a.bt", "second");
  second.Write("b.bt", "second");
  first.Write("b.bt", "first");
  const ConfinedFile a = ResolveConfined("maps/a.bt", {first.path(), second.path()}, "f", "here");
  EXPECT_EQ(a.path, fs::canonical(second.File("maps/a.bt")));
  EXPECT_EQ(a.display, "maps/a.bt");
  EXPECT_EQ(ResolveConfined("b.bt", {first.path(), second.path()}, "f", "here").path,
            fs::canonical(first.File("b.bt")));
  // ".." that stays inside is only a longer name.
  EXPECT_EQ(ResolveConfined("maps/../b.bt", {second.path()}, "f", "here").path,
            fs::canonical(second.File("b.bt")));
}

TEST(ResolveConfined, RefusesEscapesAlikeWhetherOrNotTheTargetExists) {
  testing::TempDir root, outside;
  outside.Write("secret.bt", "x");
  const std::string relative_secret = fs::relative(outside.File("secret.bt"), root.path()).string();
  ASSERT_THAT(relative_secret, ::testing::StartsWith(".."));
  const std::string refusal = "must be a relative path inside the scenes directory";
  // An existing and a missing target get the same answer, and no server path is shown.
  const std::vector<std::string> escapes = {outside.File("secret.bt"),
                                            outside.File("none.bt"),
                                            relative_secret,
                                            relative_secret + ".none",
                                            "../x.bt",
                                            "a/../../x.bt",
                                            "/etc/shadow"};
  for (const std::string& name : escapes) {
    const std::string error = ErrorOf(name, {root.path()});
    EXPECT_THAT(error, HasSubstr(refusal)) << name;
    EXPECT_THAT(error, Not(HasSubstr("not found"))) << name;
    EXPECT_THAT(error, Not(HasSubstr(root.path()))) << name;
  }
  // A symbolic link inside the root that leads out is an escape too.
  fs::create_symlink(outside.path(), root.File("link"));
  EXPECT_THAT(ErrorOf("link/secret.bt", {root.path()}), HasSubstr(refusal));
}

TEST(ResolveConfined, NamesMissingFilesRelativeToTheirRoot) {
  testing::TempDir root;
  const std::string error = ErrorOf("maps/none.bt", {root.path()});
  EXPECT_EQ(error, "octree file 'maps/none.bt' not found in the scenes directory");
  EXPECT_THAT(ErrorOf("", {root.path()}), HasSubstr("a file name is required"));
  EXPECT_THAT(ErrorOf("a\rb.bt", {root.path()}), HasSubstr("control characters"));
  // A directory is not a file; no root at all finds nothing.
  root.Write("maps/x.bt", "x");
  EXPECT_THAT(ErrorOf("maps", {root.path()}), HasSubstr("not found"));
  EXPECT_THAT(ErrorOf("maps/x.bt", {}), HasSubstr("not found"));
}

}  // namespace
}  // namespace foresight::common
