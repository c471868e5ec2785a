// The HDF5 store (see store.hpp). Every HDF5 call is checked here; a failure becomes a
// StoreError naming the file and the object. Not thread-safe (libhdf5 is not).
#include "engine/store.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <cstdlib>
#include <filesystem>
#include <iterator>
#include <limits>
#include <map>
#include <mutex>
#include <random>
#include <set>

#include "engine/errors.hpp"

namespace fs = std::filesystem;

namespace gaitflow {

// ---------------------------------------------------------------------------------------------
// Handle

Handle& Handle::operator=(Handle&& o) noexcept {
  if (this != &o) {
    (void)close();
    id_ = o.id_;
    closer_ = o.closer_;
    o.id_ = H5I_INVALID_HID;
  }
  return *this;
}

herr_t Handle::close() noexcept {
  if (id_ < 0) return 0;
  const herr_t rc = closer_(id_);
  id_ = H5I_INVALID_HID;
  return rc;
}

namespace {

// ---------------------------------------------------------------------------------------------
// Errors

/// Turns off HDF5's printing of its error stack to stderr, once for the whole process (the
/// serial library has one error-stack setting). Our messages carry the useful part instead.
void silence_hdf5_errors() {
  static std::once_flag once;
  std::call_once(once, [] {
    // No library clean-up at exit: after a failed write (a full disk) libhdf5 1.10 keeps a half-
    // closed file in its tables and crashes (SIGSEGV) flushing it from its atexit handler. Every
    // file we write is closed and committed or deleted explicitly, so nothing needs that handler.
    // Effective only before the library's first use, so main() also calls it first thing.
    (void)H5dont_atexit();
    (void)H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  });
}

/// The description of the innermost entry of HDF5's error stack ("" when empty). Must be
/// called right after the failing call: every HDF5 API call clears the stack.
std::string hdf5_detail() {
  std::string detail;
  const H5E_walk2_t take_innermost = [](unsigned n, const H5E_error2_t* e, void* out) -> herr_t {
    if (n == 0 && e != nullptr && e->desc != nullptr) *static_cast<std::string*>(out) = e->desc;
    return 0;
  };
  (void)H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, take_innermost, &detail);
  return detail;
}

/// "file: /obj: what" (the object part is left out when empty).
std::string message(const std::string& file, const std::string& obj, const std::string& what) {
  return file + ": " + (obj.empty() ? "" : obj + ": ") + what;
}

/// Throws StoreError for a failure of our own checks.
[[noreturn]] void fail(const std::string& file, const std::string& obj, const std::string& what) {
  throw StoreError(message(file, obj, what));
}

/// Throws StoreError for a failed HDF5 call, with HDF5's innermost explanation appended.
[[noreturn]] void fail_h5(const std::string& file, const std::string& obj, const std::string& what) {
  const std::string detail = hdf5_detail();
  // A failed write's detail carries the errno; a full disk (or quota) is said first, in words.
  if (detail.find("errno = 28,") != std::string::npos || detail.find("errno = 122,") != std::string::npos) {
    throw StoreError(message(file, obj, what + ": " + (detail.find("errno = 28,") != std::string::npos
                                                          ? "the disk is full (No space left on device)"
                                                          : "the disk quota is exceeded") +
                                          "; the store is unchanged"));
  }
  throw StoreError(message(file, obj, what) + (detail.empty() ? "" : " (HDF5: " + detail + ")"));
}

/// Where a call happens: the file named in messages and the object path.
struct Where {
  const std::string& file;
  const std::string& obj;
};

/// Wraps a freshly returned identifier, or throws when the call failed.
Handle checked(hid_t id, Handle::Closer closer, const Where& w, const char* what) {
  if (id < 0) fail_h5(w.file, w.obj, what);
  return Handle(id, closer);
}

void check(herr_t rc, const Where& w, const char* what) {
  if (rc < 0) fail_h5(w.file, w.obj, what);
}

// ---------------------------------------------------------------------------------------------
// Paths

/// Splits an object path into its names ("/a//b/" -> {"a", "b"}; "/" -> {}).
std::vector<std::string> components(const std::string& obj) {
  std::vector<std::string> parts;
  std::size_t i = 0;
  while (i < obj.size()) {
    if (obj[i] == '/') {
      ++i;
      continue;
    }
    const std::size_t j = std::min(obj.find('/', i), obj.size());
    parts.push_back(obj.substr(i, j - i));
    i = j;
  }
  return parts;
}

/// The canonical absolute form of an object path: "a/b/" -> "/a/b", "" or "/" -> "/".
std::string normalize(const std::string& obj) {
  std::string out;
  for (const std::string& part : components(obj)) out += "/" + part;
  return out.empty() ? "/" : out;
}

// ---------------------------------------------------------------------------------------------
// Property lists and types

/// File access: where the library offers it, do not fail on file systems without lock
/// support. `for_write` also fixes the format version bounds, so equal content gives equal
/// bytes whatever the library's defaults; v1.8 objects are readable by any h5py. The close
/// degree stays the default: HDF5 refuses to open one file twice in a process with different
/// degrees, and other code (tests, tools) opens our files with default lists.
Handle file_access(bool for_write, const Where& w) {
  Handle fapl = checked(H5Pcreate(H5P_FILE_ACCESS), H5Pclose, w, "cannot create property list");
#if (H5_VERS_MAJOR == 1 && H5_VERS_MINOR == 10 && H5_VERS_RELEASE >= 7) || H5_VERSION_GE(1, 12, 1)
  check(H5Pset_file_locking(fapl.get(), true, true), w, "cannot set file locking");
#endif
  if (for_write) {
    check(H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_V18, H5F_LIBVER_V110), w,
          "cannot set library version bounds");
  }
  return fapl;
}

/// A creation property list of class `cls` that does not record object times (they would
/// make two runs with the same content differ).
Handle untimed_creation(hid_t cls, const Where& w) {
  Handle plist = checked(H5Pcreate(cls), H5Pclose, w, "cannot create property list");
  check(H5Pset_obj_track_times(plist.get(), false), w, "cannot disable time tracking");
  return plist;
}

/// Link/attribute creation list marking names as UTF-8.
Handle utf8_names(hid_t cls, const Where& w) {
  Handle plist = checked(H5Pcreate(cls), H5Pclose, w, "cannot create property list");
  check(H5Pset_char_encoding(plist.get(), H5T_CSET_UTF8), w, "cannot set name encoding");
  return plist;
}

/// The variable-length UTF-8 string type (what h5py writes for `str`).
Handle vlen_utf8(const Where& w) {
  Handle t = checked(H5Tcopy(H5T_C_S1), H5Tclose, w, "cannot create string type");
  check(H5Tset_size(t.get(), H5T_VARIABLE), w, "cannot create string type");
  check(H5Tset_cset(t.get(), H5T_CSET_UTF8), w, "cannot create string type");
  return t;
}

/// A short name of an element type for messages: "float64", "int32", "uint8", "string"...
std::string describe_type(hid_t type) {
  const std::string bits = std::to_string(8 * H5Tget_size(type));
  switch (H5Tget_class(type)) {
    case H5T_INTEGER:
      return (H5Tget_sign(type) == H5T_SGN_NONE ? "uint" : "int") + bits;
    case H5T_FLOAT: return "float" + bits;
    case H5T_STRING: return "string";
    case H5T_COMPOUND: return "compound";
    case H5T_ENUM: return "enum";
    case H5T_ARRAY: return "array";
    case H5T_VLEN: return "vlen";
    case H5T_OPAQUE: return "opaque";
    case H5T_BITFIELD: return "bitfield";
    case H5T_REFERENCE: return "reference";
    default: return "unknown type";
  }
}

