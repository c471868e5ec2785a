// method.md §7, issue 19: the streamed median (row sums without the matrix, the matrix kept in
// bands), the sampled median, and `sync --distances/--median` on the real paper set.
#include <atomic>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <random>
#include <thread>
#include <vector>

#include "random_cycles.hpp"
#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "engine/store_spill.hpp"
#include "nodes/allpairs.hpp"
#include "nodes/cycle_source.hpp"
#include "nodes/median.hpp"
#include "pipelines/sync.hpp"
#include "tests_common.hpp"

using namespace gaitflow;
namespace fs = std::filesystem;

namespace {

using test::random_cycles;

bool same_bits(const double* a, const double* b, std::size_t n) { return std::memcmp(a, b, n * sizeof(double)) == 0; }

/// The old code's row sums: select_median's, from the whole matrix.
std::vector<double> matrix_sums(const RowMatrix& M) {
  std::vector<double> s(static_cast<std::size_t>(M.rows()));
  for (Eigen::Index n = 0; n < M.rows(); ++n) s[static_cast<std::size_t>(n)] = matrix_row_sum(M, n);
  return s;
}

/// The set `sync` stored: resampled [N, F*b] and its F, b.
struct StoredSet {
  RowMatrix X;
  int F = 0, b = 0;
  std::string group;
};
StoredSet read_set(const std::string& store) {
  const Store s = Store::open_read(store);
  const auto keys = s.list("/sync");
  REQUIRE(keys.size() == 1);
  StoredSet r;
  r.group = "/sync/" + keys[0];
  r.F = static_cast<int>(s.read_attr_i64(r.group, "F"));
  r.b = static_cast<int>(s.read_attr_i64(r.group, "b"));
  r.X = s.read_rows(r.group + "/resampled", static_cast<Eigen::Index>(r.F) * r.b);
  return r;
}

}  // namespace

TEST_CASE("all_pairs_row_sums: the matrix's row sums bit for bit, any threads and band, and bands rebuild the matrix",
          "[median][allpairs]") {
  const int N = 37, F = 16, b = 3;
  const RowMatrix X = random_cycles(N, F, b, 5);
  for (Precision prec : {Precision::Double, Precision::Float}) {
    const DsiParams P{4, 0.05, Boundary::Cyclic, prec};
    const RowMatrix M = all_pairs_distance(X, F, b, P, 2);
    const std::vector<double> ref = matrix_sums(M);
    for (int threads : {1, 2})
      for (int band : {0, 1, 7, 32, 40}) {
        CAPTURE(threads, band, prec == Precision::Float);
        RowMatrix got = RowMatrix::Constant(N, N, -1.0);
        std::vector<int> seen(N, 0);
        std::mutex mu;
        std::size_t last_done = 0, calls = 0;
        const auto sums = all_pairs_row_sums(
            X, F, b, P, threads, [&](std::size_t done, std::size_t total) {
              CHECK(total == static_cast<std::size_t>(N * (N - 1)));
              CHECK(done >= last_done);
              last_done = done;
              ++calls;
            },
            band, [&](int row0, int rows, const double* data) {
              std::lock_guard lock(mu);
              for (int r = 0; r < rows; ++r) {
                ++seen[static_cast<std::size_t>(row0 + r)];
                std::memcpy(got.row(row0 + r).data(), data + static_cast<std::size_t>(r) * N, N * sizeof(double));
              }
            });
        REQUIRE(sums.size() == ref.size());
        CHECK(same_bits(sums.data(), ref.data(), ref.size()));
        CHECK(same_bits(got.data(), M.data(), static_cast<std::size_t>(M.size())));
        CHECK(std::all_of(seen.begin(), seen.end(), [](int k) { return k == 1; }));
        CHECK(last_done == static_cast<std::size_t>(N * (N - 1)));
        CHECK(calls > 1);
        const MedianResult e = exact_median(X, F, b, P, threads);
        CHECK(e.median == select_median(M));
        CHECK(e.row_sum == matrix_row_sum(M, e.median));
        CHECK(e.pairs == static_cast<std::size_t>(N * (N - 1)));
      }
  }
  // Edge cases: 0 and 1 cycles; bad input as all_pairs_distance.
  const DsiParams P{4, 0.05, Boundary::Cyclic, Precision::Double};
  CHECK(all_pairs_row_sums(RowMatrix(0, F * b), F, b, P).empty());
  CHECK(all_pairs_row_sums(random_cycles(1, F, b, 1), F, b, P) == std::vector<double>{0.0});
  CHECK_THROWS_AS(all_pairs_row_sums(random_cycles(3, F, b, 1), F, b + 1, P), UsageError);
  CHECK_THROWS_AS(all_pairs_row_sums(random_cycles(3, F, b, 1), F, b, P, -1), UsageError);
}

