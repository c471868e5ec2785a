// Gait identification (method.md §10): similarity, protocols on synthetic subjects, leave-one-out
// without leaks and without waste, determinism, and the paper set.
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <map>
#include <random>
#include <tuple>
#include <set>

#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "nodes/similarity.hpp"
#include "nodes/verification.hpp"
#include "pipelines/identify.hpp"
#include "pipelines/detail/gallery.hpp"
#include "pipelines/openset.hpp"
#include "pipelines/producer.hpp"
#include "synthetic_store.hpp"
#include "tests_common.hpp"

using namespace gaitflow;

namespace {

constexpr double kPi = 3.14159265358979323846;

/// A gait: 36 smooth periodic signals; `style` shifts amplitudes and phases per subject.
RowMatrix gait_cycle(int frames, double style, double noise, std::mt19937_64& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  RowMatrix p(frames + 1, kPostureDim);  // frames + the closing frame
  const double jitter = 0.02 * n(rng);
  for (int t = 0; t <= frames; ++t)
    for (int k = 0; k < kPostureDim; ++k) {
      const double ph = 2 * kPi * t / frames;
      p(t, k) = std::sin(ph * (1 + k % 3) + 0.3 * k + style * (1 + 0.1 * k)) * (1 + 0.5 * style * (k % 2)) +
                0.2 * std::cos(ph + jitter) + noise * n(rng);
    }
  return p;
}

/// Writes a store holding only cycles and postures (what identification needs), from
/// per-subject styles: subject s gets `per_subject` cycles of style styles[s]. Each cycle is its
/// own trial unless `trials_per_subject` > 0.
void write_synthetic_store(const std::string& path, const std::vector<double>& styles, int per_subject, double noise,
                           unsigned seed = 3, const std::vector<std::vector<RowMatrix>>* custom = nullptr) {
  std::mt19937_64 rng(seed);
  std::vector<test::SyntheticCycle> cycles;
  for (std::size_t s = 0; s < styles.size(); ++s)
    for (int c = 0; c < per_subject; ++c) {
      const int frames = 50 + static_cast<int>(rng() % 8);
      const RowMatrix p =
          custom ? (*custom)[s][static_cast<std::size_t>(c)] : gait_cycle(frames, styles[s], noise, rng);
      char buf[16];
      std::snprintf(buf, sizeof buf, "%02d_%02d", static_cast<int>(10 + s), c + 1);
      cycles.push_back({static_cast<std::int32_t>(10 + s), buf, p});
    }
  test::write_cycles_store(path, cycles);
}

IdentifyOptions options(const std::string& store, Protocol p, double alpha = 1.0) {
  IdentifyOptions o;
  o.store = store;
  o.sync.b = 6;
  o.sync.D = 8;
  o.sync.mu = 0.05;
  o.params.protocol = p;
  o.params.alpha = alpha;
  o.params.d = 8;
  o.params.repeats = 3;
  o.params.exclude = {};
  return o;
}

}  // namespace

TEST_CASE("Similarity: identical windows score highest, alpha 0 ignores direction, direction term monotone",
          "[identify][similarity]") {
  std::mt19937_64 rng(1);
  std::normal_distribution<double> n(0.0, 1.0);
  const int F = 30, d = 6, b = 4;
  RowMatrix seq(F, b);
  for (int t = 0; t < F; ++t)
    for (int k = 0; k < b; ++k) seq(t, k) = std::sin(2 * kPi * t / F + k);
  const RowMatrix inv = RowMatrix::Ones(1, b);
  const double self = window_log_similarity(seq.row(5).data(), seq.data(), F, 5, d, b, inv.data(), 0, 1.0);
  CHECK(self == Approx(0.0).margin(1e-12));  // D_M = 0 and cos = 1: log 1 = 0, the maximum
  for (int t = 0; t < F; ++t)
    if (t != 5) CHECK(window_log_similarity(seq.row(5).data(), seq.data(), F, t, d, b, inv.data(), 0, 1.0) < self);
  // alpha = 0: only the Mahalanobis term; a reversed window then scores like D_M alone.
  RowMatrix rev(d, b);
  for (int j = 0; j < d; ++j) rev.row(j) = seq.row(5 + d - 1 - j);
  const double dm_only = window_log_similarity(rev.data(), seq.data(), F, 5, d, b, inv.data(), 0, 0.0);
  CHECK(dm_only == Approx(-mahalanobis_sum(rev.data(), seq.row(5).data(), inv.data(), d, b, 0)).epsilon(1e-12));
  CHECK(window_log_similarity(rev.data(), seq.data(), F, 5, d, b, inv.data(), 0, 2.0) < dm_only);
  // Direction term: strictly increasing in the cosine, 0 at cos = 1, finite at cos = -1.
  double prev = -1e300;
  for (double angle = kPi; angle >= 0; angle -= kPi / 16) {
    const double term = direction_log_term(std::cos(angle));
    CHECK(term > prev);
    CHECK(std::isfinite(term));
    prev = term;
  }
  CHECK(direction_log_term(1.0) == 0.0);
  const double zero[4] = {0, 0, 0, 0}, one[4] = {1, 0, 0, 0};
  CHECK(direction_cosine(zero, one, 4) == 0.0);  // a zero direction counts as cosine 0
  // Mahalanobis with c = lambda: a dimension with 4x the variance counts half.
  const double a[2] = {2, 0}, bb[2] = {0, 0}, c1[2] = {1.0, 1.0}, c4[2] = {0.25, 1.0};
  CHECK(mahalanobis_sum(a, bb, c1, 1, 2, 0) == Approx(2.0));
  CHECK(mahalanobis_sum(a, bb, c4, 1, 2, 0) == Approx(1.0));
}

TEST_CASE("Synthetic subjects with clearly different gaits are identified 100%", "[identify]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_synthetic_store(store, {0.0, 0.6, 1.2, 1.8}, 5, 0.02);
  for (Protocol p : {Protocol::FullCycle, Protocol::Subseq, Protocol::SubseqAll}) {
    INFO(protocol_name(p));
    const IdentifyResult r = run_identify(options(store, p));
    CHECK(r.accuracy == 1.0);
    CHECK(r.mean_class_accuracy == 1.0);
    CHECK(r.subjects == std::vector<std::int32_t>{10, 11, 12, 13});
    for (Eigen::Index i = 0; i < 4; ++i) CHECK(r.confusion(i, i) == 100.0);
  }
}

TEST_CASE("With identical gaits identification is at chance level", "[identify]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_synthetic_store(store, {0.5, 0.5, 0.5, 0.5}, 6, 0.05);
  auto o = options(store, Protocol::Subseq);
  o.params.repeats = 5;
  const IdentifyResult r = run_identify(o);
  INFO("accuracy " << r.accuracy);
  // Chance is 25%; leave-one-out slightly favours the other subjects' fuller models.
  CHECK(r.accuracy < 0.40);
  const IdentifyResult f = run_identify(options(store, Protocol::FullCycle));
  CHECK(f.accuracy < 0.5);
  // A cycle named by the vote of its windows has no information to pool either (24 cycles).
  auto v = options(store, Protocol::SubseqAll);
  v.params.fusion = Fusion::Vote;
  v.params.fusion_unit = FusionUnit::Cycle;
  const IdentifyResult fv = run_identify(v);
  INFO("window vote per cycle " << fv.trial_accuracy);
  CHECK(fv.trials.size() == 24);
  CHECK(fv.trial_accuracy < 0.5);
}

