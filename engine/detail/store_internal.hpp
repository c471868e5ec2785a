#pragma once
// Private helpers shared by the store's source files (engine/store*.cpp); not installed, not for
// use outside engine/. Each is defined in the file named above its group:
//   store_hdf5.cpp        checked HDF5 calls and their messages, object paths, property lists,
//                         element types, dataspaces, string and attribute reading;
//   store_files.cpp       the files beside a store: link resolution, claim, lock, temp file, fsync;
//   store_provenance.cpp  ReadScope's pins of ingest ids;
//   store_chunks.cpp      compressed datasets written chunk by chunk, the filters in parallel.
#include <hdf5.h>

#include <cstddef>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <sys/types.h>

#include "engine/store.hpp"

namespace gaitflow::detail {

// --- errors (store_hdf5.cpp) -------------------------------------------------------------------

/// Turns off HDF5's printing of its error stack to stderr, once for the whole process.
void silence_hdf5_errors();
/// The description of the innermost entry of HDF5's error stack ("" when empty). Must be
/// called right after the failing call: every HDF5 API call clears the stack.
std::string hdf5_detail();
/// "file: /obj: what" (the object part is left out when empty).
std::string message(const std::string& file, const std::string& obj, const std::string& what);
/// Throws StoreError for a failure of our own checks.
[[noreturn]] void fail(const std::string& file, const std::string& obj, const std::string& what);
/// Throws StoreError for a failed HDF5 call, with HDF5's innermost explanation appended (a full
/// disk or quota said in words).
[[noreturn]] void fail_h5(const std::string& file, const std::string& obj, const std::string& what);

/// Where a call happens: the file named in messages and the object path.
struct Where {
  const std::string& file;
  const std::string& obj;
};

/// Wraps a freshly returned identifier, or throws when the call failed.
Handle checked(hid_t id, Handle::Closer closer, const Where& w, const char* what);
void check(herr_t rc, const Where& w, const char* what);

// --- object paths (store_hdf5.cpp) -------------------------------------------------------------

/// Splits an object path into its names ("/a//b/" -> {"a", "b"}; "/" -> {}).
std::vector<std::string> components(const std::string& obj);
/// The canonical absolute form of an object path: "a/b/" -> "/a/b", "" or "/" -> "/".
std::string normalize(const std::string& obj);
/// Whether object `obj` exists in file `f` (Store::exists on a file id: every level's link, top
/// down, then the object the last one names).
bool exists_in(hid_t f, const std::string& obj);

/// A link of a group: its name and HDF5's link info (type; an external link's value size).
struct GroupLink {
  std::string name;
  H5L_info_t info;
};
/// Every link of the open group `group`, in name order, in one H5Literate pass (listing by index,
/// H5Lget_name_by_idx, rebuilds and sorts a dense group's whole link table at each call:
/// quadratic in the links, 37% of a fully stored 480-point sweep). Throws StoreError at `w`.
std::vector<GroupLink> group_links(hid_t group, const Where& w);

// --- property lists, types, dataspaces (store_hdf5.cpp) ----------------------------------------

/// File access list (lock-tolerant; `for_write` also fixes the format version bounds).
Handle file_access(bool for_write, const Where& w);
/// A creation property list of class `cls` that does not record object times.
Handle untimed_creation(hid_t cls, const Where& w);
/// Link/attribute creation list marking names as UTF-8.
Handle utf8_names(hid_t cls, const Where& w);
/// The dataset transfer list of the store's writes and string reads: 64 KiB conversion buffers
/// instead of HDF5's default 1 MiB, which a write or read that converts (variable-length
/// strings) allocates and zeroes for each dataset, however small (larger ones are converted in
/// pieces). Created once, never freed.
hid_t small_transfer();
/// The variable-length UTF-8 string type (what h5py writes for `str`).
Handle vlen_utf8(const Where& w);
/// A short name of an element type for messages: "float64", "int32", "uint8", "string"...
std::string describe_type(hid_t type);
/// "[2, 3, 4]", or "scalar" for rank 0.
std::string describe_shape(const std::vector<hsize_t>& shape);

/// Element kinds the read functions accept; each maps to a check of the stored type.
enum class Want { F64, I32, I64, String };
const char* want_name(Want want);
/// True when values of `type` convert to `want` without loss.
bool type_fits(hid_t type, Want want);
hid_t native_type(Want want);

/// The extent of a dataspace: {} for scalar. A null dataspace (no elements at all) is refused.
std::vector<hsize_t> extent(hid_t space, const Where& w);
/// Number of elements of `shape` (1 for scalar), refusing overflow of size_t.
std::size_t element_count(const std::vector<hsize_t>& shape, const Where& w);
/// Dataspace for `shape`: scalar when empty, else fixed-size simple (a 0 extent is allowed).
Handle make_space(const std::vector<hsize_t>& shape, const Where& w);
/// Chunk shape for a large dataset (at most 1 MiB a chunk, whole rows when possible).
std::vector<hsize_t> chunk_shape(const std::vector<hsize_t>& shape, std::size_t elem_size);

// --- compressed chunks (store_chunks.cpp) -------------------------------------------------------

/// deflate level of the store's compressed datasets
inline constexpr int kDeflateLevel = 4;

/// One chunk as the filters leave it: its bytes and filter mask (bit i: filter i skipped).
struct FilteredChunk {
  std::vector<unsigned char> bytes;
  std::uint32_t mask = 0;
};
/// Chunk `index` (row-major over the chunk grid) of the row-major `data` of `shape`, gathered,
/// shuffled and deflated exactly as write_chunks does it (no HDF5 call: thread-safe). With
/// `level` < 0 (a dataset without filters) only gathered: the chunk's bytes as HDF5 stores them.
FilteredChunk filter_chunk(const void* data, std::size_t elem_size, const std::vector<hsize_t>& shape,
                           const std::vector<hsize_t>& chunk, std::size_t index, int level);
/// The gathered bytes of a chunk filter_chunk shuffled and deflated (its inverse).
std::vector<unsigned char> unfilter_chunk(const FilteredChunk& c, std::size_t elem_size, const std::vector<hsize_t>& chunk);

/// GAITFLOW_STORE_COMPRESSION: false for `auto` (or unset: the default), true for `always`;
/// UsageError for anything else (docs/store.md).
bool compress_always();
/// Whether deflate pays for a large dataset under `auto`: its first chunk, filtered, is at most
/// 2/3 of the bytes of data it holds (the padding past an edge not counted). Measured float64
/// data (postures, joints, resampled and synchronised sets, distances) deflate only 1.16-1.31x,
/// at about 50 MB/s a core, against a write of the same bytes at memory speed: those are stored
/// without filters. Tables, labels, disparities (17x) and the like stay compressed.
bool deflate_pays(const FilteredChunk& first, const std::vector<hsize_t>& shape, const std::vector<hsize_t>& chunk,
                  std::size_t elem_size);

/// Writes every chunk of the chunked dataset `dset` (created with chunk shape `chunk` and, for
/// `level` >= 0, shuffle + deflate(`level`); none for `level` < 0) from the row-major buffer
/// `data` of `shape` elements of `elem_size` bytes: the filters run in parallel on the calling
/// task arena's threads, the chunks go to H5Dwrite_chunk in order. The same file as H5Dwrite
/// through HDF5's filters, for every thread count. Throws StoreError (naming `file` and `obj`)
/// when a write fails. `first`, if given, is chunk 0 already filtered (filter_chunk with the
/// same arguments): it is written, not redone.
void write_chunks(hid_t dset, const std::string& file, const std::string& obj, const void* data, std::size_t elem_size,
                  const std::vector<hsize_t>& shape, const std::vector<hsize_t>& chunk, int level,
                  const FilteredChunk* first = nullptr);

/// Reads rows [row0, row0 + count) of the rank-2 dataset `dset` of `shape` into `out` (row-major,
/// count x shape[1] elements of `mem_type`) when its chunks are what write_chunks
/// writes: whole rows (chunk width shape[1]), shuffle + deflate, every chunk allocated, and the
/// file type is `mem_type` itself. The raw chunks are read in order (H5Dread_chunk) and
/// inflated and unshuffled straight into `out` in parallel on the calling task arena's threads
/// (HDF5 1.10 runs its filters on one thread, through a chunk cache: the postures of the paper
/// set took 90 ms that way); the same bytes as H5Dread. Outside a task arena the chunks are
/// decoded on the calling thread. Returns false, having read nothing, for any other dataset
/// (the caller reads it with H5Dread); throws StoreError (naming `file`, `obj` and the chunk)
/// for a chunk that does not decode to its size.
bool read_rows_deflated(hid_t dset, hid_t mem_type, const std::string& file, const std::string& obj,
                        const std::vector<hsize_t>& shape, hsize_t row0, hsize_t count, void* out);

// --- reading strings and attributes (store_hdf5.cpp) -------------------------------------------

/// Reads the strings of a dataset (`attr` false) or attribute (`attr` true) `id` whose file
/// type is `ftype` and dataspace `space` with `n` elements.
std::vector<std::string> read_string_data(hid_t id, bool attr, hid_t ftype, hid_t space, std::size_t n, const Where& w);

/// An opened attribute with its type and element count (it must hold exactly one value).
struct OpenedAttr {
  Handle obj;  // the object the attribute is on (closed last)
  Handle attr, type, space;
  std::vector<hsize_t> shape;
};

/// Opens attribute `name` of object `p` (which `exists`), checking that it holds one `want`.
OpenedAttr open_attr(hid_t f, const std::string& file, const std::string& p, bool exists, const std::string& name,
                     Want want);

template <class T>
T read_attr_number(hid_t f, const std::string& file, const std::string& p, bool exists, const std::string& name,
                   Want want) {
  OpenedAttr a = open_attr(f, file, p, exists, name, want);
  T value{};
  check(H5Aread(a.attr.get(), native_type(want), &value), Where{file, p + ": attribute '" + name + "'"},
        "cannot read attribute");
  return value;
}

// --- the files beside a store (store_files.cpp) ------------------------------------------------

/// fsync of a path (so the renamed file's data is on disk); `dir` opens a directory.
bool sync_path(const std::string& path, bool dir);
/// A file (or directory) opened for an fsync by sync_all(): closed by its destructor.
struct SyncFile {
  int fd = -1;
  std::string unit;  ///< the object named in an error ("" for the store itself)
  std::string path;  ///< the file named in an error
  SyncFile(int f, std::string u, std::string p) : fd(f), unit(std::move(u)), path(std::move(p)) {}
  SyncFile(SyncFile&& o) noexcept : fd(std::exchange(o.fd, -1)), unit(std::move(o.unit)), path(std::move(o.path)) {}
  SyncFile(const SyncFile&) = delete;
  SyncFile& operator=(const SyncFile&) = delete;
  SyncFile& operator=(SyncFile&&) = delete;
  ~SyncFile();
};
/// fsyncs every file of `files` concurrently (up to 16 threads; ext4 and other journalling file
/// systems commit concurrent fsyncs in one journal transaction, so a commit's n new files cost
/// about one fsync's latency instead of n), then closes them. Returns once every fsync has ended;
/// throws StoreError (naming `store` and the file) for the first that failed. Each file is on disk
/// when it returns, as after one fsync each in turn.
void sync_all(std::vector<SyncFile>& files, const std::string& store);
/// The file a store path names, symbolic links (the last component; a chain of them) followed.
std::string resolve_target(const std::string& path);
/// The key of a store in the process's tables: its resolved target, absolute and normalised.
std::string store_key(const std::string& target);
/// Registers `target` as written by a live writer of this process (throws StoreError if one
/// holds it already); returns the key to release.
std::string claim_temp(const std::string& target, const std::string& display);
/// Releases a claim (no-op for an empty key) and clears the key.
void release_temp(std::string& key) noexcept;
/// strerror, with a full disk or quota said in words a user acts on.
std::string describe_errno(int err);
/// Takes an exclusive flock on `<target>.lock`, waiting if another process holds it.
int lock_store(const std::string& target, const std::string& display);
/// Releases the lock (closes `fd`; no-op for -1) and sets `fd` to -1.
void unlock_store(int& fd);
/// The mode a new file gets by default, 0666 less the umask.
mode_t new_file_mode();
/// Creates a new, empty temp file `<target>.tmp.<pid>.<random>` beside `target` (exclusively,
/// mode 0600); returns its descriptor and sets `temp` to its name.
int create_temp(const std::string& target, const std::string& display, std::string& temp);
/// Copies the content of `from` into the descriptor `to`. Throws StoreError naming `display`.
void copy_into(const std::string& from, int to, const std::string& temp, const std::string& display);
/// copy_into(), then closes `to` (also when the copy fails).
void copy_into_and_close(const std::string& from, int to, const std::string& temp, const std::string& display);

// --- the parts layout (store_parts.cpp) ---------------------------------------------------------

/// Access lists under which a traversed external link opens its file read-only (HDF5's default
/// opens it with the parent's intent: a writer's RDWR root would open, and so touch, committed
/// parts). Every path-based call of the store passes them. Created once, never freed.
hid_t link_access();
hid_t dataset_access();
/// dataset_access() without a chunk cache, for the reader's datasets: each is opened for one
/// read of each chunk (the cache lives with the open dataset), so an uncompressed chunk is read
/// straight into the caller's buffer instead of into fresh cache memory and copied from there
/// (the postures of a sweep's start: 4.8 MB, ~1,200 page faults of ~9 us on the development VM).
hid_t dataset_read_access();
hid_t group_access();

/// Creates in the root file `f` the groups above `unit` that it lacks (a unit's parents stay in
/// the root; the unit itself becomes a link to its part).
void create_parent_groups(hid_t f, const std::string& unit, const Where& w);

/// The result group (or ingest group) that `obj` belongs to, which lives in its own part file:
/// "/<family>/<key>" for the families sync, models, identify, sweeps, analysis, angles, openset,
/// "/<name>" for any other top-level group (trials, cycles, postures, gait, pca, xformat, augment).
/// "" for the root and a family group itself.
std::string part_unit(const std::string& obj);
/// `<target>.parts`, the directory of a store's part files.
std::string parts_dir(const std::string& target);

/// One external link of a store's root: where it is (`where`, e.g. "/identify/K"), the file it
/// names as stored (`file`, relative to the root's directory) and the object in it.
struct PartLink {
  std::string where, file, obj;
};
/// The external links of the root (top level and one level below), in name order.
std::vector<PartLink> part_links(hid_t root, const std::string& display);
/// Deletes the files of `<target>.parts/` that look like part files and that no link of
/// `keep` names; returns how many. Only under the store's lock (no writer is creating parts).
std::size_t remove_unreferenced_parts(const std::string& target, const std::vector<PartLink>& keep);
/// Throws StoreError when a part a link of `root` names is not a file beside it (HDF5 would then
/// look in the current directory).
void check_parts_present(hid_t root, const std::string& root_path, const std::string& display);

// --- ReadScope's pins (store_provenance.cpp) ---------------------------------------------------

/// Whether a ReadScope is open (outside one, nothing is pinned or checked).
bool scope_open();
/// Inside a ReadScope: pins `id` for `target` on first sight, else throws StoreConflict when it
/// differs from the pinned one. Outside any scope: nothing.
void check_pin(const std::string& target, const std::string& display, const std::string& id);
/// After a commit that wrote new ingested data: the scope's reads now expect it.
void move_pin(const std::string& target, const std::string& id);

}  // namespace gaitflow::detail