/// "[2, 3, 4]", or "scalar" for rank 0.
std::string describe_shape(const std::vector<hsize_t>& shape) {
  if (shape.empty()) return "scalar";
  std::string s = "[";
  for (std::size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + "]";
}

/// Element kinds the read functions accept; each maps to a check of the stored type.
enum class Want { F64, I32, I64, String };

const char* want_name(Want want) {
  switch (want) {
    case Want::F64: return "float64";
    case Want::I32: return "int32";
    case Want::I64: return "int64";
    case Want::String: return "string";
  }
  return "?";
}

/// True when values of `type` convert to `want` without loss (float widening, integers that
/// fit the target).
bool type_fits(hid_t type, Want want) {
  const H5T_class_t cls = H5Tget_class(type);
  const std::size_t size = H5Tget_size(type);
  const bool is_signed = H5Tget_sign(type) != H5T_SGN_NONE;
  switch (want) {
    case Want::F64: return cls == H5T_FLOAT && size <= 8;
    case Want::I32: return cls == H5T_INTEGER && (is_signed ? size <= 4 : size < 4);
    case Want::I64: return cls == H5T_INTEGER && (is_signed ? size <= 8 : size < 8);
    case Want::String: return cls == H5T_STRING;
  }
  return false;
}

hid_t native_type(Want want) {
  switch (want) {
    case Want::F64: return H5T_NATIVE_DOUBLE;
    case Want::I32: return H5T_NATIVE_INT32;
    case Want::I64: return H5T_NATIVE_INT64;
    case Want::String: break;
  }
  return H5I_INVALID_HID;
}

/// The extent of a dataspace: {} for scalar. A null dataspace (no elements at all) is refused.
std::vector<hsize_t> extent(hid_t space, const Where& w) {
  const H5S_class_t cls = H5Sget_simple_extent_type(space);
  if (cls == H5S_SCALAR) return {};
  if (cls == H5S_NULL) fail(w.file, w.obj, "has a null dataspace (no shape)");
  if (cls != H5S_SIMPLE) fail_h5(w.file, w.obj, "cannot read dataspace");
  const int rank = H5Sget_simple_extent_ndims(space);
  if (rank < 0) fail_h5(w.file, w.obj, "cannot read dataspace");
  std::vector<hsize_t> dims(static_cast<std::size_t>(rank));
  if (rank > 0 && H5Sget_simple_extent_dims(space, dims.data(), nullptr) < 0) {
    fail_h5(w.file, w.obj, "cannot read dataspace");
  }
  return dims;
}

/// Number of elements of `shape` (1 for scalar), refusing overflow of size_t.
std::size_t element_count(const std::vector<hsize_t>& shape, const Where& w) {
  std::size_t n = 1;
  for (hsize_t d : shape) {
    if (d != 0 && n > std::numeric_limits<std::size_t>::max() / d) {
      fail(w.file, w.obj, "shape " + describe_shape(shape) + " is too large");
    }
    n *= static_cast<std::size_t>(d);
  }
  return n;
}

/// Dataspace for `shape`: scalar when empty, else fixed-size simple (a 0 extent is allowed).
Handle make_space(const std::vector<hsize_t>& shape, const Where& w) {
  if (shape.empty()) return checked(H5Screate(H5S_SCALAR), H5Sclose, w, "cannot create dataspace");
  if (shape.size() > H5S_MAX_RANK) fail(w.file, w.obj, "rank " + std::to_string(shape.size()) + " is too high");
  return checked(H5Screate_simple(static_cast<int>(shape.size()), shape.data(), nullptr), H5Sclose,
                 w, "cannot create dataspace");
}

/// Chunk shape for a large dataset: the whole array, halving the outermost axes first until a
/// chunk is at most 1 MiB (the default chunk cache), so chunks hold whole rows when possible.
std::vector<hsize_t> chunk_shape(const std::vector<hsize_t>& shape, std::size_t elem_size) {
  constexpr hsize_t kMaxChunkBytes = 1024 * 1024;
  std::vector<hsize_t> chunk(shape.size());
  for (std::size_t i = 0; i < shape.size(); ++i) chunk[i] = std::max<hsize_t>(shape[i], 1);
  auto bytes = [&] {
    hsize_t b = elem_size;
    for (hsize_t c : chunk) b *= c;
    return b;
  };
  for (std::size_t i = 0; i < chunk.size(); ++i) {
    while (bytes() > kMaxChunkBytes && chunk[i] > 1) chunk[i] = (chunk[i] + 1) / 2;
  }
  return chunk;
}

/// Owns every block HDF5 allocates for the variable-length strings of one dataset read (its
/// vlen memory manager, set on the transfer list), and frees them all at scope exit. HDF5 1.10
/// converts into a temporary buffer: when a read fails part-way (a corrupt global heap), the
/// strings converted so far never reach the caller's buffer and H5Dvlen_reclaim cannot free
/// them (a leak found by fuzz_store); this arena can.
struct VlenArena {
  /// gaitflow's strings are names, keys and descriptions: a string over 16 MiB, or over 256 MiB
  /// in one read, can only come from a damaged file. Refusing it makes libhdf5 fail the read
  /// instead of zero-filling gigabytes (fuzz_store found such a file: a > 10 s "hang").
  static constexpr std::size_t kMaxString = std::size_t{16} << 20, kMaxTotal = std::size_t{256} << 20;
  std::vector<void*> blocks;
  std::size_t total = 0;
  static void* alloc(std::size_t size, void* info) noexcept {
    auto* a = static_cast<VlenArena*>(info);
    if (size > kMaxString || a->total + size > kMaxTotal) return nullptr;
    a->total += size;
    try {
      a->blocks.reserve(a->blocks.size() + 1);  // may throw: then nothing is allocated
    } catch (...) {
      return nullptr;
    }
    void* p = std::malloc(size > 0 ? size : 1);
    if (p != nullptr) a->blocks.push_back(p);
    return p;
  }
  static void release(void* p, void* info) noexcept {
    auto& b = static_cast<VlenArena*>(info)->blocks;
    if (p == nullptr) return;
    const auto it = std::find(b.rbegin(), b.rend(), p);
    if (it != b.rend()) b.erase(std::next(it).base());
    std::free(p);
  }
  ~VlenArena() {
    for (void* p : blocks) std::free(p);
  }
};

/// Frees the strings HDF5 allocated for a variable-length read, also on early exit.
struct VlenReclaim {
  hid_t type, space;
  void* buf;
  ~VlenReclaim() { (void)H5Dvlen_reclaim(type, space, H5P_DEFAULT, buf); }
};

/// Cuts a fixed-length string at its padding (NUL or trailing spaces).
std::string unpad(const char* p, std::size_t size, H5T_str_t pad) {
  std::string s(p, size);
  if (pad == H5T_STR_SPACEPAD) {
    s.erase(s.find_last_not_of(' ') + 1);
  } else if (const std::size_t nul = s.find('\0'); nul != std::string::npos) {
    s.erase(nul);
  }
  return s;
}

/// Reads the strings of a dataset (`attr` false) or attribute (`attr` true) `id` whose file
/// type is `ftype` and dataspace `space` with `n` elements.
std::vector<std::string> read_string_data(hid_t id, bool attr, hid_t ftype, hid_t space,
                                          std::size_t n, const Where& w) {
  std::vector<std::string> out;
  // A damaged file can claim any extent; gaitflow never writes more than a few hundred thousand
  // strings in one dataset, so 16 Mi is a bound on memory (~0.5 GiB), not on real stores.
  constexpr std::size_t kMaxStrings = std::size_t{16} << 20;
  if (n > kMaxStrings)
    fail(w.file, w.obj, "claims " + std::to_string(n) + " strings, more than any gaitflow store holds (damaged file?)");
  if (!attr && n > 1024) {
    // Each stored string takes at least a 16-byte heap reference in the dataset's storage
    // (deflate shrinks a run of references a few times, never 64 times): an extent far beyond
    // the storage is a damaged file, and reading it would allocate for all of it.
    const hsize_t stored = H5Dget_storage_size(id);
    if (static_cast<double>(n) * 16.0 > 64.0 * static_cast<double>(stored) + 65536.0)
      fail(w.file, w.obj, "claims " + std::to_string(n) + " strings in " + std::to_string(stored) +
                              " bytes of storage (damaged file?)");
  }
  out.reserve(n);
  if (n == 0) return out;
  const htri_t is_vlen = H5Tis_variable_str(ftype);
  if (is_vlen < 0) fail_h5(w.file, w.obj, "cannot inspect string type");
  Handle mtype = checked(H5Tcopy(H5T_C_S1), H5Tclose, w, "cannot create string type");
  check(H5Tset_cset(mtype.get(), H5Tget_cset(ftype)), w, "cannot create string type");
  auto read = [&](void* buf, hid_t dxpl) {
    const herr_t rc = attr ? H5Aread(id, mtype.get(), buf)
                           : H5Dread(id, mtype.get(), H5S_ALL, H5S_ALL, dxpl, buf);
    check(rc, w, attr ? "cannot read attribute" : "cannot read dataset");
  };
  if (is_vlen > 0) {
    check(H5Tset_size(mtype.get(), H5T_VARIABLE), w, "cannot create string type");
    std::vector<char*> ptrs(n, nullptr);
    if (attr) {  // H5Aread takes no transfer list (and attributes hold one string here)
      read(ptrs.data(), H5P_DEFAULT);
      VlenReclaim reclaim{mtype.get(), space, ptrs.data()};
      for (const char* p : ptrs) out.emplace_back(p ? p : "");  // a null string reads as ""
    } else {
      VlenArena arena;  // declared before the read: frees the strings also when it throws
      Handle dxpl = checked(H5Pcreate(H5P_DATASET_XFER), H5Pclose, w, "cannot create property list");
      check(H5Pset_vlen_mem_manager(dxpl.get(), &VlenArena::alloc, &arena, &VlenArena::release, &arena), w,
            "cannot set the string memory manager");
      read(ptrs.data(), dxpl.get());
      for (const char* p : ptrs) out.emplace_back(p ? p : "");  // a null string reads as ""
    }
  } else {
    const std::size_t size = H5Tget_size(ftype);
    if (size == 0) fail_h5(w.file, w.obj, "cannot inspect string type");
    check(H5Tset_size(mtype.get(), size), w, "cannot create string type");
    const H5T_str_t pad = H5Tget_strpad(ftype);
    check(H5Tset_strpad(mtype.get(), pad), w, "cannot create string type");
    if (size > VlenArena::kMaxString || n * size > VlenArena::kMaxTotal)
      fail(w.file, w.obj, "claims " + std::to_string(n) + " strings of " + std::to_string(size) +
                              " bytes, more than any gaitflow store holds (damaged file?)");
    std::vector<char> buf(n * size);
    read(buf.data(), H5P_DEFAULT);
    for (std::size_t i = 0; i < n; ++i) out.push_back(unpad(buf.data() + i * size, size, pad));
  }
  return out;
}

/// An opened dataset with its file type and shape.
struct Opened {
  Handle dset, type, space;
  std::vector<hsize_t> shape;
};

/// fsync of a path (so the renamed file's data is on disk); `dir` opens a directory.
bool sync_path(const std::string& path, bool dir) {
  const int fd = ::open(path.c_str(), (dir ? O_DIRECTORY : 0) | O_RDONLY | O_CLOEXEC);
  if (fd < 0) return false;
  const bool ok = ::fsync(fd) == 0;
  ::close(fd);
  return ok;
}

}  // namespace

