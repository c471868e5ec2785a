// method.md §6: DSI synchronisation kernels. See dsi.hpp for the recurrence and the guarantees.
//
// Fast kernel layout
// - x_m is copied once per pair (or once per other cycle, see prepare_other) into a
//   dimension-major buffer xmt of b rows and L = F + 2D columns (plus slack): column j holds
//   sample q = j - D (taken modulo F for Cyclic; +inf for Clamp when q is outside [0, F)). For
//   row p the disparities d = -D..D read columns p .. p+2D, i.e. one contiguous slice per
//   dimension: no modulo and no branch per cell. A +inf sample gives (x - inf)² = +inf, which
//   is exactly the forbidden-cell cost of Clamp.
// - Each DP row is computed for all disparities at once, with +inf in the cells just outside
//   the band (d = ±(D+1)), so S(p-1, d±1) never needs a range check. Row 0 reads a
//   "previous" row of zeros, which makes the recurrence S(0,d) = E(0,d) + 0 = E(0,d) exactly.
// - Two row variants with identical arithmetic:
//   row_avx512 (where the target has AVX-512): intrinsics, nodes/detail/dsi_row_avx512.hpp (shared
//     with the float kernel); rows indexed by xmt column so that every xmt load and row store
//     is aligned; blocks of 4 interleaved vectors; all b dimensions summed in registers in one
//     pass. When a row's slice of xmt overflows L1 (b (2D+1) doubles > 40 kB), rows_tiled runs
//     8 rows at a time block by block, the same cells in another order.
//   row_generic (elsewhere, or DsiWorkspace::generic_kernel): a plain loop over disparities
//     that GCC vectorises (-fopt-info-vec: every instantiation "vectorized using 64 byte
//     vectors" with -march=native here); fully unrolled for b <= 16, chunks of 16 beyond with
//     the partial cost kept in acc.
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
#include "nodes/detail/dsi_common.hpp"
#include "nodes/detail/dsi_row_avx512.hpp"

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
/// Column-indexed rows: doubles before column 0 (keeps alignment).
#if defined(__AVX512F__)
constexpr int kPad = dsi_avx512::kPadBytes / static_cast<int>(sizeof(double));
#else
constexpr int kPad = 8;
#endif

using detail::sq_acc;  ///< e + t², the one cost step both kernels share (see the file comment)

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
// A row function (RowFn) computes row p: the cost of the 2D+1 cells and the DP update.
// Arguments: xnp = x_n(p) (b values), xm = xmt row of the first dimension, ld = xmt row
// length, acc = partial-cost scratch, prev/cur = DP rows p-1 and p in the variant's layout
// (see RowLayout), p, D, mu. Both variants perform exactly the same floating-point operations
// per in-band cell.

