#pragma once

#include <spdlog/spdlog.h>

#include <string>
#include <string_view>

namespace foresight::server {

// Structured one-line logs on stderr: "<UTC time> <level> event=<name> key=value ...". Values
// that hold spaces, quotes, '=', control characters or nothing are double-quoted, with quotes and
// backslashes escaped by a backslash and control characters written as \n, \r, \t or \xHH, so
// every line splits into key=value pairs unambiguously and a client's text cannot forge lines or
// drive a terminal.

// Sets up the stderr logger at `level` ("trace", "debug", "info", "warn", "error", "off") and
// routes gRPC's own log lines through it. Throws std::invalid_argument for an unknown level.
void InitLogging(const std::string& level);

// `value` as it should appear after "key=" (quoted when needed).
[[nodiscard]] std::string LogValue(std::string_view value);

}  // namespace foresight::server
