#pragma once

// Helpers of the replay tests: run the `foresight` binary, read its output files.
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace foresight::testing {

struct CliRun {
  int exit_code = -1;
  std::string out;  // stdout and stderr
};

// Runs FORESIGHT_CLI with `args` (a shell word list) and collects what it printed.
inline CliRun Foresight(const std::string& args) {
  const std::string cmd = std::string(FORESIGHT_CLI) + " " + args + " 2>&1";
  CliRun r;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) r.out.append(buf.data(), n);
  const int status = pclose(p);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

inline std::string Slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// The lines of a JSON-lines file, parsed.
inline std::vector<nlohmann::json> ReadJsonLines(const std::string& path) {
  std::vector<nlohmann::json> out;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) out.push_back(nlohmann::json::parse(line));
  return out;
}

// A ticks.jsonl line without the fields that measure time (they differ between runs).
inline nlohmann::json WithoutTiming(nlohmann::json line) {
  line.erase("received");
  line.erase("latency");
  line["tick"].erase("timings");
  return line;
}

}  // namespace foresight::testing
