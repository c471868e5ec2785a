// method.md §6–§7: all ordered-pair DSI distances through the flow graph.
#include <atomic>
#include <cstring>
#include <random>
#include <vector>

#include "random_cycles.hpp"
#include "engine/errors.hpp"
#include "nodes/allpairs.hpp"
#include "tests_common.hpp"

using namespace gaitflow;

namespace {

using test::random_cycles;

/// The plain pairwise loop the graph must reproduce.
RowMatrix pairwise_loop(const RowMatrix& X, int F, int b, const DsiParams& P) {
  const auto N = X.rows();
  RowMatrix out = RowMatrix::Zero(N, N);
  for (Eigen::Index n = 0; n < N; ++n)
    for (Eigen::Index m = 0; m < N; ++m)
      if (n != m) out(n, m) = dsi_distance_reference(X.row(n).data(), X.row(m).data(), F, b, P);
  return out;
}

bool bitwise_equal(const RowMatrix& a, const RowMatrix& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         std::memcmp(a.data(), b.data(), sizeof(double) * static_cast<std::size_t>(a.size())) == 0;
}

}  // namespace

TEST_CASE("all_pairs_distance equals the pairwise loop", "[allpairs]") {
  const auto boundary = GENERATE(Boundary::Cyclic, Boundary::Clamp);
  // N = 9: one block per column; N = 45: two blocks per column (32 bases per block).
  const int N = GENERATE(9, 45);
  const int F = 16, b = 3;
  const DsiParams P{5, 0.1, boundary};
  const RowMatrix X = random_cycles(N, F, b, static_cast<std::uint64_t>(N));
  const RowMatrix expected = pairwise_loop(X, F, b, P);

  const RowMatrix serial = all_pairs_distance_serial(X, F, b, P);
  CHECK(bitwise_equal(serial, expected));
  for (int threads : {0, 1, 2, 3}) {
    INFO("threads " << threads);
    CHECK(bitwise_equal(all_pairs_distance(X, F, b, P, threads), expected));
  }
}

TEST_CASE("all_pairs_distance is bitwise identical for 1 and 2 threads", "[allpairs][threads]") {
  const int N = 24, F = 60, b = 10;
  const DsiParams P{20, 0.01, Boundary::Cyclic};
  const RowMatrix X = random_cycles(N, F, b, 42);
  const RowMatrix one = all_pairs_distance(X, F, b, P, 1);
  const RowMatrix two = all_pairs_distance(X, F, b, P, 2);
  REQUIRE(one.rows() == N);
  REQUIRE(one.cols() == N);
  CHECK(std::memcmp(one.data(), two.data(), sizeof(double) * static_cast<std::size_t>(N * N)) == 0);

  // Diagonal zero, off-diagonal positive, and not symmetric in general.
  bool asymmetric = false;
  for (int n = 0; n < N; ++n) {
    CHECK(one(n, n) == 0.0);
    for (int m = 0; m < N; ++m) {
      if (n != m) CHECK(one(n, m) > 0.0);
      if (one(n, m) != one(m, n)) asymmetric = true;
    }
  }
  CHECK(asymmetric);
}

TEST_CASE("all_pairs_distance reports progress serially", "[allpairs][progress]") {
  const int N = 40, F = 12, b = 2;
  const RowMatrix X = random_cycles(N, F, b, 3);
  std::vector<std::size_t> seen;
  std::atomic<int> inside{0};
  bool overlapped = false;
  std::size_t total_seen = 0;
  all_pairs_distance(X, F, b, DsiParams{3, 0.0, Boundary::Cyclic}, 2, [&](std::size_t done, std::size_t total) {
    if (inside.fetch_add(1) != 0) overlapped = true;
    seen.push_back(done);
    total_seen = total;
    inside.fetch_sub(1);
  });
  CHECK_FALSE(overlapped);
  REQUIRE(!seen.empty());
  CHECK(total_seen == static_cast<std::size_t>(N * (N - 1)));
  CHECK(seen.back() == total_seen);
  CHECK(std::is_sorted(seen.begin(), seen.end()));
}

TEST_CASE("all_pairs_distance edge cases and errors", "[allpairs][errors]") {
  const DsiParams P{2, 0.0, Boundary::Cyclic};
  CHECK(all_pairs_distance(RowMatrix(0, 20), 10, 2, P).size() == 0);
  const RowMatrix one = all_pairs_distance(random_cycles(1, 10, 2, 1), 10, 2, P, 2);
  REQUIRE(one.rows() == 1);
  CHECK(one(0, 0) == 0.0);

  const RowMatrix X = random_cycles(4, 10, 2, 1);
  CHECK_THROWS_AS(all_pairs_distance(X, 10, 3, P), UsageError);                   // cols != F*b
  CHECK_THROWS_AS(all_pairs_distance(X, 10, 2, DsiParams{10, 0.0}), UsageError);  // D >= F
  CHECK_THROWS_AS(all_pairs_distance(X, 10, 2, P, -1), UsageError);
  CHECK_THROWS_AS(all_pairs_distance_serial(X, 10, 2, DsiParams{1, -1.0}), UsageError);
}

