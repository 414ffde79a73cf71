#pragma once

#include <chrono>
#include <ctime>
#include <string>

namespace foresight::common {

// The clock every duration the product measures is taken on (monotonic, unaffected by changes
// of the wall clock).
using SteadyClock = std::chrono::steady_clock;

// A duration in seconds and in milliseconds, as a double.
[[nodiscard]] inline double Seconds(SteadyClock::duration d) {
  return std::chrono::duration<double>(d).count();
}
[[nodiscard]] inline double Milliseconds(SteadyClock::duration d) {
  return std::chrono::duration<double, std::milli>(d).count();
}

// Seconds and milliseconds elapsed since `start`, >= 0.
[[nodiscard]] inline double SecondsSince(SteadyClock::time_point start) {
  return Seconds(SteadyClock::now() - start);
}
[[nodiscard]] inline double MillisecondsSince(SteadyClock::time_point start) {
  return Milliseconds(SteadyClock::now() - start);
}

// The current UTC time in ISO 8601, "YYYY-MM-DDTHH:MM:SSZ" (whole seconds).
[[nodiscard]] inline std::string UtcNowIso8601() {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

}  // namespace foresight::common
