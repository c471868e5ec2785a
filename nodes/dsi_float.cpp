// Single-precision DSI cost-only kernel; see dsi_float.hpp.
//
// Layout as the double kernels of dsi.cpp: x_m dimension-major with F + 2D columns (column
// j = sample j - D, modulo F for Cyclic, +inf outside [0, F) for Clamp). Two row variants with
// the same operations per cell, as in dsi.cpp:
// - AVX-512 (where the target has it): the double kernel's row (nodes/detail/dsi_row_avx512.hpp) on
//   16 float lanes, rows column-indexed.
// - portable (elsewhere, or DsiWorkspaceFloat::generic_kernel): rows disparity-indexed with
//   +inf sentinels at both ends, one branch-free loop over the 2D+1 disparities that GCC
//   vectorises (-fopt-info-vec: "vectorized using 64 byte vectors" for every b instantiation
//   with -march=native here).
#include "nodes/dsi_float.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <string>
#include <utility>

#include "engine/errors.hpp"
#include "nodes/detail/dsi_common.hpp"
#include "nodes/detail/dsi_pair_avx512.hpp"
#include "nodes/detail/dsi_row_avx512.hpp"

#if defined(__GNUC__) && !defined(__clang__) && defined(__AVX512F__)
#define GAITFLOW_DSI_FLOAT_KERNEL __attribute__((target("prefer-vector-width=512")))
#else
#define GAITFLOW_DSI_FLOAT_KERNEL
#endif

