#pragma once
// method.md §6–§7: the synchronisation distance D_{n,m} of every ordered pair of a set of cycles.
#include <cstddef>
#include <functional>
#include <vector>

#include "engine/messages.hpp"
#include "nodes/dsi.hpp"

namespace gaitflow {

/// Progress of all_pairs_distance: `done` of `total` ordered pairs (n != m) finished. Called
/// from a serial flow-graph node, so never concurrently; the last call has done == total.
using AllPairsProgress = std::function<void(std::size_t done, std::size_t total)>;

/// A static share of the work (distributed runs, engine/distributed.hpp): block i of the list
/// below is computed only when i mod count == index; the other cells stay 0. Every share's
/// cells are written by the same kernel, so the element-wise sum of all shares' matrices is
/// the full matrix bit for bit.
/// With `draw` set the share is dynamic instead: the blocks are dealt in chunks of `chunk`
/// consecutive blocks, chunk c = draw() (a counter the ranks share, dist::WorkCounter), so a
/// rank on a slower core simply takes fewer; `draw` is called from one thread at a time.
struct AllPairsShare {
  AllPairsShare() = default;
  AllPairsShare(int share_index, int share_count) : index(share_index), count(share_count) {}
  int index = 0, count = 1;
  std::function<std::size_t()> draw;
  std::size_t chunk = 8;
};

/// How the all-pairs pass runs the kernel. Both give the same matrix bit for bit.
enum class AllPairsKernel {
  PerDirection,  ///< every ordered pair on its own (dsi_distance_prepared); blocks per column
  Pair,          ///< each unordered pair {n, m} once, both directions from one cost band
                 ///< (dsi_distance_both); blocks over the upper triangle
  Auto,          ///< the faster of the two for b and params: all_pairs_kernel()
};

/// The kernel Auto runs: Pair where the pair kernel is built for the target (AVX-512) and, in
/// both precisions, b >= 4, or D <= 5, or b >= 2 with D <= 30; else PerDirection. Measured
/// with the register DP rows (docs/performance.md "Which kernel where"; F = 200, bench_dsi's
/// serial loops, 1 thread, quiet machine), pair / per-direction, double and float: b = 4-12 at
/// D = 5-30 1.05-1.71x; b = 4 1.03-1.05x at D = 100, b = 5 1.06-1.08x, b = 6 1.15-1.16x,
/// b = 10 1.39-1.57x; b = 1-3 at D <= 5 1.02-1.30x, b = 2-3 at D = 30 1.03-1.15x; slower at
/// b = 1 with D = 30 in float (0.96x) and at b = 1-3 with D = 100 (0.72-0.98x). Kernels other
/// than Auto are returned as they are.
AllPairsKernel all_pairs_kernel(int b, const DsiParams& params, AllPairsKernel kernel = AllPairsKernel::Auto);

/// Number of blocks of an N-cycle set (the unit the shares are made of) for a kernel other than
/// Auto (pass all_pairs_kernel(b, params) for the blocks all_pairs_distance runs by default;
/// UsageError for Auto).
std::size_t all_pairs_blocks(int N, AllPairsKernel kernel = AllPairsKernel::PerDirection);
/// Ordered pairs (n != m) in a share's blocks (N(N-1) for the whole set). As all_pairs_blocks,
/// for a kernel other than Auto (UsageError for Auto, which needs b and params to resolve).
std::size_t all_pairs_share_pairs(int N, const AllPairsShare& share, AllPairsKernel kernel = AllPairsKernel::PerDirection);

/// out(n, m) = D_{n,m} (n = base cycle, m = the cycle synchronised onto it), out(n, n) = 0.
/// X: N x (F*b), row i = cycle i, F samples of b values (row-major, as dsi.hpp expects).
/// Not symmetric in general, so all N(N-1) ordered pairs are computed.
///
/// Runs as a oneTBB flow graph: an input_node emits blocks (one other cycle m, up to 32 base
/// cycles n; with the pair kernel only n > m, both directions of each pair), a
/// limiter_node keeps at most 2 x threads blocks in flight, a function_node (unlimited
/// concurrency, bounded by the limiter) lays x_m out once and runs the DSI kernel against each
/// base with a thread-local workspace, and a serial node reports progress and releases the
/// limiter. Memory: O(threads · b · (F + 2D)) scratch + the N x N result.
/// Each cell is written by exactly one task with the same deterministic kernel, so the result
/// is bitwise identical for every thread count and equal to all_pairs_distance_serial().
///
/// threads: worker threads, as `--threads` everywhere (engine/graph.hpp effective_threads): a
/// task_arena of that size capped at the machine's concurrency; 0 = every core.
/// Throws UsageError for bad params (validate()), X.cols() != F*b, or threads < 0.
/// Both kernels give the same matrix bit for bit (each equals dsi_distance_reference per cell);
/// `kernel` picks one (Auto: all_pairs_kernel(b, params)).
RowMatrix all_pairs_distance(const RowMatrix& X, int F, int b, const DsiParams& params, int threads = 0,
                             const AllPairsProgress& progress = {}, const AllPairsShare& share = {},
                             AllPairsKernel kernel = AllPairsKernel::Auto);

/// A finished band of rows of the distance matrix: rows [row0, row0 + rows), all N columns,
/// row-major (rows x N values, out(n, n) = 0), valid during the call only.
using DistanceBandSink = std::function<void(int row0, int rows, const double* data)>;

/// The row sums D_n = sum_{m != n} D_{n,m} of the matrix all_pairs_distance() computes, without
/// holding it (nodes/allpairs_stream.cpp, issues 19-20), bitwise what select_median() sums from
/// the matrix (the order m = 0..N-1 for every row), for every thread count and either kernel.
/// The blocks go band by band (`band_rows` rows of bases [r0, r1)); a sequencer_node hands
/// their values in block order to a serial node that adds them to the row sums.
/// Which kernel runs (`kernel`; Auto: all_pairs_kernel(b, params), Pair only where no sink and
/// no share is given, else PerDirection; Pair with a sink or a share: UsageError):
/// - Pair (issue 20): each unordered pair once, both directions from one cost band. Band k
///   computes only the pairs {n, m} with n in the band and m > n: first those with m in the band
///   (into a band x band stash, added to the band's rows once all are in), then m = r1..N-1 (one
///   block: one m against up to 32 of the band's rows), D_{n,m} to row n and D_{m,n} to row m.
///   Row n gets its columns < r0 from the earlier bands, then the band's own, then m >= r1, each
///   in column order: the same additions in the same order as the per-direction pass. Half the
///   cost bands of PerDirection.
/// - PerDirection: every ordered pair on its own, each band's rows against all m in order. The
///   path with a `sink` (a band's rows need their columns < r0, which the pair path added in
///   earlier bands) and with a `share` (each rank sums whole rows, so that the element-wise sum
///   of the ranks' vectors is exact; the pair path spreads a row's terms over several bands).
/// With a `sink`, each band, once all its blocks are in, is passed to it as a whole (from a
/// parallel node: different bands may be sunk concurrently, each once).
/// Memory: N sums, one open band (band_rows x N doubles, only with a sink; band_rows^2 with the
/// pair kernel) and the bands being sunk, plus the per-thread DP scratch. band_rows <= 0: 32.
/// Precision and errors as all_pairs_distance().
/// With a `share` (distributed runs) only the bands dealt to this rank are computed, each whole
/// (all its rows' N - 1 distances, in the same order): their rows' sums are bitwise the
/// single-process ones and every other row's sum is 0, so the element-wise sum of all ranks'
/// vectors is the single-process vector bit for bit (no sink then: UsageError). Progress counts
/// this rank's pairs against the whole set's.
std::vector<double> all_pairs_row_sums(const RowMatrix& X, int F, int b, const DsiParams& params, int threads = 0,
                                       const AllPairsProgress& progress = {}, int band_rows = 0,
                                       const DistanceBandSink& sink = {}, const AllPairsShare& share = {},
                                       AllPairsKernel kernel = AllPairsKernel::Auto);

/// out(i, j) = D_{rows[i], cols[j]} (0 where rows[i] == cols[j]), the per-direction kernel of
/// all_pairs_distance() in parallel blocks (one column, up to 32 rows): each cell bitwise equal to
/// the full matrix's. The sampled median's rounds (nodes/median.cpp).
RowMatrix pair_distances(const RowMatrix& X, int F, int b, const DsiParams& params, const std::vector<int>& rows,
                         const std::vector<int>& cols, int threads = 0);

/// out[i * ld + j] = D_{a_ids[i], b_ids[j]} (0 where a_ids[i] == b_ids[j]), with the base cycle
/// a_ids[i] in row i of A and the other cycle b_ids[j] in row j of B (both row-major, F*b values a
/// row): the blocks and kernel of pair_distances(), each cell bitwise equal to it when the rows
/// are the same values. For a set read in pieces (the sampled median out of core, median.cpp).
void pair_distances_rows(const double* A, const std::vector<int>& a_ids, const double* B, const std::vector<int>& b_ids,
                         int F, int b, const DsiParams& params, double* out, std::size_t ld, int threads = 0);

/// The same matrix from a plain serial loop over every ordered pair with the per-direction
/// kernel (tests, and a baseline for the benchmark).
RowMatrix all_pairs_distance_serial(const RowMatrix& X, int F, int b, const DsiParams& params);

}  // namespace gaitflow
