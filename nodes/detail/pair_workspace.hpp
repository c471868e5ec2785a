#pragma once
// The per-thread scratch of the all-pairs drivers (nodes/allpairs.cpp, nodes/allpairs_stream.cpp):
// both precisions' DSI workspaces, one other cycle x_m laid out at a time.
#include <string>

#include "engine/errors.hpp"
#include "engine/messages.hpp"
#include "nodes/dsi.hpp"
#include "nodes/dsi_float.hpp"

namespace gaitflow::detail {

/// The all-pairs drivers' checks: UsageError for bad params (validate()), b < 1, X.cols() != F*b.
inline void check_pair_inputs(const RowMatrix& X, int F, int b, const DsiParams& params, const char* who) {
  validate(params, F);
  if (b < 1) throw UsageError(std::string(who) + ": b must be >= 1 (b = " + std::to_string(b) + ")");
  if (X.cols() != static_cast<Eigen::Index>(F) * b)
    throw UsageError(std::string(who) + ": X has " + std::to_string(X.cols()) + " columns, expected F*b = " +
                     std::to_string(F) + "*" + std::to_string(b));
}

struct PairWorkspaces {
  DsiWorkspace dbl;
  DsiWorkspaceFloat flt;  ///< the unused precision stays empty
  /// Lays out the other cycle x_m for the precision of `params`.
  void prepare(const double* xm, int F, int b, const DsiParams& params) {
    if (params.precision == Precision::Float) flt.prepare_other(xm, F, b, params);
    else dbl.prepare_other(xm, F, b, params);
  }
  /// D_{n,m} against the cycle last prepared: the per-direction kernel, as all_pairs_distance().
  double distance(const double* xn, const DsiParams& params) {
    return params.precision == Precision::Float ? dsi_distance_float_prepared(xn, params, flt)
                                                : dsi_distance_prepared(xn, params, dbl);
  }
};

}  // namespace gaitflow::detail
