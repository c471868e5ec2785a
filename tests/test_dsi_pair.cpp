// method.md §6: the pair kernel (dsi_distance_both) — both directions of an unordered pair from one
// cost band — equals two reference calls bit for bit.
#include <cmath>
#include <cstring>
#include <random>
#include <tuple>
#include <vector>

#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "nodes/dsi.hpp"
#include "nodes/dsi_float.hpp"
#include "paper_cycles.hpp"
#include "tests_common.hpp"

using namespace gaitflow;

namespace {

using Samples = std::vector<double>;  // F x b row-major

Samples random_cycle(int F, int b, std::mt19937_64& rng) {
  std::normal_distribution<double> nd;
  Samples x(static_cast<std::size_t>(F) * static_cast<std::size_t>(b));
  for (double& v : x) v = nd(rng);
  return x;
}

/// Small integers: exact arithmetic and many equal costs (ties in every min).
Samples integer_cycle(int F, int b, std::mt19937_64& rng) {
  std::uniform_int_distribution<int> ud(0, 2);
  Samples x(static_cast<std::size_t>(F) * static_cast<std::size_t>(b));
  for (double& v : x) v = ud(rng);
  return x;
}

bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

/// dsi_distance_both with the fast and the portable path against two reference calls, bit for
/// bit; also the prepared form with a workspace used before for another pair.
void check_pair(const Samples& xn, const Samples& xm, int F, int b, const DsiParams& P) {
  const double nm = dsi_distance_reference(xn.data(), xm.data(), F, b, P);
  const double mn = dsi_distance_reference(xm.data(), xn.data(), F, b, P);
  for (bool generic : {false, true}) {
    INFO("generic: " << generic);
    DsiWorkspace ws;
    ws.generic_kernel = generic;
    const DsiPairDistances both = dsi_distance_both(xn.data(), xm.data(), F, b, P, ws);
    CHECK(same_bits(both.nm, nm));
    CHECK(same_bits(both.mn, mn));
    // Again with the same workspace (stale band and rows from the first call), prepared form.
    ws.prepare_other(xm.data(), F, b, P);
    const DsiPairDistances again = dsi_distance_both_prepared(xn.data(), xm.data(), P, ws);
    CHECK(same_bits(again.nm, nm));
    CHECK(same_bits(again.mn, mn));
    // The workspace is still prepared for xm (the portable path re-lays it out).
    CHECK(same_bits(dsi_distance_prepared(xn.data(), P, ws), nm));
  }
  // Single precision: the float pair kernel (AVX-512 where built, else both directions apart)
  // against the float per-direction kernel of each direction, the default (AVX-512) and the
  // portable row, which agree.
  DsiWorkspaceFloat wd, wg;
  wg.generic_kernel = true;
  const double fnm = dsi_distance_float(xn.data(), xm.data(), F, b, P, wd);
  const double fmn = dsi_distance_float(xm.data(), xn.data(), F, b, P, wd);
  CHECK(same_bits(fnm, dsi_distance_float(xn.data(), xm.data(), F, b, P, wg)));
  CHECK(same_bits(fmn, dsi_distance_float(xm.data(), xn.data(), F, b, P, wg)));
  for (bool generic : {false, true}) {
    INFO("float, generic: " << generic);
    DsiWorkspaceFloat wf;
    wf.generic_kernel = generic;
    for (int t = 0; t < 2; ++t) {  // twice: stale band and rows the second time
      wf.prepare_other(xm.data(), F, b, P);
      const DsiPairDistances both = dsi_distance_float_both_prepared(xn.data(), xm.data(), P, wf);
      CHECK(same_bits(both.nm, fnm));
      CHECK(same_bits(both.mn, fmn));
      // Still prepared for xm afterwards.
      CHECK(same_bits(dsi_distance_float_prepared(xn.data(), P, wf), fnm));
    }
  }
}

}  // namespace

TEST_CASE("dsi_distance_both equals two reference calls on random inputs", "[dsi][pair]") {
  struct Case {
    int F, b, D;
  };
  // F multiples of 8 and not (the (m, n) band's wrap lands on unaligned vectors), D = 0, D = F-1,
  // D a multiple of 8 and not, F < 8 (one partial block), every compiled-in b and run-time b up to
  // 40, the bench size F = 200, b = 10, D = 100; for float's 16 lanes also F and D at and around
  // multiples of 16, F < 16; phase 2's rows in registers up to 24 vectors and in memory past
  // that: float D = 183 and 184, double D = 91 and 92.
  const auto c = GENERATE(Case{1, 3, 0}, Case{2, 1, 1}, Case{5, 2, 4}, Case{8, 1, 0}, Case{8, 4, 7}, Case{9, 3, 8},
                          Case{16, 1, 15}, Case{17, 5, 16}, Case{23, 16, 7}, Case{24, 9, 8}, Case{30, 36, 29},
                          Case{37, 17, 10}, Case{40, 33, 12}, Case{41, 40, 40}, Case{50, 10, 25}, Case{64, 2, 63},
                          Case{90, 36, 20}, Case{100, 12, 99}, Case{200, 10, 100}, Case{203, 36, 100},
                          Case{131, 6, 64}, Case{61, 13, 30}, Case{15, 10, 14}, Case{16, 10, 3}, Case{32, 10, 16},
                          Case{33, 10, 31}, Case{47, 4, 17}, Case{48, 36, 32}, Case{49, 10, 15},
                          Case{200, 10, 183}, Case{200, 10, 184}, Case{100, 8, 91}, Case{100, 8, 92});
  const auto boundary = GENERATE(Boundary::Cyclic, Boundary::Clamp);
  const double mu = GENERATE(0.0, 0.05, 3.0);
  INFO("F=" << c.F << " b=" << c.b << " D=" << c.D << " mu=" << mu << " " << boundary_name(boundary));
  std::mt19937_64 rng(static_cast<std::uint64_t>(c.F * 7919 + c.b * 31 + c.D));
  const DsiParams P{c.D, mu, boundary};
  for (int trial = 0; trial < 2; ++trial) {
    const Samples xn = trial == 0 ? random_cycle(c.F, c.b, rng) : integer_cycle(c.F, c.b, rng);
    const Samples xm = trial == 0 ? random_cycle(c.F, c.b, rng) : integer_cycle(c.F, c.b, rng);
    check_pair(xn, xm, c.F, c.b, P);
  }
}

