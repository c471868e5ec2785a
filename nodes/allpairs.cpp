// method.md §6–§7: all ordered-pair DSI distances, as a oneTBB flow graph (see allpairs.hpp).
#include "nodes/allpairs.hpp"

#include <tbb/enumerable_thread_specific.h>
#include <tbb/flow_graph.h>

#include <algorithm>
#include <string>

#include "engine/errors.hpp"
#include "engine/graph.hpp"
#include "nodes/detail/pair_workspace.hpp"
#include "nodes/dsi_float.hpp"

namespace gaitflow {

namespace {

/// Base cycles per block. One block lays out its other cycle once and runs this many kernels
/// (~1 ms at F = 200, D = 100), small enough to balance, large enough to amortise the layout.
constexpr int kBasesPerBlock = 32;

/// A unit of work: other cycle m against base cycles [n0, n1); with the pair kernel the block
/// computes both directions of each pair {n, m} (n > m).
struct Block {
  int m = 0;
  int n0 = 0, n1 = 0;
};

void check_inputs(const RowMatrix& X, int F, int b, const DsiParams& params) {
  detail::check_pair_inputs(X, F, b, params, "all_pairs_distance");
}

using Workspaces = detail::PairWorkspaces;

/// Runs one block: out(n, m) for n in [n0, n1), n != m (the diagonal is left 0), and with the
/// pair kernel out(m, n) too. Returns the number of ordered pairs computed.
std::size_t run_block(const Block& blk, const RowMatrix& X, int F, int b, const DsiParams& params, AllPairsKernel kernel,
                      Workspaces& ws, RowMatrix& out) {
  const bool single = params.precision == Precision::Float;
  const double* xm = X.row(blk.m).data();
  ws.prepare(xm, F, b, params);
  std::size_t pairs = 0;
  for (int n = blk.n0; n < blk.n1; ++n) {
    if (n == blk.m) continue;
    const double* xn = X.row(n).data();
    if (kernel == AllPairsKernel::Pair) {
      const DsiPairDistances d = single ? dsi_distance_float_both_prepared(xn, xm, params, ws.flt)
                                        : dsi_distance_both_prepared(xn, xm, params, ws.dbl);
      out(n, blk.m) = d.nm;
      out(blk.m, n) = d.mn;
      pairs += 2;
    } else {
      out(n, blk.m) = ws.distance(xn, params);
      ++pairs;
    }
  }
  return pairs;
}

/// The blocks in order. PerDirection: column by column (m), bases [0, N) in chunks of
/// kBasesPerBlock. Pair: the upper triangle, column m with bases (m, N) in the fewest chunks of
/// at most kBasesPerBlock, of equal size (+-1), so that no block is a small remainder unless its
/// whole column is small. `next` advances and returns false at the end.
class BlockList {
 public:
  BlockList(int N, AllPairsKernel kernel) : N_(N), pair_(kernel == AllPairsKernel::Pair) {
    if (kernel == AllPairsKernel::Auto)
      throw UsageError("all-pairs blocks: AllPairsKernel::Auto must be resolved first (all_pairs_kernel)");
    start_column();
  }
  bool next(Block& blk) {
    if (m_ >= (pair_ ? N_ - 1 : N_)) return false;
    const int first = pair_ ? m_ + 1 : 0, count = N_ - first;
    const int i = chunk_++;
    // chunk i of `chunks_` near-equal chunks of [first, N)
    const int n0 = first + static_cast<int>(static_cast<long long>(count) * i / chunks_);
    const int n1 = first + static_cast<int>(static_cast<long long>(count) * (i + 1) / chunks_);
    blk = Block{m_, n0, n1};
    if (chunk_ >= chunks_) {
      ++m_;
      start_column();
    }
    return true;
  }