TEST_CASE("all_pairs_row_sums with the pair kernel: the per-direction and the matrix's row sums bit for bit",
          "[median][allpairs]") {
  struct Shape {
    int F, b, D;
  };
  // b = 3, D = 4: Auto runs per-direction; b = 10, D = 20: Auto runs the pair kernel (AVX-512).
  for (const Shape sh : {Shape{16, 3, 4}, Shape{24, 10, 20}})
    for (Precision prec : {Precision::Double, Precision::Float})
      for (Boundary bound : {Boundary::Cyclic, Boundary::Clamp}) {
        const DsiParams P{sh.D, 0.05, bound, prec};
        const int F = sh.F;
        for (int N : {1, 2, 3, 33, 45}) {
          const RowMatrix X = random_cycles(N, F, sh.b, 11 + static_cast<std::uint64_t>(N));
          const RowMatrix M = all_pairs_distance(X, F, sh.b, P, 2, {}, {}, AllPairsKernel::PerDirection);
          const std::vector<double> ref = matrix_sums(M);
          const std::vector<double> per = all_pairs_row_sums(X, F, sh.b, P, 1, {}, 0, {}, {}, AllPairsKernel::PerDirection);
          REQUIRE(per.size() == ref.size());
          CHECK(same_bits(per.data(), ref.data(), ref.size()));
          for (int threads : {1, 2})
            for (int band : {0, 1, 7, 40}) {  // 0: 32 rows
              CAPTURE(sh.b, sh.D, prec == Precision::Float, bound == Boundary::Clamp, N, threads, band);
              std::size_t last_done = 0;
              bool in_order = true;
              for (AllPairsKernel k : {AllPairsKernel::Pair, AllPairsKernel::Auto}) {
                // Auto where it does not resolve to Pair, else at band 0 only (keeps the ASan suite fast)
                if (k == AllPairsKernel::Auto && band != 0 && all_pairs_kernel(sh.b, P) == AllPairsKernel::Pair) continue;
                const auto sums = all_pairs_row_sums(
                    X, F, sh.b, P, threads,
                    [&](std::size_t done, std::size_t total) {
                      in_order = in_order && done >= last_done && total == static_cast<std::size_t>(N * (N - 1));
                      last_done = done;
                    },
                    band, {}, {}, k);
                REQUIRE(sums.size() == ref.size());
                CHECK(same_bits(sums.data(), ref.data(), ref.size()));
                CHECK(in_order);
                CHECK(last_done == static_cast<std::size_t>(N * (N - 1)));
                last_done = 0;
              }
              if (N > 2 && band == 0) {
                const MedianResult e = exact_median(X, F, sh.b, P, threads, {}, 0, {}, AllPairsKernel::Pair);
                CHECK(e.median == select_median(M));
                CHECK(e.row_sum == matrix_row_sum(M, e.median));
              }
            }
        }
      }
  // The pair path needs the whole pass in one process and no kept bands.
  const int F = 16, b = 3;
  const RowMatrix X = random_cycles(5, F, b, 3);
  const DsiParams P{4, 0.05, Boundary::Cyclic, Precision::Double};
  const DistanceBandSink sink = [](int, int, const double*) {};
  CHECK_THROWS_AS(all_pairs_row_sums(X, F, b, P, 1, {}, 0, sink, {}, AllPairsKernel::Pair), UsageError);
  CHECK_THROWS_AS(all_pairs_row_sums(X, F, b, P, 1, {}, 0, {}, AllPairsShare{0, 2}, AllPairsKernel::Pair), UsageError);
}

