#pragma once

// Helpers of the replay tests: run the `foresight` binary, read its output files.

#include <array>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "tests/testing/run_command.h"

namespace foresight::testing {

using CliRun = CommandRun;

// Runs FORESIGHT_CLI with `args` (a shell word list) and collects what it printed.
inline CliRun Foresight(const std::string& args) {
  return RunCommand(std::string(FORESIGHT_CLI) + " " + args);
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
