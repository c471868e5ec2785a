// SPEC §6: DSI synchronisation kernels. See dsi.hpp for the recurrence and the guarantees.
//
// Fast kernel layout
// - x_m is copied once per pair (or once per other cycle, see prepare_other) into a
//   dimension-major buffer xmt of b rows and L = F + 2D columns: column j holds sample
//   q = j - D (taken modulo F for Cyclic; +inf for Clamp when q is outside [0, F)). For row p
//   the disparities d = -D..D read columns p .. p+2D, i.e. one contiguous slice per dimension:
//   no modulo and no branch per cell. A +inf sample gives (x - inf)² = +inf, which is exactly
//   the forbidden-cell cost of Clamp.
// - A DP row holds W = 2D+1 disparities at indices 1..W (index i+1 <-> d = i - D) with +inf
//   sentinels at 0 and W+1, so S(p-1, d±1) never needs a range check. Row 0 reads a "previous"
//   row of zeros, which turns the recurrence into S(0,d) = E(0,d) + 0 = E(0,d) exactly.
// - One row is one pass over its W disparities: the b-term cost (fully unrolled for b <= 16;
//   chunks of 16 beyond, the partial sums kept in acc) and then the two-min DP update. Two
//   variants with identical arithmetic: row_avx512 (intrinsics, blocks of 4 interleaved
//   vectors, masked tail) where the target has AVX-512, and row_generic (plain loop that GCC
//   vectorises across disparities; -fopt-info-vec reports every instantiation vectorised with
//   64-byte vectors) elsewhere or when DsiWorkspace::generic_kernel is set.
// Bitwise agreement with the reference kernel
// - Both compute t = xn - xm and e = fma(t, t, e) for k = 0..b-1 starting from e = 0 (plain
//   t*t + e on targets without FMA, where the compiler cannot contract it either).
// - Both add E to the minimum candidate. The fast kernel forms min(S(d-1), S(d+1)) + mu, the
//   reference min(S(d-1) + mu, S(d+1) + mu); rounding is monotonic, so both are the same
//   double. Hence every S(p,d) is bitwise equal in the two kernels, and so are the paths.
#include "nodes/dsi.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <utility>

#include "engine/errors.hpp"

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

// GCC tunes most AVX-512 CPUs for 256-bit auto-vectorisation; the DP rows are long and
// L1-resident, so the kernels ask for 512-bit vectors where the target has them.
#if defined(__GNUC__) && !defined(__clang__) && defined(__AVX512F__)
#define GAITFLOW_DSI_KERNEL __attribute__((target("prefer-vector-width=512")))
#else
#define GAITFLOW_DSI_KERNEL
#endif

