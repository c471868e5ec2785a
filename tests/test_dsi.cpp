// method.md §6: DSI kernel — brute-force optimality, shift recovery, fast == reference, validation.
#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <random>
#include <vector>

#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "nodes/dsi.hpp"
#include "paper_cycles.hpp"
#include "tests_common.hpp"

using namespace gaitflow;

namespace {

using Samples = std::vector<double>;  // F x b row-major

Samples random_cycle(int F, int b, std::mt19937_64& rng, double scale = 1.0) {
  std::normal_distribution<double> nd(0.0, scale);
  Samples x(static_cast<std::size_t>(F) * static_cast<std::size_t>(b));
  for (double& v : x) v = nd(rng);
  return x;
}

/// Small integers: exact arithmetic and many equal costs, so tie-breaking is exercised.
Samples integer_cycle(int F, int b, std::mt19937_64& rng) {
  std::uniform_int_distribution<int> ud(0, 2);
  Samples x(static_cast<std::size_t>(F) * static_cast<std::size_t>(b));
  for (double& v : x) v = ud(rng);
  return x;
}

/// A smooth periodic cycle: a few random harmonics per dimension.
Samples smooth_cycle(int F, int b, std::mt19937_64& rng) {
  std::normal_distribution<double> nd;
  Samples x(static_cast<std::size_t>(F) * static_cast<std::size_t>(b), 0.0);
  for (int k = 0; k < b; ++k)
    for (int h = 1; h <= 3; ++h) {
      const double a = nd(rng) / h, ph = nd(rng);
      for (int p = 0; p < F; ++p) x[static_cast<std::size_t>(p * b + k)] += a * std::sin(2.0 * M_PI * h * p / F + ph);
    }
  return x;
}

int wrap(int q, int F) { return ((q % F) + F) % F; }

/// Independent objective: Σ_p ||xn(p) - xm(p+Δ(p))||² + mu Σ |Δ(p+1) - Δ(p)|, plain loops.
double objective_plain(const Samples& xn, const Samples& xm, int F, int b, const DsiParams& P,
                       const std::vector<int>& path) {
  double cost = 0.0, changes = 0.0;
  for (int p = 0; p < F; ++p) {
    const int q = p + path[static_cast<std::size_t>(p)];
    if (P.boundary == Boundary::Clamp && (q < 0 || q >= F)) return std::numeric_limits<double>::infinity();
    const int qq = wrap(q, F);
    for (int k = 0; k < b; ++k) {
      const double t = xn[static_cast<std::size_t>(p * b + k)] - xm[static_cast<std::size_t>(qq * b + k)];
      cost += t * t;
    }
    if (p > 0) changes += std::abs(path[static_cast<std::size_t>(p)] - path[static_cast<std::size_t>(p - 1)]);
  }
  return cost + P.mu * changes;
}

/// Every admissible path: |Δ| <= D, |Δ(p+1) - Δ(p)| <= 1, Δ(F-1) = 0, Clamp: p+Δ in [0, F).
std::vector<std::vector<int>> all_paths(int F, int D, Boundary boundary) {
  std::vector<std::vector<int>> out;
  std::vector<int> path(static_cast<std::size_t>(F), 0);
  std::function<void(int)> rec = [&](int p) {  // path[p+1..F-1] fixed; choose path[p]
    if (p < 0) {
      out.push_back(path);
      return;
    }
    const int next = path[static_cast<std::size_t>(p + 1)];
    for (int d = next - 1; d <= next + 1; ++d) {
      if (d < -D || d > D) continue;
      if (boundary == Boundary::Clamp && (p + d < 0 || p + d >= F)) continue;
      path[static_cast<std::size_t>(p)] = d;
      rec(p - 1);
    }
  };
  path[static_cast<std::size_t>(F - 1)] = 0;
  rec(F - 2);
  return out;
}

void check_path_constraints(const std::vector<int>& path, int F, const DsiParams& P) {
  REQUIRE(path.size() == static_cast<std::size_t>(F));
  CHECK(path.back() == 0);
  for (int p = 0; p < F; ++p) {
    const int d = path[static_cast<std::size_t>(p)];
    CHECK(std::abs(d) <= P.D);
    if (P.boundary == Boundary::Clamp) CHECK((p + d >= 0 && p + d < F));
    if (p > 0) CHECK(std::abs(d - path[static_cast<std::size_t>(p - 1)]) <= 1);
  }
}

/// Runs all four kernels (fast with both row variants, reference) and checks they agree.
/// Returns the reference distance and path.
double check_fast_equals_reference(const Samples& xn, const Samples& xm, int F, int b, const DsiParams& P,
                                   std::vector<int>* path_out = nullptr) {
  std::vector<int> ref_path;
  const double ref_path_dist = dsi_path_reference(xn.data(), xm.data(), F, b, P, ref_path);
  const double ref_dist = dsi_distance_reference(xn.data(), xm.data(), F, b, P);
  REQUIRE(ref_dist == ref_path_dist);
  for (bool generic : {false, true}) {
    INFO("generic row kernel: " << generic);
    DsiWorkspace ws;
    ws.generic_kernel = generic;
    const double fast = dsi_distance(xn.data(), xm.data(), F, b, P, ws);
    // The documented guarantee is bitwise equality; the 1e-12 bound is the requirement.
    CHECK(fast == ref_dist);
    CHECK_THAT(fast, Catch::Matchers::WithinRel(ref_dist, 1e-12));
    std::vector<int> path(3, 99);  // garbage: must be overwritten
    const double fast_path_dist = dsi_path(xn.data(), xm.data(), F, b, P, path, ws);
    CHECK(fast_path_dist == ref_dist);
    CHECK(path == ref_path);
  }
  if (path_out) *path_out = ref_path;
  return ref_dist;
}

}  // namespace

