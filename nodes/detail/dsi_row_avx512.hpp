#pragma once
// Internal to nodes/dsi.cpp and nodes/dsi_float.cpp (not installed): the AVX-512 row of the DSI fast kernel,
// for double (8 lanes) and float (16 lanes). Only defined where the target has AVX-512F.
//
// Rows are column-indexed: S(p, d) sits at index j = p + d + D of the row (the xmt column it
// reads), with kPadBytes before column 0, so every xmt load and every row store is 64-byte
// aligned. The neighbours S(p-1, d-1), S(p-1, d), S(p-1, d+1) are at j-2, j-1, j of row p-1;
// they come from two aligned loads and valignq/valignd (an unaligned load there splits a cache
// line every time, which costs a second load slot: measured, half the load rate). A row's
// vectors run from the one holding column p-1 to the one holding p+2D+1; lanes outside the
// band [p, p+2D] are stored as +inf, which is exactly what row p+1 must read at d = ±(D+1).
// (Writing those two cells with scalar stores instead made row p+1's first loads overlap a
// narrow store still in flight, which x86 cannot forward.)
//
// Each cell's cost is a chain of b dependent FMAs, so a block works on kLanes = 4 vectors at
// once, interleaved per dimension, all b dimensions summed in registers in one pass. Per cell
// the operations are those of the reference kernels (t = x_n - x_m, e = fma(t, t, e) for
// k = 0..b-1, then e + min(min(S(d+1), S(d-1)) + mu, S(d))), so the results are bitwise equal.
#include <cstddef>

namespace gaitflow {

/// Whether blocks of rows (dsi_avx512::rows_tiled) beat row by row: when the x_m a row reads
/// (b x (2D+1) values of `bytes` each) no longer fits in L1 with room to spare. Measured on
/// Zen 5 (48 kB L1d; bench_dsi in double, tiled / row by row): b (2D+1) 8 = 28 kB 1.03x,
/// 37 kB 0.96x, 38 kB 0.95x, 45 kB 1.12x, 51 kB 1.39x, 58 kB 1.73x, 62 kB 1.78x.
inline bool dsi_tiled_rows_pay(int b, int D, std::size_t bytes) {
  constexpr std::size_t kRowSliceL1Bytes = 40 * 1024;
  return static_cast<std::size_t>(b) * static_cast<std::size_t>(2 * D + 1) * bytes > kRowSliceL1Bytes;
}

}  // namespace gaitflow

#if defined(__AVX512F__)
#include <immintrin.h>

#include <algorithm>
#include <cstdint>
#include <limits>