TEST_CASE("The tested cycle never contributes to the model it is scored against", "[identify][leak]") {
  // Subject 10: cycle 0 walks like X, cycle 1 like A; subject 11 walks like X + delta.
  // |A - X| = 1, delta = 0.8: scored against models without it, cycle 0 is nearer subject 11
  // (0.8 < 1); had it leaked into subject 10's model (mean of X and A: 0.5 away), it would be
  // named 10.
  std::mt19937_64 rng(9);
  auto cyc = [&](double offset) {
    RowMatrix p = gait_cycle(52, 0.3, 0.0, rng);
    p.array() += offset;
    return p;
  };
  const std::vector<std::vector<RowMatrix>> cycles = {{cyc(0.0), cyc(1.0)}, {cyc(0.8), cyc(0.8)}};
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_synthetic_store(store, {0, 0}, 2, 0, 3, &cycles);
  auto o = options(store, Protocol::FullCycle, 0.0);
  o.sync.b = 36;
  o.params.covariance = Covariance::Pca;
  const IdentifyResult r = run_identify(o);
  REQUIRE(r.tests.size() == 4);
  const auto& t0 = r.tests[0];
  REQUIRE(t0.cycle == 0);
  CHECK(t0.true_subject == 10);
  CHECK(t0.predicted == 11);
}

TEST_CASE("Fast leave-one-out equals naive retraining", "[identify][loo]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_synthetic_store(store, {0.0, 0.02, 0.04}, 5, 0.3);
  for (Protocol p : {Protocol::FullCycle, Protocol::Subseq}) {
    for (Covariance c : {Covariance::Pca, Covariance::Model}) {
      INFO(protocol_name(p) << " " << covariance_name(c));
      auto o = options(store, p);
      o.params.covariance = c;
      const IdentifyResult fast = run_identify(o), naive = run_identify_naive(o);
      REQUIRE(fast.tests.size() == naive.tests.size());
      for (std::size_t i = 0; i < fast.tests.size(); ++i) {
        CHECK(fast.tests[i].predicted == naive.tests[i].predicted);
        CHECK(fast.tests[i].score == Approx(naive.tests[i].score).epsilon(1e-12));
      }
      CHECK(fast.accuracy < 1.0);  // a set hard enough that models matter
    }
  }
}

TEST_CASE("Identification gives the same results for --threads 1 and 2", "[identify][determinism]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_synthetic_store(store, {0.0, 0.2, 0.4}, 5, 0.1);
  for (Protocol p : {Protocol::FullCycle, Protocol::Subseq, Protocol::SubseqAll}) {
    auto o = options(store, p);
    o.threads = 1;
    const IdentifyResult a = run_identify(o);
    o.threads = 2;
    const IdentifyResult b = run_identify(o);
    REQUIRE(a.tests.size() == b.tests.size());
    for (std::size_t i = 0; i < a.tests.size(); ++i) {
      CHECK(a.tests[i].predicted == b.tests[i].predicted);
      CHECK(a.tests[i].score == b.tests[i].score);
    }
    CHECK(a.confusion == b.confusion);
  }
  for (Method m : {Method::Lda, Method::Nn}) {  // every subject's score, bitwise
    INFO(method_name(m));
    auto o = options(store, Protocol::FullCycle);
    o.params.method = m;
    o.threads = 1;
    const IdentifyResult a = run_identify(o);
    o.threads = 2;
    const IdentifyResult b = run_identify(o);
    REQUIRE(a.tests.size() == b.tests.size());
    for (std::size_t i = 0; i < a.tests.size(); ++i) CHECK(a.tests[i].scores == b.tests[i].scores);
  }
}

TEST_CASE("pca-scope fold and holdout trial run and differ from the defaults only where expected", "[identify]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_synthetic_store(store, {0.0, 0.6, 1.2}, 4, 0.02);
  auto o = options(store, Protocol::FullCycle);
  o.params.pca_scope = PcaScope::Fold;
  const IdentifyResult r = run_identify(o);
  CHECK(r.accuracy == 1.0);
  o.params.pca_scope = PcaScope::Global;
  o.params.holdout = Holdout::Trial;
  CHECK(run_identify(o).accuracy == 1.0);  // each synthetic cycle is its own trial here
}

TEST_CASE("Identification input checks", "[identify][errors]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_synthetic_store(store, {0.0, 0.6}, 1, 0.02);  // one cycle per subject
  CHECK_THROWS_AS(run_identify(options(store, Protocol::FullCycle)), DataError);
  write_synthetic_store(store, {0.0, 0.6}, 3, 0.02);
  auto o = options(store, Protocol::Subseq);
  o.params.d = 500;
  CHECK_THROWS_AS(run_identify(o), UsageError);
  o.params.d = 8;
  o.params.alpha = -1;
  CHECK_THROWS_AS(run_identify(o), UsageError);
  CHECK(test::run_cli("identify --store " + store + " --protocol sometimes") == 2);
  CHECK(test::run_cli("identify --store " + store + " --covariance wrong") == 2);
  // Query-mode options without --query are refused, not ignored (the protocols print tables).
  const std::string log = tmp / "query_opts.log";
  for (const char* opt : {"--json", "--reject-below -100", "--norm raw"}) {
    CHECK(test::run_cli("identify --store " + store + " " + opt, log) == 2);
    CHECK(test::slurp(log).find("is for query mode") != std::string::npos);
  }
}

TEST_CASE("A subject with a single cycle is an error naming it, unless excluded or --skip-ineligible",
          "[identify][errors]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5", log = tmp / "log";
  std::mt19937_64 rng(11);
  std::vector<test::SyntheticCycle> cycles;
  const int per_subject[] = {3, 3, 1};  // subjects 10, 11: three cycles; 12: one
  for (int s = 0; s < 3; ++s)
    for (int c = 0; c < per_subject[s]; ++c) {
      char buf[16];
      std::snprintf(buf, sizeof buf, "%02d_%02d", 10 + s, c + 1);
      cycles.push_back({10 + s, buf, gait_cycle(50 + c, 0.6 * s, 0.02, rng)});
    }
  test::write_cycles_store(store, cycles);
  auto o = options(store, Protocol::FullCycle);
  try {
    run_identify(o);
    FAIL("a single-cycle subject was accepted");
  } catch (const DataError& e) {
    const std::string msg = e.what();
    CHECK(msg.find("subject(s) 12 have a single cycle") != std::string::npos);
    CHECK(msg.find("--skip-ineligible") != std::string::npos);
    CHECK(msg.find("s.h5") != std::string::npos);
  }
  o.params.exclude = {12};
  const IdentifyResult excluded = run_identify(o);
  CHECK(excluded.subjects == std::vector<std::int32_t>{10, 11});
  o.params.exclude = {};
  o.params.skip_ineligible = true;
  const IdentifyResult skipped = run_identify(o);
  CHECK(skipped.subjects == excluded.subjects);
  CHECK(skipped.accuracy == excluded.accuracy);
  CHECK(skipped.tests.size() == excluded.tests.size());

  CHECK(test::run_cli("identify --store " + store + " --exclude '' --b 6 --D 8 --d 8", log) == 3);
  CHECK(test::slurp(log).find("subject(s) 12 have a single cycle") != std::string::npos);
  CHECK(test::run_cli("identify --store " + store + " --exclude '' --b 6 --D 8 --d 8 --skip-ineligible", log) == 0);
  CHECK(test::run_cli("identify --store " + store + " --exclude 12,abc", log) == 2);
}