TEST_CASE("validate rejects bad parameters", "[dsi][validate]") {
  CHECK_NOTHROW(validate(DsiParams{0, 0.0, Boundary::Cyclic}, 1));
  CHECK_NOTHROW(validate(DsiParams{9, 1.5, Boundary::Clamp}, 10));
  CHECK_THROWS_AS(validate(DsiParams{-1, 0.0, Boundary::Cyclic}, 10), UsageError);
  CHECK_THROWS_AS(validate(DsiParams{10, 0.0, Boundary::Cyclic}, 10), UsageError);
  CHECK_THROWS_AS(validate(DsiParams{11, 0.0, Boundary::Cyclic}, 10), UsageError);
  CHECK_THROWS_AS(validate(DsiParams{2, -0.1, Boundary::Cyclic}, 10), UsageError);
  CHECK_THROWS_AS(validate(DsiParams{2, std::nan(""), Boundary::Cyclic}, 10), UsageError);
  CHECK_THROWS_AS(validate(DsiParams{2, std::numeric_limits<double>::infinity(), Boundary::Cyclic}, 10), UsageError);
  CHECK_THROWS_AS(validate(DsiParams{0, 0.0, Boundary::Cyclic}, 0), UsageError);

  // Every entry point validates.
  std::mt19937_64 rng(1);
  const Samples x = random_cycle(10, 2, rng);
  const DsiParams bad{10, 0.0, Boundary::Cyclic};
  DsiWorkspace ws;
  std::vector<int> path;
  CHECK_THROWS_AS(dsi_distance(x.data(), x.data(), 10, 2, bad, ws), UsageError);
  CHECK_THROWS_AS(dsi_path(x.data(), x.data(), 10, 2, bad, path), UsageError);
  CHECK_THROWS_AS(dsi_distance_reference(x.data(), x.data(), 10, 2, bad), UsageError);
  CHECK_THROWS_AS(dsi_path_reference(x.data(), x.data(), 10, 2, bad, path), UsageError);
  CHECK_THROWS_AS(dsi_distance(x.data(), x.data(), 10, 0, DsiParams{1, 0.0}, ws), UsageError);

  CHECK(parse_boundary("cyclic") == Boundary::Cyclic);
  CHECK(parse_boundary("clamp") == Boundary::Clamp);
  CHECK(std::string(boundary_name(Boundary::Clamp)) == "clamp");
  CHECK_THROWS_AS(parse_boundary("wrap"), UsageError);
}

