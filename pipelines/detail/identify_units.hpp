#pragma once
// Private to pipelines/identify*.cpp and query.cpp (not installed): the in-memory pieces of a
// protocol run. A Space holds a PCA space's resampled cycles, per-subject distance matrices and
// 1/λ; a Context the parameters and the cycle labels; the functions score cycles against models.
#include <map>
#include <set>
#include <string>
#include <vector>

#include "nodes/dsi.hpp"
#include "nodes/model.hpp"
#include "pipelines/identify.hpp"
#include "pipelines/stages.hpp"

namespace gaitflow {

namespace progress {
class Stage;
}

namespace identify_detail {

using Rows = std::vector<std::int64_t>;

/// A PCA space with everything the tests need in it.
struct Space {
  int F = 0, b = 0;
  RowMatrix resampled;            ///< [N, F*b], row = row of /cycles
  Eigen::RowVectorXd inv_lambda;  ///< [b]
  std::map<int, Rows> members;    ///< subject -> its rows
  std::map<int, RowMatrix> dist;  ///< subject -> distances among its rows
  RowMatrix action_dist;          ///< [N, N] when the covariance needs the action model
};

struct Context {
  IdentifyParams params;
  DsiParams dsi;
  ModelOptions mopt;
  std::vector<int> subject;        ///< per cycle
  std::vector<std::string> trial;  ///< per cycle
  std::vector<int> eligible;       ///< ascending: the subjects tested
  bool naive = false;              ///< relearn left-out models by a full re-synchronisation
  bool need_action = false;
  /// The candidate subjects (ascending); empty: the eligible ones (the paper's protocol, query).
  std::vector<int> gallery;
  const std::vector<int>& candidates() const { return gallery.empty() ? eligible : gallery; }
};

struct ScoredModel {
  int subject;
  const ActionModel* model;
  RowMatrix inv_c;
};

/// The space of the paper (one global Ω) from the subject-scope sync (and the all-scope one when
/// `all` is given: the action model's distances).
Space space_from_syncs(std::size_t cycles, const SyncResult& subject, const SyncResult* all, const Pca& pca);
/// The model of the cycles `rows` without those in `removed`.
ActionModel model_without(const Context& ctx, const Space& sp, const RowMatrix& dist, const Rows& rows,
                          const std::set<std::int64_t>& removed);
/// 1/c for scoring against `target` (method.md §10, covariance options).
RowMatrix inverse_variance(const Context& ctx, const Space& sp, const ActionModel& target, const ActionModel* action);
/// The same for covariance `c` in place of ctx.params.covariance.
RowMatrix inverse_variance(Covariance c, const Space& sp, const ActionModel& target, const ActionModel* action);
/// A score as the argmax compares it: NaN (never expected: validate() keeps the arithmetic
/// finite) counts as -inf, the lowest score.
double comparable(double score);
/// Full-cycle test of x [F*b] against every model: warp x onto each model's mean, score, best
/// wins (ties: the first subject; the first model is taken whatever its score, so a test always
/// names an eligible subject). pipelines/identify_scoring.cpp.
TestOutcome score_full_cycle(const Context& ctx, const Space& sp, const double* x,
                             const std::vector<ScoredModel>& models);
/// score_full_cycle() for several (alpha, 1/c) at once (paper's α × covariance table, a sweep's
/// points that differ in alpha or covariance): models[k] are variant k's scored models, the same
/// subjects and models in the same order for every k (only inv_c differs); each model's warp of x
/// (its DSI path, the synchronised x and its directions) is formed once and every variant scored
/// from it by score_full_cycle()'s expression, so outcome k is bitwise score_full_cycle() with
/// models[k] and params.alpha = alphas[k] (score_full_cycle() is the one-variant call of it).
std::vector<TestOutcome> score_full_cycle_variants(const Context& ctx, const Space& sp, const double* x,
                                                   const std::vector<const std::vector<ScoredModel>*>& models,
                                                   const std::vector<double>& alphas);
/// Subsequence test of x [F*b]: every window of d postures of x against every cyclic window of
/// every model's mean; one outcome per window w (0..F−d), the best (model, phase) names it (ties
/// and the first model as in score_full_cycle). Per model the posture distances
/// δ(p, t) = sqrt(Σ_k (x_pk − m_tk)² w_tk) come from two matrix products, and the window sums
/// S(w, t) = Σ_j δ(w+j, t+j) slide along the diagonals; the same similarity as
/// window_log_similarity() up to rounding, O(F²·b) per model instead of O(F²·d·b).
/// The fast version: bitwise the scores and predictions of score_windows_reference(), which it
/// runs instead when the environment has GAITFLOW_SCORING=reference (bench/bench_sweep's
/// before/after in one run).
std::vector<TestOutcome> score_windows(const Context& ctx, const Space& sp, const double* x,
                                       const std::vector<ScoredModel>& models);
/// A (d, alpha) of score_windows_variants(); the covariance of a shared run's point
/// (compute_identify_units_shared(): each covariance's models are scored on their own).
struct ScoringVariant {
  int d = 10;
  double alpha = 1;
  Covariance covariance = Covariance::Pca;
};
/// score_windows() for several (d, alpha) at once (a sweep's points that differ only in d and
/// alpha): each model's posture distances are formed once, its window sums and cosines once per
/// d, and every variant's outcomes decided from them by score_windows()'s code, so outcome k is
/// bitwise score_windows() with params.d, params.alpha = variants[k] (tests/test_scoring.cpp).
/// Under GAITFLOW_SCORING=reference: score_windows_reference() per variant.
std::vector<std::vector<TestOutcome>> score_windows_variants(const Context& ctx, const Space& sp, const double* x,
                                                             const std::vector<ScoredModel>& models,
                                                             const std::vector<ScoringVariant>& variants);
/// score_windows() with every model's score per window (--fusion): each outcome's `scores` holds
/// every model's best over its phases t, in `models` order; score and predicted are bitwise
/// score_windows()'s (the same cells scored by the same expression; tests/test_scoring.cpp).
/// Slower: a model's cells are pruned against its own best, not the window's best over models.
std::vector<TestOutcome> score_windows_all(const Context& ctx, const Space& sp, const double* x,
                                           const std::vector<ScoredModel>& models);
/// The trial-level confusion and accuracies of r.trials (fused decisions) over r.subjects.
void summarise_trials(IdentifyResult& r);
/// The subsequence scoring as it was before issue 20 (every cell scored, a log per cell).
std::vector<TestOutcome> score_windows_reference(const Context& ctx, const Space& sp, const double* x,
                                                 const std::vector<ScoredModel>& models);
/// Whether score_windows() runs the reference: GAITFLOW_SCORING=reference in the environment
/// (read once), or select_reference_scoring(true) (tests).
bool reference_scoring_selected();
void select_reference_scoring(bool on);
std::map<int, ActionModel> full_models(const Context& ctx, const Space& sp);
/// A unit under --method lda | lda-nn | nn (method.md §10, "Learned projection"): the training
/// cycles are every candidate's rows not in `removed`, as vectors in the PCA metric; the MMC
/// projection (lda, lda-nn) is learnt from them only; each test cycle is scored against every
/// candidate (− the distance to its mean or nearest cycle; ties: the first). pipelines/identify_scoring.cpp.
std::vector<TestOutcome> run_unit_discriminant(const Context& ctx, const Space& sp, const Rows& tests,
                                               const std::set<std::int64_t>& removed, int repeat);
/// The training rows of a discriminant unit and their subjects (ascending rows).
void discriminant_training(const Context& ctx, const Space& sp, const std::set<std::int64_t>& removed, Rows& rows,
                           std::vector<int>& subjects);

}  // namespace identify_detail

/// What a protocol run computes on (its stage inputs; parts are shared between runs).
struct IdentifyInputs {
  std::vector<int> subject;                                          ///< per cycle
  std::vector<std::string> trial;                                    ///< per cycle
  std::shared_ptr<const identify_detail::Space> space;               ///< pca_scope global
  std::shared_ptr<const std::map<std::string, ActionModel>> models;  ///< full subject models, or null
  std::shared_ptr<const TrainingSet> training;                       ///< pca_scope fold
  std::shared_ptr<const Pca> pca;                                    ///< holdout xformat: projects its tests
};

/// Whether points of `params` that differ only in d, alpha and covariance can share one run of
/// their units (compute_identify_units_shared()): the mean method, a subsequence or full-cycle
/// protocol, no fusion, the fast scoring.
bool runs_shareable(const IdentifyParams& params);
/// Whether a shared run's points of different d score against one set of models (the
/// subsequence scoring reads only the means and sigmas, which do not depend on d); full cycles
/// read the model's directions too: one run per d on that d's models.
bool runs_share_models_over_d(const IdentifyParams& params);
/// compute_identify_units() for the points plans[k] with params[k], which differ only in d, alpha,
/// covariance and the keys (runs_shareable(); full cycles: one d), in one run: the units and their
/// left-out models once; subsequences: per covariance each test's posture distances once per
/// model, window sums and cosines once per d, every point decided from them
/// (score_windows_variants()); full cycles: each test's warp onto each model once, every point
/// scored from it (score_full_cycle_variants()). `in.models`: full models whose means and sigmas
/// are those of every point's models (they do not depend on d: learn_model()). Result k is
/// bitwise compute_identify_units() of plans[k] with params[k]; its `seconds` is the shared run's
/// time over the points.
std::vector<IdentifyResult> compute_identify_units_shared(const IdentifyInputs& in,
                                                          const std::vector<const IdentifyPlan*>& plans,
                                                          const std::vector<IdentifyParams>& params,
                                                          const IdentifyOptions& opt, const std::atomic<bool>* cancel,
                                                          progress::Stage* bar);
/// Runs the protocol's units on `in` (no store access). `naive`: left-out models by a full
/// re-synchronisation. `bar` (may be null) counts the units.
IdentifyResult compute_identify_units(const IdentifyInputs& in, const IdentifyPlan& plan, const IdentifyOptions& opt,
                                      const std::atomic<bool>* cancel, bool naive, progress::Stage* bar);

}  // namespace gaitflow
