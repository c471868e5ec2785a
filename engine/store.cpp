// The store, read side (see store.hpp): opening a store, its structure, and typed reads of
// datasets and attributes. The HDF5 helpers are in store_hdf5.cpp, the writer in store_writer.cpp
// and store_write.cpp, ingest ids and ReadScope in store_provenance.cpp, and the files beside a
// store (lock, temp files, links) in store_files.cpp. Not thread-safe (libhdf5 is not).
#include "engine/store.hpp"

#include <algorithm>
#include <filesystem>
#include <limits>

#include "engine/detail/store_internal.hpp"
#include "engine/errors.hpp"

namespace fs = std::filesystem;

namespace gaitflow {

using namespace detail;

namespace {
/// An opened dataset with its file type and shape.
struct Opened {
  Handle dset, type, space;
  std::vector<hsize_t> shape;
};
}  // namespace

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
  // The file itself, not a symbolic link to it: HDF5 looks for the parts beside the name it opened.
  const std::string target = resolve_target(path);
  Store store(
      checked(H5Fopen(target.c_str(), H5F_ACC_RDONLY, fapl.get()), H5Fclose, Where{path, ""}, "cannot open file"),
      path);
  store.check_schema();
  if (store.read_attr_i64("/", "schema_version") > kStoreSingleFileVersion)
    check_parts_present(store.file(), target, path);
  if (scope_open()) check_pin(resolve_target(path), path, store.ingest_id());
  return store;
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
    fail(path_, "",
         "store written by a newer gaitflow (schema_version " + std::to_string(version) + " > " +
             std::to_string(kStoreSchemaVersion) + ")");
  }
  if (version < 1) fail(path_, "", "invalid schema_version " + std::to_string(version));
}

// ---------------------------------------------------------------------------------------------
// Store: structure

bool Store::exists(const std::string& obj) const { return exists_in(file(), obj); }

bool detail::exists_in(hid_t f, const std::string& obj) {
  const std::vector<std::string> parts = components(obj);
  // H5Lexists fails (rather than answering false) when a parent is missing: walk down.
  std::string prefix;
  for (const std::string& part : parts) {
    prefix += "/" + part;
    if (H5Lexists(f, prefix.c_str(), link_access()) <= 0) return false;
  }
  return parts.empty() || H5Oexists_by_name(f, prefix.c_str(), link_access()) > 0;
}

