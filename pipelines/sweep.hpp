#pragma once
// Parameter sweeps and cross-validation at scale (`gaitflow sweep`).
//
// A sweep runs one identification protocol at every point of a grid of parameters (the Cartesian
// product of per-parameter value lists) and tabulates accuracy per point under /sweeps/<key>.
//
// Stages. Every point is the last stage of a chain of stages, each keyed by its inputs and
// parameters and stored in the store, so a stage runs once per distinct key, in this run or any
// earlier one (an interrupted sweep, another sweep, `gaitflow sync/train/identify`):
//
//   stage      key (store path)                          depends on            parameters
//   pca        /pca                                      the training set      -
//   resample   /sync/<any key with b, F>/.../resampled   pca                   b, F
//   sync       /sync/<sync_key>   (scope subject; scope   resample              b, mu, D, F, boundary
//              all as well for covariance model|action)
//   models     /models/<model_key> (full subject models)  sync (subject)        + d (ends periodic)
//   identify   /identify/<identify_key>                  sync(s), models       + protocol, alpha,
//                                                                              covariance, pca_scope,
//                                                                              holdout, R/K, seed
//
// (pca_scope fold points need no stored stage but their own: Ω, distances and models are
// relearnt per test unit inside the identify stage.) Evaluation is demand driven: a point whose
// identify result is stored reads it and needs nothing else; otherwise each missing input is
// computed (and written) before the point's identification runs. A stage counts as *reused*
// only when its stored result was read instead of computed, and each distinct key is counted
// once per run. So sweeping alpha or d reuses every synchronisation, sweeping b reuses the PCA,
// and a second identical sweep computes nothing.
//
// Execution. Every point is planned through the stage graph (identify_stage(), pipelines/stages.hpp):
// one StagePlan holds the union of the points' stages, each distinct key once, resolved against
// the store (computed or reused), so `sweep --plan` prints what a grid would compute. The points
// whose result is stored are read; the others run in waves of `max_in_flight` points in plan order
// (grouped by the syncs they read), each wave on a oneTBB flow graph (engine/stage_graph.hpp): the
// syncs and models a wave needs are computed first, its identifications concurrently (each one
// parallel inside, over its test units). Values pass in memory and are released once no later
// stage of the plan needs them, so peak memory is bounded by a wave and the stages shared with
// later waves, not by the grid's size.
//
// Durability. Every store write is atomic (StoreWriter: temp copy + rename). Finished
// results are committed in batches: a commit rewrites the whole store, so a batch (identification
// results and the syncs and models computed with them) is committed once its compute time reaches
// 4x the last commit's time (so commit overhead stays <= 20% even for large stores; before the
// first commit its time is estimated from the store's size) or it holds `commit_points` results
// (default 64, or `max_in_flight` if more: what a kill -9 can lose at most). A point is reported finished (progress line) only once
// committed. After kill -9 the store is the last commit; running the same sweep again reuses
// every committed stage and yields the same table. SIGINT/SIGTERM (`cancel`) stops at the next
// task boundary (no new point, no new identification unit; a running all-pairs pass is
// cancelled), commits what finished and writes no table.
//
// Several processes (MPI, run_sweep_distributed). Stage keys are pure functions of the
// parameters (relative to the store's training set), every stage result is deterministic and
// bit-identical for any thread count and schedule, and grid points are independent once their
// inputs exist. So the plan can be dealt out without changing results: the points reading one
// synchronisation form a task, the ranks draw tasks from a shared counter (largest estimated
// first), write their results as part files of the store, and rank 0 links them and writes the
// table in one commit (docs/mpi.md).
#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "pipelines/identify.hpp"

