#pragma once

#include <stdexcept>
#include <string>

namespace foresight {

// A broken internal invariant: a bug in Foresight, not bad input. Thrown by FORESIGHT_DEMAND so
// that in a server the request that hit it ends with INTERNAL while every other one goes on; a
// command-line tool reports it and exits non-zero. Derives from std::logic_error, never from
// std::invalid_argument, so that no handler of bad input can mistake it for a user error.
class InternalError : public std::logic_error {
 public:
  InternalError(const char* file, int line, const char* condition)
      : std::logic_error(std::string(file) + ":" + std::to_string(line) +
                         ": internal invariant failed: " + condition) {}
};

}  // namespace foresight

// FORESIGHT_DEMAND(cond): an internal invariant that is always checked, in every build type. A
// failure throws foresight::InternalError naming the file, the line and the condition.
#define FORESIGHT_DEMAND(cond)                                     \
  do {                                                             \
    if (!(cond)) {                                                 \
      throw ::foresight::InternalError(__FILE__, __LINE__, #cond); \
    }                                                              \
  } while (false)