namespace gaitflow {

namespace {

constexpr float kInfF = std::numeric_limits<float>::infinity();
constexpr int kUnrolled = 16;  ///< b up to this is a compile-time constant (fully unrolled)

using detail::sq_acc;

/// Row p for all disparities: cur[i+1] = E(p, i-D) + min(min(prev[i], prev[i+2]) + mu, prev[i+1]).
/// KC = b when b <= kUnrolled, else 0 (run-time b).
template <int KC>
GAITFLOW_DSI_FLOAT_KERNEL void row_float(const float* __restrict xnp, int b, const float* __restrict xmt,
                                         std::ptrdiff_t ld, const float* __restrict prev, float* __restrict cur, int p,
                                         int D, float mu) {
  const float* __restrict xm = xmt + p;
  const int W = 2 * D + 1;
  if constexpr (KC > 0) {
    float xv[KC];
    for (int k = 0; k < KC; ++k) xv[k] = xnp[k];
    for (int i = 0; i < W; ++i) {
      float e = 0.0f;
#pragma GCC unroll 16
      for (int k = 0; k < KC; ++k) e = sq_acc(xv[k] - xm[k * ld + i], e);
      const float l = prev[i], r = prev[i + 2], s = prev[i + 1];
      const float side = (r < l ? r : l) + mu;
      cur[i + 1] = e + (side < s ? side : s);
    }
  } else {
    for (int i = 0; i < W; ++i) {
      float e = 0.0f;
      for (int k = 0; k < b; ++k) e = sq_acc(xnp[k] - xm[k * ld + i], e);
      const float l = prev[i], r = prev[i + 2], s = prev[i + 1];
      const float side = (r < l ? r : l) + mu;
      cur[i + 1] = e + (side < s ? side : s);
    }
  }
}

using RowFloatFn = void (*)(const float*, int, const float*, std::ptrdiff_t, const float*, float*, int, int, float);

template <std::size_t... I>
constexpr std::array<RowFloatFn, sizeof...(I) + 1> row_table(std::index_sequence<I...>) {
  return {&row_float<0>, &row_float<static_cast<int>(I) + 1>...};
}
constexpr auto kRows = row_table(std::make_index_sequence<kUnrolled>{});

#if defined(__AVX512F__)
constexpr std::ptrdiff_t kPadF = dsi_avx512::kPadBytes / static_cast<int>(sizeof(float));

template <int KC>
void row_avx512(const float* __restrict xnp, int b, const float* __restrict xm, std::ptrdiff_t ld,
                const float* __restrict prev, float* __restrict cur, int p, int D, float mu) {
  dsi_avx512::row<float, KC>(xnp, b, xm, ld, prev, cur, p, D, mu);
}
template <int KC>
void rows_tiled_avx512(const float* xn, int b, const float* xm, std::ptrdiff_t ld, const float* prev, float* const* cur,
                       int p, int R, int D, float mu) {
  dsi_avx512::rows_tiled<float, KC>(xn, b, xm, ld, prev, cur, p, R, D, mu);
}
using TiledFloatFn = void (*)(const float*, int, const float*, std::ptrdiff_t, const float*, float* const*, int, int,
                              int, float);
template <std::size_t... I>
constexpr std::array<RowFloatFn, sizeof...(I) + 1> avx512_table(std::index_sequence<I...>) {
  return {&row_avx512<0>, &row_avx512<static_cast<int>(I) + 1>...};
}
template <std::size_t... I>
constexpr std::array<TiledFloatFn, sizeof...(I) + 1> tiled_table(std::index_sequence<I...>) {
  return {&rows_tiled_avx512<0>, &rows_tiled_avx512<static_cast<int>(I) + 1>...};
}
constexpr auto kRowsAvx512 = avx512_table(std::make_index_sequence<kUnrolled>{});
constexpr auto kTiledAvx512 = tiled_table(std::make_index_sequence<kUnrolled>{});
/// The float pair kernel with a compile-time b only for these b (a run-time b elsewhere: at
/// b = 10, D = 100 0.93x the compile-time one; each instantiation costs compile time twice in CI).
#if defined(GAITFLOW_FEW_KERNEL_VARIANTS)
constexpr auto kPairBlocks = dsi_avx512::pair_block_table_for<float, kUnrolled, 10>();  // as dsi_pair.cpp
#else
constexpr auto kPairBlocks = dsi_avx512::pair_block_table_for<float, kUnrolled, 6, 8, 10, 12, 16>();
#endif
constexpr int kTileRows = dsi_avx512::kTileRows;
#else
constexpr int kTileRows = 1;
#endif
/// Rolling row buffers (a block of kTileRows rows and the row before it); one more is all zeros.
constexpr int kRolling = kTileRows + 1;

/// The base cycle x_n (F x b doubles) in float, in ws.xn_.
const float* base_to_float(const double* xn, DsiWorkspaceFloat& ws) {
  const std::size_t n = static_cast<std::size_t>(ws.F_) * static_cast<std::size_t>(ws.b_);
  for (std::size_t i = 0; i < n; ++i) ws.xn_[i] = static_cast<float>(xn[i]);
  return ws.xn_.data();
}

}  // namespace

void DsiWorkspaceFloat::prepare_other(const double* xm, int F, int b, const DsiParams& params) {
  const int D = params.D;
  F_ = F;
  b_ = b;
  D_ = D;
  ld_ = detail::layout_other<16>(xmt_, xm, F, b, D, params.boundary);  // as in dsi.cpp, 16 floats a vector
  // A row buffer serves either layout: disparity-indexed needs 2D+3 floats, column-indexed
  // a pad of 16 + ld_ + 16 (vectors reach 15 past column F+2D-1).
  row_len_ = (std::max<std::ptrdiff_t>(2 * D + 3, 16 + ld_ + 16) + 15) / 16 * 16;
  rows_.assign((kRolling + 1) * static_cast<std::size_t>(row_len_), 0.0f);  // rolling rows, zero row
  xn_.resize(static_cast<std::size_t>(F) * static_cast<std::size_t>(b));
}

double dsi_distance_float_prepared(const double* xn, const DsiParams& params, DsiWorkspaceFloat& ws) {
  const int F = ws.F_, b = ws.b_, D = ws.D_;
  const float* xnf = base_to_float(xn, ws);
  const std::ptrdiff_t len = ws.row_len_;
  // Rows in turn over kRolling buffers for blocks of rows, else over two (see dsi.cpp).
  const bool blocks = dsi_tiled_rows_pay(b, D, sizeof(float));
  const auto row_buf = [&](int p) { return ws.rows_.data() + (blocks ? p % kRolling : p & 1) * len; };
  const float* zero = ws.rows_.data() + kRolling * len;  // all zeros: S(0,d) = E(0,d)
  const std::size_t fn = b <= kUnrolled ? static_cast<std::size_t>(b) : 0;
  const float mu = static_cast<float>(params.mu);
#if defined(__AVX512F__)
  if (!ws.generic_kernel) {  // column-indexed rows: S(p, d) at kPadF + p + d + D
    const float* prev = zero + kPadF;
    if (blocks) {  // blocks of rows, see detail/dsi_row_avx512.hpp
      std::array<float*, kTileRows> cur{};
      for (int p = 0; p < F; p += kTileRows) {
        const int R = std::min(kTileRows, F - p);
        for (int r = 0; r < R; ++r) cur[static_cast<std::size_t>(r)] = row_buf(p + r) + kPadF;
        kTiledAvx512[fn](xnf + static_cast<std::ptrdiff_t>(p) * b, b, ws.xmt_.data(), ws.ld_, prev, cur.data(), p, R, D,
                         mu);
        prev = cur[static_cast<std::size_t>(R - 1)];
      }
      return static_cast<double>(prev[F - 1 + D]);  // S(F-1, 0)
    }
    const RowFloatFn row = kRowsAvx512[fn];
    for (int p = 0; p < F; ++p) {
      float* cur = row_buf(p) + kPadF;
      row(xnf + static_cast<std::ptrdiff_t>(p) * b, b, ws.xmt_.data(), ws.ld_, prev, cur, p, D, mu);
      prev = cur;
    }
    return static_cast<double>(prev[F - 1 + D]);  // S(F-1, 0)
  }
#endif
  const RowFloatFn row = kRows[fn];
  const float* prev = zero;
  float* cur = row_buf(0);
  for (int p = 0; p < F; ++p) {
    cur = row_buf(p);
    cur[0] = kInfF;
    cur[2 * D + 2] = kInfF;
    row(xnf + static_cast<std::ptrdiff_t>(p) * b, b, ws.xmt_.data(), ws.ld_, prev, cur, p, D, mu);
    prev = cur;
  }
  return static_cast<double>(cur[D + 1]);  // S(F-1, 0)
}

DsiPairDistances dsi_distance_float_both_prepared(const double* xn, const double* xm, const DsiParams& params,
                                                  DsiWorkspaceFloat& ws) {
  const int F = ws.F_, b = ws.b_;
#if defined(__AVX512F__)
  if (!ws.generic_kernel) {
    return dsi_avx512::pair_distances<float>(kPairBlocks[b <= kUnrolled ? static_cast<std::size_t>(b) : 0],
                                             base_to_float(xn, ws), b, ws.xmt_.data(), ws.ld_, F, ws.D_,
                                             static_cast<float>(params.mu), ws.rows_.data(), ws.row_len_, kRolling,
                                             ws.pair_);
  }
#endif
  // Portable path: the two directions in turn with the per-direction kernel.
  DsiPairDistances out;
  out.nm = dsi_distance_float_prepared(xn, params, ws);
  ws.prepare_other(xn, F, b, params);
  out.mn = dsi_distance_float_prepared(xm, params, ws);
  ws.prepare_other(xm, F, b, params);
  return out;
}

double dsi_distance_float(const double* xn, const double* xm, int F, int b, const DsiParams& params,
                          DsiWorkspaceFloat& ws) {
  validate(params, F, b);
  ws.prepare_other(xm, F, b, params);
  return dsi_distance_float_prepared(xn, params, ws);
}

}  // namespace gaitflow
