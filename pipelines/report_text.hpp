#pragma once
#include <ostream>

#include "pipelines/identify.hpp"

namespace gaitflow {
/// Prints a confusion matrix (rows true subject, columns predicted, percent), per-subject and
/// overall accuracy.
void print_identify_result(const IdentifyResult& r, const std::string& title, std::ostream& out, bool markdown = false);
}  // namespace gaitflow
