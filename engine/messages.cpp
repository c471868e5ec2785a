#include "engine/messages.hpp"

#include "engine/errors.hpp"

namespace gaitflow {

const char* format_name(Format f) {
  switch (f) {
    case Format::Auto: return "auto";
    case Format::Amc: return "amc";
    case Format::Bvh: return "bvh";
    case Format::C3d: return "c3d";
  }
  return "?";
}

Format parse_format(const std::string& s) {
  if (s == "auto") return Format::Auto;
  if (s == "amc" || s == "asfamc" || s == "asf") return Format::Amc;
  if (s == "bvh") return Format::Bvh;
  if (s == "c3d") return Format::C3d;
  throw UsageError("unknown format '" + s + "' (auto, amc, bvh, c3d)");
}

}  // namespace gaitflow