/// Portable variant, vectorised by the compiler across disparities, for the dimensions
/// [0, KC) of xnp/xm. First: the cost starts at 0, otherwise it continues from acc; Last: the
/// DP update follows, otherwise the cost is stored to acc (b > kChunk runs several chunks).
/// Rows are disparity-indexed:
/// index i + 1 <-> d = i - D, with +inf sentinels at 0 and 2D+2 (set by forward()); acc is
/// disparity-indexed too. The pointers are restrict parameters (GCC ignores restrict on
/// locals), so the loop needs no run-time alias checks, which it would otherwise exceed for
/// KC > 8 and leave the loop scalar.
template <int KC, bool First, bool Last>
GAITFLOW_DSI_KERNEL void row_generic(const double* __restrict xnp, int /*b*/, const double* __restrict xmt,
                                     std::ptrdiff_t ld, double* __restrict acc, const double* __restrict prev,
                                     double* __restrict cur, int p, int D, double mu) {
  double xv[KC];
  for (int k = 0; k < KC; ++k) xv[k] = xnp[k];
  const double* __restrict xm = xmt + p;  // column p + i <-> disparity i - D
  const int W = 2 * D + 1;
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
/// AVX-512 variant (nodes/detail/dsi_row_avx512.hpp): one full row, all b dimensions in one pass.
/// KC = b for b <= kChunk, KC = 0 for any b; acc is unused.
template <int KC>
void row_avx512(const double* __restrict xnp, int b, const double* __restrict xm, std::ptrdiff_t ld, double* /*acc*/,
                const double* __restrict prev, double* __restrict cur, int p, int D, double mu) {
  dsi_avx512::row<double, KC>(xnp, b, xm, ld, prev, cur, p, D, mu);
}
template <int KC>
void rows_tiled_avx512(const double* xn, int b, const double* xm, std::ptrdiff_t ld, const double* prev,
                       double* const* cur, int p, int R, int D, double mu) {
  dsi_avx512::rows_tiled<double, KC>(xn, b, xm, ld, prev, cur, p, R, D, mu);
}
constexpr int kTileRows = dsi_avx512::kTileRows;
#else
constexpr int kTileRows = 1;
#endif

using RowFn = void (*)(const double*, int, const double*, std::ptrdiff_t, double*, const double*, double*, int, int,
                       double);
/// Rows p .. p+R-1 at once, R <= kTileRows: (x_n(p) .., b, xmt, ld, row p-1, rows, p, R, D, mu).
using TiledFn = void (*)(const double*, int, const double*, std::ptrdiff_t, const double*, double* const*, int, int,
                         int, double);

/// The row functions and row layout of one variant. fused[KC-1]: b = KC <= kChunk in one pass.
/// Larger b: `wide` if the variant has one (any b in one pass), else first (kChunk dims),
/// mid (kChunk dims) ..., last[KC-1] for the final KC dims, the partial cost kept in acc.
struct RowKernels {
  std::array<RowFn, kChunk> fused, last;
  RowFn first, mid, wide;
  bool column_indexed;  ///< row layout: column-indexed (AVX-512) or disparity-indexed (generic)
  /// Blocks of kTileRows rows (see tiled_rows), if the variant has them: tiled[KC] for
  /// b = KC <= kChunk, tiled[0] for any b.
  std::array<TiledFn, kChunk + 1> tiled;
};

template <bool First, bool Last, std::size_t... I>
constexpr std::array<RowFn, sizeof...(I)> generic_table(std::index_sequence<I...>) {
  return {&row_generic<static_cast<int>(I) + 1, First, Last>...};
}
constexpr RowKernels kGenericKernels{generic_table<true, true>(std::make_index_sequence<kChunk>{}),
                                     generic_table<false, true>(std::make_index_sequence<kChunk>{}),
                                     &row_generic<kChunk, true, false>,
                                     &row_generic<kChunk, false, false>,
                                     nullptr,
                                     false,
                                     {}};

#if defined(__AVX512F__)
template <std::size_t... I>
constexpr std::array<RowFn, sizeof...(I)> avx512_table(std::index_sequence<I...>) {
  return {&row_avx512<static_cast<int>(I) + 1>...};
}
template <std::size_t... I>
constexpr std::array<TiledFn, sizeof...(I) + 1> tiled_table(std::index_sequence<I...>) {
  return {&rows_tiled_avx512<0>, &rows_tiled_avx512<static_cast<int>(I) + 1>...};
}
constexpr RowKernels kAvx512Kernels{
    avx512_table(std::make_index_sequence<kChunk>{}), {}, nullptr, nullptr, &row_avx512<0>, true,
    tiled_table(std::make_index_sequence<kChunk>{})};
constexpr const RowKernels& kBestKernels = kAvx512Kernels;
#else
constexpr const RowKernels& kBestKernels = kGenericKernels;
#endif

/// Where S(p, d) lives in a row buffer of either layout. Buffers are ws.row_len_ doubles and
/// start 64-byte aligned; `row` below is the buffer start.
struct RowLayout {
  bool column_indexed;
  int D;
  /// Pointer the row kernels take for a buffer.
  double* kernel_ptr(double* row) const { return column_indexed ? row + kPad : row; }
  /// Pointer to S(p, 0) in the buffer holding row p; S(p, d) is at [d], including the +inf
  /// cells at d = ±(D+1).
  const double* center(const double* row, int p) const { return column_indexed ? row + kPad + p + D : row + D + 1; }
};

/// The variant's blocked-rows kernel for b, if it has one and it pays for this b and D.
TiledFn tiled_rows(const RowKernels& kern, int b, int D) {
  const TiledFn fn = kern.tiled[b <= kChunk ? static_cast<std::size_t>(b) : 0];
  return fn != nullptr && dsi_tiled_rows_pay(b, D, sizeof(double)) ? fn : nullptr;
}

/// Rolling row buffers of the cost-only pass (the block of rows being written and the row
/// before it); the workspace holds one more, all zeros, as row 0's predecessor.
constexpr int kRolling = kTileRows + 1;

RowLayout layout_of(const RowKernels& kern, int D) { return RowLayout{kern.column_indexed, D}; }

/// forward() in blocks of kTileRows rows with the kernel `tiled` (see tiled_rows): same cells,
/// same results. A separate function, never inlined, so that forward()'s row loop compiles as
/// before (inlined beside it, the row-by-row pass ran 3-5% slower at D = 25..40: its caller's
/// frame was realigned and the loop's values moved to the stack).
template <class RowOut>
[[gnu::noinline]] double forward_tiled(const double* xn, const DsiParams& params, DsiWorkspace& ws,
                                       const RowKernels& kern, TiledFn tiled, RowOut row_out) {
  const int F = ws.F_, b = ws.b_, D = ws.D_;
  const RowLayout lay = layout_of(kern, D);
  const double* prev = lay.kernel_ptr(ws.rows_.data() + kRolling * ws.row_len_);  // zero row
  double* last_row = nullptr;
  std::array<double*, kTileRows> cur{};
  for (int p = 0; p < F; p += kTileRows) {
    const int R = std::min(kTileRows, F - p);
    for (int r = 0; r < R; ++r) cur[static_cast<std::size_t>(r)] = lay.kernel_ptr(row_out(p + r));
    tiled(xn + static_cast<std::ptrdiff_t>(p) * b, b, ws.xmt_.data(), ws.ld_, prev, cur.data(), p, R, D, params.mu);
    last_row = row_out(p + R - 1);
    prev = cur[static_cast<std::size_t>(R - 1)];
  }
  return lay.center(last_row, F - 1)[0];
}

/// Runs the whole forward DP of the fast kernel for base xn against ws.xmt_. Row p is written
/// to the buffer `row_out(p)` (ws.row_len_ doubles, aligned; must not be the zero row).
/// Returns S(F-1, 0).
template <class RowOut>
double forward(const double* xn, const DsiParams& params, DsiWorkspace& ws, const RowKernels& kern, RowOut row_out) {
  const int F = ws.F_, b = ws.b_, D = ws.D_;
  const RowLayout lay = layout_of(kern, D);
  const std::ptrdiff_t ld = ws.ld_;
  const double* xmt = ws.xmt_.data();
  double* acc = ws.acc_.data();
  const double mu = params.mu;
  // Row 0 reads an all-zero "previous" row: S(0,d) = E(0,d) + min(0, 0 + mu) = E(0,d).
  const double* prev = lay.kernel_ptr(ws.rows_.data() + kRolling * ws.row_len_);
  double* last_row = nullptr;
  for (int p = 0; p < F; ++p) {
    last_row = row_out(p);
    double* cur = lay.kernel_ptr(last_row);
    if (!lay.column_indexed) {  // sentinels of the disparity-indexed layout
      cur[0] = kInf;
      cur[2 * D + 2] = kInf;
    }
    const double* xnp = xn + static_cast<std::ptrdiff_t>(p) * b;
    if (b <= kChunk) {
      kern.fused[static_cast<std::size_t>(b - 1)](xnp, b, xmt, ld, acc, prev, cur, p, D, mu);
    } else if (kern.wide) {
      kern.wide(xnp, b, xmt, ld, acc, prev, cur, p, D, mu);
    } else {
      // Chunks of kChunk dimensions, in order; the cost stays in acc between chunks.
      for (int k0 = 0; k0 < b; k0 += kChunk) {
        const int kc = std::min(kChunk, b - k0);
        const RowFn fn = k0 == 0 ? kern.first : k0 + kc < b ? kern.mid : kern.last[static_cast<std::size_t>(kc - 1)];
        fn(xnp + k0, kc, xmt + static_cast<std::ptrdiff_t>(k0) * ld, ld, acc, prev, cur, p, D, mu);
      }
    }
    prev = cur;
  }
  return lay.center(last_row, F - 1)[0];
}

/// The fast kernel's choice of k at (p, d), given S(p-1, ·) centred at d = 0 (see RowLayout):
/// the same tie-breaking as the reference (k = 0, then -1, then +1; strict improvement only).
inline int choose_k(const double* prev_center, int d, double mu) {
  const double stay = prev_center[d];
  const double from_lo = prev_center[d - 1] + mu;  // k = -1; +inf at d = -D
  const double from_hi = prev_center[d + 1] + mu;  // k = +1; +inf at d = D
  int k = 0;
  double best = stay;
  if (from_lo < best) {
    best = from_lo;
    k = -1;
  }
  if (from_hi < best) k = 1;
  return k;
}

const RowKernels& kernels_for(const DsiWorkspace& ws) { return ws.generic_kernel ? kGenericKernels : kBestKernels; }

void check_shape(int F, int b) {
  if (F < 1) throw UsageError("DSI: a cycle needs at least one frame (F = " + std::to_string(F) + ")");
  if (b < 1) throw UsageError("DSI: a sample needs at least one dimension (b = " + std::to_string(b) + ")");
}

}  // namespace