namespace {
/// The file a store path names. A symbolic link (the last component; a chain of them) is followed
/// to the file it points to, which need not exist yet: writes replace that file, and the lock and
/// the temp file sit beside it, so the link keeps pointing at the updated store and two commands
/// that name the store through different links lock the same file.
std::string resolve_target(const std::string& path) {
  fs::path p(path);
  for (int hops = 0; hops < 40; ++hops) {
    std::error_code ec;
    const fs::file_status st = fs::symlink_status(p, ec);
    if (ec || !fs::is_symlink(st)) return p.string();
    const fs::path to = fs::read_symlink(p, ec);
    if (ec) fail(path, "", "cannot read symbolic link " + p.string() + ": " + ec.message());
    p = to.is_absolute() ? to : p.parent_path() / to;
  }
  fail(path, "", "too many levels of symbolic links");
}

/// The key of a store in the process's tables: its resolved target, absolute and normalised.
std::string store_key(const std::string& target) {
  std::error_code ec;
  const fs::path abs = fs::absolute(target, ec);
  return (ec ? fs::path(target) : abs).lexically_normal().string();
}

/// ReadScope's state: how deep the open scopes nest, and each store's pinned ingest id.
struct Pins {
  std::mutex m;
  int depth = 0;
  std::map<std::string, std::string> ingest;  // store key -> ingest id
};
Pins& pins() {
  static Pins p;
  return p;
}

/// Whether a ReadScope is open (outside one, nothing is pinned or checked).
bool scope_open() {
  Pins& p = pins();
  const std::lock_guard<std::mutex> lock(p.m);
  return p.depth > 0;
}

/// Inside a ReadScope: pins `id` for `target` on first sight, else throws StoreConflict when it
/// differs from the pinned one. Outside any scope: nothing.
void check_pin(const std::string& target, const std::string& display, const std::string& id) {
  Pins& p = pins();
  const std::lock_guard<std::mutex> lock(p.m);
  if (p.depth == 0) return;
  const auto [it, fresh] = p.ingest.emplace(store_key(target), id);
  if (fresh || it->second == id) return;
  throw StoreConflict(display + ": another process replaced the store's ingested data while this command ran (" +
                      kIngestIdAttr + " " + (it->second.empty() ? "none" : it->second) + " when it was read, now " +
                      (id.empty() ? "none" : id) +
                      "); nothing computed from the old data was written by this command: run it again");
}

/// After a commit that wrote new ingested data: the scope's reads now expect it.
void move_pin(const std::string& target, const std::string& id) {
  Pins& p = pins();
  const std::lock_guard<std::mutex> lock(p.m);
  if (p.depth > 0) p.ingest[store_key(target)] = id;
}

/// 64-bit FNV-1a, fed in pieces.
struct Fnv {
  std::uint64_t h = 1469598103934665603ull;
  void add(const void* data, std::size_t n) {
    const auto* b = static_cast<const unsigned char*>(data);
    for (std::size_t i = 0; i < n; ++i) h = (h ^ b[i]) * 1099511628211ull;
  }
  template <class T>
  void add_values(const std::vector<T>& v) {
    const std::uint64_t n = v.size();
    add(&n, sizeof n);
    add(v.data(), v.size() * sizeof(T));
  }
};
}  // namespace

ReadScope::ReadScope() {
  Pins& p = pins();
  const std::lock_guard<std::mutex> lock(p.m);
  ++p.depth;
}

ReadScope::~ReadScope() {
  Pins& p = pins();
  const std::lock_guard<std::mutex> lock(p.m);
  if (--p.depth == 0) p.ingest.clear();
}

// ---------------------------------------------------------------------------------------------
// Store: opening

Store Store::open_read(const std::string& path) {
  silence_hdf5_errors();
  std::error_code ec;
  const fs::file_status st = fs::status(path, ec);
  if (!fs::exists(st)) fail(path, "", "no such file");
  if (fs::is_directory(st)) fail(path, "", "is a directory, not a store");
  const std::string root = "/";
  const Where w{path, root};
  const htri_t is_hdf5 = H5Fis_hdf5(path.c_str());
  if (is_hdf5 < 0) fail_h5(path, "", "cannot read file");
  if (is_hdf5 == 0) fail(path, "", "not an HDF5 file");
  Handle fapl = file_access(false, w);
  Store store(checked(H5Fopen(path.c_str(), H5F_ACC_RDONLY, fapl.get()), H5Fclose,
                      Where{path, ""}, "cannot open file"),
              path);
  store.check_schema();
  if (scope_open()) check_pin(resolve_target(path), path, store.ingest_id());
  return store;
}

std::string Store::compute_ingest_id() const {
  if (!exists("/cycles/subject")) return "";
  // Every dataset the derived results are computed from, each with its length, in fixed order
  // (a missing one counts as empty): two stores have the same id exactly when they hold the same
  // cycles and postures.
  Fnv h;
  const auto ints = [&](const char* obj) { h.add_values(exists(obj) ? read_i64(obj).data : std::vector<std::int64_t>{}); };
  const auto reals = [&](const char* obj) { h.add_values(exists(obj) ? read_f64(obj).data : std::vector<double>{}); };
  ints("/cycles/subject");
  for (const std::string& t : exists("/cycles/trial") ? read_strings("/cycles/trial") : std::vector<std::string>{}) {
    h.add(t.data(), t.size());
    h.add("", 1);
  }
  ints("/cycles/start");
  ints("/cycles/stop");
  ints("/postures/offsets");
  reals("/postures/data");
  reals("/postures/closing");
  const std::string frame = exists("/postures") && has_attr("/postures", "frame") ? read_attr_string("/postures", "frame") : "";
  h.add(frame.data(), frame.size());
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(h.h));
  return hex;
}