namespace gaitflow {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr int kChunk = 16;  ///< dimensions per fully unrolled cost chunk

/// e + t², the one cost step both kernels share (see the file comment).
inline double sq_acc(double t, double e) {
#if defined(__FMA__) || defined(__ARM_FEATURE_FMA)
  return std::fma(t, t, e);
#else
  return t * t + e;
#endif
}

/// Cost of one cell as the reference computes it: Σ_k (xn[k] - xm[k])², k in order.
inline double cost_ref(const double* xn, const double* xm, int b) {
  double e = 0.0;
  for (int k = 0; k < b; ++k) e = sq_acc(xn[k] - xm[k], e);
  return e;
}

/// Sample index p+d under the boundary rule, or -1 when forbidden (Clamp).
inline int other_index(int p, int d, int F, Boundary boundary) {
  int q = p + d;
  if (boundary == Boundary::Cyclic) return ((q % F) + F) % F;
  return (q < 0 || q >= F) ? -1 : q;
}

// One row of the fast kernel ------------------------------------------------------------------
// row_*<KC, First, Last>: the cost of dimensions [0, KC) for all W disparities of row p and,
// when Last, the DP update. First: the cost starts at 0, otherwise it continues from acc;
// !Last: the cost is stored to acc (rows with b > kChunk run several chunks). Arguments:
//   xnp   x_n(p) shifted to the chunk's first dimension (KC values)
//   xm    xmt at the chunk's first dimension, column p (the row's window start)
//   ld    columns per xmt row (F + 2D)
//   acc   partial costs, W values (b > kChunk only)
//   prev  previous DP row, padded (W + 2); cur: this row, padded, only 1..W are written
// Both variants perform exactly the same floating-point operations per cell.

/// Portable variant, vectorised by the compiler across i. The pointers are restrict parameters
/// (GCC ignores restrict on locals), so the loop needs no run-time alias checks, which it would
/// otherwise exceed for KC > 8 and leave the loop scalar.
template <int KC, bool First, bool Last>
GAITFLOW_DSI_KERNEL void row_generic(const double* __restrict xnp, const double* __restrict xm,
                                     std::ptrdiff_t ld, double* __restrict acc,
                                     const double* __restrict prev, double* __restrict cur,
                                     int W, double mu) {
  double xv[KC];
  for (int k = 0; k < KC; ++k) xv[k] = xnp[k];
  for (int i = 0; i < W; ++i) {
    double e = First ? 0.0 : acc[i];
#pragma GCC unroll 16
    for (int k = 0; k < KC; ++k) e = sq_acc(xv[k] - xm[k * ld + i], e);
    if constexpr (Last) {
      const double l = prev[i], r = prev[i + 2], s = prev[i + 1];
      const double side = (r < l ? r : l) + mu;  // min over k = ±1, then + mu (see top)
      cur[i + 1] = e + (side < s ? side : s);
    } else {
      acc[i] = e;
    }
  }
}

#if defined(__AVX512F__)
/// AVX-512 variant. Each cell's cost is a chain of KC dependent FMAs (~4 cycles each), so the
/// loop works on kLanes = 4 vectors (32 disparities) at once and interleaves them per dimension:
/// four independent chains are always ready, without relying on the out-of-order window to
/// overlap whole iterations. The last < 32 disparities run as one block of 1-4 vectors.
constexpr int kLanes = 4;

/// min(a, b) as vminpd: a < b ? a : b per lane, the same value as the scalar kernels' minimum.
/// (Through the masked form: GCC 12's _mm512_min_pd trips -Wmaybe-uninitialized, PR 105593.)
inline __m512d vmin(__m512d a, __m512d b) {
  return _mm512_mask_min_pd(a, static_cast<__mmask8>(0xFF), a, b);
}

/// S(p, d) = E + min(S(p-1,d), min(S(p-1,d-1), S(p-1,d+1)) + mu) for 8 disparities at prev/cur.
template <bool Masked>
inline void dp_vec(__m512d e, const double* prev, double* cur, __m512d vmu, __mmask8 m) {
  const __m512d l = Masked ? _mm512_maskz_loadu_pd(m, prev) : _mm512_loadu_pd(prev);
  const __m512d s = Masked ? _mm512_maskz_loadu_pd(m, prev + 1) : _mm512_loadu_pd(prev + 1);
  const __m512d r = Masked ? _mm512_maskz_loadu_pd(m, prev + 2) : _mm512_loadu_pd(prev + 2);
  const __m512d side = _mm512_add_pd(vmin(r, l), vmu);
  const __m512d out = _mm512_add_pd(e, vmin(side, s));
  if constexpr (Masked)
    _mm512_mask_storeu_pd(cur + 1, m, out);
  else
    _mm512_storeu_pd(cur + 1, out);
}

/// NV vectors (8·NV disparities from i) of one row, interleaved per dimension. Masked: the last
/// vector covers only the lanes of `last` (the row's tail); lanes outside it are neither read
/// nor written.
template <int KC, bool First, bool Last, int NV, bool Masked>
inline void row_block(const __m512d (&xv)[KC], const double* xm, std::ptrdiff_t ld, double* acc,
                      const double* prev, double* cur, __m512d vmu, int i, __mmask8 last) {
  const auto load = [&](int u, const double* p) {
    if constexpr (Masked)
      return _mm512_maskz_loadu_pd(u == NV - 1 ? last : static_cast<__mmask8>(0xFF), p);
    else
      return _mm512_loadu_pd(p);
  };
  __m512d e[NV];
  for (int u = 0; u < NV; ++u)
    e[u] = First ? _mm512_setzero_pd() : load(u, acc + i + 8 * u);
#pragma GCC unroll 16
  for (int k = 0; k < KC; ++k) {
#pragma GCC unroll 4
    for (int u = 0; u < NV; ++u) {
      const __m512d t = _mm512_sub_pd(xv[k], load(u, xm + k * ld + i + 8 * u));
      e[u] = _mm512_fmadd_pd(t, t, e[u]);
    }
  }
  for (int u = 0; u < NV; ++u) {
    const bool masked = Masked && u == NV - 1;
    if constexpr (Last) {
      if (masked)
        dp_vec<true>(e[u], prev + i + 8 * u, cur + i + 8 * u, vmu, last);
      else
        dp_vec<false>(e[u], prev + i + 8 * u, cur + i + 8 * u, vmu, 0xFF);
    } else {
      if (masked)
        _mm512_mask_storeu_pd(acc + i + 8 * u, last, e[u]);
      else
        _mm512_storeu_pd(acc + i + 8 * u, e[u]);
    }
  }
}

template <int KC, bool First, bool Last>
void row_avx512(const double* __restrict xnp, const double* __restrict xm, std::ptrdiff_t ld,
                double* __restrict acc, const double* __restrict prev, double* __restrict cur,
                int W, double mu) {
  __m512d xv[KC];
  for (int k = 0; k < KC; ++k) xv[k] = _mm512_set1_pd(xnp[k]);
  const __m512d vmu = _mm512_set1_pd(mu);
  int i = 0;
  for (; i + 8 * kLanes <= W; i += 8 * kLanes)
    row_block<KC, First, Last, kLanes, false>(xv, xm, ld, acc, prev, cur, vmu, i, 0xFF);
  // The tail (< 32 disparities) as one block of 1..4 vectors, the last one masked.
  const int rem = W - i;
  if (rem == 0) return;
  const int tail = rem % 8;
  const __mmask8 last = tail == 0 ? static_cast<__mmask8>(0xFF)
                                  : static_cast<__mmask8>((1u << tail) - 1u);
  switch ((rem + 7) / 8) {
    case 1: row_block<KC, First, Last, 1, true>(xv, xm, ld, acc, prev, cur, vmu, i, last); break;
    case 2: row_block<KC, First, Last, 2, true>(xv, xm, ld, acc, prev, cur, vmu, i, last); break;
    case 3: row_block<KC, First, Last, 3, true>(xv, xm, ld, acc, prev, cur, vmu, i, last); break;
    default: row_block<KC, First, Last, 4, true>(xv, xm, ld, acc, prev, cur, vmu, i, last); break;
  }
}
#endif

using RowFn = void (*)(const double*, const double*, std::ptrdiff_t, double*, const double*,
                      double*, int, double);

/// The row functions of one variant. fused[KC-1]: b = KC <= kChunk in one pass; otherwise
/// first (kChunk dims), mid (kChunk dims) ..., last[KC-1] for the final KC dims.
struct RowKernels {
  std::array<RowFn, kChunk> fused, last;
  RowFn first, mid;
};

template <bool First, bool Last, std::size_t... I>
constexpr std::array<RowFn, sizeof...(I)> generic_table(std::index_sequence<I...>) {
  return {&row_generic<static_cast<int>(I) + 1, First, Last>...};
}
constexpr RowKernels kGenericKernels{
    generic_table<true, true>(std::make_index_sequence<kChunk>{}),
    generic_table<false, true>(std::make_index_sequence<kChunk>{}),
    &row_generic<kChunk, true, false>, &row_generic<kChunk, false, false>};

#if defined(__AVX512F__)
template <bool First, bool Last, std::size_t... I>
constexpr std::array<RowFn, sizeof...(I)> avx512_table(std::index_sequence<I...>) {
  return {&row_avx512<static_cast<int>(I) + 1, First, Last>...};
}
constexpr RowKernels kAvx512Kernels{
    avx512_table<true, true>(std::make_index_sequence<kChunk>{}),
    avx512_table<false, true>(std::make_index_sequence<kChunk>{}),
    &row_avx512<kChunk, true, false>, &row_avx512<kChunk, false, false>};
constexpr const RowKernels& kBestKernels = kAvx512Kernels;
#else
constexpr const RowKernels& kBestKernels = kGenericKernels;
#endif

/// Runs the whole forward DP of the fast kernel for base xn against ws.xmt_. Row p is written
/// to `row_out(p)` (padded, W + 2). Returns S(F-1, 0).
template <class RowOut>
double forward(const double* xn, const DsiParams& params, DsiWorkspace& ws, RowOut row_out) {
  const RowKernels& kern = ws.generic_kernel ? kGenericKernels : kBestKernels;
  const int F = ws.F_, b = ws.b_, D = ws.D_;
  const int W = 2 * D + 1;
  const std::ptrdiff_t ld = F + 2 * D;
  const double* zero_row = ws.rows_.data() + 2 * (W + 2);
  const double* xmt = ws.xmt_.data();
  double* acc = ws.acc_.data();
  const double mu = params.mu;
  const double* prev = zero_row;
  double* cur = nullptr;
  for (int p = 0; p < F; ++p) {
    cur = row_out(p);
    const double* xnp = xn + static_cast<std::ptrdiff_t>(p) * b;
    if (b <= kChunk) {
      kern.fused[static_cast<std::size_t>(b - 1)](xnp, xmt + p, ld, acc, prev, cur, W, mu);
    } else {
      // Chunks of kChunk dimensions, in order; the cost stays in acc between chunks.
      for (int k0 = 0; k0 < b; k0 += kChunk) {
        const int kc = std::min(kChunk, b - k0);
        const double* xm = xmt + static_cast<std::ptrdiff_t>(k0) * ld + p;
        RowFn fn = k0 == 0             ? kern.first
                   : k0 + kc < b       ? kern.mid
                                       : kern.last[static_cast<std::size_t>(kc - 1)];
        fn(xnp + k0, xm, ld, acc, prev, cur, W, mu);
      }
    }
    prev = cur;
  }
  return cur[D + 1];
}

/// The fast kernel's choice of k at (p, d) from the stored row p-1 (padded, index d + D + 1):
/// the same tie-breaking as the reference (k = 0, then -1, then +1; strict improvement only).
inline int choose_k(const double* prev_row, int d, int D, double mu) {
  const double stay = prev_row[d + D + 1];
  const double from_lo = prev_row[d + D] + mu;      // k = -1 (d-1), +inf sentinel at d = -D
  const double from_hi = prev_row[d + D + 2] + mu;  // k = +1 (d+1), +inf sentinel at d = D
  int k = 0;
  double best = stay;
  if (from_lo < best) { best = from_lo; k = -1; }
  if (from_hi < best) k = 1;
  return k;
}

void check_shape(int F, int b) {
  if (F < 1) throw UsageError("DSI: a cycle needs at least one frame (F = " + std::to_string(F) + ")");
  if (b < 1) throw UsageError("DSI: a sample needs at least one dimension (b = " + std::to_string(b) + ")");
}

}  // namespace

