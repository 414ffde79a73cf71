#pragma once

#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

namespace foresight::common {

// A file that data (a scene's octree, a robot description's mesh) refers to, found inside one of
// the directories it may come from.
struct ConfinedFile {
  std::filesystem::path path;  // absolute, symbolic links resolved
  std::string display;         // `name` as given, for messages: never an absolute server path
};

// Resolves `name`, a relative '/'-separated path taken from data, against `roots` (searched in
// order; the first that holds a regular file of that name wins). Data may only name files inside
// its roots: `name` must be relative, may not climb out of its root with "..", and may not reach
// outside it through a symbolic link. Throws std::invalid_argument starting with `what` and the
// quoted name when `name` is empty, holds a control character, is absolute or escapes - with the
// same message whether or not such a file exists, so that a refusal tells nothing about the
// server's files - or when no root holds it ("not found in <roots_label>"). `roots_label` names
// the roots in messages (e.g. "the scenes directory") instead of their server paths.
[[nodiscard]] inline ConfinedFile ResolveConfined(std::string_view name,
                                                  const std::vector<std::filesystem::path>& roots,
                                                  std::string_view what,
                                                  std::string_view roots_label) {
  namespace fs = std::filesystem;
  const std::string quoted = std::string(what) + " '" + std::string(name) + "'";
  const auto refuse = [&](const std::string& why) { throw std::invalid_argument(quoted + why); };
  if (name.empty()) refuse(": a file name is required");
  for (const char c : name) {
    if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) {
      refuse(": file names may not hold control characters");
    }
  }
  const std::string outside = " must be a relative path inside " + std::string(roots_label);
  const fs::path relative = fs::path(std::string(name)).lexically_normal();
  if (relative.is_absolute() || relative.has_root_name() || relative.has_root_directory()) {
    refuse(outside);
  }
  for (const fs::path& part : relative) {
    if (part == "..") refuse(outside);
  }
  bool escapes = false;
  for (const fs::path& root : roots) {
    std::error_code ec;
    const fs::path real_root = fs::canonical(root, ec);
    if (ec) continue;  // a root that does not exist holds nothing
    const fs::path candidate = fs::weakly_canonical(real_root / relative, ec);
    if (ec) continue;
    // Inside the root when the root's components are a prefix of the candidate's.
    auto r = real_root.begin();
    auto c = candidate.begin();
    while (r != real_root.end() && c != candidate.end() && *r == *c) {
      ++r;
      ++c;
    }
    if (r != real_root.end()) {
      escapes = true;  // a symbolic link leads out: refused below unless another root has it
      continue;
    }
    if (fs::is_regular_file(candidate, ec)) return ConfinedFile{candidate, std::string(name)};
  }
  if (escapes) refuse(outside);
  refuse(" not found in " + std::string(roots_label));
  throw std::logic_error("unreachable");  // refuse() always throws
}

}  // namespace foresight::common