std::string Store::stale_reason(const std::string& group) const {
  if (!has_attr(group, kIngestIdAttr)) return "provenance unknown: written before gaitflow recorded it";
  const std::string from = read_attr_string(group, kIngestIdAttr), now = ingest_id();
  if (from == now) return "";
  return "stale: computed from ingest_id " + from + ", the store holds " + (now.empty() ? "no cycles" : now);
}

std::string Store::ingest_id() const {
  if (has_attr("/", kIngestIdAttr)) return read_attr_string("/", kIngestIdAttr);
  return compute_ingest_id();
}

hid_t Store::file() const {
  if (!file_.valid()) fail(path_, "", "store is closed");
  return file_.get();
}

void Store::check_schema() const {
  if (!has_attr("/", "schema")) fail(path_, "", "not a gaitflow store (no 'schema' attribute on /)");
  const std::string schema = read_attr_string("/", "schema");
  if (schema != kStoreSchema) fail(path_, "", "not a gaitflow store (schema = '" + schema + "')");
  if (!has_attr("/", "schema_version")) {
    fail(path_, "", "not a gaitflow store (no 'schema_version' attribute on /)");
  }
  const std::int64_t version = read_attr_i64("/", "schema_version");
  if (version > kStoreSchemaVersion) {
    fail(path_, "", "store written by a newer gaitflow (schema_version " + std::to_string(version) +
                        " > " + std::to_string(kStoreSchemaVersion) + ")");
  }
  if (version < 1) fail(path_, "", "invalid schema_version " + std::to_string(version));
}

// ---------------------------------------------------------------------------------------------
// Store: structure

bool Store::exists(const std::string& obj) const {
  const hid_t f = file();
  const std::vector<std::string> parts = components(obj);
  // H5Lexists fails (rather than answering false) when a parent is missing: walk down.
  std::string prefix;
  for (const std::string& part : parts) {
    prefix += "/" + part;
    if (H5Lexists(f, prefix.c_str(), H5P_DEFAULT) <= 0) return false;
  }
  return parts.empty() || H5Oexists_by_name(f, prefix.c_str(), H5P_DEFAULT) > 0;
}

namespace {
/// The kind of object at `obj` (H5I_BADID when there is none).
H5I_type_t object_kind(hid_t f, const std::string& obj) {
  const hid_t id = H5Oopen(f, obj.c_str(), H5P_DEFAULT);
  if (id < 0) return H5I_BADID;
  const H5I_type_t kind = H5Iget_type(id);
  (void)H5Oclose(id);
  return kind;
}
}  // namespace

bool Store::is_group(const std::string& obj) const {
  return exists(obj) && object_kind(file(), normalize(obj)) == H5I_GROUP;
}

bool Store::is_dataset(const std::string& obj) const {
  return exists(obj) && object_kind(file(), normalize(obj)) == H5I_DATASET;
}

std::vector<std::string> Store::list(const std::string& group) const {
  const std::string p = normalize(group);
  const Where w{path_, p};
  if (!exists(p)) fail(path_, p, "no such group");
  if (object_kind(file(), p) != H5I_GROUP) fail(path_, p, "is not a group");
  Handle g = checked(H5Gopen2(file(), p.c_str(), H5P_DEFAULT), H5Gclose, w, "cannot open group");
  H5G_info_t info;
  check(H5Gget_info(g.get(), &info), w, "cannot list group");
  std::vector<std::string> names;
  names.reserve(static_cast<std::size_t>(info.nlinks));
  for (hsize_t i = 0; i < info.nlinks; ++i) {
    const ssize_t len = H5Lget_name_by_idx(g.get(), ".", H5_INDEX_NAME, H5_ITER_INC, i, nullptr, 0, H5P_DEFAULT);
    if (len < 0) fail_h5(path_, p, "cannot list group");
    std::string name(static_cast<std::size_t>(len) + 1, '\0');
    if (H5Lget_name_by_idx(g.get(), ".", H5_INDEX_NAME, H5_ITER_INC, i, name.data(), name.size(), H5P_DEFAULT) < 0) {
      fail_h5(path_, p, "cannot list group");
    }
    name.resize(static_cast<std::size_t>(len));
    names.push_back(std::move(name));
  }
  std::sort(names.begin(), names.end());
  return names;
}

namespace {
/// Opens dataset `p` of `store` with its type and shape, with clear errors when it is missing.
Opened open_dataset(hid_t f, const std::string& file, const std::string& p, bool exists) {
  const Where w{file, p};
  if (!exists) fail(file, p, "no such dataset");
  if (object_kind(f, p) != H5I_DATASET) fail(file, p, "is not a dataset");
  Opened o;
  o.dset = checked(H5Dopen2(f, p.c_str(), H5P_DEFAULT), H5Dclose, w,
                   "cannot open dataset");
  o.type = checked(H5Dget_type(o.dset.get()), H5Tclose, w, "cannot read dataset type");
  o.space = checked(H5Dget_space(o.dset.get()), H5Sclose, w, "cannot read dataspace");
  o.shape = extent(o.space.get(), w);
  return o;
}

/// Throws "expected <what>, found <type> <shape>".
[[noreturn]] void type_mismatch(const std::string& file, const std::string& obj, const std::string& what,
                           const Opened& o) {
  fail(file, obj, "expected " + what + ", found " + describe_type(o.type.get()) + " " +
                      describe_shape(o.shape));
}

/// Reads a numeric dataset of any rank (or the given `rank` when >= 0).
template <class T>
Array<T> read_numeric(hid_t f, const std::string& file, const std::string& p, bool exists, Want want,
                      int rank) {
  Opened o = open_dataset(f, file, p, exists);
  const std::string what = rank == 0 ? std::string("a scalar ") + want_name(want) + " dataset"
                           : rank > 0 ? "a rank-" + std::to_string(rank) + " " + want_name(want) + " dataset"
                                      : std::string("a ") + want_name(want) + " dataset";
  if (!type_fits(o.type.get(), want) || (rank >= 0 && o.shape.size() != static_cast<std::size_t>(rank))) {
    type_mismatch(file, p, what, o);
  }
  Array<T> a;
  a.data.resize(element_count(o.shape, Where{file, p}));
  a.shape = o.shape;
  if (!a.data.empty()) {  // HDF5 refuses a null buffer even for zero elements
    check(H5Dread(o.dset.get(), native_type(want), H5S_ALL, H5S_ALL, H5P_DEFAULT, a.data.data()),
          Where{file, p}, "cannot read dataset");
  }
  return a;
}
}  // namespace

std::vector<hsize_t> Store::shape(const std::string& obj) const {
  const std::string p = normalize(obj);
  return open_dataset(file(), path_, p, exists(p)).shape;
}

// ---------------------------------------------------------------------------------------------
// Store: reading datasets

RowMatrix Store::read_matrix(const std::string& obj) const {
  const std::string p = normalize(obj);
  const Where w{path_, p};
  Opened o = open_dataset(file(), path_, p, exists(p));
  if (!type_fits(o.type.get(), Want::F64) || o.shape.size() != 2) {
    type_mismatch(path_, p, "a rank-2 float64 dataset", o);
  }
  const auto limit = static_cast<hsize_t>(std::numeric_limits<Eigen::Index>::max());
  if (o.shape[0] > limit || o.shape[1] > limit) fail(path_, p, "dataset too large for a matrix");
  (void)element_count(o.shape, w);
  RowMatrix m(static_cast<Eigen::Index>(o.shape[0]), static_cast<Eigen::Index>(o.shape[1]));
  if (m.size() > 0) {
    check(H5Dread(o.dset.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, m.data()), w,
          "cannot read dataset");
  }
  return m;
}

ArrayD Store::read_f64(const std::string& obj) const {
  const std::string p = normalize(obj);
  return read_numeric<double>(file(), path_, p, exists(p), Want::F64, -1);
}

ArrayI32 Store::read_i32(const std::string& obj) const {
  const std::string p = normalize(obj);
  return read_numeric<std::int32_t>(file(), path_, p, exists(p), Want::I32, -1);
}

ArrayI64 Store::read_i64(const std::string& obj) const {
  const std::string p = normalize(obj);
  return read_numeric<std::int64_t>(file(), path_, p, exists(p), Want::I64, -1);
}

