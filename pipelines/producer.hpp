#pragma once
#include <string>

#include "gaitflow/version.hpp"

namespace gaitflow {
/// The store's `producer` attribute: "gaitflow <version> (<git sha>)".
inline std::string producer_string() { return std::string("gaitflow ") + kVersion + " (" + kGitSha + ")"; }
}  // namespace gaitflow
