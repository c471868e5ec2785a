#pragma once
// Internal to nodes/dsi_pair.cpp and nodes/dsi_float.cpp (not installed): the AVX-512 pair kernel,
// both directions of an unordered pair {n, m} from one cost band, for double (8 lanes) and float
// (16 lanes). Only defined where the target has AVX-512F.
//
// The cost band of (m, n) is the band of (n, m) read along its diagonals: with q = p + d,
// E_{m,n}(q mod F, -d) = E_{n,m}(p, d) bitwise, since (a - b)² = (b - a)² exactly (negation is
// exact and round-to-nearest is symmetric). So the kernel computes every cost once:
// - Phase 1, the (n, m) DP in blocks of W rows (W = lanes of a vector). First the block's cost
//   tiles: for each W-column vector J of the xmt layout (dsi_common.hpp: column j = sample j - D
//   of x_m), the W rows' cost vectors E[r] (x_m's column vector loaded once per dimension for all
//   W rows, x_n(p) broadcast from memory; t = x_m - x_n, e = fma(t, t, e), k = 0..b-1: the
//   reference's operations up to the sign of t), stored into a W-row cost buffer (L1) and,
//   transposed in registers, into the band buffer B laid out for the (m, n) DP: column
//   qabs = J + c - D of the tile is (m, n)'s row q' = qabs mod F, and the tile's rows p0 .. p0+W-1
//   are that row's cells p_ext = p + q' - qabs (disparity d' = p_ext - q'). The tiles do not
//   depend on one another (in double two are computed at a time; in float, half tiles of 8 rows
//   where the other 8 have no cell in band: pair_block). Then the block's W DP rows over the cost
//   buffer, row by row.
// - Phase 2, the (m, n) DP row by row over B (the same add/min code, costs loaded from B), the
//   row held in registers where it fits (pair_mn_rows_reg; else in memory, pair_mn_rows).
// Both DPs are column-indexed exactly as dsi_row_avx512.hpp's rows: (n, m) row p at columns
// p + d + D, (m, n) row q' at columns q' + d' + Dr with Dr = D rounded up to a multiple of W (so
// that the tile's rows p0 = 0 mod W land on aligned vectors of B). Each DP performs per cell the
// operations of row<T, KC> (E + min(min(S(d+1), S(d-1)) + mu, S(d)), +inf just outside the band,
// row 0 against zeros), so both distances equal the reference's bitwise, for Cyclic and Clamp (a
// Clamp-forbidden cell has a +inf sample of x_m in xmt; the same cell, seen from (m, n), is the one
// the wrap maps onto, so it is +inf there too).
#if defined(__AVX512F__)
#include <immintrin.h>

#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <type_traits>
#include <utility>
#include <vector>

#include "nodes/detail/dsi_row_avx512.hpp"
#include "nodes/dsi.hpp"