std::int64_t Store::read_scalar_i64(const std::string& obj) const {
  const std::string p = normalize(obj);
  return read_numeric<std::int64_t>(file(), path_, p, exists(p), Want::I64, 0).data.at(0);
}

double Store::read_scalar_double(const std::string& obj) const {
  const std::string p = normalize(obj);
  return read_numeric<double>(file(), path_, p, exists(p), Want::F64, 0).data.at(0);
}

std::vector<std::string> Store::read_strings(const std::string& obj) const {
  const std::string p = normalize(obj);
  const Where w{path_, p};
  Opened o = open_dataset(file(), path_, p, exists(p));
  if (!type_fits(o.type.get(), Want::String) || o.shape.size() != 1) {
    type_mismatch(path_, p, "a rank-1 string dataset", o);
  }
  return read_string_data(o.dset.get(), false, o.type.get(), o.space.get(),
                          element_count(o.shape, w), w);
}

// ---------------------------------------------------------------------------------------------
// Store: attributes

bool Store::has_attr(const std::string& obj, const std::string& name) const {
  const std::string p = normalize(obj);
  return exists(p) && H5Aexists_by_name(file(), p.c_str(), name.c_str(), H5P_DEFAULT) > 0;
}

std::vector<std::string> Store::list_attrs(const std::string& obj) const {
  const std::string p = normalize(obj);
  const Where w{path_, p};
  if (!exists(p)) fail(path_, p, "no such object");
  Handle o = checked(H5Oopen(file(), p.c_str(), H5P_DEFAULT), H5Oclose, w, "cannot open object");
  std::vector<std::string> names;
  const H5A_operator2_t collect = [](hid_t, const char* name, const H5A_info_t*, void* out) -> herr_t {
    try {
      static_cast<std::vector<std::string>*>(out)->emplace_back(name);
      return 0;
    } catch (...) {
      return -1;  // no exception may cross the C library
    }
  };
  check(H5Aiterate2(o.get(), H5_INDEX_NAME, H5_ITER_INC, nullptr, collect, &names), w,
        "cannot list attributes");
  std::sort(names.begin(), names.end());
  return names;
}

namespace {
/// An opened attribute with its type and element count (it must hold exactly one value).
struct OpenedAttr {
  Handle attr, type, space;
  std::vector<hsize_t> shape;
};

OpenedAttr open_attr(hid_t f, const std::string& file, const std::string& p, bool exists,
                     const std::string& name, Want want) {
  const std::string where = p + ": attribute '" + name + "'";
  const Where w{file, where};
  if (!exists) fail(file, p, "no such object");
  if (H5Aexists_by_name(f, p.c_str(), name.c_str(), H5P_DEFAULT) <= 0) fail(file, where, "not found");
  OpenedAttr a;
  a.attr = checked(H5Aopen_by_name(f, p.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose,
                   w, "cannot open attribute");
  a.type = checked(H5Aget_type(a.attr.get()), H5Tclose, w, "cannot read attribute type");
  a.space = checked(H5Aget_space(a.attr.get()), H5Sclose, w, "cannot read attribute dataspace");
  a.shape = extent(a.space.get(), w);
  // One value: scalar, or a one-element array (some writers store scalars that way).
  const bool single = a.shape.empty() || (a.shape.size() == 1 && a.shape[0] == 1);
  if (!type_fits(a.type.get(), want) || !single) {
    fail(file, where, std::string("expected one ") + want_name(want) + " value, found " +
                          describe_type(a.type.get()) + " " + describe_shape(a.shape));
  }
  return a;
}

template <class T>
T read_attr_number(hid_t f, const std::string& file, const std::string& p, bool exists,
                   const std::string& name, Want want) {
  OpenedAttr a = open_attr(f, file, p, exists, name, want);
  T value{};
  check(H5Aread(a.attr.get(), native_type(want), &value),
        Where{file, p + ": attribute '" + name + "'"}, "cannot read attribute");
  return value;
}
}  // namespace

std::string Store::read_attr_string(const std::string& obj, const std::string& name) const {
  const std::string p = normalize(obj);
  OpenedAttr a = open_attr(file(), path_, p, exists(p), name, Want::String);
  const std::string where = p + ": attribute '" + name + "'";
  return read_string_data(a.attr.get(), true, a.type.get(), a.space.get(), 1, Where{path_, where}).at(0);
}

std::int64_t Store::read_attr_i64(const std::string& obj, const std::string& name) const {
  const std::string p = normalize(obj);
  return read_attr_number<std::int64_t>(file(), path_, p, exists(p), name, Want::I64);
}

double Store::read_attr_double(const std::string& obj, const std::string& name) const {
  const std::string p = normalize(obj);
  return read_attr_number<double>(file(), path_, p, exists(p), name, Want::F64);
}

// ---------------------------------------------------------------------------------------------
// StoreWriter: lifetime

namespace {
/// The root `schema` attribute of the HDF5 file at `path` ("" when it has none or is not
/// readable as a string); used to recognise a store before replacing it.
std::string root_schema(const std::string& path) {
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) return "";
  Handle file(f, H5Fclose);
  if (H5Aexists_by_name(f, "/", "schema", H5P_DEFAULT) <= 0) return "";
  const hid_t a = H5Aopen_by_name(f, "/", "schema", H5P_DEFAULT, H5P_DEFAULT);
  if (a < 0) return "";
  Handle attr(a, H5Aclose);
  Handle type(H5Aget_type(a), H5Tclose);
  Handle space(H5Aget_space(a), H5Sclose);
  if (!type.valid() || !space.valid() || H5Tget_class(type.get()) != H5T_STRING ||
      H5Sget_simple_extent_npoints(space.get()) != 1) {
    return "";
  }
  try {
    const std::string root = "/";
    return read_string_data(a, true, type.get(), space.get(), 1, Where{path, root}).at(0);
  } catch (const StoreError&) {
    return "";
  }
}

/// Writers alive in this process, by resolved target. Two writers of one target in one process
/// would each commit over the other's work; the second is refused.
std::mutex& temps_mutex() {
  static std::mutex m;
  return m;
}
std::set<std::string>& live_temps() {
  static std::set<std::string> temps;
  return temps;
}

/// Registers `target` (throws StoreError if a live writer of this process holds it); returns the
/// key to release.
std::string claim_temp(const std::string& target, const std::string& display) {
  const std::string key = store_key(target);
  const std::lock_guard<std::mutex> lock(temps_mutex());
  if (!live_temps().insert(key).second) {
    fail(display, "", "another writer of this store is already open in this process");
  }
  return key;
}

void release_temp(std::string& key) noexcept {
  if (key.empty()) return;
  const std::lock_guard<std::mutex> lock(temps_mutex());
  live_temps().erase(key);
  key.clear();  // never release twice: the name may belong to a newer writer by then
}

/// strerror, with a full disk or quota said in words a user acts on.
std::string describe_errno(int err) {
  if (err == ENOSPC) return "the disk is full (No space left on device)";
  if (err == EDQUOT) return "the disk quota is exceeded (Disk quota exceeded)";
  return std::strerror(err);
}

/// Takes an exclusive flock on `<target>.lock` (created if needed, never through a symbolic
/// link), waiting if another process holds it. Returns the descriptor.
int lock_store(const std::string& target, const std::string& display) {
  const std::string lock = target + ".lock";
  const int fd = ::open(lock.c_str(), O_RDWR | O_CREAT | O_CLOEXEC | O_NOFOLLOW, 0644);
  if (fd < 0) {
    const int err = errno;
    throw StoreError(display + ": cannot open lock file " + lock + ": " +
                     (err == ELOOP ? std::string("it is a symbolic link (refusing to follow it)") : describe_errno(err)));
  }
  if (::flock(fd, LOCK_EX | LOCK_NB) == 0) return fd;
  if (errno == EWOULDBLOCK) {
    std::fprintf(stderr, "gaitflow: %s is being written by another gaitflow process; waiting for it\n", display.c_str());
    int rc;
    while ((rc = ::flock(fd, LOCK_EX)) != 0 && errno == EINTR) {
    }
    if (rc == 0) return fd;
  }
  const int err = errno;
  ::close(fd);
  throw StoreError(display + ": cannot lock " + lock + ": " + std::strerror(err));
}

void unlock_store(int& fd) {
  if (fd >= 0) ::close(fd);  // closing the descriptor releases the flock
  fd = -1;
}

/// Eight characters from [0-9a-z], from the system's entropy source: the temp file's name is not
/// predictable from the pid.
std::string random_tag() {
  static constexpr char kChars[] = "0123456789abcdefghijklmnopqrstuvwxyz";
  std::random_device rd;
  std::string s;
  for (int i = 0; i < 8; ++i) s += kChars[rd() % 36];
  return s;
}

/// The mode a new file gets by default, 0666 less the umask (read from /proc, since umask(2)
/// cannot read it without setting it, which other threads would see).
mode_t new_file_mode() {
  unsigned mask = 022;
  if (std::FILE* f = std::fopen("/proc/self/status", "r")) {
    char line[256];
    while (std::fgets(line, sizeof line, f) != nullptr)
      if (std::sscanf(line, "Umask: %o", &mask) == 1) break;
    std::fclose(f);
  }
  return static_cast<mode_t>(0666 & ~mask);
}

/// Creates a new, empty temp file `<target>.tmp.<pid>.<random>` beside `target`: exclusively
/// (O_CREAT|O_EXCL, which never follows a link at the name; O_NOFOLLOW says so twice), mode 0600.
/// Returns its descriptor and sets `temp` to its name.
int create_temp(const std::string& target, const std::string& display, std::string& temp) {
  for (int attempt = 0; attempt < 16; ++attempt) {
    temp = target + ".tmp." + std::to_string(::getpid()) + "." + random_tag();
    const int fd = ::open(temp.c_str(), O_RDWR | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0600);
    if (fd >= 0) return fd;
    if (errno != EEXIST) fail(display, "", "cannot create " + temp + ": " + describe_errno(errno));
  }
  temp.clear();
  fail(display, "", "cannot create a temp file beside it (16 random names taken)");
}

/// Copies the content of `from` into the descriptor `to` (written from its start). Throws
/// StoreError naming `display` (a full disk says so).
void copy_into(const std::string& from, int to, const std::string& temp, const std::string& display) {
  const int in = ::open(from.c_str(), O_RDONLY | O_CLOEXEC);
  if (in < 0) fail(display, "", std::string("cannot open: ") + std::strerror(errno));
  std::vector<char> buf(std::size_t{1} << 20);
  for (;;) {
    ssize_t n = ::read(in, buf.data(), buf.size());
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const int err = errno;
      ::close(in);
      fail(display, "", std::string("cannot read: ") + std::strerror(err));
    }
    if (n == 0) break;
    for (ssize_t off = 0; off < n;) {
      const ssize_t m = ::write(to, buf.data() + off, static_cast<std::size_t>(n - off));
      if (m < 0 && errno == EINTR) continue;
      if (m <= 0) {
        const int err = m < 0 ? errno : ENOSPC;
        ::close(in);
        fail(display, "", "cannot copy to " + temp + ": " + describe_errno(err));
      }
      off += m;
    }
  }
  ::close(in);
}

