#pragma once
// The HDF5 store: a thin, checked wrapper of the HDF5 C API.
//
// Every dataset, model and result of gaitflow lives in one HDF5 file, written so that h5py
// users can read it (see shared/STYLE.md):
//   * the root carries `schema = "gaitflow"`, `schema_version = 1` (int64) and `producer`;
//   * datasets are row-major with the shape given by the caller (h5py sees the same shape);
//     float64 / int32 / int64 are stored little-endian, strings as variable-length UTF-8;
//   * datasets larger than 64 KiB are chunked and compressed (shuffle + deflate level 4), small
//     ones are contiguous;
//   * object modification times are not recorded and the library-version bounds are fixed,
//     so the same content written twice gives byte-identical files.
//
// Every HDF5 call is checked; a failure throws StoreError (exit code 4) whose message names
// the file and the object, e.g. "store.h5: /cycles/start: cannot open dataset". HDF5's own
// error-stack printing is silenced process-wide the first time a store is opened.
//
// Writes are atomic: a StoreWriter writes to a new temp file `<target>.tmp.<pid>.<random>` beside
// the target (created exclusively, never through a link; a copy of the existing store, if any)
// and commit() renames it over the target; without commit() the temp file is deleted and the
// target is left untouched. A store path that is a symbolic link is followed: the file it points
// to is locked and replaced.
//
// Lost updates (docs/store.md, "Integrity"): every store carries the identity of its ingested data
// (root attribute `ingest_id`), and every result group the ingest id it was computed from.
// Inside a ReadScope (one per command), the first read of a store pins its ingest id; any later
// read, and every writer, checks it under the lock and throws StoreConflict (exit 4) when another
// process replaced the ingested data meanwhile, so a commit never mixes results of two ingests.
//
// Thread safety: libhdf5 (serial build) is NOT thread-safe, not even across different files.
// One serial place (one flow-graph node, or code under one mutex) must do all store I/O; none
// of these classes may be used concurrently with any other HDF5 use in the process.
#include <hdf5.h>

#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "engine/errors.hpp"
#include "engine/messages.hpp"

namespace gaitflow {

inline constexpr const char* kStoreSchema = "gaitflow";  ///< root attribute `schema`
inline constexpr std::int64_t kStoreSchemaVersion = 2;   ///< newest `schema_version` we read (and write)
/// schema_version 1: one self-contained HDF5 file. 2: a root file whose result and ingest groups
/// are external links to immutable part files in `<store>.parts/` (docs/store.md, "Files on disk").
inline constexpr std::int64_t kStoreSingleFileVersion = 1;

/// Datasets larger than this many bytes are chunked and compressed.
inline constexpr std::size_t kStoreChunkThreshold = 64 * 1024;

/// Root attribute naming the ingested data (a content hash of /cycles and /postures), and the
/// attribute of every result group naming the ingested data it was computed from.
inline constexpr const char* kIngestIdAttr = "ingest_id";

/// Another process changed the store's ingested data while this command ran (exit code 4).
class StoreConflict : public StoreError {
 public:
  explicit StoreConflict(const std::string& what) : StoreError(what) {}
};

/// One command's view of its stores. While a scope is open (scopes nest; the outermost one
/// counts), the first read of each store pins the identity of its ingested data; every later
/// Store::open_read and every StoreWriter of that store (after taking its lock) checks that the
/// store still holds the same ingested data and throws StoreConflict otherwise. A StoreWriter
/// that commits new ingested data (ingest) moves the pin to it. Not for concurrent use.
class ReadScope {
 public:
  ReadScope();
  ~ReadScope();
  ReadScope(const ReadScope&) = delete;
  ReadScope& operator=(const ReadScope&) = delete;
};

/// Owns one HDF5 identifier and closes it with the matching H5?close (move-only).
class Handle {
 public:
  using Closer = herr_t (*)(hid_t);

  Handle() noexcept = default;
  /// Takes ownership of `id` (which must be valid), to be closed with `closer`.
  Handle(hid_t id, Closer closer) noexcept : id_(id), closer_(closer) {}
  ~Handle() { (void)close(); }

