#pragma once
// The synchronisation pipeline (method.md §4–§7): PCA space, resampling, all-pairs DSI distances,
// median selection and synchronisation of every cycle to the median, per set of cycles.
#include <string>
#include <vector>

#include <functional>
#include <map>
#include <memory>

#include "engine/messages.hpp"
#include "engine/stage_graph.hpp"
#include "nodes/allpairs.hpp"
#include "nodes/dsi.hpp"
#include "nodes/median.hpp"
#include "nodes/pca.hpp"

namespace gaitflow {

class Store;
class StoreWriter;
class MatrixSpill;

enum class SyncScope { All, Subject };
inline constexpr EnumTable<SyncScope, 2> kScopeNames{{{SyncScope::All, "all"}, {SyncScope::Subject, "subject"}}};
const char* scope_name(SyncScope s);
SyncScope parse_scope(const std::string& s);  // throws UsageError

/// The largest resampled cycle length F accepted (--frames, or the longest cycle that F = 0
/// resolves to). Real walking cycles are about 100-170 frames at 120 Hz, so 10,000 is 60x
/// oversampling; and the synchronising DP keeps F x (F + 2D) doubles per thread (800 MB at
/// F = 10,000), which grows with the square of F.
inline constexpr int kMaxFrames = 10000;

/// Parameters of a synchronisation. Defaults are justified in the README ("Choosing μ and D").
struct SyncParams {
  int b = 10;        ///< PCA dimensions, 1..36
  double mu = 0.05;  ///< penalty per unit change of disparity (README: Choosing mu and D)
  int D = 40;        ///< disparity range [-D, D], < F
  int F = 0;         ///< resampled frames; 0 = the longest training cycle's length
  Boundary boundary = Boundary::Cyclic;
  SyncScope scope = SyncScope::All;
  /// Arithmetic of the all-pairs distances (median choice, leave-one-out medians); the
  /// synchronising paths are always double. Float adds "_f32" to the key.
  Precision precision = Precision::Double;
  /// DSI parameters of these sync parameters.
  DsiParams dsi() const { return DsiParams{D, mu, boundary, precision}; }
  /// Throws UsageError for b outside 1..36, F outside 3..kMaxFrames, D < 0, D >= F, mu < 0
  /// (F must be resolved).
  void validate() const;
};

/// Bytes a synchronisation of N cycles with these parameters needs at its peak, about: the
/// resampled and synchronised cycles and their copies (6 x N x F x b doubles), the disparities
/// (N x F ints) and, with `matrix`, the distance matrix (N x N doubles; `sync` streams it and
/// never holds it), plus, per worker thread, the rows of the backtracking DP (F x (F + 2D + 40)
/// doubles). Identification and training need no more.
double sync_memory_estimate(const SyncParams& p, std::size_t N, int threads, bool matrix = true);

/// The memory a command may plan for: GAITFLOW_MEMORY_LIMIT (bytes) when set, else 3/4 of the
/// smaller of the physical memory and the address-space limit (ulimit -v).
double memory_limit();

/// The store's training set as the sync needs it.
struct TrainingSet {
  std::vector<int> subject;  ///< per cycle
  std::vector<std::string> trial;
  std::vector<RowMatrix> postures;  ///< per cycle: its frames [a, b) then the closing frame b
  int longest = 0;                  ///< longest cycle (frames a..b-1)
};
TrainingSet read_training_set(const Store& store);
/// The same, reading /postures/data in slices of whole cycles of about `slice_rows` rows (0, the
/// one above: an eighth of the rows, 4096 to 2^20), so that the postures are never held twice.
TrainingSet read_training_set(const Store& store, std::int64_t slice_rows);
/// Called with the postures of cycles first, first + 1, ... of one slice (each cycle's frames then
/// its closing frame); it may take (move) them.
using CycleSlices = std::function<void(std::size_t first, std::vector<RowMatrix>& postures)>;
/// The labels (subject, trial, longest; postures empty) after handing the postures to `each`
/// slice by slice, in order, with the checks of the one above: the postures are never all in
/// memory (a streamed sync, issue 19).
TrainingSet read_training_set(const Store& store, std::int64_t slice_rows, const CycleSlices& each);

/// PCA over all postures of the training cycles (closing frames excluded).
Pca fit_training_pca(const TrainingSet& set);

/// Projects each cycle to b dims and resamples it to F frames: result row i = cycle i, F*b values.
RowMatrix resample_set(const TrainingSet& set, const Pca& pca, int b, int F, int threads);

/// `sync --distances`: whether the N x N distance matrix is kept in the store. The median and
/// the synchronised set never depend on it.
enum class DistancesMode { All, None, Auto };
inline constexpr EnumTable<DistancesMode, 3> kDistancesNames{
    {{DistancesMode::All, "all"}, {DistancesMode::None, "none"}, {DistancesMode::Auto, "auto"}}};
/// `--distances auto` keeps the matrix of a set of at most this many cycles (128 MB of float64,
/// about 100 MB compressed in the store); larger sets store only the median and its row sums.
inline constexpr std::size_t kAutoKeepDistances = 4000;

/// How a synchronisation finds its median and what it keeps of the distances (not part of the
/// key: the median is the same either way, the sampled one with probability >= its confidence).
/// The default is what every stage but `gaitflow sync` asks for: the exact median from the whole
/// matrix, held in memory (identification's leave-one-out models need it) and stored.
struct SyncMedian {
  MedianOptions median;
  DistancesMode distances = DistancesMode::All;
  /// The matrix as a RowMatrix in the result (SyncedSet::distance); else it is streamed: row
  /// sums accumulate as blocks finish and a kept matrix goes to a MatrixSpill band by band.
  bool in_memory = true;
  /// Where a spilled matrix waits for the commit (the store's directory; "" = the temp dir).
  std::string spill_dir;
  /// Whether a set of N cycles keeps its matrix.
  bool keep(std::size_t N) const {
    return distances == DistancesMode::All || (distances == DistancesMode::Auto && N <= kAutoKeepDistances);
  }
  /// Whether an exact median of N cycles computes the whole matrix in memory (all_pairs_distance,
  /// whose kernel may take both directions of a pair at once; streamed row sums do so only when
  /// they keep no matrix, allpairs.hpp) rather than streamed row sums: when
  /// in_memory, or when the matrix is kept anyway and N <= kAutoKeepDistances (at most 128 MB).
  /// The stored datasets are the same bit for bit either way.
  bool matrix_in_memory(std::size_t N) const {
    return in_memory || (median.method == MedianMethod::Exact && keep(N) && N <= kAutoKeepDistances);
  }
  /// Whether an exact median of N cycles holds the N x N matrix: in one process when
  /// matrix_in_memory(N); shared over MPI ranks (`shared`) on every rank whenever it is in memory
  /// or kept (else the ranks send row sums only).
  bool holds_matrix(std::size_t N, bool shared) const {
    return shared ? in_memory || keep(N) : matrix_in_memory(N);
  }
  /// UsageError for a bad confidence, or --median sampled with --distances all.
  void validate() const;
};

/// One synchronised set of cycles (method.md §7).
struct SyncedSet {
  std::vector<std::int64_t> cycles;     ///< rows of /cycles
  RowMatrix resampled;                  ///< [N, F*b]
  RowMatrix distance;                   ///< [N, N] when held in memory; else empty
  std::shared_ptr<const MatrixSpill> distance_spill;  ///< the kept matrix, streamed (else null)
  std::int64_t median = 0;              ///< index into cycles
  std::vector<std::int32_t> disparity;  ///< [N, F]
  RowMatrix synchronized;               ///< [N, F*b]
  /// A streamed sync (sync_stream.cpp) has the two [N, F, b] sets in these instead of
  /// `resampled` and `synchronized` (then empty): compressed, waiting for the commit.
  std::shared_ptr<const MatrixSpill> resampled_spill, synchronized_spill;
  /// How the median was found: method, confidence and seed (sampled), and what it cost.
  MedianOptions median_options;
  MedianResult median_info;  ///< pairs, the winner's exact row sum, the row sums (exact)
};

/// D_n of row n of a distance matrix, summed in the order m = 0..N-1 (m != n).
double matrix_row_sum(const RowMatrix& distance, Eigen::Index n);
/// Median = argmin of the distance matrix's row sums (ties: lowest index).
std::int64_t select_median(const RowMatrix& distance);

/// The exact median of X from streamed row sums into s.median and s.median_info; a matrix that
/// `how` keeps goes to s.distance_spill in bands of its chunk rows (the stream's bands are a
/// multiple of them, at least 32 rows).
void median_streamed(SyncedSet& s, const RowMatrix& x, int F, int b, const DsiParams& dsi, int threads,
                     const AllPairsProgress& progress, const SyncMedian& how);

/// All-pairs distances, the median, and every cycle synchronised to the median. `progress` is
/// passed to the all-pairs pass (an exception it throws cancels the pass and comes out here).
/// `how` picks the median search and what is kept of the matrix (SyncMedian).
SyncedSet synchronize_set(RowMatrix resampled, std::vector<std::int64_t> cycles, int F, int b,
                          const DsiParams& dsi, int threads, const AllPairsProgress& progress = {},
                          bool distributed = false, const SyncMedian& how = {});

/// The sets a scope synchronises, name -> rows of /cycles: "all" -> every row, or one set per
/// subject named "SS" (in subject order).
std::map<std::string, std::vector<std::int64_t>> sync_sets(const std::vector<int>& subject, SyncScope scope);

/// Writes /sync/<key> (replacing it): the parameters as attributes and each synchronised set
/// (the group itself for scope all, subgroup "SS" per subject otherwise).
void write_sync_group(StoreWriter& w, const std::string& key, const SyncParams& p,
                      const std::vector<std::pair<std::string, SyncedSet>>& sets);

/// The `/sync/<key>` group name of a parameter set.
std::string sync_key(const SyncParams& p);

/// `sync --stream`: whether the command streams (pipelines/sync_stream.cpp, issue 19): the postures
/// read from the store slice by slice, X in a file beside the store (sampled) or in memory
/// (exact), the synchronised set made in blocks and both [N, F, b] sets compressed as they come.
/// The datasets are bitwise those of the in-memory stage graph; only scope all, one process.
enum class SyncStream { Auto, On, Off };
inline constexpr EnumTable<SyncStream, 3> kStreamNames{
    {{SyncStream::Auto, "auto"}, {SyncStream::On, "on"}, {SyncStream::Off, "off"}}};
/// `--stream auto` streams when what the in-memory path holds and the streamed one does not (the
/// postures, 8 x 36 bytes each, and the sets of sync_memory_estimate, 8 x (6 N F b + N F / 2)
/// bytes) exceeds this: from about N = 10,000 augmented cycles at F = 174, b = 10.
inline constexpr double kStreamAboveBytes = 1e9;

struct SyncOptions {
  std::string store;
  SyncParams params;
  int threads = 0;
  bool force = false;  ///< recompute even when /sync/<key> exists
  RunHooks hooks;      ///< cancel flag and progress watcher (the Python package)
  /// --median, --confidence, --seed and --distances (SyncMedian: `sync` streams the matrix).
  MedianOptions median;
  DistancesMode distances = DistancesMode::Auto;
  SyncStream stream = SyncStream::Auto;  ///< --stream
};

struct SyncSummary {
  std::string key;
  bool reused = false;
  int F = 0;
  std::vector<double> explained;                              ///< cumulative explained variance, b = 1..36
  std::vector<std::pair<std::string, std::int64_t>> medians;  ///< set name -> median cycle row
  std::vector<std::string> median_names;  ///< per set: its median's cycle_name ("35_14 cycle 0 (frames 16–149)")
  std::string median_method;  ///< "exact" or "sampled"
  std::size_t pairs = 0;      ///< ordered pairs the median searches computed (0 when reused)
  double seconds = 0;
};

/// Replaces /pca with `pca` (mean, components, eigenvalues, explained_variance_ratio).
void write_pca(StoreWriter& w, const Pca& pca);
/// Cycle xm synchronised to the median `base` (itself when `is_median`: the identity path):
/// the F x b synchronised row into `out`, its F disparities into `disparity`.
void synchronize_to_median(const double* base, const double* xm, bool is_median, int F, int b, const DsiParams& dsi,
                           double* out, std::int32_t* disparity);

/// A synchronisation planned against its store (pipelines/stages.hpp): the plan (resolved), its
/// sync and PCA stages, and the resolved parameters.
struct SyncJob {
  std::unique_ptr<StagePlan> plan;
  std::size_t sync = 0, pca = 0;
  SyncParams params;
};
/// Plans run_sync (no work): `estimate` times the kernels for the stages' costs.
SyncJob plan_sync(const SyncOptions& opt, bool estimate = false);

/// Runs (or reuses) the synchronisation and writes /pca and /sync/<key> atomically.
SyncSummary run_sync(const SyncOptions& opt);

/// Whether run_sync streams (SyncStream; UsageError for --stream on where it cannot: MPI, scope
/// subject). `p` resolved.
bool sync_streams(const SyncOptions& opt, const Store& store, const SyncParams& p);
/// Whether run_sync(opt) takes the streamed path, from its store (reads shapes only).
bool sync_run_streams(const SyncOptions& opt);
/// What a streamed run would do, as `sync --plan` prints it: its steps (it runs no stage graph),
/// the key, N, and the peak memory it expects (stream_memory_estimate).
std::string streamed_sync_plan(const SyncOptions& opt);
/// Bytes a streamed sync of N cycles holds at its peak, about (X when the median is exact, the
/// disparities, a slice of postures, a block of cycles, the DP rows of each thread).
double stream_memory_estimate(const SyncParams& p, std::size_t N, int threads, bool exact);
/// run_sync's streamed path (pipelines/sync_stream.cpp): the same store, bitwise.
SyncSummary run_sync_streamed(const SyncOptions& opt);
/// Medians of a stored /sync/<key> (set name -> cycle row), two small reads a set.
std::vector<std::pair<std::string, std::int64_t>> stored_medians(const Store& store, const std::string& key);

/// Resolves F (0 -> longest cycle of the store) and validates, including that the memory the
/// store's N cycles need at this F (sync_memory_estimate, with `threads` workers; 0 = all cores)
/// is within memory_limit(): UsageError otherwise. Used before any work starts.
/// `matrix`: the run holds the N x N matrix in memory (sync_memory_estimate).
/// F resolved and the parameters validated, without the memory check.
SyncParams resolve_frames(const Store& store, SyncParams p);
/// `streamed`: the limit is checked against stream_memory_estimate instead (`matrix` then means
/// an exact median, whose X is held).
SyncParams resolve_sync_params(const Store& store, SyncParams p, int threads = 0, bool matrix = true,
                               bool streamed = false);

/// The SyncMedian of a `gaitflow sync` run (streamed; under MPI, with more than one rank, the
/// shared all-pairs pass still holds the matrix).
SyncMedian sync_median_of(const SyncOptions& opt);
/// Whether the stored group /sync/<key> serves `how`: every set has /distance when the matrix
/// is wanted (in memory, or --distances all), and an exact request is not served by a sampled
/// median.
bool sync_group_serves(const Store& store, const std::string& key, const SyncMedian& how);

}  // namespace gaitflow
