// method.md §7: the median cycle, exact (streamed row sums) or sampled (see median.hpp).
#include "nodes/median.hpp"

#include <algorithm>
#include <cmath>
#include <functional>
#include <numeric>
#include <random>
#include <string>

#include "engine/errors.hpp"
#include "nodes/cycle_source.hpp"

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
                          const AllPairsProgress& progress, int band_rows, const DistanceBandSink& sink,
                          AllPairsKernel kernel) {
  return median_of_row_sums(all_pairs_row_sums(X, F, b, params, threads, progress, band_rows, sink, {}, kernel));
}

MedianResult median_of_row_sums(std::vector<double> row_sums) {
  MedianResult r;
  r.row_sums = std::move(row_sums);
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

/// A running sample (Welford's mean and sum of squared deviations).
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
  /// (Tiwari et al., NeurIPS 2020): |mean - mu| <= sigma_hat sqrt(2 log_term / t).
  double radius(double log_term) const {
    if (t < 2) return INFINITY;
    const double tt = static_cast<double>(t);
    return std::sqrt(m2 / (tt - 1)) * std::sqrt(2 * log_term / tt);
  }
};

std::vector<int> sub(const std::vector<int>& v, std::size_t a, std::size_t b) {
  return {v.begin() + static_cast<std::ptrdiff_t>(a), v.begin() + static_cast<std::ptrdiff_t>(std::min(v.size(), b))};
}

/// What the searches read X through, and how much of it a tile holds (out of core).
struct Input {
  const CycleSource& X;
  int F, b;
  const DsiParams& params;
  int threads;
  std::size_t tile;  ///< rows of X read at once (each of the two sides of a tile), out of core
  std::size_t N() const { return X.rows(); }
};

/// out(i, j) = D_{rows[i], cols[j]} (0 where rows[i] == cols[j]): pair_distances() on X in
/// memory; out of core, tiles of at most `tile` rows and `tile` columns, their cycles read into
/// two buffers, the same kernel on each cell (pair_distances_rows), so the same bits.
RowMatrix distances(const Input& in, const std::vector<int>& rows, const std::vector<int>& cols) {
  if (const RowMatrix* X = in.X.matrix()) return pair_distances(*X, in.F, in.b, in.params, rows, cols, in.threads);
  const Eigen::Index w = static_cast<Eigen::Index>(in.X.width());
  if (w != static_cast<Eigen::Index>(in.F) * in.b)
    throw UsageError("sampled_median: X has " + std::to_string(w) + " values a row, expected F*b = " +
                     std::to_string(in.F) + "*" + std::to_string(in.b));
  RowMatrix out = RowMatrix::Zero(static_cast<Eigen::Index>(rows.size()), static_cast<Eigen::Index>(cols.size()));
  const std::size_t T = std::max<std::size_t>(1, in.tile);
  RowMatrix A, B;  // Eigen's aligned rows, as X's in memory
  const auto load = [&](RowMatrix& buf, const std::vector<int>& ids, std::size_t k0, std::size_t k1) {
    buf.resize(static_cast<Eigen::Index>(k1 - k0), w);
    in.X.gather(ids.data() + k0, k1 - k0, buf.data());
    return std::vector<int>(ids.begin() + static_cast<std::ptrdiff_t>(k0), ids.begin() + static_cast<std::ptrdiff_t>(k1));
  };
  const bool cols_once = cols.size() <= T;  // the columns fit one tile: read them once
  std::vector<int> bids;
  if (cols_once && !cols.empty()) bids = load(B, cols, 0, cols.size());
  for (std::size_t i0 = 0; i0 < rows.size(); i0 += T) {
    const std::size_t i1 = std::min(rows.size(), i0 + T);
    const std::vector<int> aids = load(A, rows, i0, i1);
    for (std::size_t j0 = 0; j0 < cols.size(); j0 += T) {
      const std::size_t j1 = std::min(cols.size(), j0 + T);
      if (!cols_once) bids = load(B, cols, j0, j1);
      pair_distances_rows(A.data(), aids, B.data(), bids, in.F, in.b, in.params,
                          out.data() + i0 * cols.size() + j0, cols.size(), in.threads);
    }
  }
  return out;
}

