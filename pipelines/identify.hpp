#pragma once
// Gait identification (method.md §10): leave-one-out protocols over the training set, and query mode.
//
// A protocol run is one stage of the stage graph (pipelines/stages.hpp): plan_identify() resolves
// and validates the options and names the keys it needs (no work); identify_stage() declares the
// stage with its inputs (labels, the in-memory PCA space of the syncs, the subject models; or the
// training set for pca_scope fold); the runner computes it in memory. run_identify(), `paper` and
// the sweep all plan through identify_stage(): there is no second path.
#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "engine/errors.hpp"
#include "nodes/similarity.hpp"
#include "engine/stage_graph.hpp"
#include "pipelines/train.hpp"

namespace gaitflow {

/// The protocols. KFold: the cycles of every eligible subject (or, with holdout trial, its trials)
/// are shuffled with the seed and dealt round-robin into K folds, continuing across subjects, so
/// every fold holds about 1/K of each subject; each fold is one unit: all its cycles are left out
/// of every model at once and each is scored as a full cycle. Every cycle is tested exactly once.
enum class Protocol { FullCycle, Subseq, SubseqAll, KFold };
inline constexpr EnumTable<Protocol, 4> kProtocolNames{{{Protocol::FullCycle, "fullcycle"},
                                                        {Protocol::Subseq, "subseq"},
                                                        {Protocol::SubseqAll, "subseq-all"},
                                                        {Protocol::KFold, "kfold"}}};
const char* protocol_name(Protocol p);
Protocol parse_protocol(const std::string& s);  // throws UsageError

enum class PcaScope { Global, Fold };
inline constexpr EnumTable<PcaScope, 2> kPcaScopeNames{{{PcaScope::Global, "global"}, {PcaScope::Fold, "fold"}}};

/// What a test leaves out of the models it is scored against.
enum class Holdout {
  Cycle,  ///< the tested cycle only (the paper's protocol)
  Trial,  ///< every cycle of the tested cycle's trial: sibling cycles of one recording are nearly
          ///< identical, so this estimates how well a *new recording* of the person is named
  Speed,  ///< speed-stratified (issue 17): per subject, the slower half of its trials (walking speed
          ///< per trial from ingest's strides) is tested against models of the faster trials only
  Xformat,  ///< cross-format trial-disjoint (issue 17): the test cycles are the second-format readings
            ///< of a trial (/xformat, `gaitflow ingest-xformat`), the trial's AMC cycles leave the model
};
inline constexpr EnumTable<Holdout, 4> kHoldoutNames{{{Holdout::Cycle, "cycle"},
                                                      {Holdout::Trial, "trial"},
                                                      {Holdout::Speed, "speed"},
                                                      {Holdout::Xformat, "xformat"}}};
/// The honest protocols (issue 17): every holdout but the paper's. Their gallery is every
/// non-excluded subject; those that cannot be tested are named in IdentifyResult::not_testable.
inline bool honest_holdout(Holdout h) { return h != Holdout::Cycle; }
const char* holdout_name(Holdout h);
Holdout parse_holdout(const std::string& s);
const char* pca_scope_name(PcaScope p);
PcaScope parse_pca_scope(const std::string& s);

/// How a test cycle is named (issue 17 item 3, method.md §10 "Learned projection"). Mean: the
/// paper's mean-performance models (warp onto each subject's mean, log similarity). The others
/// score the time-normalised cycle (resampled to F frames, PCA coordinates scaled by 1/sqrt(λ):
/// the PCA metric) as one vector, from the training cycles of the unit only: Lda: MMC projection
/// (nodes/discriminant.hpp) learnt from them, nearest subject mean there; LdaNn: the same
/// projection, nearest training cycle; Nn: nearest training cycle in the PCA metric. Full cycles
/// only (fullcycle, kfold).
enum class Method { Mean, Lda, LdaNn, Nn };
inline constexpr EnumTable<Method, 4> kMethodNames{
    {{Method::Mean, "mean"}, {Method::Lda, "lda"}, {Method::LdaNn, "lda-nn"}, {Method::Nn, "nn"}}};
const char* method_name(Method m);
Method parse_method(const std::string& s);

/// Fusion of a query trial's tests into one decision (issue 17 item 3c, method.md §10 "Fusion
/// over a trial"). None: per-test results only (the default; results and keys as before). Sum:
/// the tests' score vectors (log similarities per candidate) added, the largest sum names the
/// trial: the sum of log similarities is the log of the product of the per-test similarities, so
/// this is the decision of a naive-Bayes product of likelihoods (treating the tests as
/// independent, which windows of one cycle are not). Vote: the majority of the tests' names, ties
/// to the larger summed score (then the first subject). Per trial (FusionUnit::Trial): honest
/// holdouts only (trial, speed, xformat), since under the paper's holdout a trial's other cycles
/// are in the models; per cycle (the windows of one test cycle): any holdout.
enum class Fusion { None, Sum, Vote };
inline constexpr EnumTable<Fusion, 3> kFusionNames{{{Fusion::None, "none"}, {Fusion::Sum, "sum"}, {Fusion::Vote, "vote"}}};
const char* fusion_name(Fusion f);
Fusion parse_fusion(const std::string& s);
/// What --fusion fuses (method.md §10): Trial, every test of a query trial (honest holdouts
/// only); Cycle, the windows of one test cycle (subseq, subseq-all; any holdout: the tested cycle
/// is out of its model under each), a full-cycle decision from its windows.
enum class FusionUnit { Trial, Cycle };
inline constexpr EnumTable<FusionUnit, 2> kFusionUnitNames{{{FusionUnit::Trial, "trial"}, {FusionUnit::Cycle, "cycle"}}};
const char* fusion_unit_name(FusionUnit u);
FusionUnit parse_fusion_unit(const std::string& s);

/// The largest direction weight accepted (--alpha, the grid's alpha). A score adds alpha times
/// the direction term, which is at least log(kMinDirectionTerm) = -27.6 per posture and is summed
/// over up to kMaxFrames postures before it is divided by F: at alpha <= 1e300 that stays below
/// 3e305, finite. (1.7e308 made every subject's score -inf, and the run ended in an internal
/// error, review D9.) Any alpha above about 1e16 already lets the direction term alone decide.
inline constexpr double kMaxAlpha = 1e300;

struct IdentifyParams {
  Protocol protocol = Protocol::FullCycle;
  double alpha = 1.0;      ///< direction weight, 0..kMaxAlpha
  int d = 10;              ///< subsequence / direction window
  int repeats = 10;        ///< R (subseq)
  int folds = 10;          ///< K (kfold), >= 2
  std::uint64_t seed = 1;  ///< subseq draws, kfold fold assignment
  Covariance covariance = Covariance::Pca;
  PcaScope pca_scope = PcaScope::Global;
  Holdout holdout = Holdout::Cycle;
  Method method = Method::Mean;
  Fusion fusion = Fusion::None;
  FusionUnit fusion_unit = FusionUnit::Trial;  ///< used when fusion is not none
  std::vector<int> exclude{55};  ///< subjects left out of the protocols (method.md §10: S55)
  /// A subject that is not excluded but has fewer than 2 cycles (holdout trial: 2 trials) cannot be
  /// tested by leaving one out: false = a DataError naming it (the default), true = leave it out
  /// silently, as method.md §10 does. Does not change the results of a run that passes either way.
  bool skip_ineligible = false;
  void validate(int F) const;  ///< throws UsageError
};

struct IdentifyOptions {
  std::string store;
  SyncParams sync;     ///< scope is forced to `subject`
  ModelOptions model;  ///< model.d is set from params.d
  IdentifyParams params;
  int threads = 0;
  RunHooks hooks;  ///< cancel flag and progress watcher (the Python package)
  /// Store the per-test arrays (`true`, `predicted`, `cycle`, `score`, `repeat`, `window`,
  /// `scores`) of /identify/<key>. Summaries, `subjects`, `confusion`, the accuracies and
  /// `not_testable` are always stored. With true, a stored group without them is not reused
  /// (it is recomputed, same key, same results); `identify` and `paper` keep them by default,
  /// `sweep` does not (docs/store.md).
  bool keep_tests = true;
};

/// One test: a full cycle, or one window of a test cycle (subseq).
struct TestOutcome {
  std::int32_t true_subject = 0, predicted = 0;
  std::int64_t cycle = -1;   ///< row of /cycles
  std::int32_t repeat = 0;   ///< repetition (subseq), fold (kfold), 0 otherwise
  std::int32_t window = -1;  ///< first posture of the window (subseq), -1 for full cycles
  double score = 0;          ///< best log similarity
  /// Full-cycle tests (fullcycle, kfold, query): the log similarity against every eligible
  /// subject's model, in IdentifyResult::subjects order (score = the largest). Empty for windows.
  std::vector<double> scores;
};

/// The tests as columns, as /identify/<key> stores them (true, predicted, cycle, repeat, window,
/// score) and the Python package returns them.
struct TestColumns {
  std::vector<std::int32_t> true_subject, predicted, repeat, window;
  std::vector<std::int64_t> cycle;
  std::vector<double> score;
  /// [tests x subjects] row-major: every subject's score per test (empty when the tests are
  /// windows, which keep only their best).
  std::vector<double> scores;
};
TestColumns test_columns(const std::vector<TestOutcome>& tests);

/// One fused decision: every test of one query trial (within one repetition of subseq).
struct TrialOutcome {
  /// The trial id ("07_03"; holdout xformat: "07_03:bvh", the reading); --fusion-unit cycle:
  /// the cycle, "07_03@12" (its row of /cycles, or of /xformat: "07_03:bvh@4").
  std::string trial;
  std::int32_t repeat = 0;  ///< repetition (subseq), 0 otherwise
  std::int32_t true_subject = 0, predicted = 0;
  std::int32_t tests = 0;      ///< tests fused
  std::vector<double> scores;  ///< mean of the tests' score vectors (IdentifyResult::subjects order)
  std::vector<std::int32_t> votes;  ///< tests naming each subject (subjects order)
};

/// The fused decisions as columns, one entry per decision (as stored under /identify/<key>/trial_*
/// and handed to Python): `scores` and `votes` are [decisions x subjects] row-major.
struct TrialColumns {
  std::vector<std::string> id;
  std::vector<std::int32_t> true_subject, predicted, repeat, tests, votes;
  std::vector<double> scores;
};
TrialColumns trial_columns(const std::vector<TrialOutcome>& trials);

/// Fuses tests into one decision per (repeat, trial), in order of first appearance. `trial_of`:
/// per test, its trial id; every test needs a score vector of subjects.size(). Throws
/// std::logic_error when one does not, or a trial's tests disagree on the true subject.
std::vector<TrialOutcome> fuse_trials(const std::vector<TestOutcome>& tests, const std::vector<std::string>& trial_of,
                                      const std::vector<std::int32_t>& subjects, Fusion f);

struct IdentifyResult {
  std::string key;
  std::vector<std::int32_t> subjects;  ///< eligible subjects (rows/columns of the confusion)
  RowMatrix confusion;                 ///< [S, S] percent, rows = true subject
  double accuracy = 0;                 ///< fraction of tests correct
  double mean_class_accuracy = 0;      ///< mean of the confusion's diagonal / 100
  std::vector<TestOutcome> tests;
  double seconds = 0;
  IdentifyParams params;  ///< what made it
  SyncParams sync;        ///< resolved (F set)
  std::string sync_key;
  /// Honest protocols: the gallery subjects (in `subjects`) that could not be tested, and why
  /// ("a single trial", "no bvh reading", ...); their confusion rows are zero and the mean
  /// per-subject accuracy averages the tested rows only.
  std::vector<std::int32_t> not_testable;
  std::vector<std::string> not_testable_reason;
  /// Where the tests' `cycle` rows point: "/cycles", or "/xformat" (holdout xformat).
  std::string test_cycles = "/cycles";
  /// --fusion sum|vote: one decision per query trial (params.fusion names how), its confusion
  /// ([S, S] percent, rows = true subject), fraction correct and mean per tested subject.
  std::vector<TrialOutcome> trials;
  RowMatrix trial_confusion;
  double trial_accuracy = 0, trial_mean_class_accuracy = 0;
  /// False for a result read from a group stored without its per-test arrays (`tests` is then
  /// empty and `n_tests` says how many there were).
  bool tests_kept = true;
  std::int64_t n_tests = 0;  ///< the number of tests when !tests_kept
  /// The number of tests, whether their arrays are at hand or not.
  std::size_t test_count() const { return tests_kept ? tests.size() : static_cast<std::size_t>(n_tests); }
};

/// `/identify/<key>` of a parameter set: the protocol's parameters, the models' ends when not
/// periodic, then "__" and the subject-scope sync key (its inputs' identity).
std::string identify_key(const std::string& sync_key, const IdentifyParams& p, const ModelOptions& m = {});

/// Runs a protocol: plans its stages (the syncs, models and space it needs are reused from the
/// store or computed, in memory), computes the result (always, so thread counts and timings can be
/// compared) and commits once: the computed syncs and models and, when `write`, /identify/<key>.
IdentifyResult run_identify(const IdentifyOptions& opt, bool write = true);

/// Writes one result as /identify/<key> into an open writer (replacing a group of the same key).
void write_identify_group(StoreWriter& w, const IdentifyResult& r, bool keep_tests = true);

/// Reads a stored /identify/<key> group back (every test, when they were kept: else
/// `tests_kept` is false, `tests` empty and `n_tests` the stored count).
IdentifyResult read_identify_result(const Store& store, const std::string& key);

/// Whether /identify/<key> holds its per-test arrays (attribute `tests_kept`; groups written
/// before it existed always hold them).
bool identify_tests_stored(const Store& store, const std::string& key);

/// The second-format test cycles of holdout xformat (pipelines/identify_protocols.hpp).
struct XformatCycles;

/// What a protocol run is and which stored results it reads, decided before any work.
struct IdentifyPlan {
  SyncParams sync;              ///< resolved (F set), scope subject
  ModelOptions model;           ///< the subject models' options (d = params.d)
  std::string sync_key;         ///< the subject-scope sync; part of every identify key
  std::string action_sync_key;  ///< the all-scope sync the covariance needs ("" for pca, or pca_scope fold)
  std::string model_key;        ///< /models/<key> of the full subject models ("" for pca_scope fold)
  std::string key;              ///< /identify/<key>
  bool uses_syncs = true;       ///< false for pca_scope fold: Ω, distances and models relearnt per unit
  std::vector<int> eligible;    ///< subjects tested (ascending)
  /// Honest holdouts (honest_holdout()): the candidate subjects (ascending; = eligible for the
  /// paper's holdout), the not-testable ones and why, the test trials of holdout speed (the
  /// slower trials), and the second-format test cycles of holdout xformat.
  std::vector<int> gallery;
  std::vector<std::int32_t> not_testable;
  std::vector<std::string> not_testable_reason;
  std::set<std::string> test_trials;
  std::shared_ptr<const XformatCycles> xformat;
};

/// Resolves and validates `opt` against the store (reads /cycles only). Throws UsageError for bad
/// parameters, DataError when fewer than 2 subjects are eligible.
IdentifyPlan plan_identify(const Store& store, const IdentifyOptions& opt);

/// The inputs a protocol run computes on (opaque; pipelines/detail/identify_units.hpp).
struct IdentifyInputs;

class Stages;
/// The in-memory PCA space of a plan's subject-scope sync (and action distances).
std::size_t space_stage(Stages& st, const IdentifyPlan& plan);
/// The identify stage of `plan` (and the stages it needs). `write`: its result is stored.
/// `naive`: left-out models by a full re-synchronisation (tests).
std::size_t identify_stage(Stages& st, const IdentifyPlan& plan, const IdentifyOptions& opt, bool write = true,
                           bool naive = false);

/// Whether grid points of `params` that differ only in d, alpha and covariance can share one run
/// of their units (identify_shared_stages()): the mean method, a subsequence or full-cycle
/// protocol, no fusion, the fast scoring.
bool identify_runs_shareable(const IdentifyParams& params);
/// Whether the points of plans a and b can share a run (the same plan but for d, alpha, the
/// models' d and the keys; covariance model and action share one, pca another: the space).
bool identify_plans_shareable(const IdentifyPlan& a, const IdentifyPlan& b);
/// The identify stages of the grid points `plans` (identify_runs_shareable() and pairwise
/// identify_plans_shareable()): one in-memory stage runs their units once for every (d, alpha,
/// covariance) (compute_identify_units_shared(): the left-out models once; the posture distances
/// once per covariance, the full cycles' warps once; full cycles: one run per d), and each
/// point's identify stage (stored, read and written as identify_stage()'s, the same key) takes
/// its result from it: bitwise the point's own run. Returns the points' stages, in `plans` order.
/// pipelines/identify_shared.cpp.
std::vector<std::size_t> identify_shared_stages(Stages& st, const std::vector<IdentifyPlan>& plans,
                                                const std::vector<IdentifyOptions>& opts);
/// Estimated seconds of one thread's work for a protocol run (plans, sweep estimates; 0 when `st`
/// is not estimating).
double identify_cost(Stages& st, const IdentifyPlan& plan, const IdentifyParams& ip);
/// identify_cost(), evaluated when called (the kernels' timing may still be running: deferred
/// stage costs, Stages::deferring()).
std::function<double()> identify_cost_later(Stages& st, const IdentifyPlan& plan, const IdentifyParams& ip);

/// A protocol run planned against its store: the stage plan (resolved) and its target.
struct IdentifyJob {
  std::unique_ptr<StagePlan> plan;
  IdentifyPlan identify;
  std::size_t target = 0;
};
/// Plans run_identify (no work): `estimate` times the kernels for the stages' costs.
IdentifyJob plan_identify_job(const IdentifyOptions& opt, bool write = true, bool naive = false, bool estimate = false);

/// The same protocol computed naively: every left-out model learnt by a full re-synchronisation
/// of its reduced set (all pairs recomputed). For tests of the fast leave-one-out.
IdentifyResult run_identify_naive(const IdentifyOptions& opt);

/// The marker set a query or stranger C3D file is read with by default: the CMU anatomical joint
/// centres, whose postures match the AMC training data's best (method.md "Cross-format alignment";
/// `ingest` keeps the SPEC's set).
inline constexpr const char* kQueryMarkers = "anatomical";

/// Query mode: new trials named against the per-subject models of the whole training set (every
/// subject with >= 2 cycles), with the open-set threshold `train` calibrated (pipelines/openset.hpp).
struct QueryOptions {
  std::string store;
  std::vector<std::string> paths;  ///< files or directories
  Format format = Format::Auto;
  std::string markers = kQueryMarkers;  ///< the marker set of C3D queries (TrialSpec::markers)
  SyncParams sync;
  ModelOptions model;
  /// alpha, d, covariance are used; protocol subseq-all with fusion sum|vote names each cycle by
  /// its windows (fusion unit cycle) and each trial by every window of its cycles (unit trial);
  /// accept/reject stays on the full-cycle statistic (method.md "Open-set identification").
  IdentifyParams params;
  bool has_reject = false;
  double reject_below = 0;  ///< overrides the calibrated threshold (on the statistic of `norm`)
  int threads = 0;
  int norm = -1;  ///< a ScoreNorm (nodes/verification.hpp); -1: the calibration's default
};
struct QueryCycle {
  std::string trial;
  int index = 0;  ///< the cycle's index within its trial
  std::int64_t start = 0, stop = 0;
  std::string name;       ///< cycle_name: "35_14 cycle 0 (frames 16–149)"
  std::string predicted;  ///< "SS" or "unknown"
  double score = 0;       ///< best log similarity
  std::vector<double> scores;  ///< against every enrolled subject (QueryResult::subjects order)
  double margin = 0;           ///< best minus second best score
  double statistic = 0;        ///< the normalised statistic compared with the threshold
  std::string best;            ///< the best-scoring subject "SS" (also when `unknown`)
  /// --fusion sum|vote: the windows' decision ("SS", also when `unknown`), each subject's votes
  /// (windows it names; QueryResult::subjects order), the mean window score per subject.
  std::string fused;
  std::vector<int> window_votes;
  std::vector<double> window_scores;
  int windows = 0;
};
struct QueryTrial {
  std::string trial, predicted;
  std::map<std::string, int> votes;
  std::string reason;  ///< why `none` or `unknown`; "" when named
  std::string format;  ///< the query file's format
  std::vector<double> scores;  ///< mean of its cycles' scores per subject
  double margin = 0, statistic = 0;
  std::string best;
  /// --fusion sum|vote: the decision of every window of its cycles (as QueryCycle's).
  std::string fused;
  std::vector<int> window_votes;
  std::vector<double> window_scores;
  int windows = 0;
};
struct QueryResult {
  std::vector<QueryCycle> cycles;
  std::vector<QueryTrial> trials;
  std::vector<std::int32_t> subjects;  ///< enrolled, ascending
  std::string norm;                    ///< the normalisation of `statistic`
  std::string fusion = "none";         ///< none (named by the full-cycle score) | sum | vote
  int d = 0;                           ///< window length when fusion is not none
  bool has_threshold = false;
  double cycle_threshold = 0, trial_threshold = 0;
  std::string threshold_source;        ///< "--reject-below", or how it was calibrated, or why none
  std::vector<std::string> training_formats;
  std::vector<std::string> warnings;   ///< e.g. a query in another format than the training data
  std::vector<std::string> skipped;    ///< files of a queried directory not read, with why
};
QueryResult run_query(const QueryOptions& opt);

}  // namespace gaitflow