TEST_CASE("dsi_distance_both: every D of a cycle, every b up to 17", "[dsi][pair]") {
  std::mt19937_64 rng(11);
  for (int F : {41, 48}) {
    for (int b : {1, 5, 8, 17}) {
      const Samples xn = random_cycle(F, b, rng), xm = random_cycle(F, b, rng);
      for (int D = 0; D < F; ++D)
        for (Boundary boundary : {Boundary::Cyclic, Boundary::Clamp}) {
          INFO("F=" << F << " b=" << b << " D=" << D << " " << boundary_name(boundary));
          check_pair(xn, xm, F, b, DsiParams{D, 0.2, boundary});
        }
    }
  }
}

TEST_CASE("float pair kernel: half tiles, every D", "[dsi][pair][float]") {
  // The float kernel computes only rows 0-7 of a block of at most 8 rows (F mod 16 = 1..8) and
  // only rows 8-15 of the tile columns past every cell of rows 0-7: F = 24 and 40 (last block 8
  // rows), 33 (1 row), 41 (9 rows: full tiles in the last block), every D, a compile-time b (10)
  // and a run-time one (7), both boundaries; check_pair compares with the per-direction kernels.
  std::mt19937_64 rng(23);
  for (int F : {24, 33, 40, 41}) {
    for (int b : {7, 10}) {
      const Samples xn = random_cycle(F, b, rng), xm = random_cycle(F, b, rng);
      for (int D = 0; D < F; ++D)
        for (Boundary boundary : {Boundary::Cyclic, Boundary::Clamp}) {
          INFO("F=" << F << " b=" << b << " D=" << D << " " << boundary_name(boundary));
          check_pair(xn, xm, F, b, DsiParams{D, 0.05, boundary});
        }
    }
  }
}

TEST_CASE("dsi_distance_both: one workspace across sizes and many bases", "[dsi][pair][workspace]") {
  std::mt19937_64 rng(5);
  DsiWorkspace ws;
  for (auto [F, b, D] : {std::tuple{100, 20, 60}, std::tuple{10, 3, 2}, std::tuple{60, 7, 59}, std::tuple{5, 1, 0},
                         std::tuple{200, 10, 100}}) {
    const Samples xm = random_cycle(F, b, rng);
    const DsiParams P{D, 0.1, Boundary::Cyclic};
    ws.prepare_other(xm.data(), F, b, P);
    for (int t = 0; t < 3; ++t) {
      const Samples xn = random_cycle(F, b, rng);
      const DsiPairDistances both = dsi_distance_both_prepared(xn.data(), xm.data(), P, ws);
      CHECK(same_bits(both.nm, dsi_distance_reference(xn.data(), xm.data(), F, b, P)));
      CHECK(same_bits(both.mn, dsi_distance_reference(xm.data(), xn.data(), F, b, P)));
    }
  }
  CHECK_THROWS_AS(dsi_distance_both(nullptr, nullptr, 10, 2, DsiParams{10, 0.0}, ws), UsageError);  // D >= F
  CHECK_THROWS_AS(dsi_distance_both(nullptr, nullptr, 10, 0, DsiParams{1, 0.0}, ws), UsageError);   // b < 1
}

TEST_CASE("dsi_distance_both equals the reference on the paper set's cycles", "[dsi][pair][real]") {
  // The resampled PCA cycles of the paper set (b = 36): their first b = 1, 10, 16, 36 components,
  // D = 0, the sync's D, D = F - 1, both boundaries, mu = 0 and > 0.
  GAITFLOW_REQUIRE_DATA();
  test::TempDir dir;
  const test::PaperCycles paper(dir);
  const int F = paper.F;
  const RowMatrix& dist = paper.dist;
  const auto cycle = [&](int n, int b) { return paper.cycle(n, b); };
  const auto pairs = paper.pairs();
  for (auto [n, m] : pairs) {
    INFO("pair " << n << ", " << m);
    // The stored all-pairs entries (sync's flow graph) are the reference's, both ways.
    const DsiParams sync_params{30, 0.05, Boundary::Cyclic};
    CHECK(same_bits(dist(n, m), dsi_distance_reference(cycle(n, 36).data(), cycle(m, 36).data(), F, 36, sync_params)));
    CHECK(same_bits(dist(m, n), dsi_distance_reference(cycle(m, 36).data(), cycle(n, 36).data(), F, 36, sync_params)));
    for (int b : {1, 10, 16, 36})
      for (int D : {0, 30, F - 1})
        for (Boundary boundary : {Boundary::Cyclic, Boundary::Clamp})
          for (double mu : {0.0, 0.05}) {
            INFO("b=" << b << " D=" << D << " mu=" << mu << " " << boundary_name(boundary));
            check_pair(cycle(n, b), cycle(m, b), F, b, DsiParams{D, mu, boundary});
          }
  }
}
