// method.md §7: the all-pairs row sums without the matrix, and distances of chosen pairs (see
// allpairs.hpp: all_pairs_row_sums, pair_distances).
#include <tbb/enumerable_thread_specific.h>
#include <tbb/flow_graph.h>

#include <algorithm>
#include <array>
#include <memory>
#include <string>
#include <tuple>

#include "engine/errors.hpp"
#include "engine/graph.hpp"
#include "nodes/allpairs.hpp"
#include "nodes/detail/pair_workspace.hpp"

namespace gaitflow {

namespace {

namespace flow = tbb::flow;
using detail::PairWorkspaces;

/// Base cycles per block, as in allpairs.cpp.
constexpr int kBases = 32;

/// Other cycle m against bases [n0, n1); `seq` is its place in the block order. A pair block
/// (PairBandBlocks) runs the pair kernel for both directions of each {n, m} of the band that
/// starts at row0 (`rows` rows): `in_band` when m is in the band too (then n < m), `flush` on
/// the band's last in-band block.
struct Block {
  std::size_t seq = 0;
  int m = 0, n0 = 0, n1 = 0;
  bool pair = false, in_band = false, flush = false;
  int row0 = 0, rows = 0;
};
/// A block's distances D_{n,m}, n in [n0, n1) (0 for n == m), and for a pair block D_{m,n} in mn.
struct Values {
  Block blk;
  std::array<double, kBases> d{};
  std::array<double, kBases> mn{};
};
/// A finished band of rows.
struct Band {
  int row0 = 0, rows = 0;
  std::vector<double> data;
};
using BandPtr = std::shared_ptr<Band>;

/// The blocks band by band: bands of `band` base rows, in each all m = 0..N-1, in each the
/// band's rows in the fewest near-equal chunks of at most kBases.
class BandBlocks {
 public:
  /// `share`: only the bands this rank is dealt (band k of a static share when k mod count ==
  /// index; of a dynamic one, the bands share.draw() returns, one a draw), each whole.
  BandBlocks(int N, int band, const AllPairsShare& share = {}) : N_(N), band_(band), share_(share) {
    r0_ = next_band_row();
    start_band();
  }
  bool next(Block& b) {
    if (r0_ >= N_) return false;
    const long long count = r1_ - r0_;
    b = Block{seq_++, m_, r0_ + static_cast<int>(count * sub_ / subs_), r0_ + static_cast<int>(count * (sub_ + 1) / subs_)};
    if (++sub_ == subs_) {
      sub_ = 0;
      if (++m_ == N_) {
        m_ = 0;
        r0_ = next_band_row();
        start_band();
      }
    }
    return true;
  }
  /// Blocks of the band that starts at row0.
  std::size_t band_blocks(int row0) const {
    const int rows = std::min(N_, row0 + band_) - row0;
    return static_cast<std::size_t>(N_) * static_cast<std::size_t>(std::max(1, (rows + kBases - 1) / kBases));
  }

 private:
  void start_band() {
    r1_ = std::min(N_, r0_ + band_);
    subs_ = std::max(1, (r1_ - r0_ + kBases - 1) / kBases);
  }
  /// The first row of the next band this rank computes (N_ when there is none).
  int next_band_row() {
    const std::size_t bands = (static_cast<std::size_t>(N_) + static_cast<std::size_t>(band_) - 1) / static_cast<std::size_t>(band_);
    std::size_t k = 0;
    if (share_.draw) {
      k = share_.draw();
    } else {
      while (band_k_ < bands && static_cast<int>(band_k_ % static_cast<std::size_t>(share_.count)) != share_.index)
        ++band_k_;
      k = band_k_++;
    }
    return k < bands ? static_cast<int>(k) * band_ : N_;
  }
  int N_, band_;
  AllPairsShare share_;
  std::size_t band_k_ = 0;  // static share: the next band to consider
  int r0_ = 0, r1_ = 0, m_ = 0, sub_ = 0, subs_ = 1;
  std::size_t seq_ = 0;
};

/// The pair kernel's blocks (no share, no sink): bands of `band` rows [r0, r1) in order; in each,
/// first the in-band pairs (m = r0+1..r1-1 against bases [r0, m)), then m = r1..N-1 against the
/// band's rows, each in the fewest near-equal chunks of at most kBases bases. Every unordered pair
/// is in exactly one block: {n, m}, n < m, in the band of n.
class PairBandBlocks {
 public:
  PairBandBlocks(int N, int band) : N_(N), band_(band) { start_band(0); }
  bool next(Block& b) {
    while (r0_ < N_ && m_ >= N_) start_band(r1_);  // a one-row last band has no pairs
    if (r0_ >= N_) return false;
    const bool in_band = m_ < r1_;
    const int first = r0_, count = (in_band ? m_ : r1_) - first;
    b = Block{seq_++, m_, first + static_cast<int>(static_cast<long long>(count) * sub_ / subs_),
              first + static_cast<int>(static_cast<long long>(count) * (sub_ + 1) / subs_), true, in_band,
              false, r0_, r1_ - r0_};
    if (++sub_ == subs_) {
      b.flush = in_band && m_ == r1_ - 1;
      ++m_;
      start_column();
    }
    return true;
  }