/// The root attributes `schema` and `schema_version` of the HDF5 file at `path`: {"", 0} when
/// it has none or they are not readable.
std::pair<std::string, std::int64_t> root_schema_of(const std::string& path) {
  std::pair<std::string, std::int64_t> out{root_schema(path), 0};
  if (out.first.empty()) return out;
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) return out;
  Handle file(f, H5Fclose);
  try {
    out.second = read_attr_number<std::int64_t>(f, path, "/", true, "schema_version", Want::I64);
  } catch (const StoreError&) {
  }
  return out;
}
}  // namespace

StoreWriter::StoreWriter(const std::string& path, const std::string& producer, Mode mode)
    : Store(Handle(), path), target_(resolve_target(path)) {
  silence_hdf5_errors();
  const std::string root = "/";
  const Where w{path_, root};
  // Refused before any file is touched (no lock file beside a directory or in a missing one).
  {
    std::error_code ec;
    const fs::file_status st = fs::status(target_, ec);
    if (fs::is_directory(st)) fail(path_, "", "is a directory, not a store");
    const fs::path dir = fs::path(target_).parent_path();
    if (!dir.empty() && !fs::is_directory(dir, ec)) fail(path_, "", "no such directory: " + dir.string());
  }
  // Testing hook (tests/test_integrity.cpp): widen the window between a command's reads and its
  // writer, so races with another process are reproducible. Not for production use.
  if (const char* d = std::getenv("GAITFLOW_TEST_WRITER_DELAY"); d != nullptr && *d != '\0') {
    const double seconds = std::strtod(d, nullptr);
    if (seconds > 0 && seconds < 60) ::usleep(static_cast<useconds_t>(seconds * 1e6));
  }
  claim_ = claim_temp(target_, path_);  // before `try`: a refused claim must not release another's
  // After the in-process claim (a second writer in this process is refused, not left waiting on
  // its own lock), before anything reads the target.
  try {
    lock_fd_ = lock_store(target_, path_);
  } catch (...) {
    release_temp(claim_);
    throw;
  }
  try {
    std::error_code ec;
    const fs::file_status st = fs::status(target_, ec);
    const bool existing = fs::exists(st);
    if (existing) {
      // Whatever the mode, only a gaitflow store is ever replaced.
      if (fs::is_directory(st)) fail(path_, "", "is a directory, not a store");
      const htri_t is_hdf5 = H5Fis_hdf5(target_.c_str());
      if (is_hdf5 < 0) fail_h5(path_, "", "cannot read file");
      if (is_hdf5 == 0) fail(path_, "", "exists but is not an HDF5 file (not overwriting it)");
      struct stat sb {};
      if (::stat(target_.c_str(), &sb) == 0) {
        mode_ = sb.st_mode & 07777;
        keep_mode_ = true;
      }
    }
    if (existing && mode != Mode::Update) {
      const auto [schema, version] = root_schema_of(target_);
      if (schema != kStoreSchema) fail(path_, "", "exists but is not a gaitflow store (not overwriting it)");
      if (version > kStoreSchemaVersion && mode != Mode::CreateReplacingNewer) {
        fail(path_, "", "exists and was written by a newer gaitflow (schema_version " + std::to_string(version) +
                            " > " + std::to_string(kStoreSchemaVersion) +
                            "); not replacing it (ingest --force replaces it anyway)");
      }
    }
    const int fd = create_temp(target_, path_, temp_);
    if (existing && mode == Mode::Update) {
      // Start from a byte copy of the existing store, which must be one we can read.
      try {
        copy_into(target_, fd, temp_, path_);
      } catch (...) {
        ::close(fd);
        throw;
      }
      ::close(fd);
      Handle fapl = file_access(true, w);
      file_ = checked(H5Fopen(temp_.c_str(), H5F_ACC_RDWR, fapl.get()), H5Fclose, Where{path_, ""},
                      "cannot open copy for writing");
      check_schema();
      // Under the lock: the store must still hold the ingested data this command read.
      if (scope_open()) check_pin(target_, path_, ingest_id());
    } else {
      ::close(fd);
      // New store, in the empty file just created. The file-creation list is also the root
      // group's creation list.
      Handle fapl = file_access(true, w);
      Handle fcpl = untimed_creation(H5P_FILE_CREATE, w);
      const std::string what = "cannot create " + temp_;
      file_ = checked(H5Fcreate(temp_.c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get()), H5Fclose,
                      Where{path_, ""}, what.c_str());
      set_attr("/", "schema", std::string(kStoreSchema));
      set_attr("/", "schema_version", kStoreSchemaVersion);
      set_attr("/", "producer", producer);
    }
  } catch (...) {
    (void)file_.close();
    if (!temp_.empty()) ::unlink(temp_.c_str());
    release_temp(claim_);
    unlock_store(lock_fd_);
    throw;
  }
}

StoreWriter::StoreWriter(StoreWriter&& o) noexcept
    : Store(static_cast<Store&&>(o)),
      target_(std::move(o.target_)),
      temp_(std::move(o.temp_)),
      claim_(std::move(o.claim_)),
      lock_fd_(o.lock_fd_),
      mode_(o.mode_),
      keep_mode_(o.keep_mode_),
      committed_(o.committed_),
      ingest_written_(o.ingest_written_),
      new_groups_(std::move(o.new_groups_)) {
  o.temp_.clear();  // the moved-from writer no longer owns the file
  o.claim_.clear();
  o.lock_fd_ = -1;
}