TEST_CASE("Open-set maths: ROC and EER, threshold at a FAR, CMC, score normalisations", "[identify][openset]") {
  // Worked by hand: accepted when >= t. At t = 3: FRR 0, FAR 1/4 (3.5); at t = 3.5: FRR 1/4, FAR 1/4.
  const Roc r = roc_curve({3, 4, 5, 6}, {1, 2, 3.5, 0});
  CHECK(r.eer == Approx(0.25));
  CHECK(r.eer_threshold == 3.5);
  REQUIRE(r.threshold.size() == 9);  // 8 distinct values and one past the largest
  for (std::size_t i = 1; i < r.threshold.size(); ++i) {
    CHECK(r.far[i] <= r.far[i - 1]);
    CHECK(r.frr[i] >= r.frr[i - 1]);
  }
  CHECK(r.far.back() == 0.0);
  CHECK(r.frr.back() == 1.0);
  const Roc perfect = roc_curve({5, 6}, {1, 2});
  CHECK(perfect.eer == 0.0);
  CHECK(perfect.eer_threshold == 5.0);
  const Roc swapped = roc_curve({1, 2}, {5, 6});
  CHECK(swapped.eer == Approx(1.0));
  CHECK_THROWS(roc_curve({}, {1.0}));
  // At most a quarter of 4 impostors above the threshold: between the largest two.
  CHECK(threshold_at_far({1, 2, 3, 4}, 0.25) == 3.5);
  CHECK(fraction_at_least({1, 2, 3, 4}, threshold_at_far({1, 2, 3, 4}, 0.25)) == 0.25);
  CHECK(fraction_at_least({1, 2, 3, 4}, threshold_at_far({1, 2, 3, 4}, 0.0)) == 0.0);
  CHECK_THROWS_AS(threshold_at_far({1.0}, 1.5), UsageError);
  CHECK(cmc_curve({1, 2, 1, 3}, 3) == std::vector<double>{0.5, 0.75, 1.0});
  const std::vector<double> s{-10, -2, -5};
  CHECK(rank_of(s, 1) == 1);
  CHECK(rank_of(s, 2) == 2);
  CHECK(rank_of(s, 0) == 3);
  const NormalisedScore raw = normalise_scores(s, ScoreNorm::Raw, 2);
  CHECK(raw.best == 1);
  CHECK(raw.statistic == -2.0);
  CHECK(normalise_scores(s, ScoreNorm::Frame, 2).statistic == -1.0);
  CHECK(normalise_scores(s, ScoreNorm::Margin, 2).statistic == 3.0);
  // T-norm: the others' mean -7.5, sd 2.5 (1/n)
  CHECK(normalise_scores(s, ScoreNorm::TNorm, 2).statistic == Approx(2.2));
  const CohortStats cohort{{0, -4, 0}, {1, 2, 1}};
  const NormalisedScore z = normalise_scores(s, ScoreNorm::ZNorm, 2, &cohort);
  CHECK(z.best == 1);  // named by the best raw score, standardised by that model's cohort
  CHECK(z.statistic == 1.0);
  CHECK(normalise_scores(s, ScoreNorm::GNorm, 2, &cohort).statistic == 1.0);
  CHECK_THROWS(normalise_scores(s, ScoreNorm::ZNorm, 2));
  CHECK(parse_score_norm("tnorm") == ScoreNorm::TNorm);
  CHECK_THROWS_AS(parse_score_norm("cnorm"), UsageError);
  // World: the best score minus the query's world-model score; cohort: minus the others' mean.
  const NormalisedScore w = normalise_scores(s, ScoreNorm::World, 2, nullptr, -7.0);
  CHECK(w.best == 1);
  CHECK(w.statistic == 5.0);
  CHECK_THROWS(normalise_scores(s, ScoreNorm::World, 2));  // no world score given
  CHECK(normalise_scores(s, ScoreNorm::Cohort, 2).statistic == 5.5);  // -2 - (-10 - 5) / 2
  CHECK(normalise_scores({-3.0}, ScoreNorm::Cohort, 2).statistic == 0.0);
  CHECK(parse_score_norm("world") == ScoreNorm::World);
}

TEST_CASE("Open-set maths: window statistics and the nested (leave-one-subject-out) calibration",
          "[identify][openset]") {
  // Four windows against three models; the third is outside the query's gallery (NaN).
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const std::vector<double> m{-1, -2, nan, -1, -3, nan, -5, -2, nan, -9, -2, nan};
  std::vector<double> mean;
  const NormalisedScore wm = window_statistic(m, 3, WindowStat::Mean, &mean);
  CHECK(wm.best == 1);  // means -4, -2.25 (the NaN model never wins)
  CHECK(wm.statistic == -2.25);
  CHECK(mean[0] == -4.0);
  CHECK(mean[2] == std::numeric_limits<double>::lowest());
  CHECK(rank_of(mean, 0) == 2);
  const NormalisedScore md = window_statistic(m, 3, WindowStat::Median);
  CHECK(md.best == 1);
  CHECK(md.statistic == -2.0);  // -3 -2 -2 -2
  const NormalisedScore v = window_statistic(m, 3, WindowStat::Vote);
  CHECK(v.best == 1);  // 2 votes each: the larger mean
  CHECK(v.statistic == 0.5);
  // Three windows vote for model 0, whose mean one bad window spoils: vote and mean disagree.
  const std::vector<double> m2{-1, -2, -1, -2, -1, -2, -100, -2};
  CHECK(window_statistic(m2, 2, WindowStat::Vote).best == 0);
  CHECK(window_statistic(m2, 2, WindowStat::Vote).statistic == 0.75);
  CHECK(window_statistic(m2, 2, WindowStat::Mean).best == 1);
  CHECK_THROWS(window_statistic(m2, 3, WindowStat::Mean));
  CHECK_THROWS(window_statistic({}, 2, WindowStat::Mean));
  CHECK(std::string(window_stat_name(WindowStat::Median)) == "win-median");
  // Nested: subject s's queries meet the threshold of the others' genuine and impostor queries.
  // s = 1: the others' EER threshold is 5 (genuine 5, 6 against impostors 4, 3): 10 named, 7 accepted;
  // s = 2: 7 (genuine 10, 6; impostors 7, 3): 5 rejected, 4 rejected; s = 3: 7: 6 rejected, 3 rejected.
  const std::vector<double> g{10, 5, 6}, im{7, 4, 3};
  const std::vector<int> gs{1, 2, 3}, is{1, 2, 3};
  const NestedRates n = nested_rates(g, gs, {1, 1, 1}, im, is, -1);
  REQUIRE(n.valid);
  CHECK(n.genuine_named == Approx(1.0 / 3));
  CHECK(n.impostor_rejected == Approx(2.0 / 3));
  // In sample (one threshold from every query: 6, FAR 1/3 = FRR 1/3) the rates would be 2/3 and 2/3.
  CHECK(roc_curve(g, im).eer_threshold == 6.0);
  CHECK(nested_rates(g, gs, {0, 1, 1}, im, is, -1).genuine_named == 0.0);  // named wrongly
  const NestedRates f = nested_rates(g, gs, {1, 1, 1}, im, is, 0.0);  // above every other impostor
  CHECK(f.genuine_named == Approx(1.0 / 3));
  CHECK(f.impostor_rejected == Approx(2.0 / 3));
  // Subject 1 alone has genuine queries: its complement cannot calibrate.
  CHECK_FALSE(nested_rates({10}, {1}, {1}, im, is, -1).valid);
  CHECK_THROWS(nested_rates(g, {1, 2}, {1, 1, 1}, im, is, -1));
}
TEST_CASE("Full-cycle tests keep every subject's score, stored as [tests x subjects]", "[identify][openset]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_synthetic_store(store, {0.0, 0.4, 0.8}, 4, 0.2);
  const IdentifyResult r = run_identify(options(store, Protocol::FullCycle));
  REQUIRE(r.tests.size() == 12);
  for (const auto& t : r.tests) {
    REQUIRE(t.scores.size() == 3);
    const auto best = std::max_element(t.scores.begin(), t.scores.end());
    CHECK(*best == t.score);
    CHECK(r.subjects[static_cast<std::size_t>(best - t.scores.begin())] == t.predicted);
  }
  const IdentifyResult back = read_identify_result(Store::open_read(store), r.key);
  REQUIRE(back.tests.size() == r.tests.size());
  for (std::size_t i = 0; i < r.tests.size(); ++i) CHECK(back.tests[i].scores == r.tests[i].scores);
  // Windows keep only their best: no score matrix.
  const IdentifyResult w = run_identify(options(store, Protocol::Subseq));
  CHECK(w.tests.front().scores.empty());
  CHECK_FALSE(Store::open_read(store).exists("/identify/" + w.key + "/scores"));
}