 private:
  void start_column() {
    const int count = N_ - (pair_ ? m_ + 1 : 0);
    chunk_ = 0;
    chunks_ = std::max(1, (count + kBasesPerBlock - 1) / kBasesPerBlock);
  }
  int N_;
  bool pair_;
  int m_ = 0, chunk_ = 0, chunks_ = 1;
};

/// Ordered pairs (n != m) of a block.
std::size_t block_pairs(const Block& blk, AllPairsKernel kernel) {
  const auto n = static_cast<std::size_t>(blk.n1 - blk.n0);
  if (kernel == AllPairsKernel::Pair) return 2 * n;
  return blk.m >= blk.n0 && blk.m < blk.n1 ? n - 1 : n;
}

/// input_node body: emits this share's blocks, then stops.
class BlockSource {
 public:
  BlockSource(int N, const AllPairsShare& share, AllPairsKernel kernel) : list_(N, kernel), share_(share) {}
  Block operator()(tbb::flow_control& fc) {
    Block blk;
    while (list_.next(blk)) {
      const std::size_t i = i_++;
      if (share_.draw) {  // dynamic: the blocks of the chunks this rank draws (increasing)
        if (i >= end_) {
          begin_ = share_.draw() * std::max<std::size_t>(1, share_.chunk);
          end_ = begin_ + std::max<std::size_t>(1, share_.chunk);
        }
        if (i >= begin_) return blk;
        continue;
      }
      if (static_cast<int>(i % static_cast<std::size_t>(share_.count)) == share_.index) return blk;
    }
    fc.stop();
    return {};
  }

 private:
  BlockList list_;
  AllPairsShare share_;
  std::size_t i_ = 0, begin_ = 0, end_ = 0;
};

/// Ordered pairs (n != m) in this share's blocks.
std::size_t share_pairs(int N, const AllPairsShare& share, AllPairsKernel kernel) {
  if (share.draw)  // not known before: the even share (progress only)
    return static_cast<std::size_t>(N) * static_cast<std::size_t>(std::max(N - 1, 0)) /
           static_cast<std::size_t>(std::max(share.count, 1));
  BlockList list(N, kernel);
  Block blk;
  std::size_t i = 0, pairs = 0;
  while (list.next(blk))
    if (static_cast<int>(i++ % static_cast<std::size_t>(share.count)) == share.index)
      pairs += block_pairs(blk, kernel);
  return pairs;
}

/// function_node body: one block with this thread's workspace. Writes distinct cells of `out`.
class ComputeBlock {
 public:
  ComputeBlock(const RowMatrix& X, int F, int b, const DsiParams& params, AllPairsKernel kernel,
               tbb::enumerable_thread_specific<Workspaces>& workspaces, RowMatrix& out)
      : X_(&X), F_(F), b_(b), params_(params), kernel_(kernel), workspaces_(&workspaces), out_(&out) {}
  std::size_t operator()(const Block& blk) const {
    return run_block(blk, *X_, F_, b_, params_, kernel_, workspaces_->local(), *out_);
  }

 private:
  const RowMatrix* X_;
  int F_, b_;
  DsiParams params_;
  AllPairsKernel kernel_;
  tbb::enumerable_thread_specific<Workspaces>* workspaces_;
  RowMatrix* out_;
};

/// Serial node body: accumulates finished pairs, reports progress, releases the limiter.
class ReportProgress {
 public:
  ReportProgress(std::size_t total, const AllPairsProgress& progress, std::size_t& done)
      : total_(total), progress_(&progress), done_(&done) {}
  tbb::flow::continue_msg operator()(std::size_t pairs) const {
    *done_ += pairs;
    if (*progress_) (*progress_)(*done_, total_);
    return {};
  }