const char* boundary_name(Boundary b) { return b == Boundary::Cyclic ? "cyclic" : "clamp"; }

Boundary parse_boundary(const std::string& s) {
  if (s == "cyclic") return Boundary::Cyclic;
  if (s == "clamp") return Boundary::Clamp;
  throw UsageError("unknown boundary '" + s + "' (known: cyclic, clamp)");
}

void validate(const DsiParams& params, int F) {
  if (F < 1) throw UsageError("DSI: F must be at least 1 (F = " + std::to_string(F) + ")");
  if (params.D < 0) throw UsageError("DSI: D must be >= 0 (D = " + std::to_string(params.D) + ")");
  if (params.D >= F)
    throw UsageError("DSI: D must be < F (D = " + std::to_string(params.D) +
                     ", F = " + std::to_string(F) + ")");
  if (!std::isfinite(params.mu) || params.mu < 0.0)
    throw UsageError("DSI: mu must be finite and >= 0 (mu = " + std::to_string(params.mu) + ")");
}

void DsiWorkspace::prepare_other(const double* xm, int F, int b, const DsiParams& params) {
  const int D = params.D;
  const int W = 2 * D + 1;
  const std::ptrdiff_t L = F + 2 * D;
  F_ = F;
  b_ = b;
  D_ = D;
  boundary_ = params.boundary;
  xmt_.resize(static_cast<std::size_t>(b) * static_cast<std::size_t>(L));
  for (std::ptrdiff_t j = 0; j < L; ++j) {
    const int q = static_cast<int>(j) - D;
    const int qi = other_index(q, 0, F, params.boundary);
    for (int k = 0; k < b; ++k)
      xmt_[static_cast<std::size_t>(k * L + j)] =
          qi < 0 ? kInf : xm[static_cast<std::ptrdiff_t>(qi) * b + k];
  }
  // Two rolling rows and the zero row, each with +inf sentinels at both ends.
  const std::size_t w2 = static_cast<std::size_t>(W + 2);
  rows_.assign(3 * w2, 0.0);
  for (std::size_t r = 0; r < 3; ++r) {
    rows_[r * w2] = kInf;
    rows_[r * w2 + w2 - 1] = kInf;
  }
  if (b > kChunk) acc_.resize(static_cast<std::size_t>(W));
}

