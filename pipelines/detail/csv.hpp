#pragma once
// Private to pipelines/ (not installed): one CSV table written cell by cell (docs/outputs.md).
// Numbers are written in the shortest text that reads back as exactly the same double
// (std::to_chars), so a CSV round-trips the store's values bit for bit; text cells are quoted
// only when they hold a comma, a quote or a line break (RFC 4180).
#include <charconv>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "engine/errors.hpp"

namespace gaitflow::csv {

class Table {
 public:
  Table(const std::filesystem::path& file, const std::vector<std::string>& columns)
      : file_(file.string()), out_(file, std::ios::binary), columns_(columns.size()) {
    if (!out_) throw DataError("cannot write " + file_);
    for (const auto& c : columns) text(c);
    row();
  }
  Table& num(double v) {
    char buf[32];
    const auto r = std::to_chars(buf, buf + sizeof buf, v);
    return raw(std::string_view(buf, static_cast<std::size_t>(r.ptr - buf)));
  }
  Table& num(std::int64_t v) { return raw(std::to_string(v)); }
  Table& num(int v) { return raw(std::to_string(v)); }
  Table& empty() { return raw({}); }
  Table& text(const std::string& s) {
    if (s.find_first_of(",\"\r\n") == std::string::npos) return raw(s);
    std::string q = "\"";
    for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
    return raw(q + "\"");
  }
  Table& flag(bool b) { return raw(b ? "true" : "false"); }
  /// Ends a row (which must have one cell per column).
  void row() {
    if (cells_ != columns_)
      throw std::logic_error("csv: " + file_ + ": row of " + std::to_string(cells_) + " cells, " +
                             std::to_string(columns_) + " columns");
    out_ << '\n';
    cells_ = 0;
  }
  /// Flushes and checks the file (a full disk is a DataError naming it).
  const std::string& close() {
    out_.close();
    if (!out_) throw DataError("cannot write " + file_);
    return file_;
  }

 private:
  Table& raw(std::string_view s) {
    if (cells_++) out_ << ',';
    out_ << s;
    return *this;
  }
  std::string file_;
  std::ofstream out_;
  std::size_t columns_ = 0, cells_ = 0;
};

}  // namespace gaitflow::csv
