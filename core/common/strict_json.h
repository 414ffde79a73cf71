#pragma once

#include <nlohmann/json.hpp>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

namespace foresight {

// Parses `text` as JSON, refusing what nlohmann would accept silently: a key repeated in one
// object (nlohmann keeps the last, so a file with two "torso" keys would lose one unnoticed).
// Throws std::invalid_argument starting with `source` for malformed JSON (nlohmann's message
// gives the byte offset) or a duplicate key. The caller links nlohmann_json.
inline nlohmann::json ParseStrictJson(const std::string& text, const std::string& source) {
  using nlohmann::json;
  std::vector<std::set<std::string>> open;
  std::string duplicate;
  const json::parser_callback_t callback = [&](int /*depth*/, json::parse_event_t event,
                                               json& parsed) {
    if (event == json::parse_event_t::object_start) {
      open.emplace_back();
    } else if (event == json::parse_event_t::object_end) {
      if (!open.empty()) open.pop_back();
    } else if (event == json::parse_event_t::key && !open.empty()) {
      const std::string key = parsed.get<std::string>();
      if (!open.back().insert(key).second && duplicate.empty()) duplicate = key;
    }
    return true;
  };
  json j;
  try {
    j = json::parse(text, callback);
  } catch (const json::exception& e) {
    throw std::invalid_argument(source + ": invalid JSON: " + e.what());
  }
  if (!duplicate.empty()) {
    throw std::invalid_argument(source + ": duplicate key '" + duplicate + "'");
  }
  return j;
}

}  // namespace foresight