 private:
  void start_band(int r0) {
    r0_ = r0;
    r1_ = std::min(N_, r0_ + band_);
    m_ = r0_ + 1;
    start_column();
  }
  void start_column() {
    sub_ = 0;
    subs_ = std::max(1, ((m_ < r1_ ? m_ : r1_) - r0_ + kBases - 1) / kBases);
  }
  int N_, band_;
  int r0_ = 0, r1_ = 0, m_ = 0, sub_ = 0, subs_ = 1;
  std::size_t seq_ = 0;
};

/// The serial node's state: row sums, progress, and the open band (with a sink).
class Accumulate {
 public:
  using Out = flow::multifunction_node<Values, std::tuple<flow::continue_msg, BandPtr>>;
  Accumulate(int N, int band, bool keep, std::vector<double>& sums, const AllPairsProgress& progress)
      : N_(N), band_(band), keep_(keep), blocks_(N, band), sums_(&sums), progress_(&progress) {}
  void operator()(const Values& v, Out::output_ports_type& ports) {
    if (v.blk.pair) add_pair(v);
    else add(v, ports);
    if (*progress_) (*progress_)(done_, total());
    std::get<0>(ports).try_put(flow::continue_msg{});
  }
  std::size_t total() const { return static_cast<std::size_t>(N_) * static_cast<std::size_t>(N_ - 1); }

 private:
  /// A per-direction block: D_{n,m} to row n (and into the open band, with a sink).
  void add(const Values& v, Out::output_ports_type& ports) {
    const Block& b = v.blk;
    const int row0 = b.n0 - b.n0 % band_;
    if (!open_) {
      open_ = std::make_shared<Band>();
      open_->row0 = row0;
      open_->rows = std::min(N_, row0 + band_) - row0;
      if (keep_) open_->data.assign(static_cast<std::size_t>(open_->rows) * static_cast<std::size_t>(N_), 0.0);
      left_ = blocks_.band_blocks(row0);
    }
    for (int n = b.n0; n < b.n1; ++n) {
      if (n == b.m) continue;
      const double d = v.d[static_cast<std::size_t>(n - b.n0)];
      (*sums_)[static_cast<std::size_t>(n)] += d;  // block order: m = 0..N-1 for every row
      if (keep_) open_->data[static_cast<std::size_t>(n - row0) * static_cast<std::size_t>(N_) + static_cast<std::size_t>(b.m)] = d;
      ++done_;
    }
    if (--left_ == 0) {
      if (keep_) std::get<1>(ports).try_put(std::move(open_));
      open_.reset();
    }
  }
  /// A pair block. Row n of the band gets its columns < row0 from the earlier bands (as D_{n,m}
  /// of their cross blocks, m = n, in column order), then the band's own columns from the
  /// stash (flushed after the last in-band block, before any cross block of the band), then
  /// m = r1..N-1 from the cross blocks in m order; row m >= r1 gets this band's columns in n
  /// order. So every row adds its columns in the order 0..N-1, as the per-direction pass does.
  void add_pair(const Values& v) {
    const Block& b = v.blk;
    const auto rows = static_cast<std::size_t>(b.rows);
    if (b.in_band) {
      stash_.resize(rows * rows);
      const auto j = static_cast<std::size_t>(b.m - b.row0);
      for (int n = b.n0; n < b.n1; ++n) {
        const auto i = static_cast<std::size_t>(n - b.row0), k = static_cast<std::size_t>(n - b.n0);
        stash_[i * rows + j] = v.d[k];
        stash_[j * rows + i] = v.mn[k];
      }
      if (b.flush)
        for (std::size_t i = 0; i < rows; ++i)
          for (std::size_t c = 0; c < rows; ++c)
            if (c != i) (*sums_)[static_cast<std::size_t>(b.row0) + i] += stash_[i * rows + c];
    } else {
      for (int n = b.n0; n < b.n1; ++n) (*sums_)[static_cast<std::size_t>(n)] += v.d[static_cast<std::size_t>(n - b.n0)];
      double& row_m = (*sums_)[static_cast<std::size_t>(b.m)];
      for (int n = b.n0; n < b.n1; ++n) row_m += v.mn[static_cast<std::size_t>(n - b.n0)];
    }
    done_ += 2 * static_cast<std::size_t>(b.n1 - b.n0);
  }

