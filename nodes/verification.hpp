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

}  // namespace gaitflow
