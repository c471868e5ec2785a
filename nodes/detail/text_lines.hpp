#pragma once
// Internal to nodes/ (not installed). Line/token scanning over an in-memory text file, shared by
// the text parsers (ASF, AMC).
// Accepts LF and CRLF. Numbers are parsed with std::from_chars (locale independent).
// printable()/quoted() make any text taken from an input file safe to echo (all parsers).
#include <charconv>
#include <cmath>
#include <string>
#include <string_view>

#include "engine/errors.hpp"

namespace gaitflow::text {

/// Longest echo of a file's token in an error message (characters, after escaping).
inline constexpr std::size_t kMaxEcho = 40;

/// `t` made safe to print: bytes other than printable ASCII (control bytes such as ESC, which
/// would reach the terminal, and bytes >= 0x7f) and the backslash become \xNN / \\, and the
/// result is cut to `max` characters followed by "..." (a 10 MB token gave a 10 MB message).
std::string printable(std::string_view t, std::size_t max = kMaxEcho);
/// printable(t) in single quotes: how every parser echoes a token of the file.
std::string quoted(std::string_view t, std::size_t max = kMaxEcho);

/// Reads a whole file into memory; InputError if it cannot be read. `max_bytes` bounds it.
std::string read_file(const std::string& path, std::size_t max_bytes = std::size_t(1) << 31);

/// Iterates over lines; line numbers start at 1. Strips a trailing '\r'.
class LineReader {
 public:
  explicit LineReader(std::string_view text) : text_(text) {}
  bool next(std::string_view& line) {
    if (pos_ >= text_.size()) return false;
    std::size_t end = text_.find('\n', pos_);
    if (end == std::string_view::npos) end = text_.size();
    line = text_.substr(pos_, end - pos_);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    pos_ = end + 1;
    ++number_;
    return true;
  }
  /// Pushes the last line back so the next call returns it again.
  void unread(std::string_view line) {
    pos_ = static_cast<std::size_t>(line.data() - text_.data());
    --number_;
  }
  int number() const { return number_; }

 private:
  std::string_view text_;
  std::size_t pos_ = 0;
  int number_ = 0;
};

/// Splits a line into whitespace-separated tokens, one at a time.
class Tokens {
 public:
  explicit Tokens(std::string_view line) : s_(line) {}
  bool next(std::string_view& tok) {
    while (i_ < s_.size() && is_space(s_[i_])) ++i_;
    if (i_ >= s_.size()) return false;
    std::size_t j = i_;
    while (j < s_.size() && !is_space(s_[j])) ++j;
    tok = s_.substr(i_, j - i_);
    i_ = j;
    return true;
  }
  std::string_view rest() {
    while (i_ < s_.size() && is_space(s_[i_])) ++i_;
    return s_.substr(i_);
  }

 private:
  static bool is_space(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f'; }
  std::string_view s_;
  std::size_t i_ = 0;
};

/// Parses a finite double; false when the token is not a number or not finite.
inline bool parse_double(std::string_view tok, double& v) {
  if (!tok.empty() && tok.front() == '+') tok.remove_prefix(1);
  auto [p, ec] = std::from_chars(tok.data(), tok.data() + tok.size(), v);
  return ec == std::errc() && p == tok.data() + tok.size() && std::isfinite(v);
}

inline bool parse_int(std::string_view tok, long long& v) {
  auto [p, ec] = std::from_chars(tok.data(), tok.data() + tok.size(), v);
  return ec == std::errc() && p == tok.data() + tok.size();
}

/// A number or an InputError naming the file, line and the offending token.
inline double number_or_throw(std::string_view tok, const std::string& file, int line, std::string_view what) {
  double v;
  if (parse_double(tok, v)) return v;
  const bool non_finite = tok == "NaN" || tok == "Inf" || tok.find("nan") != std::string_view::npos ||
                          tok.find("inf") != std::string_view::npos;
  const std::string why = (non_finite ? "non-finite value " : "non-numeric token ") + quoted(tok);
  throw InputError(file, "line " + std::to_string(line), why + " in " + printable(what));
}

}  // namespace gaitflow::text
