#pragma once
// The stage graph: the one place where gaitflow's work is described, planned and run.
//
// Every command (sync, train, identify, analyze, paper), every point of a sweep grid and every
// library call describes what it wants as *target stages* of a StagePlan. A stage is declared
// once, by its family in pipelines/stages*.cpp: its key (made from its parameters and the keys of
// its inputs, so a stored result is never reused against other inputs), its inputs, a pure
// compute function on in-memory values, and how its result is read from and written to the store.
//
// Describing is separate from running (as in Taskflow): StagePlan::add() builds the DAG and
// resolve() decides, against the store, which stages are computed and which are *reused* (read
// from the store: the store is the cache); nothing runs. StageRunner then runs the stages that
// are needed on a oneTBB flow graph, one continue_node per stage and one edge per input, so
// independent stages (the scope-all and scope-subject syncs, the identification runs of `paper`)
// run concurrently and results pass between stages in memory. Store reads are serialised (HDF5
// is not thread-safe); computed results are written in one commit (commit(): one StoreWriter,
// under the store's lock, with the integrity checks of docs/store.md).
//
//   StagePlan plan;                         // describe
//   const auto t = plan.add(stage);         // (pipelines/stages.hpp adds whole families)
//   plan.target(t);
//   plan.resolve(store);                    // decide: compute or reuse
//   std::cout << plan.text();               // `gaitflow plan ...` (or plan.dot())
//   StageRunner run(plan, store_path, {threads});
//   run.run();                              // execute
//   run.commit();                           // one atomic store update
//   const auto& r = run.get<Result>(t);
#include <atomic>
#include <cstddef>
#include <exception>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

namespace gaitflow {

class Store;
class StoreWriter;
struct StagedPart;

namespace progress {
class Stage;
}

/// A stage's result in memory. Each family knows its type (value_as<T>).
using StageValue = std::shared_ptr<const void>;

template <class T>
StageValue make_stage_value(T&& v) {
  return std::make_shared<const std::decay_t<T>>(std::forward<T>(v));
}
template <class T>
const T& value_as(const StageValue& v) {
  return *static_cast<const T*>(v.get());
}

/// What a compute function gets: its inputs' values (in the order of Stage::inputs) and the run.
struct StageContext {
  const std::vector<StageValue>& inputs;
  int threads = 0;                            ///< --threads of the run (0 = every core)
  const std::atomic<bool>* cancel = nullptr;  ///< set: stop at the next task boundary (Interrupted)
  progress::Stage* progress = nullptr;        ///< the stage's progress (Stage::progress_total > 0)
  /// A short status for reporters (e.g. "sync <key> 45%"); may be called from any thread.
  std::function<void(const std::string&)> status;
  template <class T>
  const T& input(std::size_t k) const {
    return value_as<T>(inputs.at(k));
  }
};

/// One stage of a plan.
struct Stage {
  std::string family;               ///< "pca", "resample", "sync", "models", "identify", "analyze", ...
  std::string key;                  ///< unique in a plan: family, parameters and the keys of its inputs
  std::string label;                ///< shown in plans, e.g. "sync b10_mu0.05_D40_F167_cyclic_all"
  std::string store_path;           ///< where the result lives in the store ("" = in memory only)
  std::vector<std::size_t> inputs;  ///< indices of its input stages in the plan
  /// True when the store holds this result (null: never stored, always computed).
  std::function<bool(const Store&)> stored;
  /// Reads the stored result (called only when stored() is true).
  std::function<StageValue(const Store&)> load;
  /// Set instead of `load` for a stored result the plan already holds in memory (e.g. the labels
  /// read while planning): taken without the store's lock, so the thread that takes it is not
  /// held up by another stage's read (it joins that read's parallel work instead).
  std::function<StageValue()> held;
  /// Computes the result from the inputs' values: a pure function, no store access.
  std::function<StageValue(const StageContext&)> compute;
  /// Writes a computed result into the commit's writer (null: the result is not stored).
  std::function<void(StoreWriter&, const StageValue&)> write;
  /// Estimated seconds of one thread's work to compute it (plans, sweep estimates).
  double cost = 0;
  /// Set instead of `cost` when the estimate waits for something still being measured (the DSI
  /// kernels' timing, which a sweep overlaps with its training set's read): StagePlan::cost()
  /// evaluates it when a cost is asked for.
  std::function<double()> deferred_cost;
  /// > 0: the run opens a progress stage named progress_name with this many `progress_unit`s.
  std::size_t progress_total = 0;
  std::string progress_name, progress_unit;
  /// Done outside the runner before it starts (ingest): planned and shown, never run.
  bool external = false;
};

/// What resolve() decided for a stage.
enum class StageStatus {
  Unneeded,  ///< not needed by any target (or by a stage that is computed)
  Reuse,     ///< read from the store
  Compute,   ///< computed in this run
  External,  ///< done before the run by its caller (e.g. ingest); shown in plans, never run
};
const char* stage_status_name(StageStatus s);

class StagePlan {
 public:
  /// Adds a stage and returns its index; a stage whose key is already planned is not added again
  /// (its index is returned), so the stages shared by targets are planned and run once.
  std::size_t add(Stage s);
  /// The index of a planned key, or nullopt.
  std::optional<std::size_t> find(const std::string& key) const;
  /// Marks a stage as a target: its value is wanted. `force`: compute it even when stored.
  void target(std::size_t i, bool force = false);

