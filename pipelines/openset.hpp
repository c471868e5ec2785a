#pragma once
// Open-set identification (method.md "Open-set identification"; issue 17): the enrolled gallery
// (every subject of the training set with >= 2 cycles) against genuine queries (trial-disjoint:
// the query's whole trial is left out of its subject's model), impostor queries (leave one
// subject out: a subject's cycles scored against the other subjects' models) and strangers
// (trials of subjects never enrolled). Per score normalisation: the ROC/DET curve, the equal
// error rate, the CMC curve (rank 1..5), the score distributions, and a threshold calibrated on
// the training data alone (genuine vs leave-one-subject-out impostors: at the EER or at a
// false-accept rate), stored under /openset/<key> for `identify --query` to use by default.
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "engine/messages.hpp"
#include "nodes/verification.hpp"
#include "pipelines/identify.hpp"

namespace gaitflow {

/// The normalisation `identify --query` and `train` use unless told otherwise: the one with the
/// lowest equal error rate on the paper set (docs/method.md, measured with `gaitflow openset`).
inline constexpr ScoreNorm kDefaultScoreNorm = ScoreNorm::Raw;

/// The covariance of open-set use (`identify --query`, `train`'s calibration, `openset`) unless
/// told otherwise: each model's own σ_t² (docs/method.md "Open-set identification": EER 9.0%
/// against pca's 11.7% on the paper gallery, 11.3% against 33.5% on the second, every stranger
/// trial `unknown` at the stored threshold against 80%; closed-set naming one cycle in 111 worse).
/// The protocols (`identify`, `sweep`, `paper`) keep the paper's pca.
inline constexpr Covariance kQueryCovariance = Covariance::Model;
/// IdentifyParams with the open-set covariance.
inline IdentifyParams open_set_params() {
  IdentifyParams p;
  p.covariance = kQueryCovariance;
  return p;
}

struct OpensetOptions {
  std::string store;
  SyncParams sync;
  ModelOptions model;
  IdentifyParams params = open_set_params();  ///< alpha, d, covariance are used
  std::vector<std::string> strangers;  ///< files or directories of never-enrolled subjects' trials
  Format format = Format::Auto;
  std::string markers = kQueryMarkers;  ///< the marker set of C3D strangers and cross-format trials
  ScoreNorm norm = kDefaultScoreNorm;  ///< the stored default
  double far = -1;                     ///< < 0: thresholds at the EER; else at this false-accept rate
  bool write = true;                   ///< store /openset/<key>
  int threads = 0;
  /// Files or directories of training trials in another format (e.g. the cgspeed BVH of AMC
  /// trials): cross-format genuine (trial left out) and leave-one-subject-out queries, which
  /// calibrate a threshold per format for queries in that format.
  std::vector<std::string> cross_format;
  /// Evaluate (and store) ScoreNorm::World too: needs the all-scope sync (computed if missing) and
  /// a world model relearnt per genuine trial and per left-out subject. `train`'s calibration
  /// leaves it out (so `train` costs what it did); `openset` evaluates it.
  bool world = true;
  /// Non-empty: write every cycle query (genuine, leave-one-subject-out, stranger; the training
  /// format's) to this CSV: its kind, id, trial, subject, score against every enrolled model (NaN:
  /// not in its gallery), world score and its resampled cycle in the PCA metric (F*b values,
  /// coordinate k scaled by 1/sqrt(lambda_k)), for analyses outside gaitflow
  /// (scripts/openset_stats.py; docs/method.md "Open-set identification").
  std::string queries_csv;
  /// Score every cycle query's windows of d postures too (score_windows_all: each window's best
  /// over every model's phases, against the models its cycle is scored with).
  bool windows = false;
  /// Non-empty: write those window scores, one row per window (kind, id, trial, subject, window,
  /// score against every enrolled model; NaN: not in its gallery).
  std::string windows_csv;
};

/// One decision level (single cycles, or trials: the mean of their cycles' score vectors).
struct OpensetLevel {
  std::vector<double> genuine, loso, stranger;  ///< the statistic of every query
  std::vector<std::string> genuine_id, loso_id, stranger_id;  ///< the query (trial, or "trial cycle k")
  std::vector<int> genuine_subject, loso_subject;  ///< the query's true subject
  std::vector<char> genuine_correct;  ///< the genuine query's best model is its subject
  std::vector<int> genuine_rank;      ///< rank of its subject's model (1 = best)
  Roc roc;           ///< genuine vs every impostor (leave-one-subject-out and strangers)
  Roc roc_training;  ///< genuine vs leave-one-subject-out only (what calibrates)
  double threshold = 0;  ///< calibrated on the training data alone (roc_training, or --far)
  std::vector<double> cmc;  ///< rank 1..5
  /// With `threshold`: fractions of strangers / leave-one-subject-out queries rejected
  /// (`unknown`) and of genuine queries accepted and named correctly.
  double stranger_rejected = 0, loso_rejected = 0, genuine_named = 0;
  /// The genuine named and leave-one-subject-out rejected at a threshold calibrated without the
  /// query's subject (nested_rates): out of sample for every query, as a stranger's rate is.
  NestedRates nested;
};

struct OpensetNorm {
  ScoreNorm norm = ScoreNorm::Raw;
  OpensetLevel cycle, trial;
  /// Per other format (--cross-format): its genuine and leave-one-subject-out queries, and the
  /// strangers in that format.
  std::map<std::string, OpensetLevel> cycle_by_format, trial_by_format;
};

/// The open-set evaluation of a window statistic (OpensetOptions::windows).
struct OpensetWindows {
  WindowStat stat = WindowStat::Mean;
  OpensetLevel cycle, trial;  ///< a cycle's windows; every window of a trial's cycles
};

struct OpensetResult {
  std::string key;                 ///< /openset/<key> (the gallery's scoring key)
  std::vector<std::int32_t> subjects;  ///< enrolled
  std::vector<OpensetNorm> norms;  ///< every normalisation, kScoreNormNames order
  std::vector<OpensetWindows> windows;  ///< every window statistic (OpensetOptions::windows), kWindowStatNames order
  ScoreNorm default_norm = kDefaultScoreNorm;
  std::string calibration;  ///< "eer" or "far=<x>"
  std::vector<std::string> formats;  ///< the training data's formats
  std::vector<std::string> skipped;  ///< stranger paths skipped, with why
  CohortStats cohort;                ///< Z-norm statistics of every model over all enrolled cycles
  CohortStats genuine_cohort;        ///< G-norm statistics: every model's genuine scores
  std::string covariance;            ///< the covariance the scores were computed with
  double seconds = 0;
};

OpensetResult run_openset(const OpensetOptions& opt);

/// The threshold `identify --query` uses by default (read from /openset/<key>/<norm>).
struct Calibration {
  bool found = false;
  ScoreNorm norm = kDefaultScoreNorm;
  double cycle_threshold = 0, trial_threshold = 0;
  std::string source;                ///< how it was calibrated, in words
  std::vector<std::string> formats;  ///< the formats of the data it was calibrated on
  CohortStats cohort;
  /// Cross-format thresholds (cycle, trial) per query format (openset --cross-format).
  std::map<std::string, std::pair<double, double>> cross;  ///< the statistics of `norm` (Z-norm or G-norm), per model
};
/// `norm_given`: false = the group's stored default normalisation.
Calibration read_calibration(const Store& store, const std::string& key, ScoreNorm norm, bool norm_given);

/// Motion files of `paths` (files, or every .amc/.bvh/.c3d under a directory, sorted); what a
/// directory holds that is not read goes to `skipped` as "path: why". A C3D file is read with the
/// marker set `markers` (TrialSpec::markers: a built-in set's name or a map file).
std::vector<TrialSpec> collect_motion_files(const std::vector<std::string>& paths, Format format,
                                            std::vector<std::string>& skipped, const std::string& markers);

/// `train`'s calibration: run_openset without strangers on the subject-scope models of `sync`
/// (its scope forced to subject) and `model`, scoring as `identify --query` does with alpha 1 and
/// `covariance` (model: the query default; `identify --query --covariance pca` reads the
/// calibration of `train --covariance pca`); stores /openset/<key>. A store with fewer than 2
/// subjects, or none with 2 trials, cannot be calibrated: the result's `calibration` says why (no error).
OpensetResult calibrate_open_set(const std::string& store, const SyncParams& sync, const ModelOptions& model,
                                 double far, int threads, Covariance covariance = kQueryCovariance);
/// One line per level of the default normalisation: the thresholds stored, and how.
void print_calibration(const OpensetResult& r, std::ostream& out);

/// Prints the table of every normalisation (EER, CMC, rates at the threshold).
void print_openset(const OpensetResult& r, std::ostream& out);

/// Per enrolled subject, at both levels of `norm`: its genuine queries (count, median statistic,
/// rejected at the threshold, named wrongly) and its leave-one-subject-out queries (count, median,
/// accepted at the threshold): who makes genuine and impostor scores overlap.
void print_openset_subjects(const OpensetResult& r, ScoreNorm norm, std::ostream& out);

}  // namespace gaitflow