StoreWriter::~StoreWriter() {
  if (temp_.empty() || committed_) {  // moved from, or done
    unlock_store(lock_fd_);
    return;
  }
  (void)file_.close();
  ::unlink(temp_.c_str());  // the target, if any, was never touched
  release_temp(claim_);
  unlock_store(lock_fd_);
}

void StoreWriter::commit() {
  if (committed_) fail(path_, "", "store already committed");
  const hid_t f = file();
  try {
    stamp_integrity();
    const std::string ingest = ingest_written_ ? ingest_id() : "";
    check(H5Fflush(f, H5F_SCOPE_GLOBAL), Where{path_, ""}, "cannot flush file");
    // With the default (weak) close degree the file only really closes once nothing in it is
    // open. Every handle of this class is scoped to one call, so only the file itself is.
    if (H5Fget_obj_count(f, H5F_OBJ_ALL | H5F_OBJ_LOCAL) != 1) {
      fail(path_, "", "cannot commit: objects of the file are still open");
    }
    if (file_.close() < 0) fail_h5(path_, "", "cannot close file");
    // The temp file gets the replaced store's permissions (it was created 0600), then reaches
    // the disk before it replaces the store.
    const int fd = ::open(temp_.c_str(), O_RDONLY | O_NOFOLLOW | O_CLOEXEC);
    if (fd < 0) fail(path_, "", "cannot reopen " + temp_ + ": " + std::strerror(errno));
    const bool moded = ::fchmod(fd, keep_mode_ ? static_cast<mode_t>(mode_) : new_file_mode()) == 0;
    const int mode_err = errno;
    const bool synced = ::fsync(fd) == 0;
    const int sync_err = errno;
    ::close(fd);
    if (!moded) fail(path_, "", "cannot set the mode of " + temp_ + ": " + std::strerror(mode_err));
    if (!synced) fail(path_, "", "cannot sync " + temp_ + ": " + describe_errno(sync_err));
    if (::rename(temp_.c_str(), target_.c_str()) != 0) {  // atomic replacement on POSIX
      fail(path_, "", "cannot rename " + temp_ + " over " + target_ + ": " + describe_errno(errno));
    }
    committed_ = true;
    release_temp(claim_);
    if (ingest_written_) move_pin(target_, ingest);
    // Make the rename itself durable; best effort (not every file system syncs directories).
    const fs::path dir = fs::path(target_).parent_path();
    (void)sync_path(dir.empty() ? "." : dir.string(), true);
    unlock_store(lock_fd_);
  } catch (...) {
    (void)file_.close();
    ::unlink(temp_.c_str());
    release_temp(claim_);
    unlock_store(lock_fd_);
    throw;
  }
}

// ---------------------------------------------------------------------------------------------
// StoreWriter: structure

namespace {
/// The result group an object belongs to ("/sync/<key>" for "/sync/<key>/median"; "/pca"), or
/// "" for objects outside the result collections.
std::string result_group_of(const std::vector<std::string>& parts) {
  if (parts.empty()) return "";
  if (parts[0] == "pca") return "/pca";
  static const std::set<std::string> collections{"sync", "models", "analysis", "identify", "sweeps"};
  if (parts.size() >= 2 && collections.count(parts[0])) return "/" + parts[0] + "/" + parts[1];
  return "";
}
}  // namespace

void StoreWriter::note_write(const std::string& obj) {
  const std::vector<std::string> parts = components(obj);
  if (!parts.empty() && (parts[0] == "cycles" || parts[0] == "postures")) ingest_written_ = true;
  const std::string g = result_group_of(parts);
  if (!g.empty() && std::find(new_groups_.begin(), new_groups_.end(), g) == new_groups_.end()) new_groups_.push_back(g);
}

void StoreWriter::stamp_integrity() {
  if (ingest_written_ || !has_attr("/", kIngestIdAttr)) {
    const std::string id = compute_ingest_id();
    if (!id.empty()) set_attr("/", kIngestIdAttr, id);
  }
  if (new_groups_.empty()) return;
  const std::string id = ingest_id();
  for (const std::string& g : new_groups_) {
    if (is_group(g)) set_attr(g, kIngestIdAttr, id);
  }
}

void StoreWriter::create_group(const std::string& obj) {
  note_write(obj);
  const hid_t f = file();
  // Groups are created one level at a time (not with H5Pset_create_intermediate_group) so that
  // every one gets the untimed creation list.
  std::string prefix;
  for (const std::string& part : components(obj)) {
    prefix += "/" + part;
    const Where w{path_, prefix};
    if (exists(prefix)) {
      if (!is_group(prefix)) fail(path_, prefix, "exists and is not a group");
      continue;
    }
    Handle gcpl = untimed_creation(H5P_GROUP_CREATE, w);
    Handle lcpl = utf8_names(H5P_LINK_CREATE, w);
    Handle g = checked(H5Gcreate2(f, prefix.c_str(), lcpl.get(), gcpl.get(), H5P_DEFAULT), H5Gclose,
                       w, "cannot create group");
    check(g.close(), w, "cannot close group");
  }
}

void StoreWriter::remove(const std::string& obj) {
  note_write(obj);
  const std::string p = normalize(obj);
  if (p == "/") fail(path_, p, "cannot remove the root group");
  if (!exists(p)) fail(path_, p, "cannot remove: no such object");
  // Unlinks the object; its file space is not reclaimed (HDF5 has no garbage collection of
  // freed space across closes; h5repack would compact). Fine for our sizes.
  check(H5Ldelete(file(), p.c_str(), H5P_DEFAULT), Where{path_, p}, "cannot remove");
}

namespace {
/// Class and size of a dataset's or attribute's element type.
std::pair<H5T_class_t, std::size_t> type_of(hid_t type_id) {
  const Handle t(type_id, H5Tclose);
  return {H5Tget_class(t.get()), H5Tget_size(t.get())};
}
}  // namespace

void StoreWriter::copy_from(const Store& src, const std::string& obj) {
  note_write(obj);
  // Through the typed reads and writes rather than H5Ocopy: libhdf5 1.10's H5Ocopy crashes on
  // variable-length string attributes in dense storage (a NULL conversion callback), and this
  // way the copy gets exactly the layout a direct write would (chunking, compression, no times).
  const std::string p = normalize(obj);
  if (p == "/") fail(path_, p, "cannot copy the root group");
  if (!src.exists(p)) fail(src.path(), p, "cannot copy: no such object");
  if (exists(p)) fail(path_, p, "cannot copy: exists already");
  if (src.is_group(p)) {
    create_group(p);
    for (const auto& name : src.list(p)) copy_from(src, p + "/" + name);
  } else {
    const Handle d = checked(H5Dopen2(src.file(), p.c_str(), H5P_DEFAULT), H5Dclose, Where{src.path(), p},
                             "cannot open dataset");
    const auto [cls, size] = type_of(H5Dget_type(d.get()));
    std::vector<hsize_t> shape = src.shape(p);
    if (cls == H5T_FLOAT) {
      write(p, src.read_f64(p).data, shape);
    } else if (cls == H5T_INTEGER && size <= 4) {
      write(p, src.read_i32(p).data, shape);
    } else if (cls == H5T_INTEGER) {
      write(p, src.read_i64(p).data, shape);
    } else if (cls == H5T_STRING && shape.size() == 1) {
      write(p, src.read_strings(p));
    } else {
      fail(src.path(), p, "cannot copy: unsupported dataset type");
    }
  }
  for (const auto& name : src.list_attrs(p)) {
    const Handle a = checked(H5Aopen_by_name(src.file(), p.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT),
                             H5Aclose, Where{src.path(), p}, "cannot open attribute");
    const auto [cls, size] = type_of(H5Aget_type(a.get()));
    (void)size;
    if (cls == H5T_STRING) set_attr(p, name, src.read_attr_string(p, name));
    else if (cls == H5T_FLOAT) set_attr(p, name, src.read_attr_double(p, name));
    else if (cls == H5T_INTEGER) set_attr(p, name, src.read_attr_i64(p, name));
    else fail(src.path(), p, "cannot copy attribute " + name + ": unsupported type");
  }
}

// ---------------------------------------------------------------------------------------------
// StoreWriter: datasets