  Handle(Handle&& o) noexcept : id_(o.id_), closer_(o.closer_) { o.id_ = H5I_INVALID_HID; }
  Handle& operator=(Handle&& o) noexcept;
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;

  hid_t get() const noexcept { return id_; }
  bool valid() const noexcept { return id_ >= 0; }
  /// Closes now (no-op when empty); returns the H5?close status so callers that must know
  /// (closing a file being written) can check it.
  herr_t close() noexcept;

 private:
  hid_t id_ = H5I_INVALID_HID;
  Closer closer_ = nullptr;
};

/// An n-dimensional array read from the store: row-major `data`, `shape` outermost first.
/// A scalar dataset has an empty shape and one element.
template <class T>
struct Array {
  std::vector<T> data;
  std::vector<hsize_t> shape;
};
using ArrayD = Array<double>;
using ArrayI32 = Array<std::int32_t>;
using ArrayI64 = Array<std::int64_t>;

class StoreWriter;
class MatrixSpill;
namespace detail {
struct SyncFile;  // engine/detail/store_internal.hpp
}

/// A part file a staged writer wrote (StoreWriter::staged): the unit it holds ("/identify/<key>")
/// and its name as a root's link gives it, relative to the store's directory
/// ("<store file name>.parts/<part name>").
struct StagedPart {
  std::string unit, file;
};

/// An open store, read side. Object paths are absolute ("/cycles/start") or relative to the
/// root ("cycles/start"); "/" is the root group. Not for concurrent use (see the top).
class Store {
 public:
  /// Opens an existing store read-only. Throws StoreError when `path` is missing, is not an
  /// HDF5 file, lacks `schema = "gaitflow"`, or has a schema_version newer than ours.
  static Store open_read(const std::string& path);

  /// The identity of the ingested data: the root attribute `ingest_id`, else (stores written
  /// before gaitflow recorded it) the same content hash computed now; "" for a store without
  /// /cycles.
  std::string ingest_id() const;
  /// The content hash of /cycles and /postures (16 hex digits; "" without /cycles).
  std::string compute_ingest_id() const;
  /// Whether result group `group` was computed from the ingested data the store holds now:
  /// "" when it was, else why not ("stale: computed from ingest_id X, the store holds Y", or
  /// "provenance unknown: ..." for a group written before gaitflow recorded it).
  std::string stale_reason(const std::string& group) const;

  Store(Store&&) noexcept = default;
  Store& operator=(Store&&) noexcept = default;
  // No slicing a writer into a reader (the writer owns a temp file and its cleanup).
  Store(StoreWriter&&) = delete;
  Store& operator=(StoreWriter&&) = delete;
  ~Store() = default;

  /// The path named in error messages (for a writer: the target, not the temp file).
  const std::string& path() const noexcept { return path_; }

  // --- structure ------------------------------------------------------------------------
  /// True when an object (group or dataset) exists at `obj`; false also when a parent is
  /// missing or is not a group.
  bool exists(const std::string& obj) const;
  bool is_group(const std::string& obj) const;
  bool is_dataset(const std::string& obj) const;
  /// Names of the members of group `group`, sorted (byte order).
  std::vector<std::string> list(const std::string& group) const;
  /// Shape of dataset `obj` (empty for a scalar).
  std::vector<hsize_t> shape(const std::string& obj) const;

