#include "nodes/text_lines.hpp"

#include <fstream>

namespace gaitflow::text {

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