TEST_CASE("all_pairs_row_sums shared: each rank's bands whole, the ranks' sums add up to the single sums bit for bit",
          "[median][allpairs][mpi]") {
  const int N = 75, F = 16, b = 3;  // 3 bands of 32 rows, the last one short
  const RowMatrix X = random_cycles(N, F, b, 9);
  const DsiParams P{4, 0.05, Boundary::Cyclic, Precision::Double};
  const std::vector<double> ref = all_pairs_row_sums(X, F, b, P, 2);
  for (int K : {2, 3, 4}) {
    CAPTURE(K);
    std::vector<double> total(N, 0.0);
    std::vector<int> owners(N, 0);
    for (int k = 0; k < K; ++k) {
      const std::vector<double> part = all_pairs_row_sums(X, F, b, P, 2, {}, 0, {}, AllPairsShare{k, K});
      REQUIRE(part.size() == ref.size());
      for (int n = 0; n < N; ++n) {
        if (part[n] != 0.0) {
          ++owners[n];
          CHECK(part[n] == ref[n]);  // a whole row, summed in the same order
        }
        total[n] += part[n];
        CHECK((part[n] != 0.0) == ((n / 32) % K == k));  // band n / 32 is rank (n / 32) mod K's
      }
    }
    CHECK(same_bits(total.data(), ref.data(), ref.size()));
    CHECK(std::all_of(owners.begin(), owners.end(), [](int c) { return c == 1; }));
  }
  // Dynamic: bands as a shared counter deals them (run one after the other, the first "rank"
  // draws every band and the second none; test_mpi runs the real counter across processes).
  std::size_t next = 0;
  AllPairsShare a{0, 2}, c{1, 2};
  a.draw = c.draw = [&] { return next++; };
  const auto pa = all_pairs_row_sums(X, F, b, P, 1, {}, 0, {}, a);
  const auto pc = all_pairs_row_sums(X, F, b, P, 1, {}, 0, {}, c);
  CHECK(std::all_of(pc.begin(), pc.end(), [](double v) { return v == 0.0; }));  // the counter, not index/count
  CHECK(next >= 3);                                                              // every band was drawn
  std::vector<double> sum(N);
  for (int n = 0; n < N; ++n) sum[n] = pa[n] + pc[n];
  CHECK(same_bits(sum.data(), ref.data(), ref.size()));
  CHECK(median_of_row_sums(sum).median == exact_median(X, F, b, P, 2).median);
  // A shared pass keeps no bands; a bad share is refused.
  const DistanceBandSink sink = [](int, int, const double*) {};
  CHECK_THROWS_AS(all_pairs_row_sums(X, F, b, P, 1, {}, 0, sink, AllPairsShare{0, 2}), UsageError);
  CHECK_THROWS_AS(all_pairs_row_sums(X, F, b, P, 1, {}, 0, {}, AllPairsShare{2, 2}), UsageError);
}

TEST_CASE("pair_distances gives the matrix's cells, 0 on the diagonal", "[median][allpairs]") {
  const int N = 41, F = 12, b = 2;
  const RowMatrix X = random_cycles(N, F, b, 9);
  const DsiParams P{3, 0.1, Boundary::Clamp, Precision::Double};
  const RowMatrix M = all_pairs_distance(X, F, b, P, 1);
  std::vector<int> rows, cols{0, 5, 5, 40, 17};
  for (int n = 0; n < N; n += 1) rows.push_back((n * 7) % N);  // every row, shuffled, > 32 of them
  for (int threads : {1, 2}) {
    const RowMatrix d = pair_distances(X, F, b, P, rows, cols, threads);
    REQUIRE(d.rows() == static_cast<Eigen::Index>(rows.size()));
    for (std::size_t i = 0; i < rows.size(); ++i)
      for (std::size_t j = 0; j < cols.size(); ++j)
        CHECK(d(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) == M(rows[i], cols[j]));
  }
  CHECK_THROWS_AS(pair_distances(X, F, b, P, {N}, {0}), UsageError);
}

