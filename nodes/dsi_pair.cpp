// method.md §6: both directions of an unordered pair from one cost band (dsi_distance_both; the
// kernel and its layout: nodes/detail/dsi_pair_avx512.hpp).
#include <algorithm>
#include <array>
#include <cstddef>
#include <utility>

#include "nodes/detail/dsi_pair_avx512.hpp"
#include "nodes/dsi.hpp"

namespace gaitflow {

namespace {

#if defined(__AVX512F__)
constexpr int kUnrolled = 16;  ///< b up to this is a compile-time constant (as dsi.cpp's kChunk)
/// The zero row's index in DsiWorkspace::rows_ (dsi.cpp: kRolling = kTileRows + 1 rolling rows).
constexpr int kZeroRow = dsi_avx512::kTileRows + 1;
#if defined(GAITFLOW_FEW_KERNEL_VARIANTS)
// The sanitizer trees (nodes/CMakeLists.txt): the run-time b and b = 10 only; clang's ASan +
// UBSan at -O1 took 280 s for the 17 instantiations.
constexpr auto kPairBlocks = dsi_avx512::pair_block_table_for<double, kUnrolled, 10>();
#else
constexpr auto kPairBlocks = dsi_avx512::pair_block_table<double>(std::make_index_sequence<kUnrolled>{});
#endif
#endif

}  // namespace

DsiPairDistances dsi_distance_both_prepared(const double* xn, const double* xm, const DsiParams& params,
                                            DsiWorkspace& ws) {
  const int F = ws.F_, b = ws.b_, D = ws.D_;
#if defined(__AVX512F__)
  if (!ws.generic_kernel)
    return dsi_avx512::pair_distances<double>(kPairBlocks[b <= kUnrolled ? static_cast<std::size_t>(b) : 0], xn, b,
                                              ws.xmt_.data(), ws.ld_, F, D, params.mu, ws.rows_.data(), ws.row_len_,
                                              kZeroRow, ws.pair_);
#endif
  // Portable path: the two directions one after the other (x_n laid out as the other cycle for
  // (m, n), then x_m again so that ws stays prepared for it).
  DsiPairDistances out;
  out.nm = dsi_distance_prepared(xn, params, ws);
  ws.prepare_other(xn, F, b, params);
  out.mn = dsi_distance_prepared(xm, params, ws);
  ws.prepare_other(xm, F, b, params);
  return out;
}

DsiPairDistances dsi_distance_both(const double* xn, const double* xm, int F, int b, const DsiParams& params,
                                   DsiWorkspace& ws) {
  validate(params, F, b);
  ws.prepare_other(xm, F, b, params);
  return dsi_distance_both_prepared(xn, xm, params, ws);
}

}  // namespace gaitflow