  int N_, band_;
  bool keep_;
  BandBlocks blocks_;  // for the blocks per band only
  std::vector<double>* sums_;
  const AllPairsProgress* progress_;
  BandPtr open_;
  std::vector<double> stash_;  // pair blocks: the open band's in-band distances, rows x rows
  std::size_t left_ = 0, done_ = 0;
};

/// Both directions of {n, m} against the cycle x_m last prepared: the pair kernel of
/// all_pairs_distance() in the precision of `params`.
DsiPairDistances both(PairWorkspaces& ws, const double* xn, const double* xm, const DsiParams& params) {
  return params.precision == Precision::Float ? dsi_distance_float_both_prepared(xn, xm, params, ws.flt)
                                              : dsi_distance_both_prepared(xn, xm, params, ws.dbl);
}

/// Whether all_pairs_row_sums runs the pair kernel: where all_pairs_kernel() picks it (or it is
/// asked for), and only without a sink or a share (UsageError where Pair is asked for with one).
bool row_sums_pair_kernel(int b, const DsiParams& params, bool sink, const AllPairsShare& share, AllPairsKernel kernel) {
  const bool shared = share.count > 1 || static_cast<bool>(share.draw);
  if (kernel == AllPairsKernel::Pair && (sink || shared))
    throw UsageError("all_pairs_row_sums: the pair kernel runs without a sink and without a share only");
  return !sink && !shared && all_pairs_kernel(b, params, kernel) == AllPairsKernel::Pair;
}

}  // namespace

std::vector<double> all_pairs_row_sums(const RowMatrix& X, int F, int b, const DsiParams& params, int threads,
                                       const AllPairsProgress& progress, int band_rows, const DistanceBandSink& sink,
                                       const AllPairsShare& share, AllPairsKernel kernel) {
  detail::check_pair_inputs(X, F, b, params, "all_pairs_row_sums");
  if (threads < 0)
    throw UsageError("all_pairs_row_sums: threads must be >= 0 (threads = " + std::to_string(threads) + ")");
  if (share.count < 1 || share.index < 0 || share.index >= share.count)
    throw UsageError("all_pairs_row_sums: share " + std::to_string(share.index) + " of " + std::to_string(share.count));
  if (sink && (share.count > 1 || share.draw))
    throw UsageError("all_pairs_row_sums: a shared pass keeps no bands (no sink)");
  const int N = static_cast<int>(X.rows());
  std::vector<double> sums(static_cast<std::size_t>(N), 0.0);
  if (N < 2) {
    if (sink && N == 1) {
      const double zero = 0.0;
      sink(0, 1, &zero);
    }
    if (progress) progress(0, 0);
    return sums;
  }
  const int band = band_rows > 0 ? std::min(band_rows, N) : std::min(kBases, N);
  const int workers = effective_threads(threads);
  const bool pair = row_sums_pair_kernel(b, params, static_cast<bool>(sink), share, kernel);
  run_in_arena(threads, [&] {
    tbb::enumerable_thread_specific<PairWorkspaces> workspaces;
    BandBlocks list(N, band, share);
    PairBandBlocks pairs(N, band);
    flow::graph g;  // declared before its nodes: destroyed after them
    flow::input_node<Block> source(g, [&](tbb::flow_control& fc) {
      Block blk;
      if (!(pair ? pairs.next(blk) : list.next(blk))) fc.stop();
      return blk;
    });
    flow::limiter_node<Block> limiter(g, 4 * static_cast<std::size_t>(workers));
    flow::function_node<Block, Values> compute(g, flow::unlimited, [&](const Block& blk) {
      PairWorkspaces& ws = workspaces.local();
      const double* xm = X.row(blk.m).data();
      ws.prepare(xm, F, b, params);
      Values v;
      v.blk = blk;
      for (int n = blk.n0; n < blk.n1; ++n) {
        const auto k = static_cast<std::size_t>(n - blk.n0);
        if (blk.pair) {
          const DsiPairDistances d = both(ws, X.row(n).data(), xm, params);
          v.d[k] = d.nm;
          v.mn[k] = d.mn;
        } else if (n != blk.m) {
          v.d[k] = ws.distance(X.row(n).data(), params);
        }
      }
      return v;
    });
    flow::sequencer_node<Values> order(g, [](const Values& v) { return v.blk.seq; });
    Accumulate::Out accumulate(g, flow::serial, Accumulate(N, band, static_cast<bool>(sink), sums, progress));
    flow::function_node<BandPtr, flow::continue_msg> sink_band(g, flow::unlimited, [&](const BandPtr& p) {
      sink(p->row0, p->rows, p->data.data());
      return flow::continue_msg{};
    });
    flow::make_edge(source, limiter);
    flow::make_edge(limiter, compute);
    flow::make_edge(compute, order);
    flow::make_edge(order, accumulate);
    flow::make_edge(flow::output_port<0>(accumulate), limiter.decrementer());
    flow::make_edge(flow::output_port<1>(accumulate), sink_band);
    source.activate();
    g.wait_for_all();
  });
  return sums;
}

RowMatrix pair_distances(const RowMatrix& X, int F, int b, const DsiParams& params, const std::vector<int>& rows,
                         const std::vector<int>& cols, int threads) {
  detail::check_pair_inputs(X, F, b, params, "pair_distances");
  const int N = static_cast<int>(X.rows());
  for (const auto* list : {&rows, &cols})
    for (int i : *list)
      if (i < 0 || i >= N)
        throw UsageError("pair_distances: cycle " + std::to_string(i) + " of " + std::to_string(N) + " does not exist");
  RowMatrix out = RowMatrix::Zero(static_cast<Eigen::Index>(rows.size()), static_cast<Eigen::Index>(cols.size()));
  if (rows.empty() || cols.empty()) return out;
  const std::size_t chunks = (rows.size() + kBases - 1) / kBases, blocks = chunks * cols.size();
  run_in_arena(threads, [&] {
    tbb::enumerable_thread_specific<PairWorkspaces> workspaces;
    graph_for_each(blocks, 4 * static_cast<std::size_t>(effective_threads(threads)), [&](std::size_t k) {
      const std::size_t j = k / chunks, i0 = (k % chunks) * kBases, i1 = std::min(rows.size(), i0 + kBases);
      PairWorkspaces& ws = workspaces.local();
      const int m = cols[j];
      ws.prepare(X.row(m).data(), F, b, params);
      for (std::size_t i = i0; i < i1; ++i)
        if (rows[i] != m)
          out(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) = ws.distance(X.row(rows[i]).data(), params);
    });
  });
  return out;
}

void pair_distances_rows(const double* A, const std::vector<int>& a_ids, const double* B, const std::vector<int>& b_ids,
                         int F, int b, const DsiParams& params, double* out, std::size_t ld, int threads) {
  validate(params, F);
  if (b < 1) throw UsageError("pair_distances_rows: b must be >= 1 (b = " + std::to_string(b) + ")");
  if (ld < b_ids.size()) throw UsageError("pair_distances_rows: the output's row stride is less than its columns");
  if (a_ids.empty() || b_ids.empty()) return;
  const std::size_t w = static_cast<std::size_t>(F) * static_cast<std::size_t>(b);
  const std::size_t chunks = (a_ids.size() + kBases - 1) / kBases, blocks = chunks * b_ids.size();
  run_in_arena(threads, [&] {
    tbb::enumerable_thread_specific<PairWorkspaces> workspaces;
    graph_for_each(blocks, 4 * static_cast<std::size_t>(effective_threads(threads)), [&](std::size_t k) {
      const std::size_t j = k / chunks, i0 = (k % chunks) * kBases, i1 = std::min(a_ids.size(), i0 + kBases);
      PairWorkspaces& ws = workspaces.local();
      const int m = b_ids[j];
      ws.prepare(B + j * w, F, b, params);
      for (std::size_t i = i0; i < i1; ++i)
        out[i * ld + j] = a_ids[i] == m ? 0.0 : ws.distance(A + i * w, params);
    });
  });
}

}  // namespace gaitflow