TEST_CASE("DP minimum equals brute force over every admissible path", "[dsi][bruteforce]") {
  const auto boundary = GENERATE(Boundary::Cyclic, Boundary::Clamp);
  const int F = GENERATE(5, 6, 7);
  const int D = GENERATE(1, 2);
  const double mu = GENERATE(0.0, 0.3, 2.0);
  const bool integer_data = GENERATE(false, true);
  const int b = 2;
  const DsiParams P{D, mu, boundary};
  INFO("F=" << F << " D=" << D << " mu=" << mu << " " << boundary_name(boundary)
            << (integer_data ? " integer data" : " gaussian data"));
  std::mt19937_64 rng(static_cast<std::uint64_t>(1000 * F + 100 * D + 10 * mu + integer_data));
  for (int trial = 0; trial < 3; ++trial) {
    const Samples xn = integer_data ? integer_cycle(F, b, rng) : random_cycle(F, b, rng);
    const Samples xm = integer_data ? integer_cycle(F, b, rng) : random_cycle(F, b, rng);
    const auto paths = all_paths(F, D, boundary);
    REQUIRE(!paths.empty());
    double best = std::numeric_limits<double>::infinity();        // DP summation order
    double best_plain = std::numeric_limits<double>::infinity();  // independent formula
    for (const auto& path : paths) {
      best = std::min(best, dsi_objective(xn.data(), xm.data(), F, b, P, path));
      best_plain = std::min(best_plain, objective_plain(xn, xm, F, b, P, path));
    }
    std::vector<int> path;
    const double dist = check_fast_equals_reference(xn, xm, F, b, P, &path);
    CHECK(dist == best);  // rounding is monotonic, so the DP finds the exact minimum
    CHECK_THAT(dist, Catch::Matchers::WithinRel(best_plain, 1e-12));
    check_path_constraints(path, F, P);
    CHECK(std::find(paths.begin(), paths.end(), path) != paths.end());
    // The path achieves the distance, recomputed from scratch.
    CHECK(dsi_objective(xn.data(), xm.data(), F, b, P, path) == dist);
    CHECK_THAT(objective_plain(xn, xm, F, b, P, path), Catch::Matchers::WithinRel(dist, 1e-12));
  }
}

TEST_CASE("A cyclically shifted copy is recovered with the right sign", "[dsi][shift]") {
  // x_m(q) = x_n(q - s): then x_m(p + Δ) = x_n(p) for Δ = +s (method.md §6: x_{n,m}(p) = x_m(p+Δ(p))).
  const int F = 120, b = 4, D = 12;
  const int s = GENERATE(3, -5, 12, -12);
  INFO("shift " << s);
  std::mt19937_64 rng(7);
  const Samples xn = smooth_cycle(F, b, rng);
  Samples xm(xn.size());
  for (int q = 0; q < F; ++q)
    std::copy_n(&xn[static_cast<std::size_t>(wrap(q - s, F) * b)], b, &xm[static_cast<std::size_t>(q * b)]);
  const DsiParams P{D, 1e-3, Boundary::Cyclic};

  std::vector<int> path;
  const double dist = check_fast_equals_reference(xn, xm, F, b, P, &path);
  check_path_constraints(path, F, P);

  // The end constraint Δ(F-1) = 0 forces a ramp back to 0 at the end; before it, Δ = s.
  const int ramp = std::abs(s);
  for (int p = 0; p < F - 1 - 2 * ramp; ++p) CHECK(path[static_cast<std::size_t>(p)] == s);

  // The fastest ramp (Δ = s, then one step per frame to 0) bounds the optimum from above.
  std::vector<int> guess(static_cast<std::size_t>(F), s);
  for (int j = 0; j < ramp; ++j) guess[static_cast<std::size_t>(F - 1 - j)] = s > 0 ? j : -j;
  const double guess_cost = dsi_objective(xn.data(), xm.data(), F, b, P, guess);
  CHECK(dist <= guess_cost);
  const std::vector<int> zero(static_cast<std::size_t>(F), 0);
  const double zero_cost = dsi_objective(xn.data(), xm.data(), F, b, P, zero);
  CHECK(dist < 0.05 * zero_cost);

  // Before the ramp, the synchronised cycle is x_n exactly.
  Samples sync(xn.size(), -1.0);
  synchronize(xm.data(), path, F, b, Boundary::Cyclic, sync.data());
  for (int p = 0; p < F - 1 - 2 * ramp; ++p)
    for (int k = 0; k < b; ++k)
      CHECK(sync[static_cast<std::size_t>(p * b + k)] == xn[static_cast<std::size_t>(p * b + k)]);
}