  // --- datasets ---------------------------------------------------------------------------
  // Each read checks the element type and rank and throws StoreError naming what was found.
  /// A rank-2 float dataset as a row-major matrix.
  RowMatrix read_matrix(const std::string& obj) const;
  /// Rows [row0, row0 + count) of a rank-2 float dataset (a hyperslab: only those rows are read),
  /// bitwise the same rows as read_matrix(); StoreError when they are not all there.
  RowMatrix read_matrix_rows(const std::string& obj, hsize_t row0, hsize_t count) const;
  /// The same rows into the caller's buffer `out` of count x cols doubles (e.g. one reused
  /// buffer for every slice of a large dataset: no fresh pages per slice); StoreError, and
  /// nothing written, when the dataset's rows do not have `cols` values.
  void read_matrix_rows(const std::string& obj, hsize_t row0, hsize_t count, hsize_t cols, double* out) const;
  /// A float dataset of rank >= 1 as a row-major matrix with one row per index of its first
  /// axis, the other axes flattened into the columns ([N, F, b] -> N x F*b, [N] -> N x 1); when
  /// `cols` >= 0 each row must hold exactly `cols` values.
  RowMatrix read_rows(const std::string& obj, Eigen::Index cols = -1) const;
  /// A rank-1 float dataset as a vector; when `size` >= 0 it must hold exactly `size` values
  /// (e.g. read_vector("/pca/mean", kPostureDim)).
  Eigen::VectorXd read_vector(const std::string& obj, Eigen::Index size = -1) const;
  ArrayD read_f64(const std::string& obj) const;    ///< any float dataset, any rank
  ArrayI32 read_i32(const std::string& obj) const;  ///< integer values that fit in int32
  ArrayI64 read_i64(const std::string& obj) const;  ///< integer values that fit in int64
  /// A rank-1 string dataset (variable- or fixed-length).
  std::vector<std::string> read_strings(const std::string& obj) const;
  std::int64_t read_scalar_i64(const std::string& obj) const;  ///< rank-0 integer dataset
  double read_scalar_double(const std::string& obj) const;     ///< rank-0 float dataset

  // --- attributes (on a group, a dataset or "/") ------------------------------------------
  bool has_attr(const std::string& obj, const std::string& name) const;
  std::vector<std::string> list_attrs(const std::string& obj) const;  ///< sorted
  std::string read_attr_string(const std::string& obj, const std::string& name) const;
  std::int64_t read_attr_i64(const std::string& obj, const std::string& name) const;
  double read_attr_double(const std::string& obj, const std::string& name) const;

 protected:
  friend class StoreWriter;  // copy_from reads another store's file id
  friend void copy_store(const std::string& from, const std::string& to);
  friend void pack_store(const std::string& from, const std::string& to, const std::string& producer);
  Store(Handle file, std::string display_path) noexcept : file_(std::move(file)), path_(std::move(display_path)) {}
  /// The file id; throws StoreError when the store has been closed (e.g. after commit()).
  hid_t file() const;
  /// Checks the root's schema attributes (throws StoreError).
  void check_schema() const;
  /// read_matrix_rows(): the checks, then the rows into dest(columns) (called once, after them).
  void read_rows_checked(const std::string& obj, hsize_t row0, hsize_t count,
                         const std::function<double*(hsize_t)>& dest) const;

  Handle file_;
  std::string path_;
};

/// Atomic creation or update of a store.
///
/// Writes go to `<target>.tmp.<pid>.<random>` beside the target, created with
/// O_CREAT|O_EXCL|O_NOFOLLOW and mode 0600 (the existing store's mode at commit). In Mode::Update
/// (the default), if the target exists (it must be a gaitflow store), the temp file starts as a
/// byte copy of it, so a command that adds groups keeps the old content; Mode::Create starts
/// from an empty store. commit() flushes, closes, syncs and renames the temp file over the target
/// (atomic on POSIX); a full disk is a StoreError that says so, with the store unchanged.
/// Destroying the writer without commit() (e.g. during exception unwinding) deletes the temp
/// file and leaves any existing target untouched.
/// A target that is a symbolic link is followed to the file it names, which is what gets locked
/// and replaced.
///
/// commit() also stamps the integrity attributes: the root `ingest_id` when this writer wrote
/// /cycles or /postures, and `ingest_id` on every result group it created (/pca, /sync/<key>,
/// /models/<key>, /analysis/<key>, /identify/<key>, /sweeps/<key>).
///
/// A dataset path that already exists is an error (remove() it first); missing parent groups
/// are created. Attributes are replaced when they exist. Only one writer of a given target may
/// be alive in a process (they would share the temp file); a second one is refused.
// Two processes never interleave their updates of one store: a writer holds an exclusive
// flock(2) on `<target>.lock` from its construction (before it reads the store) until commit or
// destruction; a second writer says on stderr that it waits, then waits. The lock file stays
// (an empty file; removing it while no gaitflow runs is harmless).
class StoreWriter : public Store {
 public:
  /// What to do with an existing target.
  enum class Mode {
    /// Start from a copy of the existing store (which must pass the checks of open_read),
    /// keeping its content and root attributes; start empty when there is none.
    Update,
    /// Start empty; commit() replaces the existing target, which must be a gaitflow store
    /// with a schema_version we know, so a mistyped path cannot clobber some other file.
    Create,
    /// As Create, but a store of a newer schema_version is replaced too (ingest --force).
    CreateReplacingNewer,
  };

