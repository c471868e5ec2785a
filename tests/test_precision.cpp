// `--precision float`: the single-precision all-pairs kernel against double, on random inputs
// and on the paper set (largest relative error printed; medians and identification unchanged).
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "nodes/allpairs.hpp"
#include "nodes/dsi.hpp"
#include "nodes/dsi_float.hpp"
#include "pipelines/identify.hpp"
#include "pipelines/ingest.hpp"
#include "pipelines/sync.hpp"
#include "engine/config.hpp"
#include "tests_common.hpp"

using namespace gaitflow;

namespace {

std::vector<double> smooth_cycle(int F, int b, std::mt19937_64& rng) {
  std::normal_distribution<double> nd;
  std::vector<double> x(static_cast<std::size_t>(F) * static_cast<std::size_t>(b), 0.0);
  for (int k = 0; k < b; ++k)
    for (int h = 1; h <= 3; ++h) {
      const double a = nd(rng) / h, ph = nd(rng);
      for (int p = 0; p < F; ++p) x[static_cast<std::size_t>(p * b + k)] += a * std::sin(2.0 * M_PI * h * p / F + ph);
    }
  for (double& v : x) v += 0.05 * nd(rng);
  return x;
}

double max_relative_error(const RowMatrix& a, const RowMatrix& b) {
  double worst = 0;
  for (Eigen::Index i = 0; i < a.rows(); ++i)
    for (Eigen::Index j = 0; j < a.cols(); ++j)
      if (a(i, j) != 0) worst = std::max(worst, std::fabs(b(i, j) - a(i, j)) / a(i, j));
  return worst;
}

/// The recurrence of dsi.hpp written out in float, with the float kernels' operations per cell
/// (t = x_n - x_m, e = fma(t, t, e) for k in order, e + min(min(S(d+1), S(d-1)) + mu, S(d))).
double float_reference(const std::vector<double>& xn, const std::vector<double>& xm, int F, int b, const DsiParams& P) {
  const int D = P.D, W = 2 * D + 1;
  const float inf = std::numeric_limits<float>::infinity(), mu = static_cast<float>(P.mu);
  std::vector<float> prev(static_cast<std::size_t>(W + 2), 0.0f), cur(prev.size());
  for (int p = 0; p < F; ++p) {
    cur.front() = cur.back() = inf;
    for (int d = -D; d <= D; ++d) {
      int q = p + d;
      float e = 0.0f;
      if (P.boundary == Boundary::Cyclic) q = ((q % F) + F) % F;
      if (q < 0 || q >= F) {
        e = inf;
      } else {
        for (int k = 0; k < b; ++k) {
          const float t = static_cast<float>(xn[static_cast<std::size_t>(p * b + k)]) -
                          static_cast<float>(xm[static_cast<std::size_t>(q * b + k)]);
          e = std::fma(t, t, e);
        }
      }
      const std::size_t i = static_cast<std::size_t>(d + D + 1);
      const float side = std::min(prev[i + 1], prev[i - 1]) + mu;
      cur[i] = e + std::min(side, prev[i]);
    }
    std::swap(prev, cur);
  }
  return static_cast<double>(prev[static_cast<std::size_t>(D + 1)]);
}

}  // namespace

