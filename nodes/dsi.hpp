#pragma once
// method.md §6: DSI (dynamic-programming) synchronisation of two walking cycles.
//
// A cycle is F samples of b values, row-major and contiguous: sample p is x[p*b .. p*b+b).
// For a base cycle x_n and another cycle x_m, with disparity d in [-D, D]:
//   E(p,d)  = ||x_n(p) - x_m(p+d)||²        (p+d modulo F, or +inf outside [0,F) for Clamp)
//   S(0,d)  = E(0,d)
//   S(p,d)  = E(p,d) + min_{k in {-1,0,+1}, |d+k| <= D} [ S(p-1,d+k) + mu*|k| ]
//   D_{n,m} = S(F-1, 0)                       (end constraint d(F-1) = 0)
// The disparity path is recovered by backtracking the argmin k: d(p-1) = d(p) + k(p, d(p)),
// and the synchronised cycle is x_{n,m}(p) = x_m(p + d(p)).
//
// Guarantees
// - Tie-breaking of the argmin is fixed: k = 0 is preferred, then k = -1 (coming from d-1),
//   then k = +1 (from d+1). A candidate replaces the current best only when strictly smaller.
// - The fast kernels (dsi_distance, dsi_path) and the reference kernels (*_reference) compute
//   every cost E(p,d) with the same operations in the same order (direct differences, summed
//   over the b dimensions in order 0..b-1, with a fused multiply-add where the target has one),
//   and every S(p,d) with the same additions. Their distances are therefore bitwise equal and
//   their paths identical (the 1e-12 relative tolerance the tests allow is never needed).
// - All results are deterministic: no dependence on thread count, alignment or call order.
//   Across builds they can differ in the last bits: the cost uses a fused multiply-add only
//   where the target has one (e.g. -march=native on x86-64-v3 and later, every AArch64).
#include <cstddef>
#include <cstdint>
#include <new>
#include <string>
#include <vector>

#include "engine/enum_names.hpp"
#include "engine/memory.hpp"

namespace gaitflow {

/// How p+d is mapped when it leaves [0, F).
enum class Boundary {
  Cyclic,  ///< p+d is taken modulo F (walking cycles are periodic). The default (method.md §6).
  Clamp,   ///< p+d outside [0, F) is forbidden (its cost is +inf).
};

inline constexpr EnumTable<Boundary, 2> kBoundaryNames{{{Boundary::Cyclic, "cyclic"}, {Boundary::Clamp, "clamp"}}};
const char* boundary_name(Boundary b);          ///< "cyclic" / "clamp"
Boundary parse_boundary(const std::string& s);  ///< inverse; throws UsageError

/// Arithmetic of the all-pairs distances (nodes/dsi_float.hpp). Paths are always double.
enum class Precision { Double, Float };
inline constexpr EnumTable<Precision, 2> kPrecisionNames{{{Precision::Double, "double"}, {Precision::Float, "float"}}};
const char* precision_name(Precision p);          ///< "double" / "float"
Precision parse_precision(const std::string& s);  ///< inverse; throws UsageError

struct DsiParams {
  int D = 10;                               ///< disparity range [-D, D]; 0 <= D < F
  double mu = 0.0;                          ///< penalty per unit disparity change; finite, >= 0
  Boundary boundary = Boundary::Cyclic;     ///< see Boundary
  Precision precision = Precision::Double;  ///< all_pairs_distance only
};

/// Throws UsageError for D < 0, D >= F, mu < 0 or non-finite mu (and F < 1).
void validate(const DsiParams& params, int F);
/// Throws UsageError for F < 1 or b < 1 (and validates params).
void validate(const DsiParams& params, int F, int b);

/// The sample a kernel workspace's column j holds (columns 0 .. F+2D-1, column j = sample
/// j - D, modulo F for Cyclic), or -1 where Clamp forbids it. Shared by the double and float
/// workspaces so that both lay out x_m the same way.
int dsi_column_sample(std::ptrdiff_t j, int D, int F, Boundary boundary);

/// Reusable scratch memory of the fast kernels. One per thread; grows to the largest problem
/// seen and is never shrunk. Holds x_m in the kernel's layout and the DP rows.
class DsiWorkspace {
 public:
  DsiWorkspace() = default;

  /// Lays out the other cycle x_m (F x b) for the kernel: dimension-major, F + 2D columns
  /// (plus slack), column j = sample (j - D) mod F (Cyclic) or +inf outside [0, F) (Clamp).
  /// After this call dsi_distance_prepared() may be called for any number of base cycles with
  /// the same F, b, params. Does not validate (dsi_distance/dsi_path do).
  void prepare_other(const double* xm, int F, int b, const DsiParams& params);

  /// Tests and benchmarks only: run the portable (compiler-vectorised) row kernel instead of
  /// the target-specific one (AVX-512 intrinsics where available). Same results either way.
  bool generic_kernel = false;

  // Internal state, public for the kernels in dsi.cpp (not part of the API).
  template <class T>
  struct CacheAligned {  ///< 64-byte aligned storage, so the kernels' vectors are aligned
    using value_type = T;
    CacheAligned() = default;
    template <class U>
    CacheAligned(const CacheAligned<U>&) noexcept {}
    T* allocate(std::size_t n) { return static_cast<T*>(::operator new (n * sizeof(T), std::align_val_t{64})); }
    void deallocate(T* p, std::size_t) noexcept { ::operator delete (p, std::align_val_t{64}); }
    template <class U>
    bool operator==(const CacheAligned<U>&) const noexcept {
      return true;
    }
  };
  using Buffer = std::vector<double, CacheAligned<double>>;