  /// The files a store is written as.
  enum class Layout {
    /// schema_version 2 (a root and its parts), or 1 for a new store or a version-1 store when
    /// the environment sets GAITFLOW_STORE_LAYOUT=single. A version-1 store is migrated to
    /// version 2 by its first write (which copies it whole, once).
    Default,
    /// One self-contained file (schema_version 1), whatever the existing store: `gaitflow pack`.
    Single,
  };

  /// Starts writing `path`. A store started empty gets the root attributes schema,
  /// schema_version and `producer` (e.g. "gaitflow 0.1.0 (abc123)"). Throws StoreError when the
  /// existing target is refused (see Mode), StoreConflict when a ReadScope pinned other
  /// ingested data than the store now holds.
  StoreWriter(const std::string& path, const std::string& producer, Mode mode = Mode::Update,
              Layout layout = Layout::Default);
  ~StoreWriter();
  StoreWriter(StoreWriter&& o) noexcept;
  StoreWriter& operator=(StoreWriter&&) = delete;
  StoreWriter(const StoreWriter&) = delete;
  StoreWriter& operator=(const StoreWriter&) = delete;

  /// Writes the store to a temp file and renames it over the target. The writer is closed
  /// afterwards (any further call throws StoreError). On failure no temp file is left.
  void commit();
  bool committed() const noexcept { return committed_; }
  /// The file this writer replaces: the store path with symbolic links followed.
  const std::string& target_path() const noexcept { return target_; }
  const std::string& temp_path() const noexcept { return temp_; }

  // --- staged parts (distributed runs) -----------------------------------------------------
  /// A writer of part files only, for the ranks of a distributed run (engine/distributed.hpp):
  /// no lock, no in-process claim, no commit of the root. It starts from a private copy of the
  /// store's root (`<target>.tmp.<pid>.<random>`); each group it writes goes to a new part file
  /// in `<store>.parts/`, named as a commit names it. stage() ends it. The one writer that holds
  /// the store's lock (a StoreWriter opened before the staged writers start, so that its clean-up
  /// of unreferenced parts cannot remove theirs) links the staged parts (link_staged) and commits.
  static StoreWriter staged(const std::string& path, const std::string& producer);
  /// Stamps, flushes and fsyncs this staged writer's parts (and the parts directory), deletes its
  /// root copy and returns the parts. Until a committed root names them they are orphans: a
  /// rank killed now leaves the store as it was, and the next writer removes them.
  std::vector<StagedPart> stage();
  /// Links a staged part at its unit (parts layout). A unit present already is left as it is:
  /// the staged file is then unreferenced and goes with this commit's clean-up. In a single-file
  /// store the part's unit is copied in instead (its file goes with the clean-up as well).
  void link_staged(const StagedPart& part);

  // --- structure ------------------------------------------------------------------------
  /// Creates group `obj` and any missing parents; an existing group is fine.
  void create_group(const std::string& obj);
  /// Deletes the link `obj` (group with all its members, or dataset), e.g. so a command can
  /// replace a group it rewrites. Throws when `obj` does not exist. Note: HDF5 does not
  /// reclaim the freed space in the file (h5repack would); for our sizes that is fine.
  void remove(const std::string& obj);
  /// Copies group or dataset `obj` (with everything under it and its attributes) from `src`
  /// to the same path here, creating its parent groups. Fails if `obj` exists here.
  void copy_from(const Store& src, const std::string& obj);
  /// Copies `src`'s root attributes (but its schema version) and every top-level group (pack,
  /// migration of a single-file store).
  void copy_contents(const Store& src);