void validate(const DsiParams& params, int F, int b) {
  check_shape(F, b);
  validate(params, F);
}

int dsi_column_sample(std::ptrdiff_t j, int D, int F, Boundary boundary) {
  return other_index(static_cast<int>(j) - D, 0, F, boundary);
}

const char* precision_name(Precision p) { return name_of(kPrecisionNames, p); }
Precision parse_precision(const std::string& s) { return parse_enum(kPrecisionNames, s, "--precision"); }

const char* boundary_name(Boundary b) { return name_of(kBoundaryNames, b); }
Boundary parse_boundary(const std::string& s) { return parse_enum(kBoundaryNames, s, "--boundary"); }

void validate(const DsiParams& params, int F) {
  if (F < 1) throw UsageError("DSI: F must be at least 1 (F = " + std::to_string(F) + ")");
  if (params.D < 0) throw UsageError("DSI: D must be >= 0 (D = " + std::to_string(params.D) + ")");
  if (params.D >= F)
    throw UsageError("DSI: D must be < F (D = " + std::to_string(params.D) + ", F = " + std::to_string(F) + ")");
  if (!std::isfinite(params.mu) || params.mu < 0.0)
    throw UsageError("DSI: mu must be finite and >= 0 (mu = " + std::to_string(params.mu) + ")");
}

