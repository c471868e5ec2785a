#pragma once
// Open-set identification maths (method.md "Open-set identification"): score normalisations of
// one query's scores against every enrolled model, ROC/DET curves and the equal error rate of
// genuine against impostor queries, a threshold at a false-accept rate, and the CMC curve.
// Pure functions on numbers: no store, no models.
#include <cstddef>
#include <string>
#include <vector>

#include "engine/enum_names.hpp"

namespace gaitflow {

/// How a query's scores s_1..s_S (log similarities, one per enrolled model) become the one
/// statistic compared with the threshold, and which model names the query.
enum class ScoreNorm {
  Raw,     ///< the best score max_k s_k (the paper's similarity)
  Frame,   ///< the best score per posture, max_k s_k / F (F postures per resampled cycle)
  Margin,  ///< the best score minus the second best, s_(1) - s_(2)
  ZNorm,   ///< (s_b - mu_b) / sd_b of the best model b: mu_b, sd_b of its impostor cohort's scores
  TNorm,   ///< the best score standardised by the query's scores against the other models
  GNorm,   ///< (s_b - mu_b) / sd_b of the best model b: mu_b, sd_b of its own subject's genuine
           ///< (trial-disjoint) scores, i.e. how typical the query is of that model's genuine queries
  World,   ///< s_b - s_W: the best score minus the query's score against a world (background)
           ///< model W of all training subjects' cycles, as in speaker verification's UBM
           ///< log-likelihood ratio: the query's own "typicality" cancels
  Cohort,  ///< s_b - mean_{k != b} s_k: the world model's score replaced by the mean of the query's
           ///< scores against the other (cohort) models, the log of their likelihoods' geometric mean
};
inline constexpr EnumTable<ScoreNorm, 8> kScoreNormNames{{{ScoreNorm::Raw, "raw"},
                                                          {ScoreNorm::Frame, "frame"},
                                                          {ScoreNorm::Margin, "margin"},
                                                          {ScoreNorm::ZNorm, "znorm"},
                                                          {ScoreNorm::TNorm, "tnorm"},
                                                          {ScoreNorm::GNorm, "gnorm"},
                                                          {ScoreNorm::World, "world"},
                                                          {ScoreNorm::Cohort, "cohort"}}};
const char* score_norm_name(ScoreNorm n);
ScoreNorm parse_score_norm(const std::string& s);  // throws UsageError

/// Z-norm statistics per model (same order as the scores): mean and standard deviation of the
/// scores of cohort (impostor) cycles against that model.
struct CohortStats {
  std::vector<double> mean, sd;
};

/// One query's decision statistic and the index of the model it names (always the best raw
/// score: naming by the largest z-score was measured worse, docs/method.md).
struct NormalisedScore {
  double statistic = 0;
  int best = -1;  ///< index into the scores (-1 when there are none)
};

/// Normalises the S scores of one query. `frames`: F (ScoreNorm::Frame). `cohort`: required for
/// ZNorm and GNorm (their statistics; sd floored at 1e-12). Margin and TNorm need S >= 2 (S = 1: margin 0, tnorm 0).
NormalisedScore normalise_scores(const std::vector<double>& scores, ScoreNorm norm, int frames,
                                 const CohortStats* cohort = nullptr);
/// The same with the query's score against the world model, `world` (ScoreNorm::World; a
/// non-finite `world` there throws std::invalid_argument). Cohort needs S >= 2 (S = 1: 0).
NormalisedScore normalise_scores(const std::vector<double>& scores, ScoreNorm norm, int frames,
                                 const CohortStats* cohort, double world);

/// The rank (1 = best) of the score at index `truth` among `scores`; ties count against it.
int rank_of(const std::vector<double>& scores, std::size_t truth);

/// A ROC/DET curve: a query is accepted when its statistic >= threshold. Points in ascending
/// threshold order (false accepts falling, false rejects rising), one per distinct statistic.
struct Roc {
  std::vector<double> threshold, far, frr;
  double eer = 0;            ///< equal error rate (linear interpolation where FAR and FRR cross)
  double eer_threshold = 0;  ///< the threshold at the crossing (the first point with FAR <= FRR)
};
/// Throws std::invalid_argument when either list is empty.
Roc roc_curve(const std::vector<double>& genuine, const std::vector<double>& impostor);

/// The smallest threshold (a midpoint between impostor statistics) at which at most a fraction
/// `far` of the impostors are accepted.
double threshold_at_far(const std::vector<double>& impostor, double far);

/// Fraction of `values` >= threshold.
double fraction_at_least(const std::vector<double>& values, double threshold);

/// CMC: entry r-1 = fraction of ranks <= r, r = 1..max_rank.
std::vector<double> cmc_curve(const std::vector<int>& ranks, int max_rank);

/// An open-set statistic of a query's windows of d postures (a cycle's, or every window of a
/// trial's cycles), each scored against every model (its best over the model's phases): the
/// evidence fused over the windows rather than one full-cycle score (method.md "Open-set
/// identification", issue 17).
enum class WindowStat {
  Mean,    ///< named by the largest mean window score (sum fusion); the statistic is that mean
  Median,  ///< named as Mean; the statistic is the median of the windows' scores against it
  Vote,    ///< named by the most windows (ties: the larger mean); the statistic is their share
};
inline constexpr EnumTable<WindowStat, 3> kWindowStatNames{
    {{WindowStat::Mean, "win-mean"}, {WindowStat::Median, "win-median"}, {WindowStat::Vote, "win-vote"}}};
const char* window_stat_name(WindowStat w);

/// The statistic and named model (index into the S columns) of the windows `m` [W x S] row-major;
/// NaN entries (a model outside the query's gallery) never win and count as the lowest score.
/// `mean` receives the mean window score per model (NaN columns: the lowest double), the vector
/// the rank of the true model is taken in. Throws std::invalid_argument unless m.size() is a
/// positive multiple of S.
NormalisedScore window_statistic(const std::vector<double>& m, std::size_t S, WindowStat stat,
                                 std::vector<double>* mean = nullptr);

/// Rates at a threshold learnt without the tested subject (nested calibration): for each subject
/// s, the threshold is calibrated on the genuine and impostor statistics of the other subjects
/// only (at their equal error rate, or, with far >= 0, at that false-accept rate of their
/// impostors) and applied to s's queries. An impostor's subject is the query's true subject (a
/// leave-one-subject-out impostor), not the model it is named by.
struct NestedRates {
  double genuine_named = 0;      ///< genuine queries at or above their threshold and named right
  double impostor_rejected = 0;  ///< impostor queries below their threshold
  bool valid = false;            ///< false: some subject's complement had no genuine or no impostor query
};
NestedRates nested_rates(const std::vector<double>& genuine, const std::vector<int>& genuine_subject,
                         const std::vector<char>& genuine_correct, const std::vector<double>& impostor,
                         const std::vector<int>& impostor_subject, double far);

}  // namespace gaitflow