  int F_ = 0, b_ = 0, D_ = -1;
  Boundary boundary_ = Boundary::Cyclic;
  std::ptrdiff_t ld_ = 0;       ///< xmt_ row length (multiple of 8)
  std::ptrdiff_t row_len_ = 0;  ///< one DP row buffer (multiple of 8)
  Buffer xmt_;                  ///< b rows x ld_ columns: x_m dimension-major, padded
  Buffer rows_;                 ///< rolling DP rows (2, or 9 for blocks of 8 rows) + a zero row
  Buffer acc_;                  ///< partial costs of a row for b > 16
  Buffer full_;                 ///< F DP rows, dsi_path only

  /// The pair kernel's cost band laid out for the (m, n) DP (dsi_distance_both; see
  /// nodes/detail/dsi_pair_avx512.hpp), for F and D; T = double here, float in DsiWorkspaceFloat.
  template <class T>
  struct PairBand {
    int F = 0, D = -1;
    int Dr = 0;                       ///< D rounded up to a multiple of the vector lanes
    std::ptrdiff_t stride = 0;        ///< B row length
    std::vector<std::ptrdiff_t> off;  ///< where a tile column goes in B (per absolute column)
    std::vector<std::uint16_t> rows_in_band;  ///< a full block's rows in band, by tile column - p0
    std::vector<T, CacheAligned<T>> band;
    std::vector<T, CacheAligned<T>> tile;  ///< phase 1's W rows of (n, m) costs (row_len_ each)
  };
  PairBand<double> pair_;
};

/// This thread's DsiWorkspace for the span of one holder, for callers that make many short
/// kernel calls from many tasks (a sweep's left-out models and full-cycle scorings): a fresh
/// workspace per call is F rows of F + 2D doubles of new memory, zeroed, and on 2 threads the
/// fresh pages were most of a fullcycle sweep's 15,600 page faults (5,000 on 1 thread). A holder
/// is exclusive: a nested one on the same thread (another task run while this one waits) gets a
/// workspace of its own. Above 32 MiB the workspace is released when its holder ends.
class ThreadDsiWorkspace {
 public:
  ~ThreadDsiWorkspace();
  DsiWorkspace& get() { return held_.get(); }

 private:
  ThreadHeld<DsiWorkspace> held_;
};

/// D_{n,m}: cost only, a few rolling DP rows (O(F + D) scratch), no path. Fast kernel
/// (vectorised across disparities; rows in blocks of 8 when a row's x_m slice overflows L1).
/// xn, xm: F x b row-major. Validates params (UsageError) and b >= 1.
double dsi_distance(const double* xn, const double* xm, int F, int b, const DsiParams& params, DsiWorkspace& ws);

/// D_{n,m} against the cycle last given to ws.prepare_other() (same F, b, params); no
/// validation. The all-pairs driver uses it to lay out each x_m once for many bases.
double dsi_distance_prepared(const double* xn, const DsiParams& params, DsiWorkspace& ws);

/// Both directions of an unordered pair: D_{n,m} (base x_n, x_m synchronised onto it) and D_{m,n}.
struct DsiPairDistances {
  double nm = 0.0, mn = 0.0;
};

/// D_{n,m} and D_{m,n} from one cost band (nodes/dsi_pair.cpp): the cost band of (m, n) is the
/// band of (n, m) read along its diagonals, E_{m,n}((p+d) mod F, -d) = E_{n,m}(p, d) bitwise, so
/// each cost is computed once for both DPs. Bitwise equal to dsi_distance_reference() in each
/// direction (and so to dsi_distance()). Validates like dsi_distance.
DsiPairDistances dsi_distance_both(const double* xn, const double* xm, int F, int b, const DsiParams& params,
                                   DsiWorkspace& ws);

/// The same against the cycle xm last given to ws.prepare_other() (same F, b, params; xm is
/// read only where the target has no AVX-512 or ws.generic_kernel is set: there the two
/// directions run as two dsi_distance_prepared() calls). No validation.
DsiPairDistances dsi_distance_both_prepared(const double* xn, const double* xm, const DsiParams& params,
                                            DsiWorkspace& ws);

/// D_{n,m} and the disparity path (resized to F; disparity[F-1] == 0). Fast kernel: keeps every
/// DP row (F x O(F + D) doubles) and backtracks with the tie-breaking rule above.
double dsi_path(const double* xn, const double* xm, int F, int b, const DsiParams& params, std::vector<int>& disparity);
double dsi_path(const double* xn, const double* xm, int F, int b, const DsiParams& params, std::vector<int>& disparity,
                DsiWorkspace& ws);

/// Straightforward reference implementations of the same recurrence (modulo and branches per
/// cell, argmin stored per cell), for tests and benchmarks. Same results as the fast kernels.
double dsi_distance_reference(const double* xn, const double* xm, int F, int b, const DsiParams& params);
double dsi_path_reference(const double* xn, const double* xm, int F, int b, const DsiParams& params,
                          std::vector<int>& disparity);

/// Synchronised cycle: out(p) = xm(p + disparity[p]) (modulo F for Cyclic; for Clamp an index
/// outside [0, F) throws UsageError, as it can never come from dsi_path). out: F x b, must not
/// alias xm.
void synchronize(const double* xm, const std::vector<int>& disparity, int F, int b, Boundary boundary, double* out);

/// The objective Σ_p E(p, d(p)) + mu Σ_p |d(p+1) - d(p)| of a given path, in the same order as
/// the DP (for tests). Does not check the path's constraints; +inf for a forbidden Clamp cell.
double dsi_objective(const double* xn, const double* xm, int F, int b, const DsiParams& params,
                     const std::vector<int>& disparity);

}  // namespace gaitflow
