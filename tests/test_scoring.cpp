// The fast subsequence scoring (pipelines/identify_scoring.cpp, issue 20) against the reference it
// replaced: every score and prediction bitwise equal, on random data (ties, exact matches, both
// covariance layouts, several d and alpha) and on the real paper set through the whole protocol.
#include <cstring>
#include <filesystem>
#include <random>

#include "pipelines/detail/identify_units.hpp"
#include "tests_common.hpp"

using namespace gaitflow;
using namespace gaitflow::identify_detail;

namespace {

bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

/// Both scorings of one test against `models`; counts the windows compared.
std::size_t check_equal(const Context& ctx, const Space& sp, const double* x, const std::vector<ScoredModel>& models) {
  const std::vector<TestOutcome> fast = score_windows(ctx, sp, x, models);
  const std::vector<TestOutcome> ref = score_windows_reference(ctx, sp, x, models);
  REQUIRE(fast.size() == ref.size());
  REQUIRE(fast.size() == static_cast<std::size_t>(sp.F - ctx.params.d + 1));
  std::size_t bad = 0;
  for (std::size_t w = 0; w < fast.size(); ++w) {
    const bool ok = fast[w].predicted == ref[w].predicted && same_bits(fast[w].score, ref[w].score) &&
                    fast[w].window == ref[w].window;
    if (!ok && bad++ < 3)
      FAIL_CHECK("window " << w << ": fast " << fast[w].predicted << " " << fast[w].score << ", reference "
                           << ref[w].predicted << " " << ref[w].score);
  }
  CHECK(bad == 0);
  return fast.size();
}

}  // namespace

TEST_CASE("Fast subsequence scoring equals the reference bitwise on random data", "[identify][scoring]") {
  REQUIRE_FALSE(reference_scoring_selected());  // score_windows() must be the fast one here
  std::mt19937_64 rng(20);
  std::normal_distribution<double> n(0.0, 1.0);
  std::size_t windows = 0, cases = 0;
  for (int F : {17, 40, 61})
    for (int b : {1, 6, 11})
      for (int d : {1, 2, 5, 16})
        for (double alpha : {0.0, 1.0, 7.5, 1e6})
          for (bool per_step : {false, true}) {
            INFO("F " << F << " b " << b << " d " << d << " alpha " << alpha << " per-step c " << per_step);
            Context ctx;
            ctx.params.d = d;
            ctx.params.alpha = alpha;
            Space sp;
            sp.F = F;
            sp.b = b;
            const int S = 5;
            std::vector<ActionModel> means(S);
            for (auto& m : means) m.mean = RowMatrix::NullaryExpr(F, b, [&] { return n(rng); });
            means[3].mean = means[1].mean;  // a tie between subjects: the first must win in both
            std::vector<ScoredModel> models;
            for (int s = 0; s < S; ++s) {
              RowMatrix inv_c = RowMatrix::NullaryExpr(per_step ? F : 1, b, [&] { return 0.2 + std::abs(n(rng)); });
              if (s == 3) inv_c = models[1].inv_c;
              models.push_back({10 + s, &means[static_cast<std::size_t>(s)], inv_c});
            }
            // A noisy copy of subject 2's mean shifted by 7 phases, and subject 4's mean itself
            // (S = 0 cells), and a test far from every model.
            RowMatrix x(F, b);
            for (int t = 0; t < F; ++t) x.row(t) = means[2].mean.row((t + 7) % F);
            x += 0.3 * RowMatrix::NullaryExpr(F, b, [&] { return n(rng); });
            windows += check_equal(ctx, sp, x.data(), models);
            windows += check_equal(ctx, sp, means[4].mean.data(), models);
            const RowMatrix far = RowMatrix::NullaryExpr(F, b, [&] { return 10 + n(rng); });
            windows += check_equal(ctx, sp, far.data(), models);
            ++cases;
          }
  CHECK(cases == 3 * 3 * 4 * 4 * 2);
  CHECK(windows > 10000);
}

TEST_CASE("Fast subsequence scoring equals the reference bitwise on the paper set", "[identify][scoring][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string store = tmp / "paper.h5";
  copy_store(test::paper_store(), store);
  struct Case {
    int d;
    double alpha;
    Covariance c;
  };
  const std::vector<Case> cases = {{5, 0.0, Covariance::Pca},    {5, 1.0, Covariance::Pca},
                                   {10, 0.0, Covariance::Pca},   {10, 1.0, Covariance::Pca},
                                   {20, 1.0, Covariance::Pca},   {20, 40.0, Covariance::Pca},
                                   {10, 1.0, Covariance::Model}, {10, 1.0, Covariance::Action}};
  for (const Case& c : cases) {
    INFO("d " << c.d << " alpha " << c.alpha << " covariance " << covariance_name(c.c));
    IdentifyOptions o;
    o.store = store;
    o.params.protocol = Protocol::Subseq;
    o.params.repeats = 3;
    o.params.d = c.d;
    o.params.alpha = c.alpha;
    o.params.covariance = c.c;
    o.threads = 2;
    select_reference_scoring(true);
    const IdentifyResult ref = run_identify(o);  // stores its syncs and models: the fast run reads them
    select_reference_scoring(false);
    const IdentifyResult fast = run_identify(o, false);
    REQUIRE(fast.tests.size() == ref.tests.size());
    REQUIRE(fast.tests.size() > 1000);
    std::size_t bad = 0;
    for (std::size_t i = 0; i < fast.tests.size(); ++i) {
      const TestOutcome &a = fast.tests[i], &r = ref.tests[i];
      bad += !(a.predicted == r.predicted && same_bits(a.score, r.score) && a.cycle == r.cycle &&
               a.window == r.window && a.repeat == r.repeat);
    }
    CHECK(bad == 0);
    CHECK(fast.accuracy == ref.accuracy);
    CHECK(fast.confusion == ref.confusion);
    CHECK(fast.accuracy > 0.3);  // far above chance (1/9): the real protocol, not a degenerate one
  }
}

TEST_CASE("Subsequence scores equal the direct window_log_similarity maximum up to rounding", "[identify][scoring]") {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> n(0.0, 1.0);
  const int F = 23, b = 4, S = 3;
  for (int d : {3, 8})
    for (double alpha : {0.0, 2.0})
      for (bool per_step : {false, true}) {
        INFO("d " << d << " alpha " << alpha << " per-step c " << per_step);
        Context ctx;
        ctx.params.d = d;
        ctx.params.alpha = alpha;
        Space sp;
        sp.F = F;
        sp.b = b;
        std::vector<ActionModel> means(S);
        std::vector<ScoredModel> models;
        for (int s = 0; s < S; ++s) {
          means[static_cast<std::size_t>(s)].mean = RowMatrix::NullaryExpr(F, b, [&] { return n(rng); });
          models.push_back({s, &means[static_cast<std::size_t>(s)],
                            RowMatrix::NullaryExpr(per_step ? F : 1, b, [&] { return 0.5 + std::abs(n(rng)); })});
        }
        const RowMatrix x = RowMatrix::NullaryExpr(F, b, [&] { return n(rng); });
        const std::vector<TestOutcome> got = score_windows(ctx, sp, x.data(), models);
        for (int w = 0; w + d <= F; ++w) {
          double best = -1e300;
          for (const auto& sm : models)
            for (int t = 0; t < F; ++t)
              best = std::max(best, window_log_similarity(x.row(w).data(), sm.model->mean.data(), F, t, d, b,
                                                          sm.inv_c.data(), per_step ? b : 0, alpha));
          CHECK(got[static_cast<std::size_t>(w)].score == Approx(best).epsilon(1e-10));
        }
      }
}