/// The survivors' exact rows, in slices of rows; each row summed in the order m = 0..N-1; the
/// least (ties: lowest index, `alive` is in index order) is the median.
void finish(const Input& in, const std::vector<int>& alive, MedianResult& r,
            const std::function<void(std::size_t)>& report) {
  const std::size_t N = in.N();
  r.survivors = alive.size();
  std::vector<int> all(N);
  std::iota(all.begin(), all.end(), 0);
  std::vector<double> sums(alive.size(), 0.0);
  const std::size_t rows_step = std::max<std::size_t>(1, kMaxCells / N);
  for (std::size_t i0 = 0; i0 < alive.size(); i0 += rows_step) {
    const std::vector<int> rows = sub(alive, i0, i0 + rows_step);
    report(rows.size() * (N - 1));
    const RowMatrix d = distances(in, rows, all);
    for (std::size_t i = 0; i < rows.size(); ++i) {
      double sum = 0;
      for (std::size_t m = 0; m < N; ++m)
        if (static_cast<int>(m) != rows[i]) sum += d(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(m));
      sums[i0 + i] = sum;
    }
    r.pairs += rows.size() * (N - 1);
  }
  report(0);
  const std::int64_t k = argmin_row_sum(sums);
  r.median = alive[static_cast<std::size_t>(k)];
  r.row_sum = sums[static_cast<std::size_t>(k)];
}

/// Cells of d that are pairs (rows[i] != cols[j]).
std::size_t pairs_of(const std::vector<int>& rows, const std::vector<int>& cols) {
  std::size_t self = 0;
  for (int n : rows) self += static_cast<std::size_t>(std::count(cols.begin(), cols.end(), n));
  return rows.size() * cols.size() - self;
}

/// The first version: independent bounds on each candidate's mean (median.hpp).
void independent_rounds(const Input& in, const MedianOptions& opt, std::vector<int>& alive, MedianResult& r,
                        const std::function<void(std::size_t)>& report) {
  const std::size_t N = in.N();
  const auto worth = [N](std::size_t batch) { return 4 * batch <= N - 1; };
  int K = 0;
  for (std::size_t batch = kFirstBatch; worth(batch); batch *= 2) ++K;
  K = std::max(K, 1);
  const double delta = (1 - opt.confidence) / (static_cast<double>(N) * K);
  const double log_term = std::log(2 / delta);
  std::vector<Sample> stats(N);
  std::mt19937_64 rng(opt.seed);
  std::uniform_int_distribution<int> column(0, static_cast<int>(N) - 1);
  for (std::size_t batch = kFirstBatch; alive.size() > kFewSurvivors && worth(batch); batch *= 2) {
    std::vector<int> cols(batch);
    for (auto& c : cols) c = column(rng);
    report(alive.size() * batch);
    const std::size_t step = std::max<std::size_t>(1, kMaxCells / alive.size());
    for (std::size_t c0 = 0; c0 < cols.size(); c0 += step) {
      const std::vector<int> slice = sub(cols, c0, c0 + step);
      const RowMatrix d = distances(in, alive, slice);
      for (std::size_t i = 0; i < alive.size(); ++i)
        for (std::size_t j = 0; j < slice.size(); ++j) {
          if (slice[j] == alive[i]) continue;  // a candidate's own column: D_{n,n} is not a term of D_n
          stats[static_cast<std::size_t>(alive[i])].add(d(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)));
          ++r.pairs;
        }
      report(0);
    }
    ++r.rounds;
    r.samples += batch;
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
  }
}

