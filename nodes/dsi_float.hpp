#pragma once
// The DSI cost-only kernel in single precision (`--precision float`): the recurrence of dsi.hpp
// with every cost E(p,d) and every S(p,d) in float, for the all-pairs pass only (the paths that
// build the synchronised sets are always computed in double).
//
// Each cell is computed as in the double kernels (direct differences summed over k = 0..b-1
// with a fused multiply-add, then min over the three predecessors, then + E), so twice as many
// cells fit in a vector. The result is returned as a double but carries float's rounding: the
// relative error against dsi_distance() grows like F * 2^-24 in the worst case (bench_dsi and
// test_dsi print the largest error seen; on the paper set it leaves the median and the
// identification results unchanged, which test_dsi checks).
#include <cstddef>
#include <vector>

#include "nodes/dsi.hpp"

namespace gaitflow {

/// Scratch memory of the float kernel (one per thread; grows, never shrinks).
class DsiWorkspaceFloat {
 public:
  /// Lays out x_m (F x b doubles, converted to float) as the kernel reads it; then
  /// dsi_distance_float_prepared() may run for any number of base cycles.
  void prepare_other(const double* xm, int F, int b, const DsiParams& params);

  /// Tests and benchmarks only: run the portable (compiler-vectorised) row kernel instead of
  /// the AVX-512 one where the target has it. Same results either way.
  bool generic_kernel = false;

  // Internal state (dsi_float.cpp).
  using Buffer = std::vector<float, DsiWorkspace::CacheAligned<float>>;
  int F_ = 0, b_ = 0, D_ = -1;
  std::ptrdiff_t ld_ = 0;       ///< xmt_ row length (multiple of 16)
  std::ptrdiff_t row_len_ = 0;  ///< one DP row buffer (multiple of 16)
  Buffer xmt_;                  ///< b rows x ld_ columns, column j = sample j - D (see dsi.cpp)
  Buffer xn_;                   ///< the base cycle in float
  Buffer rows_;                 ///< rolling DP rows (2, or 9 for blocks of 8 rows) + a zero row (see dsi.cpp)
  DsiWorkspace::PairBand<float> pair_;  ///< the pair kernel's band and cost buffer (dsi_pair_avx512.hpp)
};

/// D_{n,m} in single precision against the cycle last given to ws.prepare_other().
double dsi_distance_float_prepared(const double* xn, const DsiParams& params, DsiWorkspaceFloat& ws);

/// D_{n,m} and D_{m,n} in single precision from one cost band (as dsi_distance_both), against the
/// cycle xm last given to ws.prepare_other(); each equals dsi_distance_float_prepared() of its
/// direction bit for bit.
DsiPairDistances dsi_distance_float_both_prepared(const double* xn, const double* xm, const DsiParams& params,
                                                  DsiWorkspaceFloat& ws);

/// D_{n,m} in single precision (validates like dsi_distance).
double dsi_distance_float(const double* xn, const double* xm, int F, int b, const DsiParams& params,
                          DsiWorkspaceFloat& ws);

}  // namespace gaitflow
