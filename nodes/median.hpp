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

struct MedianOptions {
  MedianMethod method = MedianMethod::Exact;
  /// Sampled: the probability that every confidence bound holds together (so that the winner
  /// is the exact median), 0 < confidence < 1.
  double confidence = 0.999;
  std::uint64_t seed = 1;  ///< sampled: the columns drawn
  void validate() const;   ///< UsageError for a confidence outside (0, 1)
};

/// The bound the sampled search uses, as the store records it (`median_bound`).
inline constexpr const char* kSampledBound =
    "sub-Gaussian with the sample standard deviation, s sqrt(2 ln(2/delta) / t), delta = (1 - confidence) / (N K), "
    "union over candidates and rounds (BanditPAM)";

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
  std::size_t samples = 0;     ///< columns drawn per candidate in all (the last survivors')
};

/// argmin of `sums` (ties: lowest index), as select_median() of a matrix.
std::int64_t argmin_row_sum(const std::vector<double>& sums);

/// Exact median from all_pairs_row_sums() (same sums, bitwise, as select_median() of the
/// matrix); `band_rows` and `sink` are passed on (the matrix kept in bands, allpairs.hpp).
MedianResult exact_median(const RowMatrix& X, int F, int b, const DsiParams& params, int threads,
                          const AllPairsProgress& progress = {}, int band_rows = 0, const DistanceBandSink& sink = {});

/// Sampled median (successive elimination, Bagaria et al., AISTATS 2018). Round r draws
/// B_r = 32 * 2^r columns uniformly with replacement (std::mt19937_64 seeded with `seed`), the same
/// for every surviving candidate (a candidate skips its own index), and adds D_{n,m} of each to
/// the candidate's sample mean and variance. With t_n candidate n's samples and s_n their
/// standard deviation, mean_n - mu_n is bounded by
///   eps_n = s_n sqrt(2 ln(2/delta) / t_n),   delta = (1 - confidence) / (N K)
/// (the sub-Gaussian bound with the sample's own deviation, as BanditPAM, Tiwari et al. NeurIPS
/// 2020, uses it; K the most rounds there can be), union-bounded over candidates and rounds. A
/// candidate is dropped when mean_n - eps_n > min_k (mean_k + eps_k). The search stops sampling
/// when at most 4 candidates are left, or when the next round's B_r would exceed (N - 1) / 4 (so
/// the rounds cost at most half the candidates' full rows: never more than 1.5 N(N-1) pairs in
/// all, and N(N-1) when N <= 128: no round at all); the survivors' exact row sums (summed in the
/// order m = 0..N-1) then pick the median (ties: lowest index). So the winner is the exact
/// median whenever the true median survived. Deterministic for a seed, whatever the thread
/// count. `progress` gets pairs done of an estimate that grows.
MedianResult sampled_median(const RowMatrix& X, int F, int b, const DsiParams& params, int threads,
                            const MedianOptions& opt, const AllPairsProgress& progress = {});

}  // namespace gaitflow