TEST_CASE("MatrixSpill: the store's dataset and file are those of write(matrix), bands in any order",
          "[median][store]") {
  const test::TempDir dir;
  struct Shape {
    std::size_t rows, cols;
  };
  // contiguous (<= 64 KiB); one chunk; 4 bands of 150 rows with a short last one; 2 column chunks.
  // Random values hardly deflate (no filters: the chunks filtered before the first band came are
  // unfiltered again); small integers do (shuffle + deflate).
  for (const bool deflates : {false, true})
  for (const Shape sh : {Shape{5, 5}, Shape{200, 40}, Shape{590, 600}, Shape{3, 140000}}) {
    CAPTURE(sh.rows, sh.cols, deflates);
    RowMatrix M(static_cast<Eigen::Index>(sh.rows), static_cast<Eigen::Index>(sh.cols));
    std::mt19937_64 rng(sh.rows);
    std::uniform_real_distribution<double> u(0, 100);
    for (Eigen::Index i = 0; i < M.size(); ++i)
      M.data()[i] = deflates ? static_cast<double>(i % 7) : i % 3 ? u(rng) : std::round(u(rng));
    MatrixSpill spill(sh.rows, sh.cols, dir.path.string());
    std::vector<std::size_t> starts;
    for (std::size_t r = 0; r < sh.rows; r += spill.band_rows()) starts.push_back(r);
    CHECK(!spill.complete());
    std::atomic<std::size_t> next{0};
    auto add = [&] {  // from two threads, last band first
      for (std::size_t k; (k = next++) < starts.size();) {
        const std::size_t r0 = starts[starts.size() - 1 - k];
        spill.add_band(r0, std::min(spill.band_rows(), sh.rows - r0), M.row(static_cast<Eigen::Index>(r0)).data());
      }
    };
    std::thread t(add);
    add();
    t.join();
    CHECK(spill.complete());
    CHECK_THROWS(spill.add_band(0, spill.band_rows() + 1, M.data()));  // not a band
    if (spill.band_rows() > 1) CHECK_THROWS(spill.add_band(1, 1, M.data()));  // not a band start
    const std::string a = dir / "a.h5", c = dir / "c.h5";
    {
      StoreWriter w(a, "test", StoreWriter::Mode::Create);
      w.write("/m", spill);
      w.commit();
    }
    {
      StoreWriter w(c, "test", StoreWriter::Mode::Create);
      w.write("/m", M);
      w.commit();
    }
    const RowMatrix back = Store::open_read(a).read_matrix("/m");
    CHECK(same_bits(back.data(), M.data(), static_cast<std::size_t>(M.size())));
    CHECK(test::slurp(a) == test::slurp(c));
    if (spill.chunked()) CHECK(spill.deflates() == deflates);
    fs::remove(a);
    fs::remove(c);
  }
  // No spill file is left in the directory (it was unlinked at once; the stores' .lock files stay).
  for (const auto& e : fs::directory_iterator(dir.path))
    CHECK(e.path().filename().string().rfind(".gaitflow-spill", 0) == std::string::npos);
  MatrixSpill incomplete(600, 600, dir.path.string());
  StoreWriter w(dir / "x.h5", "test", StoreWriter::Mode::Create);
  CHECK_THROWS_AS(w.write("/m", incomplete), StoreError);
}