TEST_CASE("D_{n,n} = 0 with the zero path", "[dsi][self]") {
  const auto boundary = GENERATE(Boundary::Cyclic, Boundary::Clamp);
  const int D = GENERATE(0, 5, 39);
  std::mt19937_64 rng(3);
  const int F = 40, b = 10;
  const Samples x = smooth_cycle(F, b, rng);
  const DsiParams P{D, 0.5, boundary};
  std::vector<int> path;
  CHECK(check_fast_equals_reference(x, x, F, b, P, &path) == 0.0);
  CHECK(path == std::vector<int>(static_cast<std::size_t>(F), 0));
}

TEST_CASE("Fast kernels equal the reference on random inputs", "[dsi][fast]") {
  struct Case {
    int F, b, D;
  };
  // D = 0, D = F - 1, b = 1, b = 36 (three cost chunks), b = 17 (chunk + 1), odd widths so
  // that every vector-tail length occurs, and the bench size F = 200, b = 10, D = 100. The last
  // three read more x_m per row than L1 holds (b (2D+1) 8 bytes > 40 kB), so the AVX-512 kernel
  // runs them in blocks of 8 rows: run-time b and compiled-in b, F not a multiple of 8, D = F-1.
  const auto c = GENERATE(Case{1, 3, 0}, Case{8, 1, 0}, Case{16, 1, 15}, Case{30, 36, 29}, Case{50, 10, 25},
                          Case{37, 17, 10}, Case{40, 33, 12}, Case{23, 16, 7}, Case{64, 2, 63}, Case{200, 10, 100},
                          Case{90, 36, 20}, Case{203, 36, 100}, Case{301, 10, 300}, Case{61, 100, 30});
  const auto boundary = GENERATE(Boundary::Cyclic, Boundary::Clamp);
  const double mu = GENERATE(0.0, 0.05, 3.0);
  INFO("F=" << c.F << " b=" << c.b << " D=" << c.D << " mu=" << mu << " " << boundary_name(boundary));
  std::mt19937_64 rng(static_cast<std::uint64_t>(c.F * 7919 + c.b * 31 + c.D));
  const DsiParams P{c.D, mu, boundary};
  for (int trial = 0; trial < 2; ++trial) {
    const Samples xn = trial == 0 ? random_cycle(c.F, c.b, rng) : integer_cycle(c.F, c.b, rng);
    const Samples xm = trial == 0 ? random_cycle(c.F, c.b, rng) : integer_cycle(c.F, c.b, rng);
    std::vector<int> path;
    const double dist = check_fast_equals_reference(xn, xm, c.F, c.b, P, &path);
    CHECK(std::isfinite(dist));
    check_path_constraints(path, c.F, P);
    CHECK(dsi_objective(xn.data(), xm.data(), c.F, c.b, P, path) == dist);
  }
}

