#include "nodes/detail/text_lines.hpp"

#include <algorithm>
#include <fstream>

namespace gaitflow::text {

std::string printable(std::string_view t, std::size_t max) {
  static constexpr char kHex[] = "0123456789abcdef";
  std::string out;
  out.reserve(std::min(t.size(), max) + 3);
  for (const char ch : t) {
    const auto c = static_cast<unsigned char>(ch);
    char piece[4];
    std::size_t n = 0;
    if (c == '\\') {
      piece[n++] = '\\';
      piece[n++] = '\\';
    } else if (c >= 0x20 && c < 0x7f) {
      piece[n++] = ch;
    } else {
      piece[n++] = '\\';
      piece[n++] = 'x';
      piece[n++] = kHex[c >> 4];
      piece[n++] = kHex[c & 0xf];
    }
    if (out.size() + n > max) {
      out += "...";
      break;
    }
    out.append(piece, n);
  }
  return out;
}

std::string quoted(std::string_view t, std::size_t max) {
  std::string q;  // appended piecewise (GCC 12 warns falsely on "'" + std::string(...))
  q.push_back('\'');
  q += printable(t, max);
  q.push_back('\'');
  return q;
}

std::string read_file(const std::string& path, std::size_t max_bytes) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) throw InputError(path, "", "cannot open file");
  const std::streamoff size = in.tellg();
  if (size < 0) throw InputError(path, "", "cannot read file size");
  if (static_cast<std::size_t>(size) > max_bytes)
    throw InputError(path, "", "file too large (" + std::to_string(size) + " bytes)");
  std::string buf(static_cast<std::size_t>(size), '\0');
  in.seekg(0);
  if (size > 0 && !in.read(buf.data(), size)) throw InputError(path, "", "read failed");
  return buf;
}

}  // namespace gaitflow::text