  /// Decides what is computed and what is reused: a target is reused when stored (and not
  /// forced), else computed; a computed stage needs its inputs, recursively. No work is done.
  void resolve(const Store& store);

  const std::vector<Stage>& stages() const { return stages_; }
  const Stage& stage(std::size_t i) const { return stages_.at(i); }
  /// Makes stage `i` one whose value is never written (computed in memory for its consumers,
  /// released after them), e.g. a sweep's syncs and models without `--keep-syncs`.
  void drop_write(std::size_t i) { stages_.at(i).write = nullptr; }
  StageStatus status(std::size_t i) const { return status_.at(i); }
  const std::vector<std::size_t>& targets() const { return targets_; }
  bool is_target(std::size_t i) const { return is_target_.at(i) != 0; }
  std::size_t size() const { return stages_.size(); }

  /// Computed / reused stages per family.
  std::map<std::string, std::pair<std::size_t, std::size_t>> counts() const;
  /// Sum of the costs of the stages to compute.
  double compute_cost() const;
  /// Stage i's estimated cost (its deferred_cost evaluated, if it has one).
  double cost(std::size_t i) const;

  /// The plan as text: one line per needed stage in run order, with its inputs, status and cost.
  std::string text() const;
  /// The plan as Graphviz DOT (`dot -Tpng`): computed stages filled, reused ones outlined.
  std::string dot(const std::string& title = "gaitflow") const;

 private:
  void need(std::size_t i);
  std::vector<Stage> stages_;
  std::map<std::string, std::size_t> index_;
  std::vector<std::size_t> targets_;
  std::vector<char> is_target_, force_;
  std::vector<StageStatus> status_;
  const Store* resolving_ = nullptr;
};

/// A watcher of a run's progress stages (the Python package's progress callback and tqdm bar).
using StageWatch = std::function<void(const std::vector<const progress::Stage*>&)>;

struct StageRunOptions {
  int threads = 0;                            ///< 0 = every core
  const std::atomic<bool>* cancel = nullptr;  ///< stop at the next task boundary
  bool write = true;                          ///< false: commit() writes nothing (MPI rank > 0)
  std::string producer;                       ///< the producer attribute of the commit
  int commit_threads = 0;                     ///< threads of commit()'s chunk filters (0: threads)
  /// Set (a distributed sweep's ranks): commit() writes through a staged writer
  /// (StoreWriter::staged: part files only, no root commit) and hands the parts it wrote here.
  std::function<void(const std::vector<StagedPart>&)> staged;
  /// Called (serially) after each stage has run, with its index, status and seconds.
  std::function<void(std::size_t, StageStatus, double)> on_stage;
  /// Forwarded to StageContext::status.
  std::function<void(const std::string&)> status;
  bool progress = true;  ///< open a progress stage for each computed stage with a total
  /// A watcher of the run's progress stages (the Python package's progress callback and tqdm bar):
  /// called on the run's thread with the stages it opened before any runs, and with an empty list
  /// before they are closed. Their counters may be read from any thread in between.
  StageWatch watch;
};

/// Shows `stages` to `watch` for its lifetime (the empty list when it ends, also on a throw).
class WatchedStages {
 public:
  WatchedStages(const StageWatch& watch, const std::vector<const progress::Stage*>& stages) : watch_(watch) {
    if (watch_) watch_(stages);
  }
  ~WatchedStages() {
    if (watch_) watch_({});
  }
  WatchedStages(const WatchedStages&) = delete;
  WatchedStages& operator=(const WatchedStages&) = delete;

