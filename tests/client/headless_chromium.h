#pragma once

// Loads a page in headless Chromium (Debian package chromium) and returns the DOM after its
// scripts ran, for tests of report.html.
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace foresight::testing {

inline constexpr char kChromium[] = "/usr/bin/chromium";

struct ChromiumRun {
  bool ok = false;  // chromium exited 0
  std::string dom;  // --dump-dom output
  std::string log;  // its stderr (console messages are logged as INFO:CONSOLE)
};

// Runs chromium on file://`page` with software WebGL; scratch files go into `scratch_dir`.
inline ChromiumRun DumpDom(const std::string& page, const std::string& scratch_dir) {
  const std::string dom = scratch_dir + "/dom.html";
  const std::string log = scratch_dir + "/chromium.log";
  const std::string cmd = std::string(kChromium) +
                          " --headless --disable-gpu --no-sandbox --use-angle=swiftshader"
                          " --enable-unsafe-swiftshader --enable-logging=stderr --v=0"
                          " --window-size=1280,1000 --user-data-dir=" +
                          scratch_dir + "/profile" +
                          " --virtual-time-budget=5000 --dump-dom file://" + page + " > " + dom +
                          " 2> " + log;
  const int status = std::system(cmd.c_str());
  const auto slurp = [](const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    std::ostringstream s;
    s << in.rdbuf();
    return s.str();
  };
  return {WIFEXITED(status) && WEXITSTATUS(status) == 0, slurp(dom), slurp(log)};
}

// The value of attribute `name` in the first <tag ...> of `dom`, or "" when absent. (Plain string
// search: GCC 12's std::regex trips -Wmaybe-uninitialized under the sanitizers.)
inline std::string Attribute(const std::string& dom, const std::string& tag,
                             const std::string& name) {
  size_t open = 0;
  for (;;) {
    open = dom.find("<" + tag, open);
    if (open == std::string::npos) return "";
    const char next = open + 1 + tag.size() < dom.size() ? dom[open + 1 + tag.size()] : '\0';
    if (next == ' ' || next == '>' || next == '\n' || next == '\t') break;
    ++open;
  }
  const size_t close = dom.find('>', open);
  const std::string attrs =
      dom.substr(open, close == std::string::npos ? std::string::npos : close - open);
  const std::string key = " " + name + "=\"";
  const size_t at = attrs.find(key);
  if (at == std::string::npos) return "";
  const size_t begin = at + key.size();
  const size_t end = attrs.find('"', begin);
  return end == std::string::npos ? "" : attrs.substr(begin, end - begin);
}

}  // namespace foresight::testing
