#pragma once
// Leave-one-out without waste (method.md §10): a set's model relearnt without some of its cycles from
// the set's cached all-pairs distance matrix. D_{n,m} of the remaining cycles does not depend on
// the removed ones, so dropping rows and columns, re-picking the median and re-synchronising the
// remaining cycles gives exactly what a full retrain on the reduced set would.
#include <vector>

#include "engine/messages.hpp"
#include "nodes/dsi.hpp"
#include "nodes/model.hpp"

namespace gaitflow {

/// Median among the cycles with keep[i] true: argmin over kept n of Σ_{kept m≠n} D(n,m), ties to
/// the lowest index. Returns an index into the full set.
std::int64_t select_median_subset(const RowMatrix& distance, const std::vector<char>& keep);

/// Synchronises every kept cycle of `resampled` [N, F*b] to the kept median and learns the model.
/// Throws DataError when nothing is kept.
ActionModel model_from_subset(const RowMatrix& resampled, const RowMatrix& distance, const std::vector<char>& keep,
                              int F, int b, const DsiParams& dsi, const ModelOptions& opt);

}  // namespace gaitflow