 private:
  const StageWatch& watch_;
};

/// What a caller outside the CLI (the Python package) hands a command: a cancel flag (checked at
/// the task boundaries; a cancelled command throws Interrupted and writes nothing) and a watcher
/// of its progress stages (StageRunOptions::watch).
struct RunHooks {
  const std::atomic<bool>* cancel = nullptr;
  StageWatch watch;
  bool cancelled() const { return cancel && cancel->load(); }
};

/// Runs a resolved plan. Values of the stages that ran stay in memory until released (a value no
/// later stage of the plan needs is released as soon as its last consumer has run, unless it is a
/// target).
class StageRunner {
 public:
  StageRunner(const StagePlan& plan, std::string store_path, StageRunOptions opt);
  ~StageRunner();
  StageRunner(const StageRunner&) = delete;
  StageRunner& operator=(const StageRunner&) = delete;

  /// Runs every needed stage that has not run yet (the targets' closure), or only those that
  /// `targets` need (a sweep's wave). Exceptions of a stage come out here (Interrupted when
  /// cancelled); stages that finished before stay done and their results pending for commit().
  void run();
  void run(const std::vector<std::size_t>& targets);

  bool done(std::size_t i) const { return done_.at(i) != 0; }
  StageValue value(std::size_t i) const;
  template <class T>
  const T& get(std::size_t i) const {
    return value_as<T>(value(i));
  }
  /// Forgets a target's value (after the caller has used it).
  void release(std::size_t i);
  /// Seconds each stage took (load or compute), -1 for stages that did not run.
  double seconds(std::size_t i) const { return seconds_.at(i); }

  /// Computed results not yet written.
  std::size_t pending() const { return pending_.size(); }
  /// Writes every pending result (and whatever `extra` writes) in one atomic store update.
  /// Closes the run's reader first; a later run() reopens it. Returns the seconds it took.
  /// Waits for a background commit first.
  double commit(const std::function<void(StoreWriter&)>& extra = {});
  /// commit() on a background thread, so the next run() computes while it writes: the results
  /// pending now are written in one atomic update (their values kept until it is done); the
  /// store is read and written by one thread at a time (a run's loads wait for it). One at a
  /// time: waits for the previous one first.
  void commit_async();
  /// Waits for the background commit (if any); returns its seconds (0 if none) and rethrows
  /// what it threw.
  double wait_commit();
  bool committing() const { return commit_thread_.joinable(); }
  /// The store as this run reads it (opened on first use).
  const Store& reader();
  /// Closes the reader (before another process or writer replaces the store).
  void close_reader();
  /// Makes `store` (opened read-only on this run's store path, e.g. by the planner) the run's
  /// reader, so the run does not open the root and its parts again (each open file costs HDF5 a
  /// metadata cache, ~1.3 ms of fresh memory on the development VM).
  void adopt_reader(std::unique_ptr<Store> store);

 private:
  void run_set(const std::vector<char>& want);
  double write(const std::vector<std::size_t>& pending, const std::function<void(StoreWriter&)>& extra);
  bool held_for_commit(std::size_t i) const;  // under state_mutex_
  const StagePlan& plan_;
  std::string store_path_;
  StageRunOptions opt_;
  std::vector<StageValue> values_;
  std::vector<char> done_;
  std::vector<double> seconds_;
  std::vector<std::size_t> consumers_left_;  // computed consumers not yet run, per stage
  std::vector<std::size_t> pending_;         // computed, with write(), not yet committed
  std::vector<std::size_t> committing_;      // being written by the background commit
  std::thread commit_thread_;
  double commit_seconds_ = 0;
  std::exception_ptr commit_error_;
  std::unique_ptr<Store> reader_;
  std::mutex store_mutex_;  // HDF5 access: one thread at a time
  std::mutex state_mutex_;
};

}  // namespace gaitflow