void DsiWorkspace::prepare_other(const double* xm, int F, int b, const DsiParams& params) {
  const int D = params.D;
  F_ = F;
  b_ = b;
  D_ = D;
  boundary_ = params.boundary;
  // Columns j = 0 .. F+2D-1 hold sample j - D; the row kernels may read up to 7 columns past
  // the band (and the AVX-512 one aligns its vectors down), so rows get slack and a length
  // that keeps every row 64-byte aligned.
  ld_ = detail::layout_other<8>(xmt_, xm, F, b, D, params.boundary);
  // A row buffer serves either layout: disparity-indexed needs 2D+3 doubles, column-indexed
  // kPad + ld_ + 8 (vectors reach 7 past column F+2D-1, sentinels one before column 0).
  row_len_ = static_cast<std::ptrdiff_t>(kPad) + ld_ + 8;
  rows_.assign((kRolling + 1) * static_cast<std::size_t>(row_len_), 0.0);  // rolling rows, zero row
  acc_.assign(static_cast<std::size_t>(ld_) + 8, 0.0);
}

double dsi_distance_prepared(const double* xn, const DsiParams& params, DsiWorkspace& ws) {
  // Rows in turn over kRolling buffers when blocks of kTileRows rows are written while row
  // p-1 is read, else over two (the fewest, so the rows stay in L1 beside x_m).
  const RowKernels& kern = kernels_for(ws);
  double* const base = ws.rows_.data();
  const std::ptrdiff_t len = ws.row_len_;
  if (const TiledFn tiled = tiled_rows(kern, ws.b_, ws.D_))
    return forward_tiled(xn, params, ws, kern, tiled, [=](int p) { return base + (p % kRolling) * len; });
  return forward(xn, params, ws, kern, [=](int p) { return base + (p & 1) * len; });
}

