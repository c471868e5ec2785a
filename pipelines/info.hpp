#pragma once
#include <ostream>
#include <string>

namespace gaitflow {
/// Human-readable summary of a store: provenance, trials, cycles per subject (kept, discarded by
/// reason, postures, mean cycle length) and the results groups it holds.
void print_store_info(const std::string& path, std::ostream& out);
}  // namespace gaitflow