TEST_CASE("identify --no-keep-tests stores summaries only and export still reads the group", "[identify][tests]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_synthetic_store(store, {0.0, 0.4, 0.8}, 4, 0.2);
  IdentifyOptions o = options(store, Protocol::FullCycle);
  o.keep_tests = false;
  const IdentifyResult r = run_identify(o);
  REQUIRE(r.tests.size() == 12);  // computed in memory as ever
  {
    const Store st = Store::open_read(store);
    const std::string g = "/identify/" + r.key;
    CHECK(st.read_attr_i64(g, "tests_kept") == 0);
    CHECK(st.read_attr_i64(g, "n_tests") == 12);
    CHECK_FALSE(st.exists(g + "/true"));
    CHECK_FALSE(st.exists(g + "/scores"));
    CHECK(st.read_f64(g + "/confusion").data == std::vector<double>(r.confusion.data(), r.confusion.data() + 9));
    const IdentifyResult back = read_identify_result(st, r.key);
    CHECK(back.test_count() == 12);
    CHECK(back.accuracy == r.accuracy);
  }
  const std::string out = tmp / "csv";
  REQUIRE(test::run_cli("export --store '" + store + "' --out '" + out + "' --what identify") == 0);
  CHECK(std::filesystem::exists(out + "/identify." + r.key + ".confusion.csv"));
  CHECK_FALSE(std::filesystem::exists(out + "/identify." + r.key + ".tests.csv"));
  // The default keeps them, and recomputes the group (identify always does) with them.
  const IdentifyResult again = run_identify(options(store, Protocol::FullCycle));
  const Store st = Store::open_read(store);
  CHECK(st.read_attr_i64("/identify/" + r.key, "tests_kept") == 1);
  CHECK(st.read_i32("/identify/" + r.key + "/predicted").data.size() == 12);
  CHECK(again.accuracy == r.accuracy);
}

