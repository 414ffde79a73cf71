#pragma once

#include <string>
#include <string_view>

namespace foresight::common {

// `text` escaped for XML and HTML text and for attribute values in either quotes: & < > " '
// become entities, every other byte is kept.
[[nodiscard]] inline std::string XmlEscape(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  for (const char c : text) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&#39;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

}  // namespace foresight::common