double dsi_distance_prepared(const double* xn, const DsiParams& params, DsiWorkspace& ws) {
  const int W = 2 * ws.D_ + 1;
  double* rows[2] = {ws.rows_.data(), ws.rows_.data() + (W + 2)};
  return forward(xn, params, ws, [&](int p) { return rows[p & 1]; });
}

double dsi_distance(const double* xn, const double* xm, int F, int b, const DsiParams& params,
                    DsiWorkspace& ws) {
  check_shape(F, b);
  validate(params, F);
  ws.prepare_other(xm, F, b, params);
  return dsi_distance_prepared(xn, params, ws);
}

double dsi_path(const double* xn, const double* xm, int F, int b, const DsiParams& params,
                std::vector<int>& disparity, DsiWorkspace& ws) {
  check_shape(F, b);
  validate(params, F);
  ws.prepare_other(xm, F, b, params);
  const int D = params.D;
  const std::size_t w2 = static_cast<std::size_t>(2 * D + 3);
  ws.full_.resize(static_cast<std::size_t>(F) * w2);
  double* full = ws.full_.data();
  for (int p = 0; p < F; ++p) {  // sentinels of every stored row
    full[static_cast<std::size_t>(p) * w2] = kInf;
    full[static_cast<std::size_t>(p) * w2 + w2 - 1] = kInf;
  }
  const double dist =
      forward(xn, params, ws, [&](int p) { return full + static_cast<std::size_t>(p) * w2; });
  disparity.assign(static_cast<std::size_t>(F), 0);
  int d = 0;  // end constraint d(F-1) = 0
  for (int p = F - 1; p > 0; --p) {
    disparity[static_cast<std::size_t>(p)] = d;
    d += choose_k(full + static_cast<std::size_t>(p - 1) * w2, d, D, params.mu);
  }
  disparity[0] = d;
  return dist;
}

