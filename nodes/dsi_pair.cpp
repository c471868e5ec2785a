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
constexpr int kPad = dsi_avx512::kPadBytes / static_cast<int>(sizeof(double));
/// The zero row's index in DsiWorkspace::rows_ (dsi.cpp: kRolling = kTileRows + 1 rolling rows).
constexpr int kZeroRow = dsi_avx512::kTileRows + 1;

using BlockFn = void (*)(const double*, int, const double*, std::ptrdiff_t, const double*, double* const*, int, int,
                         int, int, double, const DsiWorkspace::PairBand<double>&, double*, double*, std::ptrdiff_t);
template <int KC>
void pair_block_double(const double* xn, int b, const double* xm, std::ptrdiff_t ld, const double* prev,
                       double* const* rows, int p0, int R, int F, int D, double mu,
                       const DsiWorkspace::PairBand<double>& pb, double* band, double* tile, std::ptrdiff_t tile_ld) {
  dsi_avx512::pair_block<double, KC>(xn, b, xm, ld, prev, rows, p0, R, F, D, mu, pb, band, tile, tile_ld);
}
template <std::size_t... I>
constexpr std::array<BlockFn, sizeof...(I) + 1> block_table(std::index_sequence<I...>) {
  return {&pair_block_double<0>, &pair_block_double<static_cast<int>(I) + 1>...};
}
constexpr auto kPairBlocks = block_table(std::make_index_sequence<kUnrolled>{});
#endif

}  // namespace

DsiPairDistances dsi_distance_both_prepared(const double* xn, const double* xm, const DsiParams& params,
                                            DsiWorkspace& ws) {
  const int F = ws.F_, b = ws.b_, D = ws.D_;
#if defined(__AVX512F__)
  if (!ws.generic_kernel) {
    constexpr int W = 8;
    auto& pb = ws.pair_;
    dsi_avx512::prepare_band(pb, F, D);
    const std::ptrdiff_t len = ws.row_len_;
    double* rows = ws.rows_.data();
    const double* zero = rows + kZeroRow * len + kPad;
    double* const mn_rows[2] = {rows + 2 * len + kPad, rows + 3 * len + kPad};
    double* band = pb.band.data();
    const std::size_t tile_size = static_cast<std::size_t>(W) * static_cast<std::size_t>(len);
    if (pb.tile.size() < tile_size) pb.tile.assign(tile_size, 0.0);
    double* const nm_rows[2] = {rows + kPad, rows + len + kPad};
    const BlockFn blk = kPairBlocks[b <= kUnrolled ? static_cast<std::size_t>(b) : 0];
    const double* prev = zero;
    for (int p0 = 0; p0 < F; p0 += W) {  // phase 1: (n, m) in blocks of W rows, B filled
      const int R = std::min(W, F - p0);
      blk(xn, b, ws.xmt_.data(), ws.ld_, prev, nm_rows, p0, R, F, D, params.mu, pb, band, pb.tile.data() + kPad, len);
      prev = nm_rows[(p0 + R - 1) & 1];
    }
    const double nm = prev[F - 1 + D];                                            // S(F-1, 0)
    return {nm, dsi_avx512::pair_mn_rows<double>(pb, zero, mn_rows, params.mu)};  // phase 2: (m, n)
  }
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