TEST_CASE("Every disparity width gives the reference result", "[dsi][fast]") {
  // W = 2D + 1 from 1 to 81 covers every tail of the 32-wide AVX-512 blocks.
  std::mt19937_64 rng(11);
  const int F = 41, b = 5;
  const Samples xn = random_cycle(F, b, rng), xm = random_cycle(F, b, rng);
  for (int D = 0; D < F; ++D)
    for (Boundary boundary : {Boundary::Cyclic, Boundary::Clamp}) {
      INFO("D=" << D << " " << boundary_name(boundary));
      check_fast_equals_reference(xn, xm, F, b, DsiParams{D, 0.2, boundary});
    }
}

TEST_CASE("A workspace is reusable across problem sizes", "[dsi][workspace]") {
  std::mt19937_64 rng(5);
  DsiWorkspace ws;
  for (auto [F, b, D] : {std::tuple{100, 20, 60}, std::tuple{10, 3, 2}, std::tuple{60, 7, 59}, std::tuple{5, 1, 0}}) {
    const Samples xn = random_cycle(F, b, rng), xm = random_cycle(F, b, rng);
    const DsiParams P{D, 0.1, Boundary::Cyclic};
    CHECK(dsi_distance(xn.data(), xm.data(), F, b, P, ws) == dsi_distance_reference(xn.data(), xm.data(), F, b, P));
    // prepare_other once, many bases.
    ws.prepare_other(xm.data(), F, b, P);
    for (int t = 0; t < 3; ++t) {
      const Samples base = random_cycle(F, b, rng);
      CHECK(dsi_distance_prepared(base.data(), P, ws) == dsi_distance_reference(base.data(), xm.data(), F, b, P));
    }
  }
}

TEST_CASE("The thread's workspace: one holder at a time, the same results as a fresh workspace", "[dsi][workspace]") {
  std::mt19937_64 rng(11);
  const DsiWorkspace* first = nullptr;
  for (auto [F, b, D] : {std::tuple{60, 7, 20}, std::tuple{10, 3, 2}, std::tuple{120, 10, 40}}) {
    const Samples xn = random_cycle(F, b, rng), xm = random_cycle(F, b, rng);
    const DsiParams P{D, 0.05, Boundary::Cyclic};
    std::vector<int> fresh_path, path;
    DsiWorkspace fresh;
    const double want = dsi_path(xn.data(), xm.data(), F, b, P, fresh_path, fresh);
    ThreadDsiWorkspace held;
    if (!first) first = &held.get();
    CHECK(&held.get() == first);  // the thread's own, reused by every holder in turn
    CHECK(dsi_path(xn.data(), xm.data(), F, b, P, path, held.get()) == want);
    CHECK(path == fresh_path);
    {
      ThreadDsiWorkspace nested;  // another holder on this thread while the first holds it
      CHECK(&nested.get() != &held.get());
      std::vector<int> p2;
      CHECK(dsi_path(xn.data(), xm.data(), F, b, P, p2, nested.get()) == want);
    }
    std::vector<int> p3;
    CHECK(dsi_path(xn.data(), xm.data(), F, b, P, p3) == want);  // the overload without one: a nested holder here
    CHECK(p3 == fresh_path);
  }
}

TEST_CASE("Clamp forbids p + d outside the cycle", "[dsi][clamp]") {
  // With clamp and a huge D, the first sample can only match x_m(0..D) and the last
  // x_m(F-1-D..F-1).
  std::mt19937_64 rng(9);
  const int F = 12, b = 2;
  const Samples xn = random_cycle(F, b, rng), xm = random_cycle(F, b, rng);
  std::vector<int> path;
  dsi_path(xn.data(), xm.data(), F, b, DsiParams{F - 1, 0.0, Boundary::Clamp}, path);
  check_path_constraints(path, F, DsiParams{F - 1, 0.0, Boundary::Clamp});
  // Cyclic and clamp differ in general (cyclic may wrap around).
  const DsiParams cyc{F - 1, 0.0, Boundary::Cyclic}, clamp{F - 1, 0.0, Boundary::Clamp};
  CHECK(dsi_distance_reference(xn.data(), xm.data(), F, b, cyc) <=
        dsi_distance_reference(xn.data(), xm.data(), F, b, clamp));
}

