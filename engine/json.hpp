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

#include <string_view>
#include <utility>
#include <vector>

namespace gaitflow {

struct JsonMember;

/// A parsed JSON value (RFC 8259): small configuration files such as a C3D marker map.
/// (Its special members are defined in json.cpp, where JsonMember is complete: clang with
/// libstdc++ refuses a std::pair of the still-incomplete JsonValue inside JsonValue.)
struct JsonValue {
  enum class Kind { Null, Bool, Number, String, Array, Object };
  Kind kind = Kind::Null;
  bool boolean = false;
  double number = 0;
  std::string string;
  std::vector<JsonValue> items;     ///< Array
  std::vector<JsonMember> members;  ///< Object, in file order
  /// The member named `key` of an object, or nullptr (also for a value that is not an object).
  const JsonValue* get(std::string_view key) const;

  JsonValue();
  JsonValue(const JsonValue&);
  JsonValue(JsonValue&&) noexcept;
  JsonValue& operator=(const JsonValue&);
  JsonValue& operator=(JsonValue&&) noexcept;
  ~JsonValue();
};

/// One member of a JSON object: its name and value.
struct JsonMember {
  std::string first;
  JsonValue second;
};

/// Parses one JSON document. Throws std::invalid_argument "line L, column C: what" for
/// malformed text (the caller names the file); nesting deeper than 64 is refused.
JsonValue parse_json(std::string_view text);

}  // namespace gaitflow
