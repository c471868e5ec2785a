// The fast subsequence scoring (pipelines/identify_scoring.cpp, issue 20) against the reference it
// replaced: every score and prediction bitwise equal, on random data (ties, exact matches, both
// covariance layouts, several d and alpha) and on the real paper set through the whole protocol.
#include <cstring>
#include <limits>
#include <stdexcept>
#include <filesystem>
#include <random>

#include "nodes/similarity.hpp"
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
  // --fusion's scorer: the same outcomes bitwise, and per model its own best over the phases (the
  // fast scorer against that model alone).
  const std::vector<TestOutcome> all = score_windows_all(ctx, sp, x, models);
  REQUIRE(all.size() == fast.size());
  std::size_t bad_all = 0;
  for (std::size_t w = 0; w < all.size(); ++w)
    bad_all += !(all[w].predicted == fast[w].predicted && same_bits(all[w].score, fast[w].score) &&
                 all[w].scores.size() == models.size());
  for (std::size_t k = 0; k < models.size(); ++k) {
    const std::vector<TestOutcome> one = score_windows(ctx, sp, x, {models[k]});
    for (std::size_t w = 0; w < all.size(); ++w) bad_all += !same_bits(all[w].scores.at(k), one[w].score);
  }
  CHECK(bad_all == 0);
  // Several (d, alpha) at once (a sweep's points that share a run): each variant's outcomes
  // bitwise the scorer's own at that d and alpha, whichever variants share the run, in any order.
  const int d = ctx.params.d, d2 = d > 1 ? d - 1 : d + 2;
  const std::vector<ScoringVariant> variants{{d, 0.0}, {d2, 2.5}, {d, ctx.params.alpha}, {d2, 0.0}, {d, 0.0}};
  const auto multi = score_windows_variants(ctx, sp, x, models, variants);
  REQUIRE(multi.size() == variants.size());
  std::size_t bad_multi = 0;
  for (std::size_t k = 0; k < variants.size(); ++k) {
    Context c = ctx;
    c.params.d = variants[k].d;
    c.params.alpha = variants[k].alpha;
    const std::vector<TestOutcome> one = score_windows_reference(c, sp, x, models);
    REQUIRE(multi[k].size() == one.size());
    for (std::size_t w = 0; w < one.size(); ++w)
      bad_multi += !(multi[k][w].predicted == one[w].predicted && same_bits(multi[k][w].score, one[w].score) &&
                     multi[k][w].window == one[w].window);
  }
  CHECK(bad_multi == 0);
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