TEST_CASE("Open set: a genuine query's whole trial is left out of its subject's model", "[identify][openset][leak]") {
  // Subject 10: trial 10_01 walks like X (2 cycles), 10_02 like X + 1; subject 11 (two trials) like
  // X + 0.8. Trial-disjoint, 10_01's cycles meet a model of 10_02 alone (1 away) and are nearer 11
  // (0.8). Had their trial stayed in the model (mean X + 0.5), or only the tested cycle left it
  // (X + 0.67), they would be named 10. (10_02 is nearer 11 either way: 0.2 against 1 or 0.5.)
  std::mt19937_64 rng(9);
  auto cyc = [&](double offset) {
    RowMatrix p = gait_cycle(52, 0.3, 0.0, rng);
    p.array() += offset;
    return p;
  };
  std::vector<test::SyntheticCycle> cycles;
  for (const auto& [subject, trial, offset] :
       std::vector<std::tuple<int, std::string, double>>{{10, "10_01", 0.0}, {10, "10_02", 1.0}, {11, "11_01", 0.8},
                                                         {11, "11_02", 0.8}})
    for (int k = 0; k < 2; ++k) cycles.push_back({subject, trial, cyc(offset)});
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  test::write_cycles_store(store, cycles);
  OpensetOptions o;
  o.store = store;
  o.sync.b = 36;
  o.sync.D = 8;
  o.sync.scope = SyncScope::Subject;
  o.model.d = 8;
  o.params.d = 8;
  o.params.alpha = 0;
  o.params.covariance = Covariance::Pca;  // the distances above are in the PCA metric
  o.write = false;
  o.windows = true;  // the window statistics' queries too: their windows meet the same models
  o.windows_csv = tmp / "w.csv";
  const OpensetResult r = run_openset(o);
  {
    // --windows-csv: one row per window (F - d + 1 = 45 per cycle) of the 8 genuine and 8
    // leave-one-subject-out cycles; a leave-one-subject-out window's own model is nan.
    std::ifstream in(o.windows_csv);
    std::string line;
    std::getline(in, line);
    CHECK(line == "kind,id,trial,subject,window,score_10,score_11");
    std::size_t rows = 0, own_nan = 0, loso = 0;
    while (std::getline(in, line)) {
      std::vector<std::string> c;
      std::stringstream ss(line);
      for (std::string x; std::getline(ss, x, ',');) c.push_back(x);
      REQUIRE(c.size() == 7);
      ++rows;
      if (c[0] == "loso") {
        ++loso;
        own_nan += std::isnan(std::stod(c[c[3] == "10" ? 5 : 6])) && !std::isnan(std::stod(c[c[3] == "10" ? 6 : 5]));
      }
    }
    CHECK(rows == 16 * 45);
    CHECK(loso == 8 * 45);
    CHECK(own_nan == loso);
  }
  const OpensetLevel& L = r.norms.front().cycle;
  REQUIRE(L.genuine.size() == 8);
  REQUIRE(L.loso.size() == 8);
  REQUIRE(r.windows.size() == kWindowStatNames.size());
  std::vector<std::pair<const OpensetLevel*, std::size_t>> levels{{&L, 8}, {&r.norms.front().trial, 4}};
  for (const auto& w : r.windows) levels.insert(levels.end(), {{&w.cycle, 8}, {&w.trial, 4}});  // 4 trials
  for (const auto& [lv, n] : levels) {
    REQUIRE(lv->genuine.size() == n);
    for (std::size_t i = 0; i < lv->genuine.size(); ++i) {
      INFO(lv->genuine_id[i]);
      const bool first = lv->genuine_id[i].rfind("10_", 0) == 0;
      CHECK(lv->genuine_correct[i] == (first ? 0 : 1));
      CHECK(lv->genuine_rank[i] == (first ? 2 : 1));
      CHECK(lv->genuine_subject[i] == (first ? 10 : 11));
    }
    CHECK(lv->nested.valid);  // two subjects with genuine and impostor queries each
  }
  {
    // The window statistics do not depend on the thread count: bitwise the same with 1 and 2.
    OpensetOptions o1 = o, o2 = o;
    o1.windows_csv = o2.windows_csv = "";
    o1.threads = 1;
    o2.threads = 2;
    const OpensetResult r1 = run_openset(o1), r2 = run_openset(o2);
    REQUIRE(r1.windows.size() == r2.windows.size());
    for (std::size_t k = 0; k < r1.windows.size(); ++k)
      for (const auto& [a, b] : {std::pair{&r1.windows[k].cycle, &r2.windows[k].cycle},
                                 std::pair{&r1.windows[k].trial, &r2.windows[k].trial}}) {
        CHECK(a->genuine == b->genuine);
        CHECK(a->loso == b->loso);
        CHECK(a->threshold == b->threshold);
      }
  }
  // The world model of a query leaves out what its subject's model does: a genuine query's trial,
  // a leave-one-subject-out query's whole subject (a stranger is in no world model either).
  const auto gal = identify_detail::load_gallery(store, o.sync, o.model, o.params, 1, true);
  const Store st = Store::open_read(store);
  const auto trial = st.read_strings("/cycles/trial");
  auto row_of = [&](const std::string& id) {  // "TT_TT cycle k": the k-th cycle of the trial
    const std::string t = id.substr(0, id.find(' '));
    int k = std::stoi(id.substr(id.rfind(' ') + 1));
    for (std::size_t i = 0; i < trial.size(); ++i)
      if (trial[i] == t && k-- == 0) return static_cast<std::int64_t>(i);
    return std::int64_t{-1};
  };
  auto rows_where = [&](auto pred) {
    std::set<std::int64_t> out;
    for (std::size_t i = 0; i < trial.size(); ++i)
      if (pred(trial[i])) out.insert(static_cast<std::int64_t>(i));
    return out;
  };
  const OpensetLevel* raw = nullptr;
  const OpensetLevel* world = nullptr;
  for (const auto& n : r.norms) {
    if (n.norm == ScoreNorm::Raw) raw = &n.cycle;
    if (n.norm == ScoreNorm::World) world = &n.cycle;
  }
  REQUIRE(raw);
  REQUIRE(world);
  for (std::size_t i = 0; i < world->loso.size(); ++i) {
    INFO(world->loso_id[i]);
    const std::int64_t row = row_of(world->loso_id[i]);
    REQUIRE(row >= 0);
    const std::string subj = world->loso_id[i].substr(0, 2);
    const double* x = gal.space->resampled.row(row).data();
    const double without = identify_detail::world_score(
        gal, identify_detail::world_without(gal, rows_where([&](const std::string& t) { return t.rfind(subj, 0) == 0; })), x);
    CHECK(world->loso[i] == Approx(raw->loso[i] - without).epsilon(1e-12));
    CHECK(without != Approx(identify_detail::world_score(gal, *gal.world, x)));  // the leak would differ
  }
  for (std::size_t i = 0; i < world->genuine.size(); ++i) {
    INFO(world->genuine_id[i]);
    const std::int64_t row = row_of(world->genuine_id[i]);
    REQUIRE(row >= 0);
    const std::string t = trial[static_cast<std::size_t>(row)];
    const double without = identify_detail::world_score(
        gal, identify_detail::world_without(gal, rows_where([&](const std::string& u) { return u == t; })),
        gal.space->resampled.row(row).data());
    CHECK(world->genuine[i] == Approx(raw->genuine[i] - without).epsilon(1e-12));
  }
}
TEST_CASE("Open set, covariance model and action: no query is in the variances it is scored with",
          "[identify][openset][leak]") {
  // Under --covariance action every model's distances are weighed by the whole-action model's
  // sigma_t, under model a model of < 2 cycles falls back to it. That action model must leave out
  // what the query's models do: a genuine query's trial (10_01 leaves 10 one cycle, 10_02), a
  // leave-one-subject-out query's whole subject.
  std::mt19937_64 rng(17);
  std::vector<test::SyntheticCycle> cycles;
  for (const auto& [subject, trial, style, n] : std::vector<std::tuple<int, std::string, double, int>>{
           {10, "10_01", 0.0, 2}, {10, "10_02", 0.05, 1}, {11, "11_01", 0.6, 2}, {11, "11_02", 0.65, 2},
           {12, "12_01", 1.2, 2}})
    for (int k = 0; k < n; ++k) cycles.push_back({subject, trial, gait_cycle(52, style, 0.05, rng)});
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  test::write_cycles_store(store, cycles);
  for (const Covariance cov : {Covariance::Model, Covariance::Action}) {
    INFO(covariance_name(cov));
    OpensetOptions o;
    o.store = store;
    o.sync.b = 6;
    o.sync.D = 8;
    o.sync.scope = SyncScope::Subject;
    o.model.d = 8;
    o.params.d = 8;
    o.params.covariance = cov;
    o.world = false;
    o.write = false;
    o.queries_csv = tmp / "q.csv";
    const OpensetResult r = run_openset(o);
    const OpensetLevel& raw = r.norms.front().cycle;
    REQUIRE(r.norms.front().norm == ScoreNorm::Raw);
    CHECK(r.covariance == covariance_name(cov));
    {
      // --queries-csv: one row per cycle query, in the evaluation's order; the best score is the
      // raw statistic, a leave-one-subject-out query's own model is not in its gallery (nan).
      std::ifstream in(o.queries_csv);
      std::string line;
      std::vector<std::vector<std::string>> rows;
      while (std::getline(in, line)) {
        std::vector<std::string> cells;
        std::stringstream ss(line);
        for (std::string c; std::getline(ss, c, ',');) cells.push_back(c);
        rows.push_back(cells);
      }
      REQUIRE(rows.size() == 1 + raw.genuine.size() + raw.loso.size());
      const std::size_t S = r.subjects.size();
      CHECK(rows[0].size() == 6 + S + static_cast<std::size_t>(6 * 52));  // b = 6, F = the longest cycle, 52
      CHECK(rows[0][6] == "score_10");
      for (std::size_t i = 1; i < rows.size(); ++i) {
        REQUIRE(rows[i].size() == rows[0].size());
        const bool genuine = i <= raw.genuine.size();
        const std::size_t k = genuine ? i - 1 : i - 1 - raw.genuine.size();
        CHECK(rows[i][0] == (genuine ? "genuine" : "loso"));
        CHECK(rows[i][1] == (genuine ? raw.genuine_id[k] : raw.loso_id[k]));
        double top = -std::numeric_limits<double>::infinity();
        for (std::size_t j = 0; j < S; ++j) {
          const double v = std::stod(rows[i][6 + j]);
          if (!genuine && r.subjects[j] == std::stoi(rows[i][3])) CHECK(std::isnan(v));
          if (!std::isnan(v)) top = std::max(top, v);
        }
        CHECK(top == (genuine ? raw.genuine[k] : raw.loso[k]));
      }
    }
    const auto g = identify_detail::load_gallery(store, o.sync, o.model, o.params, 1);
    const auto& ctx = g.ctx;
    const auto& sp = *g.space;
    auto rows_where = [&](auto pred) {
      std::set<std::int64_t> out;
      for (std::size_t i = 0; i < ctx.trial.size(); ++i)
        if (pred(i)) out.insert(static_cast<std::int64_t>(i));
      return out;
    };
    // The best score of cycle `row` against the gallery, every 1/c from `action`; subject s's
    // model replaced by `own` (nullptr: dropped, leave-one-subject-out).
    auto best = [&](std::int64_t row, int s, const ActionModel* own,
                    const ActionModel& action) {
      std::vector<identify_detail::ScoredModel> models;
      for (const auto& sm : g.models) {
        const ActionModel* m = sm.subject == s ? own : sm.model;
        if (m) models.push_back({sm.subject, m, identify_detail::inverse_variance(ctx, sp, *m, &action)});
      }
      return identify_detail::score_full_cycle(ctx, sp, sp.resampled.row(row).data(), models).score;
    };
    // 10_01's two cycles: 10's model is 10_02's single cycle (the fallback to the action model).
    const std::set<std::int64_t> t1 = rows_where([&](std::size_t i) { return ctx.trial[i] == "10_01"; });
    const identify_detail::Rows& rows10 = sp.members.at(10);
    const ActionModel m10 = identify_detail::model_without(ctx, sp, sp.dist.at(10), rows10, t1);
    REQUIRE(m10.n_cycles == 1);
    const ActionModel act = identify_detail::world_without(g, t1);
    int checked = 0;
    for (std::size_t i = 0; i < raw.genuine.size(); ++i) {
      if (raw.genuine_id[i].rfind("10_01 cycle ", 0) != 0) continue;
      INFO(raw.genuine_id[i]);
      const std::int64_t row = *std::next(t1.begin(), std::stoi(raw.genuine_id[i].substr(12)));
      CHECK(raw.genuine[i] == Approx(best(row, 10, &m10, act)).epsilon(1e-12));
      CHECK(raw.genuine[i] != Approx(best(row, 10, &m10, *g.action)).epsilon(1e-9));  // the leak would differ
      ++checked;
    }
    CHECK(checked == 2);
    if (cov != Covariance::Action) continue;  // under model, full models (>= 2 cycles) use their own sigma_t
    for (std::size_t i = 0; i < raw.loso.size(); ++i) {
      INFO(raw.loso_id[i]);
      const std::string t = raw.loso_id[i].substr(0, 5);
      const int s = std::stoi(t.substr(0, 2));
      const std::set<std::int64_t> own = rows_where([&](std::size_t k) { return ctx.trial[k] == t; });
      const std::int64_t row = *std::next(own.begin(), std::stoi(raw.loso_id[i].substr(12)));
      const ActionModel without = identify_detail::world_without(
          g, rows_where([&](std::size_t k) { return ctx.subject[k] == s; }));
      CHECK(raw.loso[i] == Approx(best(row, s, nullptr, without)).epsilon(1e-12));
      CHECK(raw.loso[i] != Approx(best(row, s, nullptr, *g.action)).epsilon(1e-9));
    }
  }
}

