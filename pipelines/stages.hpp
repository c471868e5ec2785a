#pragma once
// The stage families of gaitflow's method, declared once for the stage graph (engine/stage_graph.hpp).
// Every command, `paper`, every sweep point and (later) a Python call plans through these.
//
//   family     value (in memory)           stored at                     inputs
//   labels     CycleLabels                 /cycles                       - (ingest)
//   training   TrainingSet                 /postures                     - (ingest)
//   pca        Pca                         /pca                          training
//   resample   RowMatrix [N, F*b]          inside /sync/<key> groups      training, pca
//   sync       SyncResult                  /sync/<sync_key>              labels, resample
//   models     SubjectModels               /models/<model_key>           sync
//   space      (identify.hpp)              - (in memory)                 labels, sync(subject), sync(all), pca
//   identify   IdentifyResult              /identify/<identify_key>      labels, space, models | training
//   analyze    (analyze.hpp)               /analysis/<key>               labels, training, pca, models(all), joints
//   joints     TrialJoints                 /trials/<trial>/joints        - (ingest)
//
// Keys are made from a stage's parameters and the keys of its inputs (a sync key names b, mu, D,
// F, boundary, scope and precision; a model key is its sync key plus d and ends; an identify key
// holds its sync key, and every parameter of the protocol and the models), relative to the
// store's training set, whose identity (its ingest id) every stored result carries
// (docs/store.md).
#include <oneapi/tbb/task_group.h>

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

#include "engine/stage_graph.hpp"
#include "nodes/body_model.hpp"
#include "nodes/model.hpp"
#include "pipelines/sync.hpp"

namespace gaitflow {

/// Per cycle: subject, trial and frames [start, stop) (the rows of /cycles).
struct CycleLabels {
  std::vector<int> subject;
  std::vector<std::string> trial;
  std::vector<std::int64_t> start, stop;
};
CycleLabels read_cycle_labels(const Store& store);

/// A synchronisation: its parameters and its sets (one "all", or one per subject "SS").
struct SyncResult {
  SyncParams params;
  std::string key;
  std::vector<std::pair<std::string, SyncedSet>> sets;
};
/// The sync parameters b, mu, D, F and boundary stored as attributes of `group`.
SyncParams read_sync_params(const Store& store, const std::string& group);
/// Reads /sync/<key> (every dataset of every set).
SyncResult read_sync_group(const Store& store, const std::string& key);

/// The models of one synchronisation: one per set, with the rows of /cycles it was learnt from.
struct SubjectModels {
  std::string key, sync_key;
  ModelOptions options;
  std::map<std::string, ActionModel> models;
  std::map<std::string, std::vector<std::int64_t>> cycles;
};

/// The joints of some trials (for analysis in the world frame).
using TrialJoints = std::map<std::string, Joints>;

/// A trial's stored joints, rate and (where ingest stored /trials/<t>/feet) feet.
Joints read_trial_joints(const Store& store, const std::string& trial);

/// Reads /pca.
Pca read_pca(const Store& store);
/// Whether the store holds every dataset of /pca that read_pca reads.
bool pca_stored(const Store& store);

/// Seconds per cell of the DSI kernels and of the subsequence scoring, timed once per
/// (F, D, b, boundary) at a small size (a few milliseconds): the stages' cost estimates.
struct KernelCost {
  double dist = 0, path = 0, window = 0;
};
KernelCost time_kernels(int F, int D, int b, Boundary boundary);

/// A stage of `family` whose result is named `key` and stored at `path`: plan key "family:key",
/// label "family key".
Stage keyed_stage(const std::string& family, const std::string& key, const std::string& path);

/// Adds the stages of gaitflow's method to a plan. Stages shared by several targets (one PCA,
/// one resampling per (b, F), one sync per key) are planned once. Reads the store's cycle labels
/// (for costs and set sizes) when made; the stages themselves read and write only when run.
/// The DSI kernels' timings of a plan's estimates, shared by the stages' deferred costs (they
/// outlive the Stages that made them). Thread-safe.
class KernelTimings {
 public:
  /// Starts timing `ahead`'s kernels (at most 16 distinct) as a task of the calling thread's
  /// arena: an idle worker runs it; without workers, the first get() does.
  explicit KernelTimings(const std::vector<SyncParams>& ahead = {});
  ~KernelTimings();
  KernelTimings(const KernelTimings&) = delete;
  KernelTimings& operator=(const KernelTimings&) = delete;
  /// p's kernels' costs: waits for the timing ahead (rethrowing what it threw), times p's
  /// kernels if they were not among them (beyond 16 distinct: the mean of those timed).
  KernelCost get(const SyncParams& p);