namespace {
/// The kind of object at `obj` (H5I_BADID when there is none).
H5I_type_t object_kind(hid_t f, const std::string& obj) {
  const hid_t id = H5Oopen(f, obj.c_str(), link_access());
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
  Handle g = checked(H5Gopen2(file(), p.c_str(), group_access()), H5Gclose, w, "cannot open group");
  std::vector<std::string> names;
  for (GroupLink& l : group_links(g.get(), w)) names.push_back(std::move(l.name));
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
  o.dset = checked(H5Dopen2(f, p.c_str(), dataset_read_access()), H5Dclose, w, "cannot open dataset");
  o.type = checked(H5Dget_type(o.dset.get()), H5Tclose, w, "cannot read dataset type");
  o.space = checked(H5Dget_space(o.dset.get()), H5Sclose, w, "cannot read dataspace");
  o.shape = extent(o.space.get(), w);
  return o;
}

/// Throws "expected <what>, found <type> <shape>".
[[noreturn]] void type_mismatch(const std::string& file, const std::string& obj, const std::string& what,
                                const Opened& o) {
  fail(file, obj, "expected " + what + ", found " + describe_type(o.type.get()) + " " + describe_shape(o.shape));
}

/// Reads a numeric dataset of any rank (or the given `rank` when >= 0).
template <class T>
Array<T> read_numeric(hid_t f, const std::string& file, const std::string& p, bool exists, Want want, int rank) {
  Opened o = open_dataset(f, file, p, exists);
  const std::string what = rank == 0  ? std::string("a scalar ") + want_name(want) + " dataset"
                           : rank > 0 ? "a rank-" + std::to_string(rank) + " " + want_name(want) + " dataset"
                                      : std::string("a ") + want_name(want) + " dataset";
  if (!type_fits(o.type.get(), want) || (rank >= 0 && o.shape.size() != static_cast<std::size_t>(rank))) {
    type_mismatch(file, p, what, o);
  }
  Array<T> a;
  a.data.resize(element_count(o.shape, Where{file, p}));
  a.shape = o.shape;
  if (!a.data.empty()) {  // HDF5 refuses a null buffer even for zero elements
    check(H5Dread(o.dset.get(), native_type(want), H5S_ALL, H5S_ALL, H5P_DEFAULT, a.data.data()), Where{file, p},
          "cannot read dataset");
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

namespace {
/// Reads the whole float dataset `o` into a new `rows` x `cols` Eigen matrix or vector M, whose
/// storage order is HDF5's (row-major, or a vector); rows * cols is its element count.
template <class M>
M read_eigen(const Opened& o, hsize_t rows, hsize_t cols, const Where& w) {
  const auto limit = static_cast<hsize_t>(std::numeric_limits<Eigen::Index>::max());
  if (rows > limit || cols > limit) fail(w.file, w.obj, "dataset too large for a matrix");
  (void)element_count(o.shape, w);
  M m(static_cast<Eigen::Index>(rows), static_cast<Eigen::Index>(cols));
  if (m.size() > 0 && !(o.shape.size() == 2 && read_rows_deflated(o.dset.get(), H5T_NATIVE_DOUBLE, w.file, w.obj,
                                                                    o.shape, 0, o.shape[0], m.data()))) {
    check(H5Dread(o.dset.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, m.data()), w, "cannot read dataset");
  }
  return m;
}
}  // namespace

RowMatrix Store::read_matrix(const std::string& obj) const {
  const std::string p = normalize(obj);
  const Where w{path_, p};
  Opened o = open_dataset(file(), path_, p, exists(p));
  if (!type_fits(o.type.get(), Want::F64) || o.shape.size() != 2) {
    type_mismatch(path_, p, "a rank-2 float64 dataset", o);
  }
  return read_eigen<RowMatrix>(o, o.shape[0], o.shape[1], w);
}

RowMatrix Store::read_matrix_rows(const std::string& obj, hsize_t row0, hsize_t count) const {
  RowMatrix m;
  read_rows_checked(obj, row0, count, [&](hsize_t cols) {
    m.resize(static_cast<Eigen::Index>(count), static_cast<Eigen::Index>(cols));
    return m.data();
  });
  return m;
}

void Store::read_matrix_rows(const std::string& obj, hsize_t row0, hsize_t count, hsize_t cols, double* out) const {
  read_rows_checked(obj, row0, count, [&](hsize_t have) {
    if (have != cols)
      fail(path_, normalize(obj), std::to_string(have) + " columns where " + std::to_string(cols) + " were expected");
    return out;
  });
}

void Store::read_rows_checked(const std::string& obj, hsize_t row0, hsize_t count,
                              const std::function<double*(hsize_t)>& dest) const {
  const std::string p = normalize(obj);
  const Where w{path_, p};
  Opened o = open_dataset(file(), path_, p, exists(p));
  if (!type_fits(o.type.get(), Want::F64) || o.shape.size() != 2) {
    type_mismatch(path_, p, "a rank-2 float64 dataset", o);
  }
  if (row0 > o.shape[0] || count > o.shape[0] - row0)
    fail(path_, p, "rows " + std::to_string(row0) + ".." + std::to_string(row0 + count) + " asked of " +
                       std::to_string(o.shape[0]));
  double* out = dest(o.shape[1]);
  if (count == 0 || o.shape[1] == 0) return;
  if (read_rows_deflated(o.dset.get(), H5T_NATIVE_DOUBLE, path_, p, o.shape, row0, count, out)) return;
  const hsize_t start[2] = {row0, 0}, size[2] = {count, o.shape[1]};
  check(H5Sselect_hyperslab(o.space.get(), H5S_SELECT_SET, start, nullptr, size, nullptr), w, "cannot select rows");
  const Handle mem = checked(H5Screate_simple(2, size, nullptr), H5Sclose, w, "cannot make a dataspace");
  check(H5Dread(o.dset.get(), H5T_NATIVE_DOUBLE, mem.get(), o.space.get(), H5P_DEFAULT, out), w,
        "cannot read dataset");
}

RowMatrix Store::read_rows(const std::string& obj, Eigen::Index cols) const {
  const std::string p = normalize(obj);
  const Where w{path_, p};
  Opened o = open_dataset(file(), path_, p, exists(p));
  if (!type_fits(o.type.get(), Want::F64) || o.shape.empty()) {
    type_mismatch(path_, p, "a float64 dataset of rank 1 or more", o);
  }
  const std::size_t per_row = element_count(std::vector<hsize_t>(o.shape.begin() + 1, o.shape.end()), w);
  if (cols >= 0 && per_row != static_cast<std::size_t>(cols)) {
    type_mismatch(path_, p, "a float64 dataset of " + std::to_string(cols) + " values per row", o);
  }
  return read_eigen<RowMatrix>(o, o.shape[0], per_row, w);
}

Eigen::VectorXd Store::read_vector(const std::string& obj, Eigen::Index size) const {
  const std::string p = normalize(obj);
  const Where w{path_, p};
  Opened o = open_dataset(file(), path_, p, exists(p));
  if (!type_fits(o.type.get(), Want::F64) || o.shape.size() != 1 ||
      (size >= 0 && o.shape[0] != static_cast<hsize_t>(size))) {
    type_mismatch(path_, p, size >= 0 ? "a [" + std::to_string(size) + "] float64 dataset" : "a rank-1 float64 dataset",
                  o);
  }
  return read_eigen<Eigen::VectorXd>(o, o.shape[0], 1, w);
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
  return read_string_data(o.dset.get(), false, o.type.get(), o.space.get(), element_count(o.shape, w), w);
}

// ---------------------------------------------------------------------------------------------
// Store: attributes

bool Store::has_attr(const std::string& obj, const std::string& name) const {
  const std::string p = normalize(obj);
  return exists(p) && H5Aexists_by_name(file(), p.c_str(), name.c_str(), link_access()) > 0;
}

std::vector<std::string> Store::list_attrs(const std::string& obj) const {
  const std::string p = normalize(obj);
  const Where w{path_, p};
  if (!exists(p)) fail(path_, p, "no such object");
  Handle o = checked(H5Oopen(file(), p.c_str(), link_access()), H5Oclose, w, "cannot open object");
  std::vector<std::string> names;
  const H5A_operator2_t collect = [](hid_t, const char* name, const H5A_info_t*, void* out) -> herr_t {
    try {
      static_cast<std::vector<std::string>*>(out)->emplace_back(name);
      return 0;
    } catch (...) {
      return -1;  // no exception may cross the C library
    }
  };
  check(H5Aiterate2(o.get(), H5_INDEX_NAME, H5_ITER_INC, nullptr, collect, &names), w, "cannot list attributes");
  std::sort(names.begin(), names.end());
  return names;
}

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

}  // namespace gaitflow