namespace {
/// What a numeric write needs: the buffer, its element count and size, and the types.
struct Payload {
  const void* data;
  std::size_t count;
  std::size_t elem_size;
  hid_t mem_type;   // e.g. H5T_NATIVE_DOUBLE
  hid_t file_type;  // e.g. H5T_IEEE_F64LE (explicit little-endian: portable files)
  bool compressible;
};

/// Creates dataset `obj` with `shape` and writes `payload` into it. Large numeric datasets are
/// chunked with shuffle + deflate(4); the rest is contiguous.
void write_dataset(StoreWriter& w, hid_t f, const std::string& file, const std::string& obj,
                          const Payload& payload, const std::vector<hsize_t>& shape) {
  const std::string p = normalize(obj);
  const Where where{file, p};
  if (p == "/") fail(file, p, "cannot write a dataset at the root");
  const std::size_t n = element_count(shape, where);
  if (n != payload.count) {
    fail(file, p, "shape " + describe_shape(shape) + " holds " + std::to_string(n) +
                      " elements but the data has " + std::to_string(payload.count));
  }
  if (w.exists(p)) fail(file, p, "already exists (remove it first)");
  const std::size_t slash = p.find_last_of('/');
  if (slash > 0) w.create_group(p.substr(0, slash));

  Handle space = make_space(shape, where);
  Handle dcpl = untimed_creation(H5P_DATASET_CREATE, where);
  if (payload.compressible && !shape.empty() && n * payload.elem_size > kStoreChunkThreshold) {
    const std::vector<hsize_t> chunk = chunk_shape(shape, payload.elem_size);
    check(H5Pset_chunk(dcpl.get(), static_cast<int>(chunk.size()), chunk.data()), where, "cannot set chunking");
    check(H5Pset_shuffle(dcpl.get()), where, "cannot set shuffle filter");
    check(H5Pset_deflate(dcpl.get(), 4), where, "cannot set deflate filter");
  }
  Handle lcpl = utf8_names(H5P_LINK_CREATE, where);
  Handle dset = checked(H5Dcreate2(f, p.c_str(), payload.file_type, space.get(), lcpl.get(), dcpl.get(),
                                   H5P_DEFAULT),
                        H5Dclose, where, "cannot create dataset");
  if (n > 0) {  // HDF5 refuses a null buffer even for zero elements
    if (H5Dwrite(dset.get(), payload.mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, payload.data) < 0) {
      const std::string detail = hdf5_detail();
      (void)dset.close();
      (void)H5Ldelete(f, p.c_str(), H5P_DEFAULT);  // leave no half-written dataset behind
      throw StoreError(message(file, p, "cannot write dataset") +
                       (detail.empty() ? "" : " (HDF5: " + detail + ")"));
    }
  }
  check(dset.close(), where, "cannot close dataset");
}
}  // namespace

void StoreWriter::write(const std::string& obj, const RowMatrix& m) {
  note_write(obj);
  // RowMatrix is row-major, so m.data() is already in HDF5's (C) order.
  write_dataset(*this, file(), path_, obj,
                Payload{m.data(), static_cast<std::size_t>(m.size()), sizeof(double),
                        H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, true},
                {static_cast<hsize_t>(m.rows()), static_cast<hsize_t>(m.cols())});
}

void StoreWriter::write(const std::string& obj, const std::vector<double>& data,
                        std::vector<hsize_t> shape) {
  note_write(obj);
  write_dataset(*this, file(), path_, obj,
                Payload{data.data(), data.size(), sizeof(double), H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, true},
                shape);
}

void StoreWriter::write(const std::string& obj, const std::vector<std::int32_t>& data,
                        std::vector<hsize_t> shape) {
  note_write(obj);
  write_dataset(*this, file(), path_, obj,
                Payload{data.data(), data.size(), sizeof(std::int32_t), H5T_NATIVE_INT32, H5T_STD_I32LE, true},
                shape);
}

void StoreWriter::write(const std::string& obj, const std::vector<std::int64_t>& data,
                        std::vector<hsize_t> shape) {
  note_write(obj);
  write_dataset(*this, file(), path_, obj,
                Payload{data.data(), data.size(), sizeof(std::int64_t), H5T_NATIVE_INT64, H5T_STD_I64LE, true},
                shape);
}

void StoreWriter::write(const std::string& obj, const std::vector<double>& data) {
  write(obj, data, std::vector<hsize_t>{data.size()});
}

void StoreWriter::write(const std::string& obj, const std::vector<std::int32_t>& data) {
  write(obj, data, std::vector<hsize_t>{data.size()});
}

void StoreWriter::write(const std::string& obj, const std::vector<std::int64_t>& data) {
  write(obj, data, std::vector<hsize_t>{data.size()});
}

void StoreWriter::write(const std::string& obj, const std::vector<std::string>& strings) {
  note_write(obj);
  const std::string p = normalize(obj);
  const Where where{path_, p};
  std::vector<const char*> ptrs;
  ptrs.reserve(strings.size());
  for (std::size_t i = 0; i < strings.size(); ++i) {
    if (strings[i].find('\0') != std::string::npos) {
      fail(path_, p, "string " + std::to_string(i) + " contains a NUL character");
    }
    ptrs.push_back(strings[i].c_str());
  }
  // Variable-length strings live on HDF5's global heap; the dataset holds only references, so
  // compressing it would gain nothing: always contiguous.
  Handle type = vlen_utf8(where);
  write_dataset(*this, file(), path_, p,
                Payload{ptrs.data(), ptrs.size(), sizeof(const char*), type.get(), type.get(), false},
                {static_cast<hsize_t>(strings.size())});
}

void StoreWriter::write_scalar(const std::string& obj, std::int64_t value) {
  note_write(obj);
  write_dataset(*this, file(), path_, obj,
                Payload{&value, 1, sizeof value, H5T_NATIVE_INT64, H5T_STD_I64LE, false}, {});
}

void StoreWriter::write_scalar(const std::string& obj, double value) {
  note_write(obj);
  write_dataset(*this, file(), path_, obj,
                Payload{&value, 1, sizeof value, H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, false}, {});
}

// ---------------------------------------------------------------------------------------------
// StoreWriter: attributes

namespace {
/// Writes (replacing) scalar attribute `name` on `p`.
void write_attr(StoreWriter& w, hid_t f, const std::string& file, const std::string& p,
                const std::string& name, hid_t file_type, hid_t mem_type, const void* value) {
  const std::string where = p + ": attribute '" + name + "'";
  const Where at{file, where};
  if (name.empty()) fail(file, p, "empty attribute name");
  if (!w.exists(p)) fail(file, p, "no such object");
  Handle o = checked(H5Oopen(f, p.c_str(), H5P_DEFAULT), H5Oclose, at, "cannot open object");
  const htri_t present = H5Aexists(o.get(), name.c_str());
  if (present < 0) fail_h5(file, where, "cannot inspect attribute");
  if (present > 0) check(H5Adelete(o.get(), name.c_str()), at, "cannot replace attribute");
  Handle space = checked(H5Screate(H5S_SCALAR), H5Sclose, at, "cannot create dataspace");
  Handle acpl = utf8_names(H5P_ATTRIBUTE_CREATE, at);
  Handle a = checked(H5Acreate2(o.get(), name.c_str(), file_type, space.get(), acpl.get(), H5P_DEFAULT),
                     H5Aclose, at, "cannot create attribute");
  check(H5Awrite(a.get(), mem_type, value), at, "cannot write attribute");
  check(a.close(), at, "cannot close attribute");
}
}  // namespace

void StoreWriter::set_attr(const std::string& obj, const std::string& name, const std::string& value) {
  const std::string p = normalize(obj);
  const Where at{path_, p};
  if (value.find('\0') != std::string::npos) {
    fail(path_, p + ": attribute '" + name + "'", "value contains a NUL character");
  }
  Handle type = vlen_utf8(at);
  const char* c = value.c_str();
  write_attr(*this, file(), path_, p, name, type.get(), type.get(), &c);
}

void StoreWriter::set_attr(const std::string& obj, const std::string& name, std::int64_t value) {
  write_attr(*this, file(), path_, normalize(obj), name, H5T_STD_I64LE, H5T_NATIVE_INT64, &value);
}

void StoreWriter::set_attr(const std::string& obj, const std::string& name, double value) {
  write_attr(*this, file(), path_, normalize(obj), name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &value);
}

}  // namespace gaitflow