double dsi_distance(const double* xn, const double* xm, int F, int b, const DsiParams& params, DsiWorkspace& ws) {
  check_shape(F, b);
  validate(params, F);
  ws.prepare_other(xm, F, b, params);
  return dsi_distance_prepared(xn, params, ws);
}

double dsi_path(const double* xn, const double* xm, int F, int b, const DsiParams& params, std::vector<int>& disparity,
                DsiWorkspace& ws) {
  check_shape(F, b);
  validate(params, F);
  ws.prepare_other(xm, F, b, params);
  const RowKernels& kern = kernels_for(ws);
  const RowLayout lay = layout_of(kern, params.D);
  const std::size_t len = static_cast<std::size_t>(ws.row_len_);
  ws.full_.resize(static_cast<std::size_t>(F) * len);  // every row kept for the backtrack
  double* full = ws.full_.data();
  const auto row = [&](int p) { return full + static_cast<std::size_t>(p) * len; };
  const TiledFn tiled = tiled_rows(kern, b, params.D);
  const double dist = tiled ? forward_tiled(xn, params, ws, kern, tiled, row) : forward(xn, params, ws, kern, row);
  disparity.assign(static_cast<std::size_t>(F), 0);
  int d = 0;  // end constraint d(F-1) = 0
  for (int p = F - 1; p > 0; --p) {
    disparity[static_cast<std::size_t>(p)] = d;
    d += choose_k(lay.center(row(p - 1), p - 1), d, params.mu);
  }
  disparity[0] = d;
  return dist;
}

double dsi_path(const double* xn, const double* xm, int F, int b, const DsiParams& params,
                std::vector<int>& disparity) {
  ThreadDsiWorkspace ws;
  return dsi_path(xn, xm, F, b, params, disparity, ws.get());
}

ThreadDsiWorkspace::~ThreadDsiWorkspace() {
  if (!held_.kept()) return;
  DsiWorkspace& ws = held_.get();
  const std::size_t bytes = sizeof(double) * (ws.xmt_.capacity() + ws.rows_.capacity() + ws.acc_.capacity() +
                                              ws.full_.capacity() + ws.pair_.band.capacity() + ws.pair_.tile.capacity());
  if (bytes > kThreadKeepBytes) ws = DsiWorkspace{};
  ws.generic_kernel = false;
}

// ---------------------------------------------------------------------------------------------
// Reference kernels: the recurrence written out literally.

double dsi_distance_reference(const double* xn, const double* xm, int F, int b, const DsiParams& params) {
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

double dsi_path_reference(const double* xn, const double* xm, int F, int b, const DsiParams& params,
                          std::vector<int>& disparity) {
  check_shape(F, b);
  validate(params, F);
  const int D = params.D;
  const int W = 2 * D + 1;
  const auto at = [W, D](int p, int d) {
    return static_cast<std::size_t>(p) * static_cast<std::size_t>(W) + static_cast<std::size_t>(d + D);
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

void synchronize(const double* xm, const std::vector<int>& disparity, int F, int b, Boundary boundary, double* out) {
  check_shape(F, b);
  if (disparity.size() != static_cast<std::size_t>(F))
    throw UsageError("synchronize: the path has " + std::to_string(disparity.size()) +
                     " entries, expected F = " + std::to_string(F));
  for (int p = 0; p < F; ++p) {
    const int q = other_index(p, disparity[static_cast<std::size_t>(p)], F, boundary);
    if (q < 0)
      throw UsageError("synchronize: p + d(p) = " + std::to_string(p + disparity[static_cast<std::size_t>(p)]) +
                       " is outside [0, F) under the clamp boundary");
    std::copy_n(xm + static_cast<std::ptrdiff_t>(q) * b, b, out + static_cast<std::ptrdiff_t>(p) * b);
  }
}

double dsi_objective(const double* xn, const double* xm, int F, int b, const DsiParams& params,
                     const std::vector<int>& disparity) {
  check_shape(F, b);
  if (disparity.size() != static_cast<std::size_t>(F)) throw UsageError("dsi_objective: the path must have F entries");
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
