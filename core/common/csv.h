#pragma once

#include <string>

namespace foresight::common {

// A CSV field (RFC 4180): as it is, or quoted with its quotes doubled when it holds a comma, a
// quote or a line break.
inline std::string CsvField(const std::string& s) {
  if (s.find_first_of(",\"\r\n") == std::string::npos) return s;
  std::string q = "\"";
  for (const char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}

}  // namespace foresight::common
