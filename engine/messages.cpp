#include "engine/messages.hpp"

#include "engine/config.hpp"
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

std::string fps_out_of_range(double fps) {
  return key_number(fps) + " frames per second is outside the plausible " + key_number(kMinFps) + ".." +
         key_number(kMaxFps) + " Hz";
}

Format parse_format(const std::string& s) {
  if (s == "auto") return Format::Auto;
  if (s == "amc" || s == "asfamc" || s == "asf") return Format::Amc;
  if (s == "bvh") return Format::Bvh;
  if (s == "c3d") return Format::C3d;
  throw UsageError("unknown format '" + s + "' (auto, amc, bvh, c3d)");
}

}  // namespace gaitflow
