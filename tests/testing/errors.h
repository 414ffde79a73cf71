#pragma once

#include <stdexcept>
#include <string>

namespace foresight::testing {

// Runs f and returns the message of the std::invalid_argument it throws, or a marker string
// ("<no exception>", "<other exception>") that no expected message matches.
template <typename F>
std::string InvalidArgumentMessage(F f) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    return e.what();
  } catch (...) {
    return "<other exception>";
  }
  return "<no exception>";
}

}  // namespace foresight::testing