  // --- datasets ---------------------------------------------------------------------------
  /// float64 [rows, cols].
  void write(const std::string& obj, const RowMatrix& m);
  /// The matrix's elements in row-major order with any `shape` whose product is m.size(), e.g. an
  /// N x F*b matrix as [N, F, b] (the inverse of read_rows).
  void write(const std::string& obj, const RowMatrix& m, std::vector<hsize_t> shape);
  /// float64 [rows, cols] from a MatrixSpill (engine/store_spill.hpp), every band added: the
  /// dataset write(obj, matrix) makes, byte for byte, without the matrix in memory.
  void write(const std::string& obj, const MatrixSpill& spill);
  /// float64 [n].
  void write(const std::string& obj, const Eigen::VectorXd& v);
  /// Any other Eigen expression (a column-major matrix, a block, a Map, a product, ...) is
  /// evaluated first: one with a single column at compile time (a vector expression such as
  /// v.head(b) or m.col(j)) is written as float64 [n], any other as a RowMatrix [rows, cols].
  template <class Derived>
  void write(const std::string& obj, const Eigen::MatrixBase<Derived>& e) {
    if constexpr (Derived::ColsAtCompileTime == 1) {
      write(obj, Eigen::VectorXd(e));
    } else {
      write(obj, RowMatrix(e));
    }
  }
  /// Row-major `data` with any `shape` (e.g. {N, F, b}); the product of `shape` must equal
  /// data.size(). An empty shape writes a scalar (data.size() == 1); a 0 in the shape writes
  /// an empty dataset.
  void write(const std::string& obj, const std::vector<double>& data, std::vector<hsize_t> shape);
  void write(const std::string& obj, const std::vector<std::int32_t>& data, std::vector<hsize_t> shape);
  void write(const std::string& obj, const std::vector<std::int64_t>& data, std::vector<hsize_t> shape);
  /// One-dimensional [N] convenience forms.
  void write(const std::string& obj, const std::vector<double>& data);
  void write(const std::string& obj, const std::vector<std::int32_t>& data);
  void write(const std::string& obj, const std::vector<std::int64_t>& data);
  /// Variable-length UTF-8 strings [N] (no embedded NUL characters).
  void write(const std::string& obj, const std::vector<std::string>& strings);
  /// Rank-0 datasets.
  void write_scalar(const std::string& obj, std::int64_t value);
  void write_scalar(const std::string& obj, double value);
  /// Any other integer (int, std::size_t, ...) is stored as int64.
  template <class I>
  requires(std::is_integral_v<I> && !std::is_same_v<I, bool> &&
           !std::is_same_v<I, std::int64_t>) void write_scalar(const std::string& obj, I value) {
    write_scalar(obj, static_cast<std::int64_t>(value));
  }

  // --- attributes -------------------------------------------------------------------------
  void set_attr(const std::string& obj, const std::string& name, const std::string& value);
  void set_attr(const std::string& obj, const std::string& name, const char* value) {
    set_attr(obj, name, std::string(value));
  }
  void set_attr(const std::string& obj, const std::string& name, std::int64_t value);
  void set_attr(const std::string& obj, const std::string& name, double value);
  /// Any other integer (int, std::size_t, ...) is stored as int64.
  template <class I>
  requires(std::is_integral_v<I> && !std::is_same_v<I, bool> &&
           !std::is_same_v<I, std::int64_t>) void set_attr(const std::string& obj, const std::string& name, I value) {
    set_attr(obj, name, static_cast<std::int64_t>(value));
  }