 private:
  std::size_t total_;
  const AllPairsProgress* progress_;
  std::size_t* done_;  // touched by this serial node only
};

/// Builds and runs the graph in the calling arena.
void run_graph(const RowMatrix& X, int F, int b, const DsiParams& params, int in_flight,
               const AllPairsProgress& progress, const AllPairsShare& share, AllPairsKernel kernel, RowMatrix& out) {
  const int N = static_cast<int>(X.rows());
  const std::size_t total = share_pairs(N, share, kernel);
  std::size_t done = 0;
  tbb::enumerable_thread_specific<Workspaces> workspaces;

  tbb::flow::graph g;  // declared before its nodes: destroyed after them
  tbb::flow::input_node<Block> source(g, BlockSource(N, share, kernel));
  tbb::flow::limiter_node<Block> limiter(g, static_cast<std::size_t>(in_flight));
  tbb::flow::function_node<Block, std::size_t> compute(g, tbb::flow::unlimited,
                                                       ComputeBlock(X, F, b, params, kernel, workspaces, out));
  tbb::flow::function_node<std::size_t, tbb::flow::continue_msg> report(g, tbb::flow::serial,
                                                                        ReportProgress(total, progress, done));

  tbb::flow::make_edge(source, limiter);
  tbb::flow::make_edge(limiter, compute);
  tbb::flow::make_edge(compute, report);
  tbb::flow::make_edge(report, limiter.decrementer());
  source.activate();
  g.wait_for_all();
}

/// Where the pair kernel is the faster (see all_pairs_kernel in allpairs.hpp), in both
/// precisions: b >= 4, or D <= 5, or b >= 2 with D <= 30.
bool pair_kernel_pays(int b, int D) { return b >= 4 || D <= 5 || (b >= 2 && D <= 30); }

}  // namespace

AllPairsKernel all_pairs_kernel(int b, const DsiParams& params, AllPairsKernel kernel) {
  if (kernel != AllPairsKernel::Auto) return kernel;
#if defined(__AVX512F__)
  const bool pair_built = true;  // the AVX-512 pair kernels; elsewhere they run the two directions apart
#else
  const bool pair_built = false;
#endif
  return pair_built && pair_kernel_pays(b, params.D)
             ? AllPairsKernel::Pair
             : AllPairsKernel::PerDirection;
}

std::size_t all_pairs_blocks(int N, AllPairsKernel kernel) {
  BlockList list(N, kernel);
  Block blk;
  std::size_t n = 0;
  while (list.next(blk)) ++n;
  return n;
}

std::size_t all_pairs_share_pairs(int N, const AllPairsShare& share, AllPairsKernel kernel) {
  return share_pairs(N, share, kernel);
}

RowMatrix all_pairs_distance(const RowMatrix& X, int F, int b, const DsiParams& params, int threads,
                             const AllPairsProgress& progress, const AllPairsShare& share, AllPairsKernel kernel) {
  check_inputs(X, F, b, params);
  if (share.count < 1 || share.index < 0 || share.index >= share.count)
    throw UsageError("all_pairs_distance: share " + std::to_string(share.index) + " of " + std::to_string(share.count) +
                     " does not exist");
  if (threads < 0)
    throw UsageError("all_pairs_distance: threads must be >= 0 (threads = " + std::to_string(threads) + ")");
  const Eigen::Index N = X.rows();
  RowMatrix out = RowMatrix::Zero(N, N);
  if (N < 2) {
    if (progress) progress(0, 0);
    return out;
  }
  // --threads' one meaning (engine/graph.hpp): 0 = every core, more than the cores = the cores.
  // The graph is built inside the arena, so it attaches to (and runs in) it.
  const int workers = effective_threads(threads);
  const AllPairsKernel k = all_pairs_kernel(b, params, kernel);
  run_in_arena(threads, [&] { run_graph(X, F, b, params, 2 * workers, progress, share, k, out); });
  return out;
}

RowMatrix all_pairs_distance_serial(const RowMatrix& X, int F, int b, const DsiParams& params) {
  check_inputs(X, F, b, params);
  const int N = static_cast<int>(X.rows());
  RowMatrix out = RowMatrix::Zero(N, N);
  Workspaces ws;
  for (int m = 0; m < N; ++m) run_block(Block{m, 0, N}, X, F, b, params, AllPairsKernel::PerDirection, ws, out);
  return out;
}

}  // namespace gaitflow