double dsi_path(const double* xn, const double* xm, int F, int b, const DsiParams& params,
                std::vector<int>& disparity) {
  DsiWorkspace ws;
  return dsi_path(xn, xm, F, b, params, disparity, ws);
}

// ---------------------------------------------------------------------------------------------
// Reference kernels: the recurrence written out literally.

double dsi_distance_reference(const double* xn, const double* xm, int F, int b,
                              const DsiParams& params) {
  check_shape(F, b);
  validate(params, F);
  const int D = params.D;
  const int W = 2 * D + 1;
  std::vector<double> prev(static_cast<std::size_t>(W)), cur(static_cast<std::size_t>(W));
  for (int p = 0; p < F; ++p) {
    for (int d = -D; d <= D; ++d) {
      const int q = other_index(p, d, F, params.boundary);
      const double e = q < 0 ? kInf : cost_ref(xn + p * b, xm + q * b, b);
      double best = 0.0;
      if (p > 0) {
        best = prev[static_cast<std::size_t>(d + D)];
        for (int k : {-1, 1}) {
          if (d + k < -D || d + k > D) continue;
          const double c = prev[static_cast<std::size_t>(d + k + D)] + params.mu * std::abs(k);
          if (c < best) best = c;
        }
      }
      cur[static_cast<std::size_t>(d + D)] = p > 0 ? e + best : e;
    }
    std::swap(prev, cur);
  }
  return prev[static_cast<std::size_t>(D)];
}

