#pragma once
// method.md §5: resampling of one cycle's projected sequence to F frames at uniform phase.
//
// The knots are the cycle's frames a..b at x = 0..n (n = b − a); frame b closes the period. Each
// column is interpolated by a natural cubic spline (GSL gsl_interp_cspline) and sampled at
// x_p = p·n/F, p = 0..F−1, so sample 0 is frame a and the closing frame b itself is not sampled
// (it is the next period's sample 0).
//
// Thread-safe: every call owns its GSL objects; nothing is shared between calls.
#include <vector>

#include "engine/messages.hpp"

namespace gaitflow {

struct Pca;

/// Resamples Y ((n+1) x b: frames a..b inclusive, the last row the closing frame b) to F x b.
/// Row p is the spline of each column evaluated at x = p·n/F. Needs n+1 >= 3 rows (a cubic
/// spline needs 3 knots) and F >= 2; otherwise, or for a non-finite value in Y, throws DataError.
/// Y may have 0 columns (the result is then F x 0).
RowMatrix resample_cycle(const RowMatrix& Y, int F);

/// A cycle's postures (frames a..b, the closing frame last) projected to the first b dimensions
/// of `pca` and resampled to F frames (method.md §4-§5): the one place these two steps are chained.
RowMatrix project_and_resample(const Pca& pca, const RowMatrix& postures, int b, int F);

/// The natural cubic spline (GSL gsl_interp_cspline) through the knots (x[i], Y.row(i)), one per
/// column, evaluated at `xs`: result row j = the splines at xs[j]. The one spline of gaitflow
/// (resample_cycle, and the splice of a model's ends in nodes/model.cpp). x strictly increasing,
/// at least 3 knots, every xs in [x.front(), x.back()]; otherwise throws DataError. Y finite.
RowMatrix natural_spline(const std::vector<double>& x, const RowMatrix& Y, const std::vector<double>& xs);

/// method.md §5 default F: the frame count n = b − a of the longest cycle (frames a..b−1), given the
/// cycles' frame counts. Throws DataError for an empty list, a count < 1, or a result < 2.
int default_frames(const std::vector<int>& cycle_lengths);

}  // namespace gaitflow