TEST_CASE("sampled_median: the exact median on random sets, deterministic for any threads", "[median][sampled]") {
  const int N = 160, F = 16, b = 3;
  const DsiParams P{4, 0.05, Boundary::Cyclic, Precision::Double};
  for (MedianBound bound : {MedianBound::Paired, MedianBound::Independent})
    for (std::uint64_t set : {1, 2, 3}) {
      const RowMatrix X = random_cycles(N, F, b, 100 + set);
      const MedianResult e = exact_median(X, F, b, P, 2);
      for (std::uint64_t seed = 1; seed <= 5; ++seed) {
        CAPTURE(name_of(kMedianBoundNames, bound), set, seed);
        MedianOptions o;
        o.method = MedianMethod::Sampled;
        o.bound = bound;
        o.seed = seed;
        const MedianResult s1 = sampled_median(X, F, b, P, 1, o), s2 = sampled_median(X, F, b, P, 2, o);
        CHECK(s1.median == e.median);
        CHECK(s1.row_sum == e.row_sum);  // the winner's exact row sum, bit for bit
        CHECK(s1.median == s2.median);
        CHECK(s1.pairs == s2.pairs);
        CHECK(s1.rounds == s2.rounds);
        CHECK(s1.survivors == s2.survivors);
        CHECK(s1.survivors >= 1);
        // Rounds of at most (N-1)/4 columns (independent: 1.5 N(N-1) at most) or (N-1)/2 (paired:
        // 2 N(N-1) at most), and at N = 160 a round of 32 columns runs (paired: 64 more).
        CHECK(s1.rounds == (bound == MedianBound::Paired ? 2 : 1));
        CHECK(s1.samples == (bound == MedianBound::Paired ? 96u : 32u));
        CHECK(s1.pairs <= (bound == MedianBound::Paired ? 2 * e.pairs : e.pairs + e.pairs / 2));
      }
    }
  MedianOptions bad;
  bad.confidence = 1;
  CHECK_THROWS_AS(bad.validate(), UsageError);
  bad.confidence = 0;
  CHECK_THROWS_AS(sampled_median(random_cycles(4, F, b, 1), F, b, P, 1, bad), UsageError);
}

TEST_CASE("sampled_median, paired bound: eliminates more than the independent one, keeps the median, ties to the lowest index",
          "[median][sampled]") {
  // A set whose median is known: cycle c_i = a_i * w + noise, w one fixed random cycle and a_i
  // spread over [0.5, 1.5] (so the cycles are far apart along w and the middle a is the median),
  // with the median's cycle copied to three later indices. The copies' row sums are equal bit for
  // bit (their distance is 0), so the exact median is the first of them and the search must keep
  // all four to return it.
  const int N = 400, F = 16, b = 3;
  const DsiParams P{4, 0.05, Boundary::Cyclic, Precision::Double};
  const RowMatrix w = random_cycles(1, F, b, 77), noise = random_cycles(N, F, b, 78);
  RowMatrix X(N, F * b);
  for (int i = 0; i < N; ++i) {
    const double a = 0.5 + static_cast<double>((i * 151) % N) / N;  // a permutation of i/N
    X.row(i) = a * w.row(0) + 0.05 * noise.row(i);
  }
  const MedianResult e0 = exact_median(X, F, b, P, 2);
  for (int k : {150, 250, 399}) X.row(k) = X.row(e0.median);
  const MedianResult e = exact_median(X, F, b, P, 2);
  const int first = static_cast<int>(std::min<std::int64_t>(e0.median, 150));
  REQUIRE(e.median == first);
  REQUIRE(e.row_sums[150] == e.row_sums[399]);  // the copies tie
  int equal = 0;
  std::size_t pairs[2] = {0, 0}, survivors[2] = {0, 0};
  for (std::uint64_t seed = 1; seed <= 10; ++seed)
    for (MedianBound bound : {MedianBound::Paired, MedianBound::Independent}) {
      MedianOptions o;
      o.method = MedianMethod::Sampled;
      o.bound = bound;
      o.seed = seed;
      const MedianResult r = sampled_median(X, F, b, P, 2, o);
      const int k = bound == MedianBound::Paired ? 0 : 1;
      equal += r.median == e.median && r.row_sum == e.row_sum;
      pairs[k] += r.pairs;
      survivors[k] += r.survivors;
      CHECK(r.survivors >= 4);  // the four copies tie: none can be dropped without all
    }
  CHECK(equal == 20);
  // The paired bound eliminates more candidates than the independent one on the same columns
  // (the differences to the anchor spread less than the distances), and saves pairs.
  WARN("paired: " << pairs[0] / 10 << " pairs, " << survivors[0] / 10.0 << " survivors; independent: " << pairs[1] / 10
                  << " pairs, " << survivors[1] / 10.0 << " survivors; exact " << e.pairs);
  CHECK(survivors[0] * 2 < survivors[1]);
  CHECK(pairs[0] < pairs[1]);
  CHECK(pairs[0] / 10 < e.pairs);
}