double dsi_path_reference(const double* xn, const double* xm, int F, int b,
                          const DsiParams& params, std::vector<int>& disparity) {
  check_shape(F, b);
  validate(params, F);
  const int D = params.D;
  const int W = 2 * D + 1;
  const auto at = [W, D](int p, int d) {
    return static_cast<std::size_t>(p) * static_cast<std::size_t>(W) +
           static_cast<std::size_t>(d + D);
  };
  std::vector<double> S(static_cast<std::size_t>(F) * static_cast<std::size_t>(W));
  std::vector<std::int8_t> K(S.size(), 0);  // argmin k per cell
  for (int p = 0; p < F; ++p) {
    for (int d = -D; d <= D; ++d) {
      const int q = other_index(p, d, F, params.boundary);
      const double e = q < 0 ? kInf : cost_ref(xn + p * b, xm + q * b, b);
      if (p == 0) {
        S[at(p, d)] = e;
        continue;
      }
      // Tie-breaking: k = 0 first, then -1, then +1; replace only on strict improvement.
      double best = S[at(p - 1, d)];
      int kbest = 0;
      for (int k : {-1, 1}) {
        if (d + k < -D || d + k > D) continue;
        const double c = S[at(p - 1, d + k)] + params.mu * std::abs(k);
        if (c < best) {
          best = c;
          kbest = k;
        }
      }
      S[at(p, d)] = e + best;
      K[at(p, d)] = static_cast<std::int8_t>(kbest);
    }
  }
  disparity.assign(static_cast<std::size_t>(F), 0);
  int d = 0;
  for (int p = F - 1; p >= 0; --p) {
    disparity[static_cast<std::size_t>(p)] = d;
    if (p > 0) d += K[at(p, d)];
  }
  return S[at(F - 1, 0)];
}

void synchronize(const double* xm, const std::vector<int>& disparity, int F, int b,
                 Boundary boundary, double* out) {
  check_shape(F, b);
  if (disparity.size() != static_cast<std::size_t>(F))
    throw UsageError("synchronize: the path has " + std::to_string(disparity.size()) +
                     " entries, expected F = " + std::to_string(F));
  for (int p = 0; p < F; ++p) {
    const int q = other_index(p, disparity[static_cast<std::size_t>(p)], F, boundary);
    if (q < 0)
      throw UsageError("synchronize: p + d(p) = " +
                       std::to_string(p + disparity[static_cast<std::size_t>(p)]) +
                       " is outside [0, F) under the clamp boundary");
    std::copy_n(xm + static_cast<std::ptrdiff_t>(q) * b, b, out + static_cast<std::ptrdiff_t>(p) * b);
  }
}

double dsi_objective(const double* xn, const double* xm, int F, int b, const DsiParams& params,
                     const std::vector<int>& disparity) {
  check_shape(F, b);
  if (disparity.size() != static_cast<std::size_t>(F))
    throw UsageError("dsi_objective: the path must have F entries");
  double s = 0.0;
  for (int p = 0; p < F; ++p) {
    const int d = disparity[static_cast<std::size_t>(p)];
    const int q = other_index(p, d, F, params.boundary);
    const double e = q < 0 ? kInf : cost_ref(xn + p * b, xm + q * b, b);
    if (p == 0) {
      s = e;
    } else {
      const int k = disparity[static_cast<std::size_t>(p - 1)] - d;
      s = e + (s + params.mu * std::abs(k));
    }
  }
  return s;
}

}  // namespace gaitflow