TEST_CASE("float kernel: parse, and within single precision of double on random inputs", "[dsi][float]") {
  CHECK(parse_precision("float") == Precision::Float);
  CHECK(parse_precision("double") == Precision::Double);
  CHECK(std::string(precision_name(Precision::Float)) == "float");
  CHECK_THROWS_AS(parse_precision("half"), UsageError);

  struct Case {
    int F, b, D;
  };
  const auto c = GENERATE(Case{1, 3, 0}, Case{8, 1, 0}, Case{30, 36, 29}, Case{50, 10, 25}, Case{37, 17, 10},
                          Case{200, 10, 100}, Case{64, 2, 63},
                          // b (2D+1) 4 bytes > 40 kB: blocks of 8 rows (F % 8 != 0, b run-time and not)
                          Case{203, 60, 100}, Case{501, 16, 400});
  const auto boundary = GENERATE(Boundary::Cyclic, Boundary::Clamp);
  const double mu = GENERATE(0.0, 0.05);
  INFO("F=" << c.F << " b=" << c.b << " D=" << c.D << " mu=" << mu << " " << boundary_name(boundary));
  std::mt19937_64 rng(static_cast<std::uint64_t>(c.F * 131 + c.b * 7 + c.D));
  const DsiParams P{c.D, mu, boundary};
  DsiWorkspace wd;
  DsiWorkspaceFloat wf, wg;
  wg.generic_kernel = true;
  for (int t = 0; t < 3; ++t) {
    const auto xn = smooth_cycle(c.F, c.b, rng), xm = smooth_cycle(c.F, c.b, rng);
    const double d = dsi_distance(xn.data(), xm.data(), c.F, c.b, P, wd);
    const double f = dsi_distance_float(xn.data(), xm.data(), c.F, c.b, P, wf);
    REQUIRE(std::isfinite(d));
    // Both float row variants perform the reference's operations: bitwise equal.
    CHECK(f == float_reference(xn, xm, c.F, c.b, P));
    CHECK(dsi_distance_float(xn.data(), xm.data(), c.F, c.b, P, wg) == f);
    // float's rounding per cell (2^-24) accumulated over at most F cells of the path
    CHECK(std::fabs(f - d) <= 4.0 * c.F * 6e-8 * d + 1e-30);
  }
  // D_{n,n} = 0 exactly in float too
  const auto x = smooth_cycle(c.F, c.b, rng);
  CHECK(dsi_distance_float(x.data(), x.data(), c.F, c.b, P, wf) == 0.0);
  CHECK_THROWS_AS(dsi_distance_float(x.data(), x.data(), c.F, c.b, DsiParams{c.F, mu, boundary}, wf), UsageError);
}

TEST_CASE("float all-pairs: close to double, identical for 1 and 2 threads", "[dsi][float][allpairs]") {
  const int N = 24, F = 60, b = 8;
  std::mt19937_64 rng(3);
  RowMatrix X(N, F * b);
  for (int n = 0; n < N; ++n) {
    const auto c = smooth_cycle(F, b, rng);
    std::copy(c.begin(), c.end(), X.row(n).data());
  }
  DsiParams P{15, 0.05, Boundary::Cyclic};
  const RowMatrix dbl = all_pairs_distance(X, F, b, P, 2);
  P.precision = Precision::Float;
  const RowMatrix f1 = all_pairs_distance(X, F, b, P, 1), f2 = all_pairs_distance(X, F, b, P, 2);
  CHECK(f1 == f2);
  CHECK(f1 == all_pairs_distance_serial(X, F, b, P));
  CHECK(f1 != dbl);  // it really ran in float
  CHECK(max_relative_error(dbl, f1) < 1e-4);
}

TEST_CASE("float on the paper set: small error, same medians, same identification", "[float][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir dir;
  const std::string store = dir / "p.h5";
  IngestOptions io;
  io.store = store;
  io.data_dir = test::data_dir();
  for (const auto& id : paper_trials()) io.trials.push_back(locate_trial(id, io.data_dir, Format::Auto));
  run_ingest(io);

  double worst = 0;
  for (SyncScope scope : {SyncScope::All, SyncScope::Subject}) {
    SyncParams p;
    p.scope = scope;
    const SyncSummary d = run_sync({store, p, 0, false});
    p.precision = Precision::Float;
    const SyncSummary f = run_sync({store, p, 0, false});
    CHECK(f.key == d.key + "_f32");
    CHECK(f.medians == d.medians);
    const Store st = Store::open_read(store);
    for (const auto& [name, row] : d.medians) {
      const std::string gd = "/sync/" + d.key + (scope == SyncScope::All ? "" : "/" + name);
      const std::string gf = "/sync/" + f.key + (scope == SyncScope::All ? "" : "/" + name);
      const RowMatrix md = st.read_matrix(gd + "/distance"), mf = st.read_matrix(gf + "/distance");
      worst = std::max(worst, max_relative_error(md, mf));
      CHECK(st.read_f64(gd + "/synchronized").data == st.read_f64(gf + "/synchronized").data);
    }
    CHECK(st.read_attr_string("/sync/" + f.key, "precision") == "float");
  }
  WARN("paper set, --precision float: largest relative distance error against double " << worst);
  CHECK(worst > 0);
  CHECK(worst < 1e-4);

  for (Protocol protocol : {Protocol::FullCycle, Protocol::Subseq}) {
    IdentifyOptions o;
    o.store = store;
    o.params.protocol = protocol;
    const IdentifyResult d = run_identify(o, false);
    o.sync.precision = Precision::Float;
    const IdentifyResult f = run_identify(o, false);
    REQUIRE(f.tests.size() == d.tests.size());
    for (std::size_t i = 0; i < d.tests.size(); ++i) CHECK(f.tests[i].predicted == d.tests[i].predicted);
    CHECK(f.accuracy == d.accuracy);
  }
}