/// Paired bounds on the differences to an anchor (median.hpp).
void paired_rounds(const Input& in, const MedianOptions& opt, std::vector<int>& alive, MedianResult& r,
                   const std::function<void(std::size_t)>& report) {
  const std::size_t N = in.N();
  const auto worth = [N](std::size_t batch) { return 2 * batch <= N - 1; };
  int K = 0;
  for (std::size_t batch = kFirstBatch; worth(batch); batch *= 2) ++K;
  K = std::max(K, 1);
  const double delta = (1 - opt.confidence) / (static_cast<double>(N) * K);
  const double log_term = std::log(2 / delta);
  std::vector<Sample> diff(N);  // x = D_{n,m} - D_{anchor,m}, every column drawn
  std::mt19937_64 rng(opt.seed);
  std::uniform_int_distribution<int> column(0, static_cast<int>(N) - 1);
  int anchor = -1;
  for (std::size_t batch = kFirstBatch; alive.size() > kFewSurvivors && worth(batch); batch *= 2) {
    std::vector<int> cols(batch);
    for (auto& c : cols) c = column(rng);
    report(alive.size() * batch);
    // The rows of the round: the survivors, and the anchor after it was dropped (last row).
    std::vector<int> rows = alive;
    if (anchor >= 0 && !std::binary_search(alive.begin(), alive.end(), anchor)) rows.push_back(anchor);
    const auto add = [&](const RowMatrix& d, std::size_t ia) {
      for (std::size_t i = 0; i < alive.size(); ++i) {
        Sample& s = diff[static_cast<std::size_t>(alive[i])];
        for (Eigen::Index j = 0; j < d.cols(); ++j)
          s.add(d(static_cast<Eigen::Index>(i), j) - d(static_cast<Eigen::Index>(ia), j));
      }
    };
    if (anchor < 0) {
      // Round 0 whole (N x B_0 distances): its least row mean is the anchor.
      const RowMatrix d = distances(in, rows, cols);
      r.pairs += pairs_of(rows, cols);
      Eigen::Index ia = 0;
      d.rowwise().sum().minCoeff(&ia);  // ties: the first, the lowest index
      anchor = rows[static_cast<std::size_t>(ia)];
      add(d, static_cast<std::size_t>(ia));
      report(0);
    } else {
      const std::size_t ia = static_cast<std::size_t>(std::find(rows.begin(), rows.end(), anchor) - rows.begin());
      const std::size_t step = std::max<std::size_t>(1, kMaxCells / rows.size());
      for (std::size_t c0 = 0; c0 < cols.size(); c0 += step) {
        const std::vector<int> slice = sub(cols, c0, c0 + step);
        const RowMatrix d = distances(in, rows, slice);
        r.pairs += pairs_of(rows, slice);
        add(d, ia);
        report(0);
      }
    }
    ++r.rounds;
    r.samples += batch;
    double best_upper = INFINITY;
    for (int n : alive) {
      const Sample& s = diff[static_cast<std::size_t>(n)];
      best_upper = std::min(best_upper, s.mean + s.radius(log_term));
    }
    std::vector<int> kept;
    for (int n : alive) {
      const Sample& s = diff[static_cast<std::size_t>(n)];
      if (s.mean - s.radius(log_term) <= best_upper) kept.push_back(n);
    }
    alive = std::move(kept);
  }
}

}  // namespace

MedianResult sampled_median(const RowMatrix& X, int F, int b, const DsiParams& params, int threads,
                            const MedianOptions& opt, const AllPairsProgress& progress) {
  return sampled_median(MatrixSource(X), F, b, params, threads, opt, progress);
}

MedianResult sampled_median(const CycleSource& X, int F, int b, const DsiParams& params, int threads,
                            const MedianOptions& opt, const AllPairsProgress& progress, std::size_t tile_rows) {
  opt.validate();
  const std::size_t N = X.rows();
  const Input in{X, F, b, params, threads, tile_rows};
  MedianResult r;
  if (N < 2) {
    if (progress) progress(0, 0);
    return r;
  }
  const std::function<void(std::size_t)> report = [&](std::size_t next) {
    if (progress) progress(r.pairs, r.pairs + next);
  };
  std::vector<int> alive(N);
  std::iota(alive.begin(), alive.end(), 0);
  if (opt.bound == MedianBound::Paired) paired_rounds(in, opt, alive, r, report);
  else independent_rounds(in, opt, alive, r, report);
  finish(in, alive, r, report);
  return r;
}

}  // namespace gaitflow