// --- the honest protocols (issue 17) -----------------------------------------------------------

namespace {

/// Subject 10: trial 10_01 = two cycles walking like X, trial 10_02 = one like X + 1; subject
/// 11: trials 11_01, 11_02, one cycle each like X + 0.8; subject 12: one trial (12_01) like X +
/// 3. Scored against models without it, a 10_01 cycle is nearer 11 (0.8 < 1); had its trial (its
/// sibling, or for xformat the AMC reading of the same trial) leaked into 10's model, it would be
/// named 10. Speeds: 10_01 is 10's slower trial, 11_01 is 11's.
void write_leak_store(const std::string& path, bool with_xformat) {
  std::mt19937_64 rng(9);
  const RowMatrix base = gait_cycle(52, 0.3, 0.0, rng);
  auto cyc = [&](double offset) {
    RowMatrix p = base;
    p.array() += offset;
    return p;
  };
  test::write_cycles_store(path, {{10, "10_01", cyc(0.0)},
                                  {10, "10_01", cyc(0.0)},
                                  {10, "10_02", cyc(1.0)},
                                  {11, "11_01", cyc(0.8)},
                                  {11, "11_02", cyc(0.8)},
                                  {12, "12_01", cyc(3.0)}});
  StoreWriter w(path, producer_string());
  const std::pair<const char*, double> speeds[] = {{"10_01", 1.0}, {"10_02", 1.4}, {"11_01", 1.2},
                                                   {"11_02", 1.3}, {"12_01", 1.1}};
  for (const auto& [t, v] : speeds) {
    const std::string g = std::string("/trials/") + t;
    w.create_group(g);
    w.set_attr(g, "subject", static_cast<std::int64_t>(std::stoi(std::string(t).substr(0, 2))));
    w.write(g + "/gait/strides/side", std::vector<std::string>{"left", "right"});
    w.write(g + "/gait/strides/start", std::vector<std::int64_t>{0, 10});
    w.write(g + "/gait/strides/stop", std::vector<std::int64_t>{50, 60});
    w.write(g + "/gait/strides/speed", std::vector<double>{v, v});
  }
  if (with_xformat) {  // BVH readings of 12_01 (not testable: one trial), 10_01 (like X), 11_02 (X + 0.8)
    const RowMatrix z = cyc(3.0), a = cyc(0.0), b = cyc(0.8);
    RowMatrix all(z.rows() + a.rows() + b.rows(), a.cols());
    all << z, a, b;
    w.create_group("/xformat");
    w.write("/xformat/trial", std::vector<std::string>{"12_01", "10_01", "11_02"});
    w.write("/xformat/format", std::vector<std::string>{"bvh", "bvh", "bvh"});
    w.write("/xformat/source", std::vector<std::string>{"12_01.bvh", "10_01.bvh", "11_02.bvh"});
    w.write("/xformat/subject", std::vector<std::int32_t>{12, 10, 11});
    w.write("/xformat/index", std::vector<std::int32_t>{0, 0, 0});
    w.write("/xformat/start", std::vector<std::int64_t>{0, 0, 0});
    w.write("/xformat/stop", std::vector<std::int64_t>{z.rows() - 1, a.rows() - 1, b.rows() - 1});
    w.write("/xformat/offset", std::vector<std::int64_t>{0, z.rows(), z.rows() + a.rows(), all.rows()});
    w.write("/xformat/postures", all);
  }
  w.commit();
}

IdentifyOptions leak_options(const std::string& store, Holdout h) {
  auto o = options(store, Protocol::FullCycle, 0.0);
  o.sync.b = 36;
  o.params.holdout = h;
  return o;
}

}  // namespace