TEST_CASE("the pair kernel gives the per-direction kernel's matrix, and shares sum to it", "[allpairs][pair]") {
  const auto boundary = GENERATE(Boundary::Cyclic, Boundary::Clamp);
  // N = 2: one pair; N = 33: columns of 32 and fewer bases; N = 70: columns split in 3, 2, 1 chunks.
  const int N = GENERATE(2, 3, 33, 70);
  const auto precision = GENERATE(Precision::Double, Precision::Float);
  const int F = 24, b = 4;
  DsiParams P{9, 0.05, boundary};
  P.precision = precision;
  INFO("N=" << N << " " << boundary_name(boundary) << " " << precision_name(precision));
  const RowMatrix X = random_cycles(N, F, b, static_cast<std::uint64_t>(N) + 7);
  const RowMatrix pair = all_pairs_distance(X, F, b, P, 2, {}, {}, AllPairsKernel::Pair);
  const RowMatrix per = all_pairs_distance(X, F, b, P, 2, {}, {}, AllPairsKernel::PerDirection);
  CHECK(bitwise_equal(pair, per));
  CHECK(bitwise_equal(pair, all_pairs_distance_serial(X, F, b, P)));
  CHECK(bitwise_equal(all_pairs_distance(X, F, b, P, 1, {}, {}, AllPairsKernel::Pair), pair));
  if (precision == Precision::Double) CHECK(bitwise_equal(pair, pairwise_loop(X, F, b, P)));

  // Static shares (engine/distributed.cpp), for either kernel: disjoint, element-wise sum = the
  // full matrix bit for bit, all_pairs_share_pairs() = the cells each share wrote; with as many
  // shares as blocks every share has exactly one block.
  for (AllPairsKernel kernel : {AllPairsKernel::Pair, AllPairsKernel::PerDirection}) {
    const std::size_t blocks = all_pairs_blocks(N, kernel);
    CHECK(blocks >= 1);
    for (int count : {1, 3, static_cast<int>(blocks)}) {
      INFO("shares " << count << (kernel == AllPairsKernel::Pair ? " pair" : " per-direction"));
      RowMatrix sum = RowMatrix::Zero(N, N);
      std::size_t total = 0;
      for (int index = 0; index < count; ++index) {
        const AllPairsShare share{index, count};
        const RowMatrix part = all_pairs_distance(X, F, b, P, 2, {}, share, kernel);
        std::size_t written = 0;
        for (int n = 0; n < N; ++n)
          for (int m = 0; m < N; ++m)
            if (part(n, m) != 0.0) {
              ++written;
              CHECK(sum(n, m) == 0.0);  // no cell in two shares
            }
        CHECK(written == all_pairs_share_pairs(N, share, kernel));
        if (count == static_cast<int>(blocks)) CHECK(written > 0);
        total += written;
        sum += part;
      }
      CHECK(total == static_cast<std::size_t>(N) * static_cast<std::size_t>(N - 1));
      CHECK(bitwise_equal(sum, pair));
    }
  }
}

TEST_CASE("Auto runs the faster kernel for b and precision, with the same matrix", "[allpairs][pair][auto]") {
  DsiParams P{20, 0.02, Boundary::Cyclic};
#if defined(__AVX512F__)
  const AllPairsKernel wide = AllPairsKernel::Pair;  // the AVX-512 pair kernel is built
#else
  const AllPairsKernel wide = AllPairsKernel::PerDirection;
#endif
  // Both precisions: b >= 4, or D <= 5, or b >= 2 with D <= 30.
  for (const Precision prec : {Precision::Double, Precision::Float}) {
    const auto at = [prec](int D) { return DsiParams{D, 0.02, Boundary::Cyclic, prec}; };
    CHECK(all_pairs_kernel(10, at(20)) == wide);
    CHECK(all_pairs_kernel(4, at(100)) == wide);
    CHECK(all_pairs_kernel(6, at(14)) == wide);
    CHECK(all_pairs_kernel(3, at(100)) == AllPairsKernel::PerDirection);
    CHECK(all_pairs_kernel(3, at(31)) == AllPairsKernel::PerDirection);
    CHECK(all_pairs_kernel(2, at(30)) == wide);
    CHECK(all_pairs_kernel(1, at(30)) == AllPairsKernel::PerDirection);
    CHECK(all_pairs_kernel(1, at(6)) == AllPairsKernel::PerDirection);
    CHECK(all_pairs_kernel(1, at(5)) == wide);
    CHECK(all_pairs_kernel(1, at(0)) == wide);
    CHECK(all_pairs_kernel(10, at(20), AllPairsKernel::PerDirection) == AllPairsKernel::PerDirection);
    CHECK(all_pairs_kernel(1, at(100), AllPairsKernel::Pair) == AllPairsKernel::Pair);
  }
  DsiParams Pf = P;
  Pf.precision = Precision::Float;
  // Counting blocks needs a resolved kernel.
  CHECK_THROWS_AS(all_pairs_blocks(10, AllPairsKernel::Auto), UsageError);
  CHECK_THROWS_AS(all_pairs_share_pairs(10, AllPairsShare{0, 2}, AllPairsKernel::Auto), UsageError);

  // The default (Auto) matrix is both kernels' bit for bit, at a b on either side of the switch,
  // in both precisions.
  for (const DsiParams& Q : {P, Pf})
    for (int b : {1, 10}) {  // D = 20: per-direction at b = 1, pair at b = 10
      INFO("b=" << b << " " << precision_name(Q.precision));
      const int N = 13, F = 50;
      const RowMatrix X = random_cycles(N, F, b, static_cast<std::uint64_t>(b));
      const RowMatrix def = all_pairs_distance(X, F, b, Q, 2);
      CHECK(bitwise_equal(def, all_pairs_distance(X, F, b, Q, 2, {}, {}, AllPairsKernel::Pair)));
      CHECK(bitwise_equal(def, all_pairs_distance(X, F, b, Q, 1, {}, {}, AllPairsKernel::PerDirection)));
      if (Q.precision == Precision::Double) CHECK(bitwise_equal(def, pairwise_loop(X, F, b, Q)));
    }
}
