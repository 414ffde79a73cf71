#include "server/log.h"

#include <google/protobuf/stubs/logging.h>
#include <grpc/support/log.h>
#include <spdlog/sinks/stdout_sinks.h>

#include <cstdio>
#include <stdexcept>

namespace foresight::server {
namespace {

void ForwardGrpcLog(gpr_log_func_args* args) {
  // gRPC's own messages keep their source location; they arrive on gRPC's threads.
  const std::string line = std::string("event=grpc file=") + LogValue(args->file) + ":" +
                           std::to_string(args->line) + " message=" + LogValue(args->message);
  switch (args->severity) {
    case GPR_LOG_SEVERITY_DEBUG:
      spdlog::debug(line);
      break;
    case GPR_LOG_SEVERITY_INFO:
      spdlog::info(line);
      break;
    case GPR_LOG_SEVERITY_ERROR:
      spdlog::error(line);
      break;
  }
}

// Protobuf's own messages (e.g. a client's string field with invalid UTF-8) would otherwise
// reach stderr in another format.
void ForwardProtobufLog(google::protobuf::LogLevel level, const char* file, int line,
                        const std::string& message) {
  const std::string text = std::string("event=protobuf file=") + LogValue(file) + ":" +
                           std::to_string(line) + " message=" + LogValue(message);
  if (level >= google::protobuf::LOGLEVEL_ERROR) {
    spdlog::warn(text);
  } else {
    spdlog::debug(text);
  }
}

}  // namespace

void InitLogging(const std::string& level) {
  const spdlog::level::level_enum parsed = spdlog::level::from_str(level);
  // from_str maps anything unknown to "off"; only the word "off" may mean that.
  if (parsed == spdlog::level::off && level != "off") {
    throw std::invalid_argument("unknown log level '" + level +
                                "' (trace, debug, info, warn, error, off)");
  }
  auto logger = spdlog::stderr_logger_mt("foresight-server");
  spdlog::set_default_logger(logger);
  spdlog::set_pattern("%Y-%m-%dT%H:%M:%S.%fZ %l %v", spdlog::pattern_time_type::utc);
  spdlog::set_level(parsed);
  spdlog::flush_on(spdlog::level::info);
  gpr_set_log_function(ForwardGrpcLog);
  google::protobuf::SetLogHandler(ForwardProtobufLog);
}

std::string LogValue(std::string_view value) {
  const auto is_control = [](char c) {
    return static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) == 0x7f;
  };
  bool plain = !value.empty();
  for (const char c : value) {
    if (c == ' ' || c == '"' || c == '=' || c == '\\' || is_control(c)) plain = false;
  }
  if (plain) return std::string(value);
  std::string out = "\"";
  for (const char c : value) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (c == '\n') {
      out += "\\n";
    } else if (c == '\r') {
      out += "\\r";
    } else if (c == '\t') {
      out += "\\t";
    } else if (is_control(c)) {
      // A client's label or id must not move the cursor or recolour an operator's terminal.
      char hex[8];
      std::snprintf(hex, sizeof(hex), "\\x%02x", static_cast<unsigned char>(c));
      out += hex;
    } else {
      out += c;
    }
  }
  out += '"';
  return out;
}

}  // namespace foresight::server
