// method.md §7: the median cycle, exact (streamed row sums) or sampled (see median.hpp).
#include "nodes/median.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <string>

#include "engine/errors.hpp"

namespace gaitflow {

void MedianOptions::validate() const {
  if (!(confidence > 0 && confidence < 1))
    throw UsageError("--confidence must be in (0, 1) (got " + std::to_string(confidence) + ")");
}

std::int64_t argmin_row_sum(const std::vector<double>& sums) {
  std::int64_t best = 0;
  for (std::size_t n = 1; n < sums.size(); ++n)
    if (sums[n] < sums[static_cast<std::size_t>(best)]) best = static_cast<std::int64_t>(n);
  return best;
}

MedianResult exact_median(const RowMatrix& X, int F, int b, const DsiParams& params, int threads,
                          const AllPairsProgress& progress, int band_rows, const DistanceBandSink& sink) {
  MedianResult r;
  r.row_sums = all_pairs_row_sums(X, F, b, params, threads, progress, band_rows, sink);
  const std::size_t N = r.row_sums.size();
  r.pairs = N > 1 ? N * (N - 1) : 0;
  if (N == 0) return r;
  r.median = argmin_row_sum(r.row_sums);
  r.row_sum = r.row_sums[static_cast<std::size_t>(r.median)];
  return r;
}

namespace {

/// Cells of one pair_distances() call at most (32 MB of doubles): rounds and the survivors'
/// rows are split into calls of this size, so memory stays bounded whatever N is.
constexpr std::size_t kMaxCells = std::size_t{1} << 22;
constexpr std::size_t kFirstBatch = 32;
constexpr std::size_t kFewSurvivors = 4;

/// A candidate's running sample (Welford's mean and sum of squared deviations).
struct Sample {
  std::size_t t = 0;
  double mean = 0, m2 = 0;
  void add(double x) {
    ++t;
    const double d = x - mean;
    mean += d / static_cast<double>(t);
    m2 += d * (x - mean);
  }
  /// The sub-Gaussian bound with the sample's own standard deviation, as BanditPAM uses it
  /// (Tiwari et al., NeurIPS 2020): |mean - mu| <= sigma_hat sqrt(2 ln(2/delta) / t).
  double radius(double log_term) const {
    if (t < 2) return INFINITY;
    const double tt = static_cast<double>(t);
    return std::sqrt(m2 / (tt - 1)) * std::sqrt(2 * log_term / tt);
  }
};

}  // namespace

MedianResult sampled_median(const RowMatrix& X, int F, int b, const DsiParams& params, int threads,
                            const MedianOptions& opt, const AllPairsProgress& progress) {
  opt.validate();
  const std::size_t N = static_cast<std::size_t>(X.rows());
  MedianResult r;
  if (N < 2) {
    if (progress) progress(0, 0);
    return r;
  }
  // The rounds that can run: batch 32 * 2^r while it is at most (N - 1) / 4, so that the rounds
  // cost at most half of the candidates' full rows (when nothing is eliminated: 1.5 N(N-1) in all).
  const auto worth = [N](std::size_t batch) { return 4 * batch <= N - 1; };
  int K = 0;
  for (std::size_t batch = kFirstBatch; worth(batch); batch *= 2) ++K;
  K = std::max(K, 1);
  const double delta = (1 - opt.confidence) / (static_cast<double>(N) * K);
  const double log_term = std::log(2 / delta);

  std::vector<int> alive(N);
  std::iota(alive.begin(), alive.end(), 0);
  std::vector<Sample> stats(N);
  std::mt19937_64 rng(opt.seed);
  std::uniform_int_distribution<int> column(0, static_cast<int>(N) - 1);
  std::size_t batch = kFirstBatch;
  auto report = [&](std::size_t next) {
    if (progress) progress(r.pairs, r.pairs + next);
  };
  while (alive.size() > kFewSurvivors && worth(batch)) {
    std::vector<int> cols(batch);
    for (auto& c : cols) c = column(rng);
    report(alive.size() * batch);
    // The round in slices of columns, each one pair_distances() call of at most kMaxCells.
    const std::size_t step = std::max<std::size_t>(1, kMaxCells / alive.size());
    for (std::size_t c0 = 0; c0 < cols.size(); c0 += step) {
      const std::vector<int> slice(cols.begin() + static_cast<std::ptrdiff_t>(c0),
                                   cols.begin() + static_cast<std::ptrdiff_t>(std::min(cols.size(), c0 + step)));
      const RowMatrix d = pair_distances(X, F, b, params, alive, slice, threads);
      for (std::size_t i = 0; i < alive.size(); ++i)
        for (std::size_t j = 0; j < slice.size(); ++j) {
          if (slice[j] == alive[i]) continue;  // a candidate's own column: D_{n,n} is not a term of D_n
          const double v = d(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j));
          stats[static_cast<std::size_t>(alive[i])].add(v);
          ++r.pairs;
        }
      report(0);
    }
    ++r.rounds;
    double best_upper = INFINITY;
    for (int n : alive) {
      const Sample& s = stats[static_cast<std::size_t>(n)];
      best_upper = std::min(best_upper, s.mean + s.radius(log_term));
    }
    std::vector<int> kept;
    for (int n : alive) {
      const Sample& s = stats[static_cast<std::size_t>(n)];
      if (s.mean - s.radius(log_term) <= best_upper) kept.push_back(n);
    }
    alive = std::move(kept);
    batch *= 2;
  }
  for (int n : alive) r.samples = std::max(r.samples, stats[static_cast<std::size_t>(n)].t);
  // The survivors' exact rows, in slices of rows; each row summed in the order m = 0..N-1.
  r.survivors = alive.size();
  std::vector<int> all(N);
  std::iota(all.begin(), all.end(), 0);
  std::vector<double> sums(alive.size(), 0.0);
  const std::size_t rows_step = std::max<std::size_t>(1, kMaxCells / N);
  for (std::size_t i0 = 0; i0 < alive.size(); i0 += rows_step) {
    const std::vector<int> rows(alive.begin() + static_cast<std::ptrdiff_t>(i0),
                                alive.begin() + static_cast<std::ptrdiff_t>(std::min(alive.size(), i0 + rows_step)));
    report(rows.size() * (N - 1));
    const RowMatrix d = pair_distances(X, F, b, params, rows, all, threads);
    for (std::size_t i = 0; i < rows.size(); ++i) {
      double sum = 0;
      for (std::size_t m = 0; m < N; ++m)
        if (static_cast<int>(m) != rows[i]) sum += d(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(m));
      sums[i0 + i] = sum;
    }
    r.pairs += rows.size() * (N - 1);
  }
  report(0);
  const std::int64_t k = argmin_row_sum(sums);  // alive is in index order: ties go to the lowest index
  r.median = alive[static_cast<std::size_t>(k)];
  r.row_sum = sums[static_cast<std::size_t>(k)];
  return r;
}

}  // namespace gaitflow