TEST_CASE("sampled_median out of core: a FileSource read in tiles gives the in-memory search bit for bit",
          "[median][sampled]") {
  // Cycles spread along one direction (as above), so that several rounds eliminate candidates
  // and a few survive to full rows; tiles of 7 and 50 rows make every read stream (round 0's
  // 32 columns are more than one tile of 7), 4096 holds the whole set in one tile.
  const int N = 200, F = 16, b = 3;
  const DsiParams P{4, 0.05, Boundary::Cyclic, Precision::Double};
  const RowMatrix w = random_cycles(1, F, b, 91), noise = random_cycles(N, F, b, 92);
  RowMatrix X(N, F * b);
  for (int i = 0; i < N; ++i) X.row(i) = (0.5 + static_cast<double>((i * 101) % N) / N) * w.row(0) + 0.05 * noise.row(i);
  const test::TempDir dir;
  FileSource file(static_cast<std::size_t>(F * b), dir.path.string());
  file.append(X.data(), 100);  // in two pieces, as a stream of cycles writes it
  file.append(X.row(100).data(), N - 100);
  REQUIRE(file.rows() == static_cast<std::size_t>(N));
  CHECK(file.bytes() == static_cast<std::size_t>(N) * F * b * sizeof(double));
  {
    const std::vector<int> ids{199, 5, 6, 7, 0, 0, 150};
    RowMatrix g(static_cast<Eigen::Index>(ids.size()), F * b), h(g.rows(), g.cols());
    file.gather(ids.data(), ids.size(), g.data());
    MatrixSource(X).gather(ids.data(), ids.size(), h.data());
    for (std::size_t i = 0; i < ids.size(); ++i) CHECK(same_bits(g.row(static_cast<Eigen::Index>(i)).data(), X.row(ids[i]).data(), F * b));
    CHECK(same_bits(g.data(), h.data(), static_cast<std::size_t>(g.size())));
    const int bad = N;
    CHECK_THROWS_AS(file.gather(&bad, 1, g.data()), UsageError);
  }
  const MedianResult e = exact_median(X, F, b, P, 2);
  int rounds_seen = 0;
  for (MedianBound bound : {MedianBound::Paired, MedianBound::Independent})
    for (std::uint64_t seed : {1, 2}) {
      MedianOptions o;
      o.method = MedianMethod::Sampled;
      o.bound = bound;
      o.seed = seed;
      const MedianResult m = sampled_median(X, F, b, P, 2, o);
      CHECK(m.median == e.median);
      rounds_seen = std::max(rounds_seen, m.rounds);
      // Tiles of 7 rows on 2 threads, of 50 on 1 (of 4096 for the last seed: one tile).
      for (const auto& [tile, threads] : {std::pair<std::size_t, int>{7, 2}, {seed == 2 ? 4096 : 50, 1}}) {
          CAPTURE(name_of(kMedianBoundNames, bound), seed, tile, threads);
          const MedianResult f = sampled_median(file, F, b, P, threads, o, {}, tile);
          CHECK(f.median == m.median);
          CHECK(same_bits(&f.row_sum, &m.row_sum, 1));
          CHECK(f.pairs == m.pairs);
          CHECK(f.rounds == m.rounds);
          CHECK(f.survivors == m.survivors);
          CHECK(f.samples == m.samples);
        }
    }
  CHECK(rounds_seen >= 2);  // the paired search ran rounds after round 0 (columns in slices)
  // A source whose rows are not F*b values is a usage error.
  MedianOptions o;
  o.method = MedianMethod::Sampled;
  CHECK_THROWS_AS(sampled_median(file, F + 1, b, P, 1, o), UsageError);
}

