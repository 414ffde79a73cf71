#pragma once

// Runs a command line through the shell and collects what it printed (tests of the binaries).
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <string>

namespace foresight::testing {

struct CommandRun {
  int exit_code = -1;  // -1 when the command could not be started or did not exit normally
  std::string out;     // stdout and stderr, interleaved
};

// Runs `command_line` (a shell command; stderr is merged into stdout) and waits for it.
inline CommandRun RunCommand(const std::string& command_line) {
  const std::string cmd = command_line + " 2>&1";
  CommandRun r;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) r.out.append(buf.data(), n);
  const int status = pclose(p);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

}  // namespace foresight::testing