 private:
  /// A part file this writer created (uncommitted: unreferenced by the store until commit).
  struct Part {
    std::string path;  // absolute or relative to the CWD, as opened
    Handle file;       // held open read-write; writes through the root's link reach it
  };
  struct StagedTag {};
  StoreWriter(const std::string& path, const std::string& producer, StagedTag);
  // Tracks what commit() must stamp; `prepare_unit`: prepare(obj) first (not for a removal).
  void note_write(const std::string& obj, bool prepare_unit = true);
  /// Parts layout: before `obj` is changed, gives its unit a part of this writer (a new one, or a
  /// copy of the committed one: committed parts are never modified).
  /// `group`: `obj` is a group being created (a dataset or attribute at a unit's own path stays in
  /// the root).
  void prepare(const std::string& obj, bool group = false);
  /// Parts layout: creates the part of `unit` (copying `from`, a committed part file, if given)
  /// and links it from the root at `unit`.
  void make_part(const std::string& unit, const std::string& from);
  /// Closes and deletes this writer's part of `unit` (if any).
  void drop_part(const std::string& unit) noexcept;
  /// The file a write of `obj` goes to: this writer's part of its unit when it has one (the part
  /// holds the unit at the same path), else the root. Writing into the part directly rather than
  /// through the root's external link: HDF5 copies and frees the file access list at every
  /// traversal of an external link, and a dataset write traverses its path several times
  /// (docs/performance.md, "gaitflow paper").
  hid_t file_of(const std::string& obj) const;
  /// Migrates the version-1 store at target_ into this (empty) writer.
  void migrate_single_file();
  /// Flushes and closes this writer's parts, gives them the store's mode and opens them and the
  /// parts directory for the fsyncs before the root's rename (detail::sync_all).
  std::vector<detail::SyncFile> close_parts();
  void stamp_integrity();
  /// The one clean-up of a writer that does not (or did not yet) commit: a failed construction
  /// or commit, or destruction. Closes and deletes the temp file (unless it was renamed over the
  /// target), releases the in-process claim and the lock. Idempotent: what a committed or
  /// moved-from writer still holds (nothing, or only its lock) is released too.
  void abandon() noexcept;

  std::string target_;      // the file replaced: path_ with symbolic links followed
  std::string temp_;        // "<target>.tmp.<pid>.<random>"; empty once moved from
  std::string claim_;       // key of target_ in the process-wide set of live writers
  int lock_fd_ = -1;        // flock on "<target>.lock", held from construction to commit/destruction
  unsigned mode_ = 0;       // permission bits of the existing target
  bool keep_mode_ = false;  // the target existed: the new file gets mode_
  bool committed_ = false;
  bool ingest_written_ = false;          // /cycles or /postures changed: re-stamp the root
  std::vector<std::string> new_groups_;  // result groups created by this writer
  bool parts_ = false;                   // schema_version 2: a root and part files
  std::map<std::string, Part> fresh_;    // unit -> this writer's part of it
  bool staged_ = false;                  // staged(): parts only, no lock, no root commit
};

/// Copies a store to `to` (replacing a store there): a version-1 store byte for byte; a version-2
/// store as its root and its parts, the copy's root naming the copy's own `<to>.parts/`. Takes
/// `to`'s lock. For copies of a store (tests, benches, backups); `cp` of the root alone would leave
/// the copy naming the original's parts.
void copy_store(const std::string& from, const std::string& to);

/// Bytes a store takes on disk: its file plus, for a version-2 store, every file of its parts
/// directory `<store>.parts/` (0 for what does not exist).
std::uintmax_t store_disk_bytes(const std::string& store);

/// Writes `to` as one self-contained HDF5 file (schema_version 1) with the content of `from`
/// (`gaitflow pack`): what to hand to a reader that does not follow external links, or to mail.
void pack_store(const std::string& from, const std::string& to, const std::string& producer);

/// Removes the temp files that writers killed before commit left beside `store` (the path as
/// given; a StoreWriter names them `<target>.tmp.<pid>.<8 of [0-9a-z]>`, gaitflow before that
/// `<target>.tmp.<pid>`; a distributed sweep's staged writers make the same), when process
/// `<pid>` no longer exists on this host (never this process's own). Returns the paths removed.
/// Meant for a store no writer of another host is writing.
std::vector<std::string> remove_stale_store_temp_files(const std::string& store);

}  // namespace gaitflow
