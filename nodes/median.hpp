#pragma once
// method.md §7: the median (pattern) cycle of a set, argmin_n D_n with D_n = sum_{m != n} D_{n,m}:
// exactly, from row sums streamed over all N(N-1) pairs, or by a sampled search that certifies
// its winner with confidence bounds and computes only the survivors' rows in full (issue 19).
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "engine/enum_names.hpp"
#include "engine/messages.hpp"
#include "nodes/allpairs.hpp"
#include "nodes/dsi.hpp"

namespace gaitflow {

enum class MedianMethod { Exact, Sampled };
inline constexpr EnumTable<MedianMethod, 2> kMedianMethodNames{
    {{MedianMethod::Exact, "exact"}, {MedianMethod::Sampled, "sampled"}}};

/// The confidence bound of the sampled search (`--median-bound`, method.md §7).
enum class MedianBound {
  Paired,      ///< on the paired differences d(n,m) - d(c,m) to a reference c (the default)
  Independent  ///< on each candidate's own sample mean (the first version, issue 19)
};
inline constexpr EnumTable<MedianBound, 2> kMedianBoundNames{
    {{MedianBound::Paired, "paired"}, {MedianBound::Independent, "independent"}}};

struct MedianOptions {
  MedianMethod method = MedianMethod::Exact;
  /// Sampled: the probability that every confidence bound holds together (so that the winner
  /// is the exact median), 0 < confidence < 1.
  double confidence = 0.999;
  std::uint64_t seed = 1;  ///< sampled: the columns drawn
  MedianBound bound = MedianBound::Paired;  ///< sampled: which bound eliminates candidates
  void validate() const;   ///< UsageError for a confidence outside (0, 1)
};

/// The independent bound as the store records it (`median_bound`).
inline constexpr const char* kSampledBound =
    "sub-Gaussian with the sample standard deviation, s sqrt(2 ln(2/delta) / t), delta = (1 - confidence) / (N K), "
    "union over candidates and rounds (BanditPAM)";
/// The paired bound as the store records it.
inline constexpr const char* kPairedBound =
    "paired differences to an anchor a: x = d(n,m) - d(a,m) on the same columns (self columns 0), sub-Gaussian with "
    "their sample standard deviation, s sqrt(2 ln(2/delta) / t), delta = (1 - confidence) / (N K), union over "
    "candidates and rounds (Baharav & Tse 2019, BanditPAM)";
/// What `median_bound` records for a bound.
inline const char* median_bound_text(MedianBound b) { return b == MedianBound::Paired ? kPairedBound : kSampledBound; }

/// What a median search found and what it cost.
struct MedianResult {
  std::int64_t median = 0;  ///< index in the set
  double row_sum = 0;       ///< D_median, exact (summed in the order m = 0..N-1)
  std::size_t pairs = 0;    ///< ordered pairs whose distance was computed
  /// Exact: D_n for every n. Sampled: empty.
  std::vector<double> row_sums;
  // Sampled only:
  int rounds = 0;              ///< sampling rounds run
  std::size_t survivors = 0;   ///< candidates whose rows were computed in full
  std::size_t samples = 0;     ///< columns drawn in all rounds (each survivor of a round sees them all)
};

/// argmin of `sums` (ties: lowest index), as select_median() of a matrix.
std::int64_t argmin_row_sum(const std::vector<double>& sums);

/// Exact median from all_pairs_row_sums() (same sums, bitwise, as select_median() of the
/// matrix); `band_rows`, `sink` and `kernel` are passed on (the matrix kept in bands, the
/// kernel: allpairs.hpp).
MedianResult exact_median(const RowMatrix& X, int F, int b, const DsiParams& params, int threads,
                          const AllPairsProgress& progress = {}, int band_rows = 0, const DistanceBandSink& sink = {},
                          AllPairsKernel kernel = AllPairsKernel::Auto);
/// The median of row sums already summed (ties: lowest index): median, row_sum, row_sums, pairs.
MedianResult median_of_row_sums(std::vector<double> row_sums);

/// Sampled median (successive elimination, Bagaria et al., AISTATS 2018). Round r draws
/// B_r = 32 * 2^r columns uniformly with replacement (std::mt19937_64 seeded with `seed`), the same
/// for every surviving candidate, and computes D_{n,m} for every survivor n and drawn column m.
///
/// Paired bound (the default): after round 0, its candidate with the least row mean becomes the
/// anchor a, fixed for the search (its row is computed in every round, dropped or not). Every
/// candidate n sums the differences x = D_{n,m} - D_{a,m} over all the columns drawn, self columns
/// included as D_{n,n} = D_{a,a} = 0, so that N * mean(x) estimates D_n - D_a without bias and the
/// order of the means is that of the row sums. As a far cycle m is far from both n and a, the
/// differences spread far less than the distances. With t terms and s_n their standard deviation,
///   eps_n = s_n sqrt(2 ln(2/delta) / t),  delta = (1 - confidence) / (N K)
/// (union over candidates and rounds, K the most rounds there can be), and n is dropped when
/// mean_n - eps_n > min_k (mean_k + eps_k). Rounds of at most (N - 1) / 2 columns: a round costs
/// at most half of the full rows it can save.
///
/// Independent bound (`MedianBound::Independent`, the first version): each candidate's own mean
/// of D_{n,m} (its own column skipped), eps_n = s_n sqrt(2 ln(2/delta) / t_n), delta = (1 -
/// confidence) / (N K), and n is dropped when mean_n - eps_n > min_k (mean_k + eps_k); rounds of
/// at most (N - 1) / 4 columns (so its results are those of the first version).
///
/// Sampling stops when at most 4 candidates are left or when the next round's B_r would exceed its
/// cap. The survivors' exact row sums (summed in the order
/// m = 0..N-1) then pick the median (ties: lowest index). So the winner is the exact median
/// whenever the true median survived. Deterministic for a seed, whatever the thread count.
/// Memory: 3 doubles per candidate, round 0's N x 32 distances (paired), and slices of at most
/// 4·10^6 distances. `progress` gets pairs done of an estimate that grows.
MedianResult sampled_median(const RowMatrix& X, int F, int b, const DsiParams& params, int threads,
                            const MedianOptions& opt, const AllPairsProgress& progress = {});

class CycleSource;  // nodes/cycle_source.hpp
/// Default rows of X a tile of the out-of-core search reads at once (each side: 2 x 2048 rows of
/// F*b = 1,740 values are 57 MB).
inline constexpr std::size_t kMedianTileRows = 2048;

/// The same search on X in memory or on disk (a FileSource, issue 19): X in memory is read in
/// place (the function above); out of core, each call for distances reads tiles of at most
/// `tile_rows` cycles on each side (the rounds: the survivors against the drawn columns; the
/// full rows: a slice of survivors against all N columns, streamed in order), so memory is the
/// in-memory search's less X, plus two tiles. Pairs, rounds, survivors, winner and row sum are
/// bitwise those of the in-memory search, whatever `tile_rows`.
MedianResult sampled_median(const CycleSource& X, int F, int b, const DsiParams& params, int threads,
                            const MedianOptions& opt, const AllPairsProgress& progress = {},
                            std::size_t tile_rows = kMedianTileRows);

}  // namespace gaitflow