TEST_CASE("synchronize samples x_m along the path", "[dsi][synchronize]") {
  std::mt19937_64 rng(13);
  const int F = 30, b = 3, D = 6;
  const Samples xm = random_cycle(F, b, rng);
  // A random admissible path (random walk within [-D, D], ending at 0).
  std::vector<int> path(static_cast<std::size_t>(F), 0);
  std::uniform_int_distribution<int> step(-1, 1);
  for (int p = F - 2; p >= 0; --p)
    path[static_cast<std::size_t>(p)] = std::clamp(path[static_cast<std::size_t>(p + 1)] + step(rng), -D, D);
  path[0] = -D;  // wraps below 0 under Cyclic (path[1] may differ by more; synchronize doesn't care)
  Samples out(xm.size(), std::nan(""));
  synchronize(xm.data(), path, F, b, Boundary::Cyclic, out.data());
  for (int p = 0; p < F; ++p) {
    const int q = wrap(p + path[static_cast<std::size_t>(p)], F);
    for (int k = 0; k < b; ++k)
      CHECK(out[static_cast<std::size_t>(p * b + k)] == xm[static_cast<std::size_t>(q * b + k)]);
  }
  CHECK_THROWS_AS(synchronize(xm.data(), path, F, b, Boundary::Clamp, out.data()), UsageError);
  CHECK_THROWS_AS(synchronize(xm.data(), std::vector<int>(3, 0), F, b, Boundary::Cyclic, out.data()), UsageError);

  // The synchronised cycle of a DSI path: its cost against x_n is the E part of the objective.
  const Samples xn = random_cycle(F, b, rng);
  const DsiParams P{D, 0.0, Boundary::Clamp};
  std::vector<int> dpath;
  const double dist = dsi_path(xn.data(), xm.data(), F, b, P, dpath);
  synchronize(xm.data(), dpath, F, b, Boundary::Clamp, out.data());
  double e = 0.0;
  for (std::size_t i = 0; i < out.size(); ++i) e += (xn[i] - out[i]) * (xn[i] - out[i]);
  CHECK_THAT(e, Catch::Matchers::WithinRel(dist, 1e-12));  // mu = 0: objective = Σ E
}

TEST_CASE("Fast kernels equal the reference on the paper set's cycles", "[dsi][fast][real]") {
  // Real inputs: the resampled PCA cycles of the paper set (b = 36, every component), their
  // first b = 1, 10, 36 components, D = 0, the sync's D and D = F - 1 (b = 36 there takes the
  // blocked-rows path), both boundaries; and the distances `sync` stored are the reference's.
  GAITFLOW_REQUIRE_DATA();
  test::TempDir dir;
  const test::PaperCycles paper(dir);
  const int F = paper.F;
  const RowMatrix& dist = paper.dist;
  const auto cycle = [&](int n, int b) { return paper.cycle(n, b); };
  const auto pairs = paper.pairs();
  for (auto [n, m] : pairs) {
    INFO("pair " << n << ", " << m);
    // The stored all-pairs entry (flow graph, fast kernel) is the reference's value.
    CHECK(dist(n, m) == dsi_distance_reference(cycle(n, 36).data(), cycle(m, 36).data(), F, 36,
                                               DsiParams{30, 0.05, Boundary::Cyclic}));
    for (int b : {1, 10, 36})
      for (int D : {0, 30, F - 1})
        for (Boundary boundary : {Boundary::Cyclic, Boundary::Clamp})
          for (double mu : {0.0, 0.05}) {
            INFO("b=" << b << " D=" << D << " mu=" << mu << " " << boundary_name(boundary));
            const double d = check_fast_equals_reference(cycle(n, b), cycle(m, b), F, b, DsiParams{D, mu, boundary});
            CHECK(std::isfinite(d));
          }
  }
}
