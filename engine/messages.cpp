#include "engine/messages.hpp"

#include "engine/config.hpp"
#include "engine/errors.hpp"

namespace gaitflow {

const char* format_name(Format f) { return name_of(kFormatNames, f); }

std::string fps_out_of_range(double fps) {
  return key_number(fps) + " frames per second is outside the plausible " + key_number(kMinFps) + ".." +
         key_number(kMaxFps) + " Hz";
}

Format parse_format(const std::string& s) { return parse_enum(kFormatNames, s, "--format"); }

}  // namespace gaitflow