TEST_CASE("sync --distances all|none and --median sampled on the paper set: today's median and paths",
          "[median][sync][real]") {
  GAITFLOW_REQUIRE_DATA();
  const test::TempDir dir;
  const std::string all = dir / "all.h5", none = dir / "none.h5", sampled = dir / "sampled.h5";
  for (const auto& s : {all, none, sampled}) copy_store(test::paper_store(), s);
  const std::string params = " --b 10 --D 30 --mu 0.05 --threads 2";
  REQUIRE(test::run_cli("sync --store " + all + params + " --distances all") == 0);
  REQUIRE(test::run_cli("sync --store " + none + params + " --distances none") == 0);
  REQUIRE(test::run_cli("sync --store " + sampled + params + " --median sampled --seed 3 --confidence 0.99") == 0);
  const StoredSet set = read_set(all);
  const int N = static_cast<int>(set.X.rows());
  // The old code: the whole matrix in memory, select_median.
  const DsiParams P{30, 0.05, Boundary::Cyclic, Precision::Double};
  const RowMatrix M = all_pairs_distance(set.X, set.F, set.b, P, 2);
  const std::int64_t med = select_median(M);
  const std::vector<double> ref = matrix_sums(M);
  const Store sa = Store::open_read(all), sn = Store::open_read(none), ss = Store::open_read(sampled);
  const std::string g = set.group;
  const RowMatrix stored = sa.read_matrix(g + "/distance");
  CHECK(same_bits(stored.data(), M.data(), static_cast<std::size_t>(M.size())));
  const auto sums = sa.read_f64(g + "/row_sums").data;
  REQUIRE(sums.size() == ref.size());
  CHECK(same_bits(sums.data(), ref.data(), ref.size()));
  // --distances none: the streamed row sums (the pair kernel at b = 10, D = 30 where it is built).
  const auto none_sums = sn.read_f64(g + "/row_sums").data;
  REQUIRE(none_sums.size() == ref.size());
  CHECK(same_bits(none_sums.data(), ref.data(), ref.size()));
  CHECK(!sn.exists(g + "/distance"));
  CHECK(!ss.exists(g + "/distance"));
  CHECK(sa.read_attr_string(g, "distances") == "all");
  CHECK(sn.read_attr_string(g, "distances") == "none");
  for (const Store* s : {&sa, &sn, &ss}) {
    CHECK(s->read_scalar_i64(g + "/median") == med);
    CHECK(s->read_attr_double(g, "median_row_sum") == ref[static_cast<std::size_t>(med)]);
    CHECK(s->read_i32(g + "/disparity").data == sa.read_i32(g + "/disparity").data);
    CHECK(s->read_f64(g + "/synchronized").data == sa.read_f64(g + "/synchronized").data);
  }
  CHECK(sa.read_attr_string(g, "median_method") == "exact");
  CHECK(sa.read_attr_i64(g, "median_pairs") == static_cast<std::int64_t>(N) * (N - 1));
  CHECK(ss.read_attr_string(g, "median_method") == "sampled");
  CHECK(ss.read_attr_double(g, "median_confidence") == 0.99);
  CHECK(ss.read_attr_i64(g, "median_seed") == 3);
  CHECK(ss.read_attr_i64(g, "median_pairs") > 0);
  // N = 124: one paired round of 32 columns ((N-1)/2 = 61), then the survivors' rows.
  CHECK(ss.read_attr_i64(g, "median_pairs") <= static_cast<std::int64_t>(N) * (N - 1 + 32));
  CHECK(ss.read_attr_i64(g, "median_rounds") == 1);
  CHECK(ss.read_attr_string(g, "median_bound") == kPairedBound);
  // What a later stage may reuse: identification needs the matrix, an exact request no sampled median.
  const std::string key = g.substr(std::string("/sync/").size());
  SyncMedian streamed;
  streamed.in_memory = false;
  streamed.distances = DistancesMode::Auto;
  CHECK(sync_group_serves(sa, key, SyncMedian{}));
  CHECK(!sync_group_serves(sn, key, SyncMedian{}));
  CHECK(sync_group_serves(sn, key, streamed));
  CHECK(!sync_group_serves(ss, key, streamed));
  streamed.median.method = MedianMethod::Sampled;
  streamed.median.confidence = 0.99;  // as stored
  CHECK(sync_group_serves(ss, key, streamed));
  CHECK(sync_group_serves(sa, key, streamed));
  streamed.median.confidence = 0.9;
  CHECK(sync_group_serves(ss, key, streamed));
  // A sampled median stored at confidence 0.99 does not certify a request for 0.999 (the default).
  streamed.median.confidence = 0.999;
  CHECK(!sync_group_serves(ss, key, streamed));
  CHECK(sync_group_serves(sa, key, streamed));  // an exact one serves any
  // Ten seeds of the sampled search on the paper set, each bound: the exact median every time.
  MedianOptions o;
  o.method = MedianMethod::Sampled;
  for (MedianBound bound : {MedianBound::Paired, MedianBound::Independent})
    for (std::uint64_t seed = 1; seed <= 10; ++seed) {
      o.bound = bound;
      o.seed = seed;
      const MedianResult r = sampled_median(set.X, set.F, set.b, P, 2, o);
      CHECK(r.median == med);
      CHECK(r.row_sum == ref[static_cast<std::size_t>(med)]);
    }
  // A bad combination is a usage error before any work.
  CHECK(test::run_cli("sync --store " + none + params + " --median sampled --distances all --force") == 2);
  CHECK(test::run_cli("sync --store " + none + params + " --median sampled --confidence 1.5 --force") == 2);
}