namespace gaitflow {

// --- grid --------------------------------------------------------------------------------------

/// One parameter of a grid with its values (numbers for mu, D, b, F, alpha, d; names for
/// boundary, covariance, pca_scope, holdout), in the order given.
struct GridAxis {
  std::string name;                ///< canonical name (see kGridParameters)
  std::vector<double> numbers;     ///< numeric parameters
  std::vector<std::string> names;  ///< categorical parameters
  std::size_t size() const { return numbers.empty() ? names.size() : numbers.size(); }
};

/// The parameters a grid may name, in canonical order (the table's column order).
inline constexpr std::array<const char*, 10> kGridParameters = {"mu",    "D", "b",          "F",         "boundary",
                                                                "alpha", "d", "covariance", "pca_scope", "holdout"};

struct Grid {
  std::vector<GridAxis> axes;  ///< in canonical order; parameters not named keep their defaults
  /// Number of points (1 for an empty grid: the defaults).
  std::size_t points() const;
  /// Canonical text, e.g. "mu=0,0.01 D=25,50" (numbers as %.17g shortest round-trip).
  std::string canonical() const;
};

/// Parses `mu=0,0.01,0.1 D=25,50 alpha=0:4:1 covariance=pca,action`: whitespace-separated
/// name=values, values comma separated, each a value or a range start:stop:step (inclusive of
/// stop within rounding; values rounded to 12 significant digits). Names: mu, D, b, F (or
/// frames), alpha, d, boundary, covariance, pca_scope (or pca-scope), holdout. Throws
/// UsageError naming the problem: unknown parameter, duplicate parameter, empty list or value,
/// non-numeric or non-integer value, inverted range, zero or negative step, unknown category,
/// a value listed twice, more than kMaxAxisValues values of one parameter or more than
/// kMaxGridPoints points.
Grid parse_grid(const std::string& text);

/// At most 100,000 points (and values per parameter): each point is a whole identification run,
/// so 1e5 points are already days of work on one machine. (fuzz_grid found that a range of
/// 750,000 values, within the earlier 1e6 bound, took over a second just to parse under ASan.)
inline constexpr std::size_t kMaxGridPoints = 100000;
/// At most 10,000 values per parameter (a 10-minute fuzz_grid run found ranges of ~100,000
/// values taking up to 1.8 s to check under ASan).
inline constexpr std::size_t kMaxAxisValues = 10000;

/// One point of a grid: every parameter (the grid's values, defaults elsewhere).
struct SweepPoint {
  SyncParams sync;        ///< scope subject; F as given (0 = the longest cycle)
  IdentifyParams params;  ///< protocol etc. from the sweep's base
};

/// Point i of the grid (0 <= i < points()): mixed radix, the last axis varying fastest.
SweepPoint grid_point(const Grid& grid, std::size_t i, const SyncParams& base_sync, const IdentifyParams& base);

/// "mu=0.05 D=40 b=10 F=167 boundary=cyclic alpha=1 d=10 covariance=pca pca_scope=global holdout=cycle".
std::string describe_point(const SweepPoint& p);

// --- running -----------------------------------------------------------------------------------

enum class SweepStage { Pca, Resample, Sync, Models, Identify };
inline constexpr std::size_t kSweepStages = 5;
const char* sweep_stage_name(SweepStage s);

struct StageCounts {
  std::array<std::size_t, kSweepStages> computed{}, reused{};
  std::size_t total_computed() const;
  std::size_t total_reused() const;
};

/// One row of a sweep's table.
struct SweepRow {
  SweepPoint point;          ///< F resolved
  std::string identify_key;  ///< the point's /identify/<key>
  double accuracy = 0, mean_class_accuracy = 0;
  double seconds = 0;  ///< the identify stage's compute time (as stored with it)
  std::size_t tests = 0;
  bool computed = false;  ///< computed in this run (false: read from the store)
};

/// A progress event, reported from one serial place (never concurrently).
struct SweepProgress {
  enum class Kind { Point, Stage } kind = Kind::Point;
  std::size_t done = 0, total = 0;  ///< points finished (committed or reused) of all
  const SweepRow* row = nullptr;    ///< Kind::Point: the finished point's row
  std::size_t index = 0;            ///< Kind::Point: its grid index
  std::string stage;                ///< Kind::Stage: e.g. "sync b10_mu0.05_..._subject 45%"
  StageCounts counts;               ///< so far
  double elapsed = 0;               ///< seconds since the sweep started
  double eta = -1;                  ///< seconds left (estimate; -1 unknown)
};

/// What a sweep will compute and how long that is estimated to take, worked out before it starts.
/// Points and stages already in the store (an earlier or interrupted run) are not counted.
///
/// The estimate: the DSI kernels (distance and backtracking path) and the subsequence scoring are
/// timed here for each distinct (F, D, b, boundary) of the points to compute (at F <= 256 and
/// D <= 128, scaled by the cells F x (2D + 1) x b, or F x F; at most 16 timings, the rest use
/// their mean), then every stage is counted in kernel calls: a synchronisation computes the
/// all-pairs distances of its sets and one path per cycle, an identification one path (or one
/// window scoring) per test and model plus the paths that relearn the models a unit leaves cycles
/// out of (pca_scope fold adds each unit's own distances and models). That sum is divided by the
/// worker threads; the store node's serial work is added: per new synchronisation 0.1 s plus the
/// store's size at 40 MB/s (its commit), per point 0.05 s (measured on the paper set). It is meant
/// to be right within a factor of 2-3 (README, "Commands": sweeps).
struct SweepEstimate {
  std::size_t points = 0;      ///< grid points
  std::size_t to_compute = 0;  ///< points whose identification is not stored yet
  std::size_t syncs = 0;       ///< synchronisations to compute
  int workers = 1;             ///< threads (x ranks) the estimate divides by
  double seconds = 0;          ///< estimated wall time of the to_compute points
};

/// A sweep that would compute more points than this, or run for longer than kConfirmSeconds by
/// its estimate, needs SweepOptions::yes (`--yes`): UsageError otherwise, before any work.
inline constexpr std::size_t kConfirmPoints = 1000;
inline constexpr double kConfirmSeconds = 3600;

struct SweepOptions {
  std::string store;
  Grid grid;
  SyncParams base_sync;                       ///< defaults of the sync parameters not on the grid
  IdentifyParams base;                        ///< protocol, repeats, folds, seed, exclude; defaults of the rest
  ModelOptions model;                         ///< ends, splice_window (d comes from the grid)
  int threads = 0;                            ///< worker threads in all (0 = every core)
  std::size_t max_in_flight = 0;              ///< grid points in flight (0: max(2, threads / 4))
  std::size_t commit_points = 0;              ///< most points a commit waits for (0: 64, or max_in_flight if more)
  const std::atomic<bool>* cancel = nullptr;  ///< set (e.g. by SIGINT) to stop at the next task boundary
  std::function<void(const SweepProgress&)> progress;  ///< optional
  /// Distributed runs (run_sweep_distributed sets both on every rank). The points are grouped
  /// into tasks by the synchronisation they read (sweep_tasks), and the run draws task numbers
  /// from `draw` (a counter the ranks share: each task goes to the first rank that asks) until
  /// one is past the last; it writes its results through staged writers (StoreWriter::staged:
  /// part files, no root), hands their parts to `staged`, and writes no table.
  std::function<std::size_t()> draw;
  std::function<void(const std::vector<StagedPart>&)> staged;
  /// Run even above kConfirmPoints points to compute or kConfirmSeconds estimated (`--yes`).
  bool yes = false;
  /// Print the estimate (progress::note) and check it against the limits before the run. The
  /// runs of run_sweep_distributed turn it off: it checks once, for the whole grid.
  bool check_size = true;
  /// Store each point's per-test arrays in /identify/<key> (`--keep-tests`); off by default: a
  /// point then costs its summary and confusion (docs/store.md, /identify).
  bool keep_tests = false;
  /// Store the synchronisations and models the points compute (/sync/<key>, /models/<key>;
  /// `--keep-syncs`); off by default: on the paper set they are about 2.9 MB a sync and 0.5 MB a
  /// model set, most of a sweep's store, and cost well under a second each to recompute. Without
  /// them a later sweep or identify recomputes the syncs its new points need.
  bool keep_syncs = false;
};

struct SweepSummary {
  std::string key;             ///< /sweeps/<key>
  std::vector<SweepRow> rows;  ///< grid order; complete unless interrupted
  StageCounts counts;
  std::size_t finished = 0;  ///< points finished in this run (computed or reused)
  bool interrupted = false;  ///< stopped by `cancel`: no table written
  double seconds = 0;
  /// Per grid point: its row was finished by this run (all of them for a whole run; a
  /// distributed rank's share for one of its ranks).
  std::vector<char> have;
  std::size_t tasks = 0;     ///< distributed runs: tasks this rank ran (of all in sweep_tasks)
  double cost = 0;           ///< their estimated cost (seconds of one thread; rank 0 alone knows it)
};

/// The /sweeps/<key> name of a sweep: "<protocol>_<16 hex digits>", a hash of its canonical
/// description (grid, protocol and the protocol parameters that matter to it, model options).
std::string sweep_key(const SweepOptions& opt);

/// The stage plan of a sweep (every point's stages, computed or reused) with its estimate, as text
/// or Graphviz DOT (`sweep --plan [--dot]`); no work, no writes.
std::string sweep_plan(const SweepOptions& opt, bool dot);

/// Validates every grid point against the store and estimates the sweep (no work, no writes).
/// `ranks`: processes that will share the grid (the estimate divides by threads x ranks).
SweepEstimate estimate_sweep(const SweepOptions& opt, int ranks = 1);

/// "sweep: 120 points: 96 to compute (24 stored), 4 synchronisations; estimated 0:42 with 2 threads".
std::string describe_estimate(const SweepEstimate& e);

/// Throws UsageError unless `yes` or the estimate is within kConfirmPoints and kConfirmSeconds.
void check_sweep_size(const SweepEstimate& e, bool yes);

/// Validates every grid point against the store (UsageError / DataError before any work), prints
/// the estimate and checks its size (check_sweep_size, unless !opt.check_size), runs the sweep and
/// writes /sweeps/<key> (unless interrupted). See the top of this file.
SweepSummary run_sweep(const SweepOptions& opt);

/// run_sweep over the ranks of a distributed run (engine/distributed.hpp; run_sweep itself with
/// one rank). Rank 0 opens the store's writer first (its lock is held for the whole run, so no
/// other writer's clean-up can remove the ranks' uncommitted parts); every rank then draws tasks
/// (groups of points reading one synchronisation, largest estimated cost first) from a counter
/// on rank 0, computes them and writes their results as part files of the store itself
/// (StoreWriter::staged), fsynced. Rank 0 gathers the parts' names and the rows (a few hundred
/// bytes a point), links the parts into its root, writes the table and commits: one atomic
/// update, nothing copied. The results are those of a single process whatever the schedule:
/// each stage is the same deterministic computation wherever it runs. A rank that fails ends
/// the job before rank 0 commits: the store is unchanged and the parts written so far are
/// removed by the next writer. Counts in the summary are the sums over the ranks.
SweepSummary run_sweep_distributed(const SweepOptions& opt);

/// Writes the table of `sum` (every row finished) as /sweeps/<key>, replacing one there.
void write_sweep_table(StoreWriter& w, const SweepOptions& opt, const SweepSummary& sum, double seconds);

/// The tasks a distributed sweep deals out (grid indices, each task the points that read one
/// synchronisation, in plan order), largest estimated cost first, with their costs (seconds of
/// one thread, from the plan's kernel timings). `costs` may be null.
std::vector<std::vector<std::size_t>> sweep_tasks(const SweepOptions& opt, std::vector<double>* costs = nullptr);

// --- stored sweeps -----------------------------------------------------------------------------

/// A stored sweep table (columns of equal length).
struct SweepTable {
  std::string key, protocol, grid;
  std::vector<std::string> columns;             ///< in order
  std::vector<std::vector<std::string>> cells;  ///< [row][column], as text (numbers %.17g)
  std::vector<double> accuracy, mean_class_accuracy;
};
std::vector<SweepTable> read_sweep_tables(const Store& store);

/// The one "best point" rule of sweeps: a point (accuracy, mean class accuracy) beats the best so
/// far when its accuracy is higher, or equal with a higher mean class accuracy (so ties keep the
/// earlier point).
inline bool better_point(double accuracy, double mean_class, double best_accuracy, double best_mean_class) {
  return accuracy > best_accuracy || (accuracy == best_accuracy && mean_class > best_mean_class);
}

/// The best row of a table: highest accuracy, then mean class accuracy, then lowest index
/// (-1 for an empty table).
std::ptrdiff_t best_row(const SweepTable& t);

/// Writes each stored sweep as DIR/sweep_<key>.csv (header + one line per point); returns the files.
std::vector<std::string> export_sweep_csv(const std::string& store, const std::string& dir);

}  // namespace gaitflow