namespace gaitflow::dsi_avx512 {

/// Rows of a phase-1 block and of its W x W cost tiles: W (8 in double, 16 in float).
/// Tile columns computed at a time for a compile-time b: kTileCols (see pair_block).
template <class T>
inline constexpr int kTileCols = Vec<T>::kW == 8 ? 2 : 1;

/// A block's W x W cost tile transposed in registers: from_rows(in), in[r] = row r's W lanes;
/// then v[c] lane r = row r of column c.
template <class T>
struct TileCols;

template <>
struct TileCols<double> {  // 8 x 8: 24 shuffles
  __m512d v[8];
  [[gnu::always_inline]] inline void from_rows(const __m512d* in) {
    __m512d t[8], u[8];
    for (int i = 0; i < 4; ++i) {
      t[2 * i] = _mm512_unpacklo_pd(in[2 * i], in[2 * i + 1]);      // r0[0] r1[0] r0[2] r1[2] ..
      t[2 * i + 1] = _mm512_unpackhi_pd(in[2 * i], in[2 * i + 1]);  // r0[1] r1[1] r0[3] r1[3] ..
    }
    const __m512i lo = _mm512_setr_epi64(0, 1, 8, 9, 4, 5, 12, 13), hi = _mm512_setr_epi64(2, 3, 10, 11, 6, 7, 14, 15);
    for (int h = 0; h < 2; ++h) {  // rows 0-3, rows 4-7
      const int o = 4 * h;
      u[o + 0] = _mm512_permutex2var_pd(t[o + 0], lo, t[o + 2]);  // r0..r3 [0] | [4]
      u[o + 1] = _mm512_permutex2var_pd(t[o + 1], lo, t[o + 3]);  // [1] | [5]
      u[o + 2] = _mm512_permutex2var_pd(t[o + 0], hi, t[o + 2]);  // [2] | [6]
      u[o + 3] = _mm512_permutex2var_pd(t[o + 1], hi, t[o + 3]);  // [3] | [7]
    }
    for (int c = 0; c < 4; ++c) {
      v[c] = _mm512_shuffle_f64x2(u[c], u[c + 4], 0x44);      // r0..r7 [c]
      v[c + 4] = _mm512_shuffle_f64x2(u[c], u[c + 4], 0xEE);  // r0..r7 [c + 4]
    }
  }
};

template <>
struct TileCols<float> {  // 16 x 16: 64 shuffles
  __m512 v[16];
  [[gnu::always_inline]] inline void from_rows(const __m512* in) {
    __m512 t[16], u[16], w[16];
    for (int i = 0; i < 8; ++i) {
      t[2 * i] = _mm512_unpacklo_ps(in[2 * i], in[2 * i + 1]);      // r0[0] r1[0] r0[1] r1[1] | [4] ..
      t[2 * i + 1] = _mm512_unpackhi_ps(in[2 * i], in[2 * i + 1]);  // r0[2] r1[2] r0[3] r1[3] | ..
    }
    for (int i = 0; i < 4; ++i) {  // groups of 4 rows
      const int o = 4 * i;
      const __m512d a0 = _mm512_castps_pd(t[o]), a1 = _mm512_castps_pd(t[o + 1]);
      const __m512d b0 = _mm512_castps_pd(t[o + 2]), b1 = _mm512_castps_pd(t[o + 3]);
      u[o + 0] = _mm512_castpd_ps(_mm512_unpacklo_pd(a0, b0));  // r0..r3 [0] | [4] | [8] | [12]
      u[o + 1] = _mm512_castpd_ps(_mm512_unpackhi_pd(a0, b0));  // [1] | [5] ..
      u[o + 2] = _mm512_castpd_ps(_mm512_unpacklo_pd(a1, b1));  // [2] ..
      u[o + 3] = _mm512_castpd_ps(_mm512_unpackhi_pd(a1, b1));  // [3] ..
    }
    // 128-bit lanes: u[4i + c] lane L holds rows 4i..4i+3 of column c + 4L.
    for (int c = 0; c < 4; ++c) {
      w[c] = _mm512_shuffle_f32x4(u[c], u[c + 4], 0x88);            // rows 0-3 L0, L2 | rows 4-7 L0, L2
      w[c + 4] = _mm512_shuffle_f32x4(u[c], u[c + 4], 0xDD);        // L1, L3
      w[c + 8] = _mm512_shuffle_f32x4(u[c + 8], u[c + 12], 0x88);   // rows 8-11, 12-15
      w[c + 12] = _mm512_shuffle_f32x4(u[c + 8], u[c + 12], 0xDD);  //
    }
    for (int c = 0; c < 4; ++c) {
      // w[c]: [r0-3 col c, r0-3 col c+8, r4-7 col c, r4-7 col c+8]; w[c+8] the same for rows 8-15.
      v[c] = _mm512_shuffle_f32x4(w[c], w[c + 8], 0x88);            // col c: r0-3 r4-7 r8-11 r12-15
      v[c + 8] = _mm512_shuffle_f32x4(w[c], w[c + 8], 0xDD);        // col c + 8
      v[c + 4] = _mm512_shuffle_f32x4(w[c + 4], w[c + 12], 0x88);   // col c + 4
      v[c + 12] = _mm512_shuffle_f32x4(w[c + 4], w[c + 12], 0xDD);  // col c + 12
    }
  }
};

/// B row q' starts at its first vector's column: max(0, (q' + s - 1) rounded down to W), s = Dr - D.
inline int band_row_base(int qq, int s, int W) { return std::max(0, (qq + s - 1) & ~(W - 1)); }

/// Sizes the band buffer B for F, D (a no-op when it already has them). B: W of slack, F rows
/// of `stride`, W of slack; B row q' holds the (m, n) costs of columns base(q') onwards.
template <class T>
void prepare_band(DsiWorkspace::PairBand<T>& pb, int F, int D) {
  constexpr int W = Vec<T>::kW;
  if (F == pb.F && D == pb.D) return;
  pb.F = F;
  pb.D = D;
  pb.Dr = (D + W - 1) / W * W;
  const int s = pb.Dr - D;
  // A row's vectors span at most 2D + 2 + W columns from its first; + W lanes.
  pb.stride = (2 * static_cast<std::ptrdiff_t>(D) + 2 * W + 1 + W - 1) / W * W;
  pb.band.assign(static_cast<std::size_t>(F) * static_cast<std::size_t>(pb.stride) + 2 * W, T(0));
  // off[qabs + D + W] for the tile columns qabs = -D - W .. F + D + 2W - 1: the B offset of
  // lane 0 (p = p0) minus p0, i.e. of row q' = qabs mod F at p_ext = q' - qabs + p0. Columns
  // beyond the band are never stored (0).
  pb.off.assign(static_cast<std::size_t>(F + 2 * D + 3 * W), 0);
  for (int qabs = -D - W; qabs < F + D + 2 * W; ++qabs) {
    const int qq = qabs < 0 ? qabs + F : qabs >= F ? qabs - F : qabs;
    if (qq < 0 || qq >= F) continue;
    pb.off[static_cast<std::size_t>(qabs + D + W)] =
        W + static_cast<std::ptrdiff_t>(qq) * pb.stride - band_row_base(qq, s, W) + (qq - qabs) + pb.Dr;
  }
  // rows_in_band[x + D + W]: the rows r < W of a full block with |x - r| <= D (bit r), for the
  // tile columns x = qabs - p0 = -D - W .. D + 2W - 1.
  pb.rows_in_band.assign(static_cast<std::size_t>(2 * D + 3 * W), 0);
  for (int x = -D - W; x < D + 2 * W; ++x)
    for (int r = 0; r < W; ++r)
      if (std::abs(x - r) <= D)
        pb.rows_in_band[static_cast<std::size_t>(x + D + W)] |= static_cast<std::uint16_t>(1u << r);
}

/// What a tile column needs.
template <class T, int KC>
struct PairCtx {
  const T* xr[Vec<T>::kW];  ///< x_n(p0 + r), r < W (rows past the cycle repeat its last row)
  int b;
  const T* xm;  ///< xmt, column 0 of dimension 0
  std::ptrdiff_t ld;
};

/// Cost vectors of the tile's W rows at column vectors J .. J + (NC-1) W (the operations of
/// row_block per cell, up to the sign of t: t = x_m - x_n, e = fma(t, t, e), k = 0..b-1;
/// e[u * W + r]: row r, column vector u). For a compile-time b the W rows' x_n values come from
/// one pointer (xw: W rows of KC values, consecutive), broadcast from memory, so they need no
/// register per row (tile_dim: one dimension k). (Two of the subtractions as fnmadd, as
/// row_block does, measured no faster here, within 1%.)
template <class T, int KC, int NC, int R0 = 0, int R1 = Vec<T>::kW>
[[gnu::always_inline]] inline void tile_dim(const PairCtx<T, KC>& c, const T* __restrict xw, int k,
                                            const T* __restrict xk, typename Vec<T>::V* e) {
  using O = Vec<T>;
  using V = typename O::V;
  constexpr int W = O::kW;
  V xm[NC];
  for (int u = 0; u < NC; ++u) xm[u] = O::load(xk + u * W);
#pragma GCC unroll 16
  for (int r = R0; r < R1; ++r) {
    const V xn = O::set1(KC > 0 ? xw[r * KC + k] : c.xr[r][k]);
    for (int u = 0; u < NC; ++u) {
      const V t = O::sub(xm[u], xn);
      e[u * W + r] = O::fmadd(t, t, e[u * W + r]);
    }
  }
}

/// The tile's cost vectors (tile_dim over the b dimensions) for its rows R0 .. R1-1; the other
/// rows' vectors are left 0 (rows that are not in band anywhere in the tile, or past the cycle).
template <class T, int KC, int NC = 1, int R0 = 0, int R1 = Vec<T>::kW>
[[gnu::always_inline]] inline void tile_costs(const PairCtx<T, KC>& c, const T* __restrict xw, int J,
                                              typename Vec<T>::V* e) {
  for (int r = 0; r < NC * Vec<T>::kW; ++r) e[r] = Vec<T>::zero();
  const T* x = c.xm + J;
  if constexpr (KC > 0) {  // k = 0..b-1, unrolled for a compile-time b
#pragma GCC unroll 16
    for (int k = 0; k < KC; ++k, x += c.ld) tile_dim<T, KC, NC, R0, R1>(c, xw, k, x, e);
  } else {
    for (int k = 0; k < c.b; ++k, x += c.ld) tile_dim<T, KC, NC, R0, R1>(c, xw, k, x, e);
  }
}

/// One DP vector: E + min(min(S(d+1), S(d-1)) + mu, S(d)) from row p-1's vectors a (J - W) and
/// r (J), as row_block computes it, with both additions as fma(x, 1, y) (x * 1 is exact, so it
/// rounds x + y once, exactly as vaddpd; one = 1 hidden from the optimiser): they then run on the
/// FMA pipes, the min on the add pipes (Zen 5 runs vminpd and vaddpd on the same pipes: in a
/// register-only loop here, min + add mixed ran at 7.3e9 zmm ops/s, either alone 7.2e9, min + fma
/// 14.5e9). Measured: phase 2 1.06x.
template <class T>
[[gnu::always_inline]] inline typename Vec<T>::V dp_step(typename Vec<T>::V e, typename Vec<T>::V a,
                                                         typename Vec<T>::V r, typename Vec<T>::V vmu,
                                                         typename Vec<T>::V one) {
  using O = Vec<T>;
  const auto l = O::template shift_in<2>(a, r), s = O::template shift_in<1>(a, r);
  return O::fmadd(e, one, O::min(O::fmadd(O::min(r, l), one, vmu), s));
}

/// Where a DP row's vectors start: the one holding column lo - 1, or 0 (then column -1, in the
/// pad before column 0, is set to +inf in `cur`). As row() in dsi_row_avx512.hpp.
template <class T>
[[gnu::always_inline]] inline int dp_row_start(T* cur, int lo) {
  constexpr int W = Vec<T>::kW;
  int j0 = (lo - 1) & ~(W - 1);
  if (j0 < 0) {
    Vec<T>::store(cur - W, Vec<T>::set1(Vec<T>::kInfinity));
    j0 = 0;
  }
  return j0;
}

/// One DP row over a row of costs: for the vectors J from the one holding column lo - 1 to the
/// one holding hi + 1, cur[J] = dp_step(e[J], prev[J - W], prev[J]), lanes outside the band
/// [lo, hi] +inf (as row<T, KC> stores them). e, prev, cur: column 0 pointers (e's lanes outside
/// the band are never used).
template <class T>
[[gnu::always_inline]] inline void dp_row(const T* __restrict e, const T* __restrict prev, T* __restrict cur, int lo,
                                          int hi, typename Vec<T>::V vmu) {
  using O = Vec<T>;
  using V = typename O::V;
  using M = typename O::M;
  constexpr int W = O::kW;
  const int j0 = dp_row_start(cur, lo);
  const int jl = (hi + 1) & ~(W - 1);
  V one = O::set1(T(1));
  asm("" : "+v"(one));
  const M m_lo = band_mask<T>(j0, lo, hi), m_hi = band_mask<T>(jl, lo, hi);
  V a = O::load(prev + j0 - W);
  {
    const V r = O::load(prev + j0);
    V out = O::blend_inf(m_lo, dp_step<T>(O::load(e + j0), a, r, vmu, one));
    if (j0 == jl) out = O::blend_inf(m_hi, out);
    O::store(cur + j0, out);
    a = r;
  }
  int J = j0 + W;
#pragma GCC unroll 4
  for (; J < jl; J += W) {
    const V r = O::load(prev + J);
    O::store(cur + J, dp_step<T>(O::load(e + J), a, r, vmu, one));
    a = r;
  }
  if (J == jl) O::store(cur + J, O::blend_inf(m_hi, dp_step<T>(O::load(e + J), a, O::load(prev + J), vmu, one)));
}

/// Vectors of a DP row held in registers (dp_row_reg): enough for any alignment of the row's
/// first column, at least 3. Up to kMaxRegRowVectors (the row, its left neighbour and 7 more
/// live vectors fit the 32 registers): float D <= 183, double D <= 91.
template <class T>
constexpr int reg_row_vectors(int D) {
  constexpr int W = Vec<T>::kW;
  return std::max(3, (2 * D + 2 + W - 1) / W + 1);
}
inline constexpr int kMaxRegRowVectors = 24;

/// dp_row with the rows in registers: v[i] holds row p-1's vector at column j0 + W i (j0 as
/// dp_row_start: the vector holding lo - 1, or 0) and becomes row p's, each vector updated in
/// place from its left neighbour's previous value (a: the one left of v[0]); e: the row's costs
/// at column 0. The same cells and operations as dp_row, with NV vectors in every row: vector 0
/// and the last two masked to the band, those between in band. No stores and no loads but the
/// costs, so the row-to-row chain does not go through store forwarding (a DP row in memory alone
/// took about 19 cycles per row plus 1.4 per vector: latency-bound).
template <class T, int NV>
[[gnu::always_inline]] inline void dp_row_reg(typename Vec<T>::V* v, typename Vec<T>::V a, const T* __restrict e,
                                              int j0, int lo, int hi, typename Vec<T>::V vmu, typename Vec<T>::V one) {
  using O = Vec<T>;
  constexpr int W = O::kW;
#pragma GCC unroll 32
  for (int i = 0; i < NV; ++i) {
    const typename O::V r = v[i];
    typename O::V out = dp_step<T>(O::load(e + j0 + W * i), a, r, vmu, one);
    if (i == 0 || i >= NV - 2) out = O::blend_inf(band_mask<T>(j0 + W * i, lo, hi), out);
    a = r;
    v[i] = out;
  }
}

/// Moves dp_row_reg's vectors down by one when the next row's first vector is W further (at most
/// once per row); the new top one is +inf (its lanes are past the previous row's band, read only
/// by lanes out of band, as dp_row's loads find them).
template <class T, int NV>
[[gnu::always_inline]] inline void dp_row_reg_advance(typename Vec<T>::V* v, int& j0, int next_j0) {
  if (next_j0 == j0) return;
  for (int i = 0; i < NV - 1; ++i) v[i] = v[i + 1];
  v[NV - 1] = Vec<T>::set1(Vec<T>::kInfinity);
  j0 = next_j0;
}

/// Where dp_row_reg's first vector is for the band [lo, ...]: dp_row_start's j0.
template <class T>
inline int reg_row_start(int lo) {
  return std::max(0, (lo - 1) & ~(Vec<T>::kW - 1));
}

/// Phase 1's R DP rows of a block (rows p0 .. p0+R-1 over the cost buffer `tile`, as pair_block's
/// dp_row loop) in registers: row p0-1 loaded from prev, row p0+R-1 stored into `last` (its
/// vectors up to the one holding column hi + 1, as dp_row stores them). The left neighbour of
/// vector 0 is the zero row's (0) for p = 0 and +inf after (dp_row reads +inf there in every lane
/// an in-band cell uses).
template <class T, int NV>
void dp_rows_reg(const T* __restrict tile, std::ptrdiff_t tile_ld, const T* __restrict prev, T* __restrict last,
                 int p0, int R, int D, T mu) {
  using O = Vec<T>;
  using V = typename O::V;
  constexpr int W = O::kW;
  const V vmu = O::set1(mu), inf = O::set1(O::kInfinity);
  V one = O::set1(T(1));
  asm("" : "+v"(one));
  int j0 = reg_row_start<T>(p0);
  V v[NV];
  for (int i = 0; i < NV; ++i) v[i] = O::load(prev + j0 + W * i);
  for (int r = 0; r < R; ++r) {
    const int p = p0 + r;
    dp_row_reg_advance<T, NV>(v, j0, reg_row_start<T>(p));
    dp_row_reg<T, NV>(v, p == 0 ? O::zero() : inf, tile + r * tile_ld, j0, p, p + 2 * D, vmu, one);
  }
  const int p = p0 + R - 1;
  if (p == 0) O::store(last - W, inf);  // as dp_row_start
  const int jl = (p + 2 * D + 1) & ~(W - 1);
  for (int i = 0; i < NV && j0 + W * i <= jl; ++i) O::store(last + j0 + W * i, v[i]);
}

/// The NV that dp_rows_reg and pair_mn_rows_reg are built for: 3 .. kMaxRegRowVectors, or in
/// the sanitizer trees (GAITFLOW_FEW_KERNEL_VARIANTS, nodes/CMakeLists.txt) only 3, 4 and 14 (so
/// that both the register and the memory rows run there); rows of any other NV stay in memory.
constexpr bool reg_rows_built(int nv) {
#if defined(GAITFLOW_FEW_KERNEL_VARIANTS)
  return nv == 3 || nv == 4 || nv == 14;
#else
  return nv >= 3 && nv <= kMaxRegRowVectors;
#endif
}

/// A register-row kernel by NV = 0 .. kMaxRegRowVectors: entry(std::integral_constant<int, NV>)
/// for each (the kernel's instantiation for NV, or nullptr where not reg_rows_built).
template <class Fn, class Entry, std::size_t... I>
constexpr std::array<Fn, sizeof...(I)> reg_rows_table(Entry entry, std::index_sequence<I...>) {
  return {entry(std::integral_constant<int, static_cast<int>(I)>{})...};
}
template <class Fn, class Entry>
constexpr auto reg_rows_table(Entry entry) {
  return reg_rows_table<Fn>(entry, std::make_index_sequence<kMaxRegRowVectors + 1>{});
}
/// The table's kernel for rows of disparity range D (nullptr: the rows stay in memory).
template <class T, class Fn, std::size_t N>
Fn reg_rows_for(const std::array<Fn, N>& table, int D) {
  const int nv = reg_row_vectors<T>(D);
  return nv < static_cast<int>(N) ? table[static_cast<std::size_t>(nv)] : nullptr;
}

/// dp_rows_reg<T, NV>'s type.
template <class T>
using RegRowsFn = void (*)(const T*, std::ptrdiff_t, const T*, T*, int, int, int, T);

/// A block's W x W tile at column vector J (rows[r]: row r's cost vector) transposed into B:
/// unmasked where every row and lane is in band (inner), else each column's rows in band (from
/// PairBand::rows_in_band for a full block: 1.03-1.06x computing the masks per column).
template <class T>
[[gnu::always_inline]] inline void emit_band(const typename Vec<T>::V* rows, int J, int p0, int R, int D, bool inner,
                                             const std::ptrdiff_t* off, const std::uint16_t* rows_in_band,
                                             T* __restrict band) {
  using O = Vec<T>;
  using M = typename O::M;
  constexpr int W = O::kW;
  TileCols<T> cols;
  cols.from_rows(rows);
  if (inner) {
#pragma GCC unroll 16
    for (int cc = 0; cc < W; ++cc) O::storeu(band + off[J + cc - D] + p0, cols.v[cc]);
  } else if (R == W) {  // a full block: column x = J + cc - D - p0 at rows_in_band[x + D + W]
    const std::uint16_t* m = rows_in_band + (J - p0 + W);
#pragma GCC unroll 16
    for (int cc = 0; cc < W; ++cc) O::mask_storeu(band + off[J + cc - D] + p0, static_cast<M>(m[cc]), cols.v[cc]);
  } else {
#pragma GCC unroll 16
    for (int cc = 0; cc < W; ++cc) {
      const int qabs = J + cc - D;
      // Rows r < R with |qabs - (p0 + r)| <= D.
      const int from = std::max(qabs - D - p0, 0), to = std::min(qabs + D - p0, R - 1);
      if (from > to) continue;
      const M m = static_cast<M>(((1u << (to + 1)) - 1u) & ~((1u << from) - 1u));
      O::mask_storeu(band + off[qabs] + p0, m, cols.v[cc]);
    }
  }
}

/// Where a block's tiles go (pair_block).
template <class T>
struct BlockTiles {
  int p0, R, D, Jin0, Jin1;  ///< the block, D, its inner tile columns (full blocks)
  const std::ptrdiff_t* off;
  const std::uint16_t* rows_in_band;
  T* band;
  T* tile;
  std::ptrdiff_t tile_ld;
  bool inner(int J) const { return R == Vec<T>::kW && J >= Jin0 && J <= Jin1; }
};

/// The cost rows of tile columns J .. J + (NC-1) W into the cost buffer and, transposed, into B.
template <class T, int KC, int NC, int R0 = 0, int R1 = Vec<T>::kW>
[[gnu::always_inline]] inline void block_tiles(const PairCtx<T, KC>& c, const T* __restrict xw, int J,
                                               const BlockTiles<T>& bt) {
  using O = Vec<T>;
  using V = typename O::V;
  constexpr int W = O::kW;
  V e[NC * W];
  tile_costs<T, KC, NC, R0, R1>(c, xw, J, e);
#pragma GCC unroll 2
  for (int u = 0; u < NC; ++u) {
#pragma GCC unroll 16
    for (int r = 0; r < W; ++r) O::store(bt.tile + r * bt.tile_ld + J + u * W, e[u * W + r]);
    emit_band<T>(e + u * W, J + u * W, bt.p0, bt.R, bt.D, bt.inner(J + u * W), bt.off, bt.rows_in_band, bt.band);
  }
}

/// Phase 1 for rows p0 .. p0+R-1 (R <= W, p0 a multiple of W), costs and DP apart: first every
/// tile column J of the block (the cost vectors of its R rows into `tile`, transposed into B:
/// emit_band), with no dependency between tile columns; then the R DP rows over `tile`, each a
/// row of independent vectors (dp_row). (In the previous kernel the block's DP ran in registers
/// per tile column, a chain of W dependent DP steps per column that the tiles' arithmetic could
/// not hide.) rows: the (n, m) DP row buffers, row p in rows[p & 1]; prev: row p0-1 (or the zero
/// row). The cells and their operations are those of row<T, KC>.
template <class T, int KC>
void pair_block(const T* __restrict xn, int b, const T* __restrict xm, std::ptrdiff_t ld, const T* prev, T* const* rows,
                int p0, int R, int F, int D, T mu, const DsiWorkspace::PairBand<T>& pb, T* __restrict band,
                T* __restrict tile, std::ptrdiff_t tile_ld) {
  using O = Vec<T>;
  using V = typename O::V;
  constexpr int W = O::kW;
  PairCtx<T, KC> c;
  for (int r = 0; r < W; ++r) c.xr[r] = xn + static_cast<std::ptrdiff_t>(std::min(p0 + r, F - 1)) * b;
  c.b = b;
  c.xm = xm;
  c.ld = ld;
  const std::ptrdiff_t* off = pb.off.data() + D + W;
  const std::uint16_t* rib = pb.rows_in_band.data();
  // Tile columns: the vectors holding the block's band columns p0 .. p0+R-1+2D. Those where
  // every row is in band at every lane (Jin0 .. Jin1, full blocks only) store B unmasked.
  const int Jend = (p0 + R - 1 + 2 * D) & ~(W - 1);
  const int Jin0 = p0 + W, Jin1 = ((p0 + 2 * D + 1) & ~(W - 1)) - W;
  // x_n's W rows from one pointer (rows past the cycle repeat its last row).
  T xpad[W * (KC > 0 ? KC : 1)];
  const T* xw = xn + static_cast<std::ptrdiff_t>(p0) * b;
  if (KC > 0 && p0 + W > F) {
    for (int r = 0; r < W; ++r)
      for (int k = 0; k < KC; ++k) xpad[r * KC + k] = c.xr[r][k];
    xw = xpad;
  }
  // In double two tile columns at a time for a compile-time b: 16 independent FMA chains (one
  // column's 8 have their latency about equal to their throughput), each broadcast of x_n
  // serving both (measured 1.08x one column at a time at b = 10, D = 100; for a run-time b,
  // 0.82x at b = 36). In float one column has 16 chains (two would need all 32 registers).
  const BlockTiles<T> bt{p0, R, D, Jin0, Jin1, off, rib, band, tile, tile_ld};
  int J = p0;
  if constexpr (KC > 0 && kTileCols<T> == 2)
    for (; J + W <= Jend; J += 2 * W) block_tiles<T, KC, 2>(c, xw, J, bt);
  if constexpr (kTileCols<T> == 1) {
    // Half tiles where half the rows have no cell in band: a block of at most W/2 rows (the
    // cycle's last, when F mod W <= W/2), and a full block's last tile columns, those past
    // every cell of rows 0 .. W/2-1 (J > p0 + W/2 - 1 + 2D). At F = 200, D = 100: 7% fewer
    // tile FMAs (13.5 tiles per full block instead of 14, the last block's 14 at half cost),
    // measured 1.005-1.02x at b = 10, 1.03-1.05x at D = 50 and at b = 7, 12, 16. (Leaving the
    // empty rows' stores into the cost buffer out measured slower, 0.95-0.97x.)
    constexpr int H = W / 2;
    if (R <= H) {
      for (; J <= Jend; J += W) block_tiles<T, KC, 1, 0, H>(c, xw, J, bt);
    } else {
      const int Jh = ((p0 + H - 1 + 2 * D) & ~(W - 1)) + W;  // the first tile column past rows < H
      for (; J < Jh; J += W) block_tiles<T, KC, 1>(c, xw, J, bt);
      for (; J <= Jend; J += W) block_tiles<T, KC, 1, H, W>(c, xw, J, bt);
    }
  } else {
    for (; J <= Jend; J += W) block_tiles<T, KC, 1>(c, xw, J, bt);
  }
  // The block's DP rows: in registers where a row fits (float, F = 200, b = 10: 1.02-1.05x the
  // kernel with phase 2's rows alone in registers at D = 100, 1.07x at D = 25 and 50), else in
  // memory.
  static constexpr auto kRegRows = reg_rows_table<RegRowsFn<T>>([](auto nv) -> RegRowsFn<T> {
    if constexpr (reg_rows_built(decltype(nv)::value)) return &dp_rows_reg<T, decltype(nv)::value>;
    return nullptr;
  });
  if (const RegRowsFn<T> reg = reg_rows_for<T>(kRegRows, D)) {
    reg(tile, tile_ld, prev, rows[(p0 + R - 1) & 1], p0, R, D, mu);
    return;
  }
  const V vmu = O::set1(mu);
  for (int r = 0; r < R; ++r) {
    const int p = p0 + r;
    T* cur = rows[p & 1];
    dp_row<T>(tile + r * tile_ld, prev, cur, p, p + 2 * D, vmu);
    prev = cur;
  }
}

/// Phase 2 with the rows in memory (where a row has more than kMaxRegRowVectors vectors; else
/// pair_mn_rows_reg): the (m, n) DP over B, row by row (rows buffers: rows[0], rows[1] in turn;
/// zero: the zero row; all column 0 pointers). Returns S(F-1, 0).
template <class T>
T pair_mn_rows(const DsiWorkspace::PairBand<T>& pb, const T* __restrict zero, T* const* rows, T mu) {
  using O = Vec<T>;
  constexpr int W = O::kW;
  const int F = pb.F, D = pb.D, s = pb.Dr - pb.D;
  const auto vmu = O::set1(mu);
  const T* prev = zero;
  T* cur = rows[0];
  for (int q = 0; q < F; ++q) {
    cur = rows[q & 1];
    const int lo = q + s;
    // B row q holds column J at e + J (its first vector, column band_row_base, at the row's start).
    const T* e = pb.band.data() + W + static_cast<std::ptrdiff_t>(q) * pb.stride - band_row_base(q, s, W);
    dp_row<T>(e, prev, cur, lo, lo + 2 * D, vmu);
    prev = cur;
  }
  return cur[F - 1 + s + D];
}

/// Phase 2 with the DP row in registers (dp_row_reg; rows of at most kMaxRegRowVectors
/// vectors, else pair_mn_rows): the same cells and operations as pair_mn_rows, B row q read as
/// row q's costs, nothing stored. Returns S(F-1, 0). Measured 1.06-1.10x the whole float pair
/// kernel at F = 200, b = 10, D = 100 (bitwise the same distances).
template <class T, int NV>
T pair_mn_rows_reg(const DsiWorkspace::PairBand<T>& pb, T mu) {
  using O = Vec<T>;
  using V = typename O::V;
  constexpr int W = O::kW;
  const int F = pb.F, D = pb.D, s = pb.Dr - pb.D;
  const V vmu = O::set1(mu), inf = O::set1(O::kInfinity);
  V one = O::set1(T(1));
  asm("" : "+v"(one));
  V v[NV];
  for (int i = 0; i < NV; ++i) v[i] = O::zero();  // row -1: the zero row
  int j0 = reg_row_start<T>(s);
  for (int q = 0; q < F; ++q) {
    const int lo = q + s;
    dp_row_reg_advance<T, NV>(v, j0, reg_row_start<T>(lo));
    // B row q holds column J at e + J (its first vector, column band_row_base = j0, at the row's start).
    const T* e = pb.band.data() + W + static_cast<std::ptrdiff_t>(q) * pb.stride - j0;
    dp_row_reg<T, NV>(v, q == 0 ? O::zero() : inf, e, j0, lo, lo + 2 * D, vmu, one);
  }
  alignas(64) T last[NV * W];
  for (int i = 0; i < NV; ++i) O::store(last + W * i, v[i]);
  return last[F - 1 + s + D - j0];  // column F-1 + s + D: S(F-1, 0)
}

/// pair_mn_rows_reg<T, NV>'s type.
template <class T>
using RegMnFn = T (*)(const DsiWorkspace::PairBand<T>&, T);

/// pair_block<T, KC> for one KC.
template <class T>
using PairBlockFn = void (*)(const T*, int, const T*, std::ptrdiff_t, const T*, T* const*, int, int, int, int, T,
                             const DsiWorkspace::PairBand<T>&, T*, T*, std::ptrdiff_t);

/// pair_block<T, KC> by b: entry b for the compile-time b = 1 .. sizeof...(I), entry 0 the
/// run-time b.
template <class T, std::size_t... I>
constexpr std::array<PairBlockFn<T>, sizeof...(I) + 1> pair_block_table(std::index_sequence<I...>) {
  return {&pair_block<T, 0>, &pair_block<T, static_cast<int>(I) + 1>...};
}

/// The same with a compile-time b only for the b in Bs (each <= N), the run-time b elsewhere.
template <class T, std::size_t N, int... Bs>
constexpr std::array<PairBlockFn<T>, N + 1> pair_block_table_for() {
  std::array<PairBlockFn<T>, N + 1> t{};
  t.fill(&pair_block<T, 0>);
  ((t[static_cast<std::size_t>(Bs)] = &pair_block<T, Bs>), ...);
  return t;
}

/// Both distances of a pair: phase 1 with `blk` (pair_block<T, b or 0>) over blocks of W rows,
/// then phase 2. xn: F x b values of T; xmt, ld: x_m laid out (dsi_common.hpp); rows: the
/// workspace's DP row buffers, `len` values each, 64-byte aligned: rows 0-1 for (n, m), rows
/// 2-3 for (m, n), row zero_row all zeros; pb: the band and cost buffer, sized here.
template <class T>
DsiPairDistances pair_distances(PairBlockFn<T> blk, const T* xn, int b, const T* xmt, std::ptrdiff_t ld, int F, int D,
                                T mu, T* rows, std::ptrdiff_t len, int zero_row, DsiWorkspace::PairBand<T>& pb) {
  constexpr std::ptrdiff_t kPad = kPadBytes / static_cast<int>(sizeof(T));
  prepare_band(pb, F, D);
  const T* zero = rows + zero_row * len + kPad;
  T* const nm_rows[2] = {rows + kPad, rows + len + kPad};
  T* const mn_rows[2] = {rows + 2 * len + kPad, rows + 3 * len + kPad};
  constexpr int W = Vec<T>::kW;
  // (+ 3W: the register rows read up to 3W past a row's band at small D, dp_rows_reg)
  const std::size_t tile_size = static_cast<std::size_t>(W) * static_cast<std::size_t>(len) + 3 * W;
  if (pb.tile.size() < tile_size) pb.tile.assign(tile_size, T(0));
  const T* prev = zero;
  for (int p0 = 0; p0 < F; p0 += W) {  // phase 1: (n, m) in blocks of W rows, B filled
    const int R = std::min(W, F - p0);
    blk(xn, b, xmt, ld, prev, nm_rows, p0, R, F, D, mu, pb, pb.band.data(), pb.tile.data() + kPad, len);
    prev = nm_rows[(p0 + R - 1) & 1];
  }
  const T nm = prev[F - 1 + D];  // S(F-1, 0)
  // Phase 2: (m, n), its rows in registers where they fit.
  static constexpr auto kRegRows = reg_rows_table<RegMnFn<T>>([](auto nv) -> RegMnFn<T> {
    if constexpr (reg_rows_built(decltype(nv)::value)) return &pair_mn_rows_reg<T, decltype(nv)::value>;
    return nullptr;
  });
  const RegMnFn<T> reg = reg_rows_for<T>(kRegRows, D);
  const T mn = reg != nullptr ? reg(pb, mu) : pair_mn_rows<T>(pb, zero, mn_rows, mu);
  return {static_cast<double>(nm), static_cast<double>(mn)};
}

}  // namespace gaitflow::dsi_avx512
#endif