 private:
  using KernelKey = std::tuple<int, int, int, int>;  // F, D, b, boundary
  std::mutex mutex_;
  std::map<KernelKey, KernelCost> kernels_;
  std::unique_ptr<oneapi::tbb::task_group> ahead_;
  std::map<KernelKey, KernelCost> ahead_costs_;
};

class Stages {
 public:
  /// `ahead` (with estimate_costs): the sync parameters (F resolved) whose kernels the plan
  /// will ask for. They are timed on a worker while the labels are read and the plan is made,
  /// and the stages' costs are deferred (Stage::deferred_cost: evaluated when the estimate is
  /// asked for, so a sweep's training set is read while the timing ends).
  Stages(StagePlan& plan, const Store& store, bool estimate_costs = false, const std::vector<SyncParams>& ahead = {});

  StagePlan& plan() { return plan_; }
  const CycleLabels& labels() const { return *labels_; }
  std::shared_ptr<const CycleLabels> shared_labels() const { return labels_; }

  /// Adds the ingest that made the store as an external stage (done before the run; `paper`):
  /// labels and training then show it as their input.
  std::size_t ingest(const std::string& label);
  std::size_t labels_stage();
  std::size_t training();
  std::size_t pca();
  std::size_t resample(int b, int F);
  /// `p` resolved (resolve_sync_params). `distributed`: the all-pairs pass is shared by the MPI
  /// ranks (only rank 0 then holds the result). `how`: the median search and what is kept of
  /// the matrix (the default: exact, the matrix in memory, as identification needs it); a
  /// stored group is reused only when it serves `how` (sync_group_serves).
  std::size_t sync(const SyncParams& p, bool distributed = false, const SyncMedian& how = {});
  /// The models of sync(p): one per set.
  std::size_t models(const SyncParams& p, const ModelOptions& m);
  std::size_t joints(const std::vector<std::string>& trials);

  /// Kernel costs for `p` (timed once; zero unless estimate_costs).
  KernelCost kernel_cost(const SyncParams& p);
  /// kernel_cost(p), asked for later (by a deferred cost); zero unless estimate_costs.
  std::function<KernelCost()> kernel_cost_later(const SyncParams& p);
  bool estimating() const { return estimate_; }
  /// Whether the stages' costs are deferred (Stage::deferred_cost) instead of set now.
  bool deferring() const { return deferring_; }

 private:
  /// A stage of what ingest wrote (always stored): read by `load`, or `held` in memory already.
  std::size_t ingested(const std::string& family, const std::string& label, const std::string& path,
                       std::function<StageValue(const Store&)> load, std::function<StageValue()> held = {});
  StagePlan& plan_;
  std::shared_ptr<const CycleLabels> labels_;
  bool estimate_ = false, deferring_ = false;
  std::optional<std::size_t> ingest_;
  std::shared_ptr<KernelTimings> kernels_;
};

/// A command's runner options: its threads and producer, and the caller's hooks (cancel flag,
/// progress watcher); only MPI rank 0 writes the store.
StageRunOptions command_run_options(int threads, const RunHooks& hooks = {});
/// Runs a command's resolved plan and commits what it computed in one store update; the runner
/// holds the values of the targets. Cancelled (hooks.cancel): throws Interrupted, commits nothing.
std::unique_ptr<StageRunner> run_and_commit(const StagePlan& plan, const std::string& store, int threads,
                                            const RunHooks& hooks = {});

/// Prints a plan: text, or Graphviz DOT when `dot`.
void print_plan(const StagePlan& plan, bool dot, const std::string& title);

}  // namespace gaitflow