TEST_CASE("Honest protocols: no test data enters a model it is tested on", "[identify][leak][honest]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_leak_store(store, true);
  const Store st = Store::open_read(store);
  const auto trial = st.read_strings("/cycles/trial");

  SECTION("trial-disjoint: a tested cycle's trial is not in its model") {
    const IdentifyResult r = run_identify(leak_options(store, Holdout::Trial));
    REQUIRE(r.tests.size() == 5);  // 12 has a single trial: a candidate, never tested
    CHECK(r.subjects == std::vector<std::int32_t>{10, 11, 12});
    CHECK(r.not_testable == std::vector<std::int32_t>{12});
    REQUIRE(r.not_testable_reason.size() == 1);
    CHECK(r.not_testable_reason[0] == "a single trial (12_01)");
    for (const auto& t : r.tests)
      if (trial[static_cast<std::size_t>(t.cycle)] == "10_01") CHECK(t.predicted == 11);  // 10 if the sibling leaked
    // The paper's protocol keeps the sibling: the same cycles are named 10 there.
    auto paper = leak_options(store, Holdout::Cycle);
    paper.params.exclude = {12};
    for (const auto& t : run_identify(paper).tests)
      if (trial[static_cast<std::size_t>(t.cycle)] == "10_01") CHECK(t.predicted == 10);
  }
  SECTION("speed-stratified: the slower trials are tested against models of the faster ones only") {
    const IdentifyResult r = run_identify(leak_options(store, Holdout::Speed));
    std::set<std::string> tested;
    for (const auto& t : r.tests) tested.insert(trial[static_cast<std::size_t>(t.cycle)]);
    CHECK(tested == std::set<std::string>{"10_01", "11_01"});
    for (const auto& t : r.tests)
      if (trial[static_cast<std::size_t>(t.cycle)] == "10_01") CHECK(t.predicted == 11);  // 10 if 10_01 leaked
    CHECK(r.not_testable == std::vector<std::int32_t>{12});
    CHECK(r.key.find("_holdspeed") != std::string::npos);
  }
  SECTION("cross-format: a second-format reading is tested against models without its trial's AMC cycles") {
    const IdentifyResult r = run_identify(leak_options(store, Holdout::Xformat));
    REQUIRE(r.tests.size() == 2);
    CHECK(r.test_cycles == "/xformat");
    CHECK(r.tests[0].cycle == 1);  // rows of /xformat (row 0, S12's reading, is not tested)
    CHECK(r.tests[1].cycle == 2);
    CHECK(r.tests[0].true_subject == 10);
    CHECK(r.tests[0].predicted == 11);  // 10 if the AMC reading of 10_01 were in 10's model
    CHECK(r.tests[1].true_subject == 11);
    CHECK(r.tests[1].predicted == 11);
    // Stored and read back with the not-testable subjects and where the test rows point.
    const IdentifyResult back = read_identify_result(Store::open_read(store), r.key);
    CHECK(back.not_testable == r.not_testable);
    CHECK(back.not_testable_reason == r.not_testable_reason);
    CHECK(back.test_cycles == "/xformat");
    CHECK(back.mean_class_accuracy == r.mean_class_accuracy);
    CHECK(r.mean_class_accuracy == 0.5);  // the mean over the tested subjects 10 (0%) and 11 (100%)
  }
  SECTION("--skip-ineligible leaves the not-testable subjects out of the gallery too") {
    auto o = leak_options(store, Holdout::Trial);
    o.params.skip_ineligible = true;
    const IdentifyResult r = run_identify(o);
    CHECK(r.subjects == std::vector<std::int32_t>{10, 11});
    CHECK(r.not_testable == std::vector<std::int32_t>{12});
  }
}

TEST_CASE("Methods lda, lda-nn, nn: no test data in the projection or the gallery it is scored against",
          "[identify][leak][honest][discriminant]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_leak_store(store, true);
  const Store st = Store::open_read(store);
  const auto trial = st.read_strings("/cycles/trial");
  for (Method m : {Method::Lda, Method::LdaNn, Method::Nn}) {
    INFO(method_name(m));
    auto o = leak_options(store, Holdout::Trial);
    o.params.method = m;
    const IdentifyResult r = run_identify(o);
    REQUIRE(r.tests.size() == 5);
    CHECK(r.key.find(std::string("_m") + method_name(m)) != std::string::npos);
    for (const auto& t : r.tests) {
      REQUIRE(t.scores.size() == 3);  // every candidate scored: 10, 11, 12
      // A 10_01 cycle is X: without its sibling, 11 (X + 0.8) is nearer than 10's 10_02 (X + 1).
      if (trial[static_cast<std::size_t>(t.cycle)] == "10_01") CHECK(t.predicted == 11);  // 10 if it leaked
    }
    // The paper's protocol keeps the sibling: named 10 (nn, lda-nn at distance 0; lda: 10's mean
    // X + 0.5 against 11's X + 0.8).
    auto paper = leak_options(store, Holdout::Cycle);
    paper.params.exclude = {12};
    paper.params.method = m;
    for (const auto& t : run_identify(paper).tests)
      if (trial[static_cast<std::size_t>(t.cycle)] == "10_01") CHECK(t.predicted == 10);
    // Cross-format: the BVH reading of 10_01 meets no AMC cycle of 10_01.
    auto xf = leak_options(store, Holdout::Xformat);
    xf.params.method = m;
    const IdentifyResult x = run_identify(xf);
    REQUIRE(x.tests.size() == 2);
    CHECK(x.tests[0].true_subject == 10);
    CHECK(x.tests[0].predicted == 11);
    // Stored with its method and read back.
    const IdentifyResult back = read_identify_result(Store::open_read(store), r.key);
    CHECK(back.params.method == m);
    CHECK(back.accuracy == r.accuracy);
  }
  // The default stays the paper's, with the key and stored group of before.
  const IdentifyResult mean = run_identify(leak_options(store, Holdout::Trial));
  for (const char* suffix : {"_mlda", "_mnn", "_mmean"}) CHECK(mean.key.find(suffix) == std::string::npos);
  CHECK(read_identify_result(Store::open_read(store), mean.key).params.method == Method::Mean);
  auto sub = leak_options(store, Holdout::Trial);
  sub.params.method = Method::Lda;
  sub.params.protocol = Protocol::Subseq;
  CHECK_THROWS_AS(run_identify(sub), UsageError);
}

TEST_CASE("Honest protocols: clear errors", "[identify][honest][errors]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5", log = tmp / "log";
  write_leak_store(store, false);
  try {
    run_identify(leak_options(store, Holdout::Xformat));
    FAIL("xformat without /xformat was accepted");
  } catch (const DataError& e) {
    CHECK(std::string(e.what()).find("ingest-xformat") != std::string::npos);
  }
  auto o = leak_options(store, Holdout::Speed);
  o.params.protocol = Protocol::KFold;
  CHECK_THROWS_AS(run_identify(o), UsageError);
  CHECK(test::run_cli("identify --store " + store + " --exclude '' --b 6 --D 8 --d 8 --holdout speed", log) == 0);
  CHECK(test::slurp(log).find("not testable") != std::string::npos);
  CHECK(test::run_cli("identify --store " + store + " --exclude 12 --b 6 --D 8 --d 8 --compare", log) == 0);
  const std::string out = test::slurp(log);
  CHECK(out.find("speed-stratified") != std::string::npos);
  CHECK(out.find("trial-disjoint") != std::string::npos);
  CHECK(out.find("xformat") == std::string::npos);  // no /xformat in this store
}