namespace gaitflow::dsi_avx512 {

constexpr int kPadBytes = 64;  ///< bytes before column 0 of a row buffer (keeps alignment)
constexpr int kLanes = 4;      ///< vectors per block
/// Dimensions whose subtraction runs as fnmadd(x_m, 1, x_n) = -(x_m * 1) + x_n on the FMA pipes
/// (x_m * 1 is exact, so it rounds x_n - x_m once, exactly as vsubpd). Zen 5 has two FMA and two
/// add pipes (measured with a port micro-benchmark); the row's other add-pipe work (2 min, 2
/// add, 2 valign per vector) would otherwise leave the FMA pipes idle part of the time.
constexpr int kOnFma = 2;

/// The vector operations of one element type.
template <class T>
struct Vec;

// Vec<double> and Vec<float>: the same operations, spelled with the _pd / _ps intrinsics (T, its
// vector V and mask M, W lanes; SFX = pd or ps; LANE = 64 or 32, the bits of a lane for valign).
// min() goes through the masked form: GCC 12's _mm512_min_pd trips -Wmaybe-uninitialized (PR
// 105593). shift_in<S>(lo, hi): the lanes of (hi:lo) shifted down by W - S, so S = 1 gives
// lo[W-1], hi[0..W-2].
#define GAITFLOW_DSI_VEC512(T, VT, MT, W, SFX, LANE)                                                    \
  template <>                                                                                           \
  struct Vec<T> {                                                                                       \
    using V = VT;                                                                                       \
    using M = MT;                                                                                       \
    static constexpr int kW = W;                                                                        \
    static constexpr T kInfinity = std::numeric_limits<T>::infinity();                                  \
    static V load(const T* p) { return _mm512_load_##SFX(p); }                                          \
    static void store(T* p, V v) { _mm512_store_##SFX(p, v); }                                          \
    static void storeu(T* p, V v) { _mm512_storeu_##SFX(p, v); }                                        \
    static void mask_storeu(T* p, M m, V v) { _mm512_mask_storeu_##SFX(p, m, v); }                      \
    static V set1(T x) { return _mm512_set1_##SFX(x); }                                                 \
    static V zero() { return _mm512_setzero_##SFX(); }                                                  \
    static V sub(V a, V b) { return _mm512_sub_##SFX(a, b); }                                           \
    static V add(V a, V b) { return _mm512_add_##SFX(a, b); }                                           \
    static V fmadd(V a, V b, V c) { return _mm512_fmadd_##SFX(a, b, c); }                               \
    static V fnmadd(V a, V b, V c) { return _mm512_fnmadd_##SFX(a, b, c); }                             \
    static V min(V a, V b) { return _mm512_mask_min_##SFX(a, static_cast<M>(~M(0)), a, b); }            \
    static V blend_inf(M keep, V v) { return _mm512_mask_mov_##SFX(set1(kInfinity), keep, v); }         \
    template <int S>                                                                                    \
    static V shift_in(V lo, V hi) {                                                                     \
      return _mm512_castsi512_##SFX(                                                                    \
          _mm512_alignr_epi##LANE(_mm512_cast##SFX##_si512(hi), _mm512_cast##SFX##_si512(lo), kW - S)); \
    }                                                                                                   \
  }

GAITFLOW_DSI_VEC512(double, __m512d, __mmask8, 8, pd, 64);
GAITFLOW_DSI_VEC512(float, __m512, __mmask16, 16, ps, 32);
#undef GAITFLOW_DSI_VEC512

/// Lanes of the vector at column j inside the band [lo, hi].
template <class T>
inline typename Vec<T>::M band_mask(int j, int lo, int hi) {
  constexpr int W = Vec<T>::kW;
  const int from = std::max(lo - j, 0), to = std::min(hi - j, W - 1);  // may be empty
  if (from > to) return 0;
  return static_cast<typename Vec<T>::M>(((1u << (to + 1)) - 1u) & ~((1u << from) - 1u));
}

/// What one row needs besides its pointers.
template <class T, int KC>
struct RowCtx {
  using V = typename Vec<T>::V;
  V xv[KC > 0 ? KC : 1];  ///< x_n(p) broadcast, when b = KC is a compile-time constant
  const T* xnp;           ///< x_n(p), when b is a run-time value (KC == 0)
  int b;
  const T* xm;  ///< xmt, column 0 of dimension 0
  std::ptrdiff_t ld;
  const T* prev;  ///< column 0 of row p-1
  T* cur;         ///< column 0 of row p
  V vmu;
  V one;  ///< 1.0, hidden from the optimiser so that fnmadd(x, 1, y) stays an FMA
};

/// x_n - x_m for dimension k (see kOnFma).
template <class T>
inline typename Vec<T>::V diff(int k, typename Vec<T>::V xv, typename Vec<T>::V xm, typename Vec<T>::V one) {
  return k < kOnFma ? Vec<T>::fnmadd(xm, one, xv) : Vec<T>::sub(xv, xm);
}

/// NV vectors of one row from column j (aligned). Edge: the first vector keeps only the lanes
/// of m_first and the last one those of m_last (the band's ends); the others are stored +inf.
template <class T, int KC, int NV, bool Edge>
[[gnu::always_inline]] inline void row_block(const RowCtx<T, KC>& c, int j, typename Vec<T>::M m_first,
                                             typename Vec<T>::M m_last) {
  using O = Vec<T>;
  using V = typename O::V;
  constexpr int W = O::kW;
  V e[NV];
  for (int u = 0; u < NV; ++u) e[u] = O::zero();
  if constexpr (KC > 0) {
#pragma GCC unroll 16
    for (int k = 0; k < KC; ++k) {
#pragma GCC unroll 8
      for (int u = 0; u < NV; ++u) {
        const V t = diff<T>(k, c.xv[k], O::load(c.xm + k * c.ld + j + W * u), c.one);
        e[u] = O::fmadd(t, t, e[u]);
      }
    }
  } else {
    const T* x = c.xm + j;
    for (int k = 0; k < c.b; ++k, x += c.ld) {
      const V xk = O::set1(c.xnp[k]);
#pragma GCC unroll 8
      for (int u = 0; u < NV; ++u) {
        const V t = diff<T>(k, xk, O::load(x + W * u), c.one);
        e[u] = O::fmadd(t, t, e[u]);
      }
    }
  }
  for (int u = 0; u < NV; ++u) {
    const int ju = j + W * u;
    const V a = O::load(c.prev + ju - W), r = O::load(c.prev + ju);  // columns ju-W.., ju..
    const V l = O::template shift_in<2>(a, r), s = O::template shift_in<1>(a, r);
    V out = O::add(e[u], O::min(O::add(O::min(r, l), c.vmu), s));
    if constexpr (Edge) {
      if (u == 0) out = O::blend_inf(m_first, out);
      if (u == NV - 1) out = O::blend_inf(m_last, out);
    }
    O::store(c.cur + ju, out);
  }
}

/// row_block for a run-time NV in 1..kLanes (the row's first and last blocks). Always inlined:
/// as a call (which GCC chose once rows_tiled also used it) the row ran 20-30% slower at b = 10.
template <class T, int KC, int NV = kLanes>
[[gnu::always_inline]] inline void edge_block(int nv, const RowCtx<T, KC>& c, int j, typename Vec<T>::M m_first,
                                              typename Vec<T>::M m_last) {
  if constexpr (NV > 1) {
    if (nv < NV) return edge_block<T, KC, NV - 1>(nv, c, j, m_first, m_last);
  }
  row_block<T, KC, NV, true>(c, j, m_first, m_last);
}

/// One full row p (cost of all b dimensions + DP). KC = b when b is a compile-time constant,
/// KC = 0 for any b. prev/cur point at column 0 of rows p-1 and p (kPadBytes into buffers
/// that are 64-byte aligned); xm at column 0 of dimension 0 of xmt (ld a multiple of kW).
template <class T, int KC>
void row(const T* __restrict xnp, int b, const T* __restrict xm, std::ptrdiff_t ld, const T* __restrict prev,
         T* __restrict cur, int p, int D, T mu) {
  using O = Vec<T>;
  constexpr int W = O::kW;
  RowCtx<T, KC> c;
  if constexpr (KC > 0)
    for (int k = 0; k < KC; ++k) c.xv[k] = O::set1(xnp[k]);
  c.xnp = xnp;
  c.b = b;
  c.xm = xm;
  c.ld = ld;
  c.prev = prev;
  c.cur = cur;
  c.vmu = O::set1(mu);
  c.one = O::set1(T(1));
  asm("" : "+v"(c.one));
  const int lo = p, hi = p + 2 * D;  // the band: columns of d = -D .. D
  // Vectors from the one holding column lo - 1 to the one holding hi + 1 (see the top).
  int j0 = (lo - 1) & ~(W - 1);
  if (j0 < 0) {  // p = 0: column -1 lies in the pad before column 0, which has no x_m
    O::store(cur - W, O::set1(O::kInfinity));
    j0 = 0;
  }
  const int jl = (hi + 1) & ~(W - 1);
  const int nvec = (jl - j0) / W + 1;
  using M = typename O::M;
  const M m_lo = band_mask<T>(j0, lo, hi);  // first vector of the row
  const M m_hi = band_mask<T>(jl, lo, hi);  // last vector of the row
  const M all = static_cast<M>(~M(0));
  const int n_first = std::min(kLanes, nvec);
  // (With a single vector, row_block applies both masks to it.)
  edge_block<T, KC>(n_first, c, j0, m_lo, n_first == nvec ? m_hi : all);
  int v = n_first;
  for (; v + kLanes < nvec; v += kLanes) row_block<T, KC, kLanes, false>(c, j0 + W * v, all, all);
  if (v < nvec) edge_block<T, KC>(nvec - v, c, j0 + W * v, all, m_hi);
}

/// Rows p .. p+R-1 (R <= kTileRows), KC as in row(), in column blocks of kLanes vectors: block
/// by block, each row computes its vectors in the block, row after row. Row r's vector at
/// column j needs row r-1 at j-W and j, which this or an earlier block has computed, so the
/// cells and their operations are those of R calls of row<T, KC>; only the order differs. It
/// keeps x_m's columns of a block in L1 for all R rows: for large b a row's x_m slice
/// (b x (2D+1) values; 58 kB for b = 36, D = 100 in double) no longer fits there, and row by row
/// every cell's x_m was refetched from L2 (measured: b = 36 ran at a third of b = 24's speed per
/// dimension). xn: R consecutive samples; cur[r] points at column 0 of row p+r; prev at row p-1.
constexpr int kTileRows = 8;

template <class T, int KC>
void rows_tiled(const T* __restrict xn, int b, const T* __restrict xm, std::ptrdiff_t ld, const T* __restrict prev,
                T* const* cur, int p, int R, int D, T mu) {
  using O = Vec<T>;
  using M = typename O::M;
  constexpr int W = O::kW;
  RowCtx<T, KC> c[kTileRows];
  int j0[kTileRows], jl[kTileRows];
  M m_lo[kTileRows], m_hi[kTileRows];
  typename O::V one = O::set1(T(1));
  asm("" : "+v"(one));
  for (int r = 0; r < R; ++r) {
    c[r].xnp = xn + static_cast<std::ptrdiff_t>(r) * b;
    if constexpr (KC > 0)
      for (int k = 0; k < KC; ++k) c[r].xv[k] = O::set1(c[r].xnp[k]);
    c[r].b = b;
    c[r].xm = xm;
    c[r].ld = ld;
    c[r].prev = r == 0 ? prev : cur[r - 1];
    c[r].cur = cur[r];
    c[r].vmu = O::set1(mu);
    c[r].one = one;
    const int lo = p + r, hi = lo + 2 * D;  // as in row()
    j0[r] = (lo - 1) & ~(W - 1);
    if (j0[r] < 0) {
      O::store(cur[r] - W, O::set1(O::kInfinity));
      j0[r] = 0;
    }
    jl[r] = (hi + 1) & ~(W - 1);
    m_lo[r] = band_mask<T>(j0[r], lo, hi);
    m_hi[r] = band_mask<T>(jl[r], lo, hi);
  }
  const M all = static_cast<M>(~M(0));
  constexpr int kBlock = W * kLanes;
  for (int J = j0[0]; J <= jl[R - 1]; J += kBlock)
    for (int r = 0; r < R; ++r) {
      const int ja = std::max(J, j0[r]), jb = std::min(J + kBlock - W, jl[r]);  // vector starts
      if (ja > jb) continue;
      edge_block<T, KC>((jb - ja) / W + 1, c[r], ja, ja == j0[r] ? m_lo[r] : all, jb == jl[r] ? m_hi[r] : all);
    }
}

}  // namespace gaitflow::dsi_avx512
#endif
