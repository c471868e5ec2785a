// The HDF5 layer under the store (see store.hpp): handles, checked calls and their error
// messages, object paths, property lists, element types, dataspaces, and the reading of strings
// and attributes that both Store and StoreWriter need. Declared in engine/detail/store_internal.hpp.
// Not thread-safe (libhdf5 is not).
#include <algorithm>
#include <cstdlib>
#include <exception>
#include <iterator>
#include <limits>
#include <mutex>

#include "engine/detail/store_internal.hpp"
#include "engine/errors.hpp"
#include "engine/store.hpp"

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

namespace detail {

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
    throw StoreError(
        message(file, obj,
                what + ": " +
                    (detail.find("errno = 28,") != std::string::npos ? "the disk is full (No space left on device)"
                                                                     : "the disk quota is exceeded") +
                    "; the store is unchanged"));
  }
  throw StoreError(message(file, obj, what) + (detail.empty() ? "" : " (HDF5: " + detail + ")"));
}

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

std::vector<GroupLink> group_links(hid_t group, const Where& w) {
  struct Visit {
    std::vector<GroupLink> out;
    std::exception_ptr error;
  } v;
  const H5L_iterate_t collect = [](hid_t, const char* name, const H5L_info_t* info, void* data) -> herr_t {
    auto& vis = *static_cast<Visit*>(data);
    try {
      vis.out.push_back({name, *info});
      return 0;
    } catch (...) {  // e.g. bad_alloc: never through HDF5's C frames
      vis.error = std::current_exception();
      return -1;
    }
  };
  hsize_t idx = 0;
  const herr_t rc = H5Literate(group, H5_INDEX_NAME, H5_ITER_INC, &idx, collect, &v);
  if (v.error) std::rethrow_exception(v.error);
  check(rc, w, "cannot list group");
  return std::move(v.out);
}

// ---------------------------------------------------------------------------------------------
// Property lists and types

/// File access: where the library offers it, do not fail on file systems without lock
/// support. `for_write` also fixes the format version bounds, so equal content gives equal
/// bytes whatever the library's defaults; v1.8 objects are readable by any h5py. The close
/// degree stays the default: HDF5 refuses to open one file twice in a process with different
/// degrees, and other code (tests, tools) opens our files with default lists.
namespace {
constexpr unsigned kPartFileCacheSize = 64;  // part files held open per root (a few fds each; 2048 made a
                                             // fully stored 480-point sweep slower: 1.5 CPU-s, not 0.9)
}  // namespace

Handle file_access(bool for_write, const Where& w) {
  Handle fapl = checked(H5Pcreate(H5P_FILE_ACCESS), H5Pclose, w, "cannot create property list");
#if (H5_VERS_MAJOR == 1 && H5_VERS_MINOR == 10 && H5_VERS_RELEASE >= 7) || H5_VERSION_GE(1, 12, 1)
  check(H5Pset_file_locking(fapl.get(), true, true), w, "cannot set file locking");
#endif
  // Keep the part files that external links open (schema_version 2) open while the root is,
  // instead of opening and closing a part for every object reached through its link: without
  // the cache, reading many small datasets of one part (e.g. every trial's gait tables) cost 15x.
  check(H5Pset_elink_file_cache_size(fapl.get(), kPartFileCacheSize), w, "cannot set the external link file cache");
  if (for_write) {
    check(H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_V18, H5F_LIBVER_V110), w, "cannot set library version bounds");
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

hid_t small_transfer() {
  static const hid_t p = [] {
    const hid_t l = H5Pcreate(H5P_DATASET_XFER);
    if (l < 0 || H5Pset_buffer(l, std::size_t{64} << 10, nullptr, nullptr) < 0)
      throw StoreError("HDF5: cannot create a dataset transfer list");
    return l;
  }();
  return p;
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
    case H5T_INTEGER: return (H5Tget_sign(type) == H5T_SGN_NONE ? "uint" : "int") + bits;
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
  return checked(H5Screate_simple(static_cast<int>(shape.size()), shape.data(), nullptr), H5Sclose, w,
                 "cannot create dataspace");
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

namespace {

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

}  // namespace

/// Reads the strings of a dataset (`attr` false) or attribute (`attr` true) `id` whose file
/// type is `ftype` and dataspace `space` with `n` elements.
std::vector<std::string> read_string_data(hid_t id, bool attr, hid_t ftype, hid_t space, std::size_t n,
                                          const Where& w) {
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
      fail(w.file, w.obj,
           "claims " + std::to_string(n) + " strings in " + std::to_string(stored) +
               " bytes of storage (damaged file?)");
  }
  out.reserve(n);
  if (n == 0) return out;
  const htri_t is_vlen = H5Tis_variable_str(ftype);
  if (is_vlen < 0) fail_h5(w.file, w.obj, "cannot inspect string type");
  Handle mtype = checked(H5Tcopy(H5T_C_S1), H5Tclose, w, "cannot create string type");
  check(H5Tset_cset(mtype.get(), H5Tget_cset(ftype)), w, "cannot create string type");
  auto read = [&](void* buf, hid_t dxpl) {
    const herr_t rc = attr ? H5Aread(id, mtype.get(), buf) : H5Dread(id, mtype.get(), H5S_ALL, H5S_ALL, dxpl, buf);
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
      Handle dxpl = checked(H5Pcopy(small_transfer()), H5Pclose, w, "cannot create property list");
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
      fail(w.file, w.obj,
           "claims " + std::to_string(n) + " strings of " + std::to_string(size) +
               " bytes, more than any gaitflow store holds (damaged file?)");
    std::vector<char> buf(n * size);
    read(buf.data(), H5P_DEFAULT);
    for (std::size_t i = 0; i < n; ++i) out.push_back(unpad(buf.data() + i * size, size, pad));
  }
  return out;
}

OpenedAttr open_attr(hid_t f, const std::string& file, const std::string& p, bool exists, const std::string& name,
                     Want want) {
  const std::string where = p + ": attribute '" + name + "'";
  const Where w{file, where};
  if (!exists) fail(file, p, "no such object");
  // Through the object, not H5Aopen_by_name: HDF5 1.10 reads a variable-length string attribute
  // opened by name through an external link from the wrong file's heap ("bad global heap
  // collection signature").
  OpenedAttr a;
  a.obj = checked(H5Oopen(f, p.c_str(), link_access()), H5Oclose, w, "cannot open object");
  if (H5Aexists(a.obj.get(), name.c_str()) <= 0) fail(file, where, "not found");
  a.attr = checked(H5Aopen(a.obj.get(), name.c_str(), H5P_DEFAULT), H5Aclose, w, "cannot open attribute");
  a.type = checked(H5Aget_type(a.attr.get()), H5Tclose, w, "cannot read attribute type");
  a.space = checked(H5Aget_space(a.attr.get()), H5Sclose, w, "cannot read attribute dataspace");
  a.shape = extent(a.space.get(), w);
  // One value: scalar, or a one-element array (some writers store scalars that way).
  const bool single = a.shape.empty() || (a.shape.size() == 1 && a.shape[0] == 1);
  if (!type_fits(a.type.get(), want) || !single) {
    fail(file, where,
         std::string("expected one ") + want_name(want) + " value, found " + describe_type(a.type.get()) + " " +
             describe_shape(a.shape));
  }
  return a;
}

}  // namespace detail
}  // namespace gaitflow
