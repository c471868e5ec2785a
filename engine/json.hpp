#pragma once
// Tiny helpers for the JSON the CLI prints (query results, sweep and stage progress lines).
#include <string>

namespace gaitflow {

/// `s` as the body of a JSON string: quotes, backslashes and control characters escaped.
inline std::string json_escape(const std::string& s) {
  static const char* hex = "0123456789abcdef";
  std::string o;
  for (unsigned char c : s) {
    if (c == '"' || c == '\\') {
      o += '\\';
      o += static_cast<char>(c);
    } else if (c < 0x20) {
      o += "\\u00";
      o += hex[c >> 4];
      o += hex[c & 15];
    } else {
      o += static_cast<char>(c);
    }
  }
  return o;
}

}  // namespace gaitflow
