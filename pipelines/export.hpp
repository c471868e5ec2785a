#pragma once
#include <string>
#include <vector>

namespace gaitflow {
/// Writes every dataset under store path `what` (a group or a dataset; shortcuts: cycles, pca,
/// postures, sync, models, analysis, identify) as CSV files in `dir`, one per dataset, named after
/// its path. Rank-1 datasets are one column; rank-2 are a table; higher ranks are flattened to
/// rows with their leading indices as the first columns. Returns the files written.
std::vector<std::string> export_csv(const std::string& store, const std::string& what, const std::string& dir);
}  // namespace gaitflow