TEST_CASE("sampled median of an augmented set (N = 300): the exact median on >= 99 of 100 seeds", "[median][sampled][real]") {
  GAITFLOW_REQUIRE_DATA();
  const test::TempDir dir;
  const std::string big = dir / "big.h5";
  REQUIRE(test::run_cli("augment --store " + test::paper_store() + " --cycles 300 --seed 7 --out " + big) == 0);
  // Small F, b and D keep 100 searches cheap (a fraction of a microsecond a pair).
  REQUIRE(test::run_cli("sync --store " + big + " --b 2 --frames 16 --D 4 --distances none --threads 2") == 0);
  const StoredSet set = read_set(big);
  const DsiParams P{4, 0.05, Boundary::Cyclic, Precision::Double};
  const MedianResult e = exact_median(set.X, set.F, set.b, P, 2);
  CHECK(Store::open_read(big).read_scalar_i64(set.group + "/median") == e.median);
  MedianOptions o;
  o.method = MedianMethod::Sampled;
  int equal = 0;
  std::size_t most_survivors = 0, pairs = 0;
  for (std::uint64_t seed = 1; seed <= 100; ++seed) {
    o.seed = seed;
    const MedianResult r = sampled_median(set.X, set.F, set.b, P, 2, o);
    equal += r.median == e.median && r.row_sum == e.row_sum;
    most_survivors = std::max(most_survivors, r.survivors);
    pairs += r.pairs;
  }
  CHECK(equal >= 99);
  // The paired rounds eliminated candidates and saved pairs even at N = 300 (0.90 N(N-1); the
  // independent bound of the first version used 1.02 N(N-1) here).
  CHECK(pairs / 100 < e.pairs);
  CHECK(most_survivors < static_cast<std::size_t>(set.X.rows()));
  WARN("N = 300: " << equal << " of 100 seeds exact; mean pairs " << pairs / 100 << " of " << e.pairs
                   << "; at most " << most_survivors << " survivors");
}