TEST_CASE("Full-cycle scoring of several (alpha, covariance) at once equals one run per variant bitwise",
          "[identify][scoring]") {
  // score_full_cycle_variants() (the paper's alpha x covariance table in one run) against each
  // variant scored on its own, written out here as score_full_cycle() was before it shared the
  // warps: per model the DSI path, the synchronised test, its directions, the log-similarity.
  std::mt19937_64 rng(21);
  std::normal_distribution<double> n(0.0, 1.0);
  std::size_t compared = 0, bad = 0;
  for (int F : {20, 47})
    for (int b : {1, 5})
      for (int d : {1, 6}) {
        INFO("F " << F << " b " << b << " d " << d);
        Context ctx;
        ctx.params.d = d;
        ctx.dsi.D = F / 4;
        ctx.dsi.mu = 0.05;
        Space sp;
        sp.F = F;
        sp.b = b;
        const int S = 4;
        std::vector<ActionModel> ms(S);
        for (auto& m : ms) {
          m.mean = RowMatrix::NullaryExpr(F, b, [&] { return n(rng); });
          m.direction = direction_vectors(m.mean, d);
        }
        ms[2] = ms[0];  // a tie: the first subject must win in both
        // Three covariance layouts of the same models (one 1/c row, per step, and a third) and
        // the alphas of the paper (0, 1, 4) and a large one, in a mixed order.
        std::vector<std::vector<ScoredModel>> lists(3);
        for (std::size_t c = 0; c < lists.size(); ++c)
          for (int s = 0; s < S; ++s)
            lists[c].push_back({30 + s, &ms[static_cast<std::size_t>(s)],
                                RowMatrix::NullaryExpr(c == 1 ? F : 1, b, [&] { return 0.2 + std::abs(n(rng)); })});
        const std::vector<std::pair<std::size_t, double>> variants = {{0, 1.0}, {1, 0.0}, {2, 4.0}, {0, 0.0},
                                                                      {1, 4.0}, {2, 1.0}, {0, 1e3}};
        std::vector<const std::vector<ScoredModel>*> models;
        std::vector<double> alphas;
        for (const auto& [c, a] : variants) {
          models.push_back(&lists[c]);
          alphas.push_back(a);
        }
        RowMatrix x(F, b);
        for (int t = 0; t < F; ++t) x.row(t) = ms[1].mean.row((t + 3) % F);
        x += 0.2 * RowMatrix::NullaryExpr(F, b, [&] { return n(rng); });
        for (const RowMatrix* test : {&x, &ms[3].mean}) {
          const std::vector<TestOutcome> multi = score_full_cycle_variants(ctx, sp, test->data(), models, alphas);
          REQUIRE(multi.size() == variants.size());
          for (std::size_t k = 0; k < variants.size(); ++k) {
            std::vector<int> path;
            RowMatrix xs(F, b);
            double best = -std::numeric_limits<double>::infinity();
            int who = -1;
            for (const ScoredModel& sm : *models[k]) {
              dsi_path(sm.model->mean.data(), test->data(), F, b, ctx.dsi, path);
              synchronize(test->data(), path, F, b, ctx.dsi.boundary, xs.data());
              const double sc = comparable(sequence_log_similarity(xs, sm.model->mean, direction_vectors(xs, d),
                                                                   sm.model->direction, sm.inv_c, alphas[k]));
              bad += !same_bits(multi[k].scores.at(static_cast<std::size_t>(&sm - models[k]->data())), sc);
              if (who < 0 || sc > best) {
                best = sc;
                who = sm.subject;
              }
            }
            bad += !(multi[k].predicted == who && same_bits(multi[k].score, best) && multi[k].scores.size() == S);
            ++compared;
            // score_full_cycle() is the one-variant case.
            Context one = ctx;
            one.params.alpha = alphas[k];
            const TestOutcome o = score_full_cycle(one, sp, test->data(), *models[k]);
            bad += !(o.predicted == who && same_bits(o.score, best));
          }
        }
        // The variants must score the same models: a list of other models is refused.
        std::vector<ScoredModel> other = lists[0];
        other[1].model = &ms[3];
        CHECK_THROWS_AS(score_full_cycle_variants(ctx, sp, x.data(), {&lists[0], &other}, {0.0, 1.0}), std::logic_error);
      }
  CHECK(compared == 2 * 2 * 2 * 2 * 7);
  CHECK(bad == 0);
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

namespace {
TestOutcome scored(std::int32_t truth, std::vector<double> scores, std::int32_t repeat = 0) {
  TestOutcome t;
  t.true_subject = truth;
  t.repeat = repeat;
  t.scores = std::move(scores);
  t.predicted = 0;
  for (std::size_t k = 1; k < t.scores.size(); ++k)
    if (t.scores[k] > t.scores[static_cast<std::size_t>(t.predicted)]) t.predicted = static_cast<std::int32_t>(k);
  t.score = t.scores[static_cast<std::size_t>(t.predicted)];
  t.predicted += 10;  // subjects 10, 11, 12
  return t;
}
}  // namespace

TEST_CASE("Fusion of a trial's tests: sum, vote, ties, grouping by repetition and trial", "[identify][fusion]") {
  const std::vector<std::int32_t> subjects{10, 11, 12};
  // Trial A (subject 10): two tests narrowly for 11, one strongly for 10: the sum names 10
  // (-3 + -3 + 0 = -6 against -2.9 - 2.9 - 20 = -25.8), the vote 11 (2 of 3).
  // Trial B (subject 11): one vote each for 11 and 12, 12's sum larger: vote tie -> 12.
  // Trial C (subject 12), repetitions 0 and 1: separate decisions; in r1 sum and vote tie exactly
  // between 10 and 11: the first subject.
  std::vector<TestOutcome> t{scored(10, {-3, -2.9, -9}),  scored(11, {-9, -1, -2}),
                             scored(10, {-3, -2.9, -9}),  scored(11, {-9, -5, -0.5}),
                             scored(10, {0, -20, -9}),    scored(12, {-5, -5, -1}),
                             scored(12, {-1, -1, -5}, 1), scored(11, {0, -1, -9}),
                             scored(11, {-1, 0, -9})};
  // Trial D (subject 11): one vote each for 10 and 11 with equal sums: the first subject, 10.
  const std::vector<std::string> trial{"A", "B", "A", "B", "A", "C", "C", "D", "D"};
  const auto sum = fuse_trials(t, trial, subjects, Fusion::Sum);
  const auto vote = fuse_trials(t, trial, subjects, Fusion::Vote);
  REQUIRE(sum.size() == 5);  // A, B, C r0, C r1, D in order of first appearance
  REQUIRE(vote.size() == 5);
  CHECK(vote[4].votes == std::vector<std::int32_t>{1, 1, 0});
  CHECK(vote[4].predicted == 10);
  CHECK(sum[4].predicted == 10);
  CHECK(sum[0].trial == "A");
  CHECK(sum[0].tests == 3);
  CHECK(sum[0].predicted == 10);
  CHECK(vote[0].predicted == 11);
  CHECK(vote[0].votes == std::vector<std::int32_t>{1, 2, 0});
  CHECK(sum[0].scores[0] == Approx(-2.0));  // the mean of the tests' scores
  CHECK(sum[0].scores[1] == Approx(-25.8 / 3));
  CHECK(sum[1].predicted == 12);   // sums 10: -18, 11: -6, 12: -2.5
  CHECK(vote[1].predicted == 12);  // 1 : 1, the larger sum
  CHECK(sum[2].trial == "C");
  CHECK(sum[2].repeat == 0);
  CHECK(sum[2].predicted == 12);
  CHECK(sum[3].repeat == 1);
  CHECK(sum[3].tests == 1);
  CHECK(sum[3].predicted == 10);   // tie -1, -1: the first subject
  CHECK(vote[3].predicted == 10);  // the test itself named 10 (ties in a test: the first)
  for (const auto& o : sum) CHECK(o.true_subject == (o.trial == "A" ? 10 : o.trial == "C" ? 12 : 11));
  // A trial holding two subjects' tests, or a test without a score per subject, is a bug.
  CHECK_THROWS_AS(fuse_trials({scored(10, {0, -1, -2}), scored(11, {0, -1, -2})}, {"A", "A"}, subjects, Fusion::Sum),
                  std::logic_error);
  CHECK_THROWS_AS(fuse_trials({scored(10, {0, -1})}, {"A"}, subjects, Fusion::Vote), std::logic_error);
}