TEST_CASE("Honest protocols on the paper set: who is testable, and cross-format tests only second-format cycles",
          "[identify][honest][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string store = tmp / "p.h5";
  copy_store(test::paper_store(), store);
  REQUIRE(test::run_cli("ingest-xformat --store " + store + " --data " + test::data_dir()) == 0);
  IdentifyOptions o;
  o.store = store;
  o.params.holdout = Holdout::Trial;
  const IdentifyResult trial = run_identify(o, false);
  CHECK(trial.subjects.size() == 11);  // every subject but S55 stays a candidate
  CHECK(trial.not_testable == std::vector<std::int32_t>{5, 12, 43, 49});
  o.params.holdout = Holdout::Xformat;
  const IdentifyResult xf = run_identify(o, false);
  const Store st = Store::open_read(store);
  const auto xsubject = st.read_i32("/xformat/subject").data;
  std::set<std::int32_t> tested;
  std::size_t expected = 0;
  for (std::int32_t s : xsubject) expected += s == 2 || s == 7 || s == 8;
  CHECK(xf.tests.size() == expected);  // every BVH/C3D cycle of S02, S07, S08, once
  for (const auto& t : xf.tests) {
    REQUIRE(t.cycle >= 0);
    REQUIRE(static_cast<std::size_t>(t.cycle) < xsubject.size());
    CHECK(xsubject[static_cast<std::size_t>(t.cycle)] == t.true_subject);
    tested.insert(t.true_subject);
  }
  CHECK(tested == std::set<std::int32_t>{2, 7, 8});  // S05, S12: one trial; S16 and the rest: no BVH/C3D
  CHECK(xf.accuracy > 0.5);                          // far above chance (1/11)
}

TEST_CASE("Fusion: one decision per query trial, no test trial in its model, under every honest holdout",
          "[identify][fusion][leak][honest]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_leak_store(store, true);
  auto tally = [](const IdentifyResult& r) {
    std::map<std::string, std::pair<int, int>> out;  // trial -> (tests, predicted)
    for (const auto& t : r.trials) out[t.trial] = {t.tests, t.predicted};
    return out;
  };
  for (Fusion f : {Fusion::Sum, Fusion::Vote}) {
    INFO(fusion_name(f));
    auto o = leak_options(store, Holdout::Trial);
    o.params.fusion = f;
    const IdentifyResult r = run_identify(o);
    CHECK(r.key.find(std::string("_f") + fusion_name(f)) != std::string::npos);
    const auto t = tally(r);
    REQUIRE(t.size() == 4);  // 10_01 (two cycles), 10_02, 11_01, 11_02; 12 is not testable
    CHECK(t.at("10_01") == std::pair<int, int>{2, 11});  // 10 if the sibling had stayed in 10's model
    CHECK(t.at("10_02").first == 1);
    // The per-test results are those of --fusion none, whose key has no fusion part.
    auto none = leak_options(store, Holdout::Trial);
    const IdentifyResult n = run_identify(none);
    CHECK(n.key.find("_f") == std::string::npos);
    CHECK(n.trials.empty());
    REQUIRE(n.tests.size() == r.tests.size());
    for (std::size_t i = 0; i < n.tests.size(); ++i) CHECK(n.tests[i].predicted == r.tests[i].predicted);
    double correct = 0;
    for (const auto& tr : r.trials) correct += tr.predicted == tr.true_subject;
    CHECK(r.trial_accuracy == Approx(correct / static_cast<double>(r.trials.size())));
    // Stored and read back.
    const IdentifyResult back = read_identify_result(Store::open_read(store), r.key);
    CHECK(back.params.fusion == f);
    REQUIRE(back.trials.size() == r.trials.size());
    for (std::size_t i = 0; i < r.trials.size(); ++i) {
      CHECK(back.trials[i].trial == r.trials[i].trial);
      CHECK(back.trials[i].predicted == r.trials[i].predicted);
      CHECK(back.trials[i].scores == r.trials[i].scores);
      CHECK(back.trials[i].votes == r.trials[i].votes);
    }
    CHECK(back.trial_confusion == r.trial_confusion);
    CHECK(back.trial_mean_class_accuracy == r.trial_mean_class_accuracy);

    o.params.holdout = Holdout::Speed;  // the slower trials only
    const auto sp = tally(run_identify(o));
    CHECK(sp.size() == 2);
    CHECK(sp.at("10_01") == std::pair<int, int>{2, 11});  // 10 if 10_01 had stayed in 10's model
    CHECK(sp.count("11_01") == 1);
    o.params.holdout = Holdout::Xformat;  // readings: trial:format
    const auto xf = tally(run_identify(o));
    CHECK(xf.size() == 2);
    CHECK(xf.at("10_01:bvh") == std::pair<int, int>{1, 11});  // 10 if 10_01's AMC cycles were in 10's model
    CHECK(xf.at("11_02:bvh").second == 11);

    // Windows: every window of every cycle of the trial is one test of its trial.
    auto w = leak_options(store, Holdout::Trial);
    w.params.protocol = Protocol::SubseqAll;
    w.params.fusion = f;
    const IdentifyResult rw = run_identify(w);
    const auto tw = tally(rw);
    const int W = rw.sync.F - w.params.d + 1;
    CHECK(tw.at("10_01").first == 2 * W);
    CHECK(tw.at("10_01").second == 11);
    for (const auto& test : rw.tests) CHECK(test.scores.empty());  // only the trials' vectors are kept
    for (const auto& tr : rw.trials) CHECK(tr.scores.size() == 3);

    // Per cycle: one decision per test cycle from its windows, under the paper's holdout too.
    w.params.fusion_unit = FusionUnit::Cycle;
    const IdentifyResult rc = run_identify(w);
    CHECK(rc.trials.size() == 5);
    for (const auto& tr : rc.trials) CHECK(tr.tests == W);
    CHECK(tally(rc).at("10_01@0").second == 11);
    CHECK(rc.key.find(std::string("_f") + fusion_name(f) + "cycle") != std::string::npos);
    w.params.holdout = Holdout::Cycle;
    w.params.exclude = {12};
    const IdentifyResult pc = run_identify(w);
    CHECK(pc.trials.size() == 5);
    CHECK(tally(pc).at("10_01@0").second == 10);  // its sibling is in 10's model here
    w.params.protocol = Protocol::FullCycle;  // a full cycle has no windows to fuse
    CHECK_THROWS_AS(run_identify(w), UsageError);

    // The paper's holdout keeps a trial's other cycles in the models: refused.
    auto paper = leak_options(store, Holdout::Cycle);
    paper.params.fusion = f;
    CHECK_THROWS_AS(run_identify(paper), UsageError);
  }
}

TEST_CASE("Fusion gives bitwise the same trial decisions for --threads 1 and 2", "[identify][fusion][determinism]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_synthetic_store(store, {0.0, 0.2, 0.4}, 5, 0.1);
  for (Protocol p : {Protocol::FullCycle, Protocol::Subseq, Protocol::SubseqAll})
    for (Fusion f : {Fusion::Sum, Fusion::Vote}) {
      INFO(protocol_name(p) << " " << fusion_name(f));
      auto o = options(store, p);
      o.params.holdout = Holdout::Trial;
      o.params.fusion = f;
      o.threads = 1;
      const IdentifyResult a = run_identify(o);
      o.threads = 2;
      const IdentifyResult b = run_identify(o);
      REQUIRE(a.trials.size() == b.trials.size());
      REQUIRE(!a.trials.empty());
      for (std::size_t i = 0; i < a.trials.size(); ++i) {
        CHECK(a.trials[i].trial == b.trials[i].trial);
        CHECK(a.trials[i].predicted == b.trials[i].predicted);
        CHECK(a.trials[i].scores == b.trials[i].scores);
        CHECK(a.trials[i].votes == b.trials[i].votes);
      }
      CHECK(a.trial_confusion == b.trial_confusion);
    }
}
