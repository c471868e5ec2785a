// What a StoreWriter writes (see store.hpp): groups, removal, copies from another store, datasets
// (chunked and compressed when large) and attributes. Its lifetime and commit are in
// store_writer.cpp.
#include <algorithm>
#include <optional>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "engine/detail/store_internal.hpp"
#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "engine/store_spill.hpp"

namespace gaitflow {

using namespace detail;

// ---------------------------------------------------------------------------------------------
// StoreWriter: structure

void StoreWriter::create_group(const std::string& obj) {
  prepare(obj, true);
  note_write(obj);
  // Groups are created one level at a time (not with H5Pset_create_intermediate_group) so that
  // every one gets the untimed creation list.
  // Top down, so each level's parent is known to exist: one link lookup per level (exists() and
  // is_group() would walk every ancestor again, O(depth²) lookups per dataset written; a third of
  // an ingest's HDF5 time, docs/performance.md).
  std::string prefix;
  for (const std::string& part : components(obj)) {
    prefix += "/" + part;
    const Where w{path_, prefix};
    const hid_t f = file_of(prefix);  // the root above the unit, its part from the unit down
    if (H5Lexists(f, prefix.c_str(), link_access()) > 0 && H5Oexists_by_name(f, prefix.c_str(), link_access()) > 0) {
      const hid_t id = H5Oopen(f, prefix.c_str(), link_access());
      const H5I_type_t kind = id < 0 ? H5I_BADID : H5Iget_type(id);
      if (id >= 0) (void)H5Oclose(id);
      if (kind != H5I_GROUP) fail(path_, prefix, "exists and is not a group");
      continue;
    }
    Handle gcpl = untimed_creation(H5P_GROUP_CREATE, w);
    Handle lcpl = utf8_names(H5P_LINK_CREATE, w);
    Handle g =
        checked(H5Gcreate2(f, prefix.c_str(), lcpl.get(), gcpl.get(), group_access()), H5Gclose, w, "cannot create group");
    check(g.close(), w, "cannot close group");
  }
}

void StoreWriter::remove(const std::string& obj) {
  note_write(obj, false);
  const std::string p = normalize(obj);
  if (p == "/") fail(path_, p, "cannot remove the root group");
  if (!exists(p)) fail(path_, p, "cannot remove: no such object");
  // Unlinks the object; its file space is not reclaimed (HDF5 has no garbage collection of
  // freed space across closes; h5repack would compact). Fine for our sizes. A whole part (a
  // unit, or a family of them) is only unlinked from the root: its file goes after the commit.
  if (parts_) {
    const std::string unit = part_unit(p);
    if (unit.empty() || unit == p) {
      for (auto it = fresh_.begin(); it != fresh_.end();) {
        const std::string u = (it++)->first;
        if (u == p || u.rfind(p + "/", 0) == 0) drop_part(u);
      }
    } else {
      prepare(p);
    }
  }
  check(H5Ldelete(file(), p.c_str(), link_access()), Where{path_, p}, "cannot remove");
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
    const Handle d =
        checked(H5Dopen2(src.file(), p.c_str(), dataset_access()), H5Dclose, Where{src.path(), p}, "cannot open dataset");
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
    const Handle o = checked(H5Oopen(src.file(), p.c_str(), link_access()), H5Oclose, Where{src.path(), p},
                             "cannot open object");
    const Handle a =
        checked(H5Aopen(o.get(), name.c_str(), H5P_DEFAULT), H5Aclose, Where{src.path(), p}, "cannot open attribute");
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

/// The payload of `count` numbers of type T (double, int32 or int64) at `data`: the native memory
/// type and the explicit little-endian file type of T. Scalars are not compressible.
template <class T>
Payload numeric_payload(const T* data, std::size_t count, bool compressible = true) {
  if constexpr (std::is_same_v<T, double>) {
    return {data, count, sizeof(T), H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, compressible};
  } else if constexpr (std::is_same_v<T, std::int32_t>) {
    return {data, count, sizeof(T), H5T_NATIVE_INT32, H5T_STD_I32LE, compressible};
  } else {
    static_assert(std::is_same_v<T, std::int64_t>, "stored numbers are float64, int32 or int64");
    return {data, count, sizeof(T), H5T_NATIVE_INT64, H5T_STD_I64LE, compressible};
  }
}

/// Creates dataset `obj` with `shape` and writes `payload` into it. Large numeric datasets are
/// chunked, with shuffle + deflate(4) where that pays (deflate_pays; every one with
/// GAITFLOW_STORE_COMPRESSION=always; a chunked spill decided it at its first chunk), their
/// chunks gathered and filtered in parallel on the calling task arena's threads; the rest is
/// contiguous.
/// `spill`: the data come from its chunks (payload.data then unused when chunked).
void write_dataset(StoreWriter& w, hid_t f, const std::string& file, const std::string& obj, const Payload& payload,
                   const std::vector<hsize_t>& shape, const MatrixSpill* spill = nullptr) {
  const std::string p = normalize(obj);
  const Where where{file, p};
  if (p == "/") fail(file, p, "cannot write a dataset at the root");
  const std::size_t n = element_count(shape, where);
  if (n != payload.count) {
    fail(file, p,
         "shape " + describe_shape(shape) + " holds " + std::to_string(n) + " elements but the data has " +
             std::to_string(payload.count));
  }
  if (exists_in(f, p)) fail(file, p, "already exists (remove it first)");
  const std::size_t slash = p.find_last_of('/');
  if (slash > 0) w.create_group(p.substr(0, slash));

  Handle space = make_space(shape, where);
  Handle dcpl = untimed_creation(H5P_DATASET_CREATE, where);
  const bool chunked = payload.compressible && !shape.empty() && n * payload.elem_size > kStoreChunkThreshold;
  std::vector<hsize_t> chunk;
  std::optional<FilteredChunk> first;  // auto: chunk 0 filtered to decide, then written as is
  bool deflate = false;
  if (chunked) {
    chunk = chunk_shape(shape, payload.elem_size);
    if (spill && (!spill->chunked() || spill->chunk() != chunk)) fail(file, p, "the spill's chunking is not the store's");
    if (spill) {
      deflate = spill->deflates();
    } else if (compress_always()) {
      deflate = true;
    } else {
      first = filter_chunk(payload.data, payload.elem_size, shape, chunk, 0, kDeflateLevel);
      deflate = deflate_pays(*first, shape, chunk, payload.elem_size);
      if (!deflate) first.reset();
    }
    check(H5Pset_chunk(dcpl.get(), static_cast<int>(chunk.size()), chunk.data()), where, "cannot set chunking");
    if (deflate) {
      check(H5Pset_shuffle(dcpl.get()), where, "cannot set shuffle filter");
      check(H5Pset_deflate(dcpl.get(), kDeflateLevel), where, "cannot set deflate filter");
    }
  }
  Handle lcpl = utf8_names(H5P_LINK_CREATE, where);
  Handle dset = checked(H5Dcreate2(f, p.c_str(), payload.file_type, space.get(), lcpl.get(), dcpl.get(), dataset_access()),
                        H5Dclose, where, "cannot create dataset");
  const auto drop = [&] {  // leave no half-written dataset behind
    (void)dset.close();
    (void)H5Ldelete(f, p.c_str(), link_access());
  };
  try {  // a failed write (a full disk) leaves no dataset behind; fail_h5 says why in words
    if (chunked) {  // the filters in parallel (store_chunks.cpp), the same file as H5Dwrite's
      if (spill) spill->write_chunks(dset.get(), file, p);
      else
        write_chunks(dset.get(), file, p, payload.data, payload.elem_size, shape, chunk, deflate ? kDeflateLevel : -1,
                     first ? &*first : nullptr);
    } else if (n > 0) {  // HDF5 refuses a null buffer even for zero elements
      if (H5Dwrite(dset.get(), payload.mem_type, H5S_ALL, H5S_ALL, small_transfer(), payload.data) < 0)
        fail_h5(file, p, "cannot write dataset");
    }
  } catch (...) {
    drop();
    throw;
  }
  check(dset.close(), where, "cannot close dataset");
}
}  // namespace

void StoreWriter::write(const std::string& obj, const RowMatrix& m) {
  note_write(obj);
  // RowMatrix is row-major, so m.data() is already in HDF5's (C) order.
  write_dataset(*this, file_of(obj), path_, obj, numeric_payload(m.data(), static_cast<std::size_t>(m.size())),
                {static_cast<hsize_t>(m.rows()), static_cast<hsize_t>(m.cols())});
}

void StoreWriter::write(const std::string& obj, const MatrixSpill& spill) {
  note_write(obj);
  const std::vector<hsize_t>& shape = spill.shape();
  if (!spill.chunked() && !spill.complete()) fail(path_, normalize(obj), "the spilled matrix is incomplete");
  const double* data = spill.chunked() ? nullptr : spill.small_data().data();
  write_dataset(*this, file_of(obj), path_, obj, numeric_payload(data, spill.rows() * spill.cols()), shape, &spill);
}

void StoreWriter::write(const std::string& obj, const RowMatrix& m, std::vector<hsize_t> shape) {
  note_write(obj);
  write_dataset(*this, file_of(obj), path_, obj, numeric_payload(m.data(), static_cast<std::size_t>(m.size())), shape);
}

void StoreWriter::write(const std::string& obj, const Eigen::VectorXd& v) {
  note_write(obj);
  write_dataset(*this, file_of(obj), path_, obj, numeric_payload(v.data(), static_cast<std::size_t>(v.size())),
                {static_cast<hsize_t>(v.size())});
}

void StoreWriter::write(const std::string& obj, const std::vector<double>& data, std::vector<hsize_t> shape) {
  note_write(obj);
  write_dataset(*this, file_of(obj), path_, obj, numeric_payload(data.data(), data.size()), shape);
}

void StoreWriter::write(const std::string& obj, const std::vector<std::int32_t>& data, std::vector<hsize_t> shape) {
  note_write(obj);
  write_dataset(*this, file_of(obj), path_, obj, numeric_payload(data.data(), data.size()), shape);
}

void StoreWriter::write(const std::string& obj, const std::vector<std::int64_t>& data, std::vector<hsize_t> shape) {
  note_write(obj);
  write_dataset(*this, file_of(obj), path_, obj, numeric_payload(data.data(), data.size()), shape);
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
  write_dataset(*this, file_of(p), path_, p,
                Payload{ptrs.data(), ptrs.size(), sizeof(const char*), type.get(), type.get(), false},
                {static_cast<hsize_t>(strings.size())});
}

void StoreWriter::write_scalar(const std::string& obj, std::int64_t value) {
  note_write(obj);
  write_dataset(*this, file_of(obj), path_, obj, numeric_payload(&value, 1, false), {});
}

void StoreWriter::write_scalar(const std::string& obj, double value) {
  note_write(obj);
  write_dataset(*this, file_of(obj), path_, obj, numeric_payload(&value, 1, false), {});
}

// ---------------------------------------------------------------------------------------------
// StoreWriter: attributes

namespace {
/// Writes (replacing) scalar attribute `name` on `p`.
void write_attr(hid_t f, const std::string& file, const std::string& p, const std::string& name,
                hid_t file_type, hid_t mem_type, const void* value) {
  const std::string where = p + ": attribute '" + name + "'";
  const Where at{file, where};
  if (name.empty()) fail(file, p, "empty attribute name");
  if (!exists_in(f, p)) fail(file, p, "no such object");
  Handle o = checked(H5Oopen(f, p.c_str(), link_access()), H5Oclose, at, "cannot open object");
  const htri_t present = H5Aexists(o.get(), name.c_str());
  if (present < 0) fail_h5(file, where, "cannot inspect attribute");
  if (present > 0) check(H5Adelete(o.get(), name.c_str()), at, "cannot replace attribute");
  Handle space = checked(H5Screate(H5S_SCALAR), H5Sclose, at, "cannot create dataspace");
  Handle acpl = utf8_names(H5P_ATTRIBUTE_CREATE, at);
  Handle a = checked(H5Acreate2(o.get(), name.c_str(), file_type, space.get(), acpl.get(), H5P_DEFAULT), H5Aclose, at,
                     "cannot create attribute");
  check(H5Awrite(a.get(), mem_type, value), at, "cannot write attribute");
  check(a.close(), at, "cannot close attribute");
}
}  // namespace

void StoreWriter::set_attr(const std::string& obj, const std::string& name, const std::string& value) {
  const std::string p = normalize(obj);
  prepare(p);
  const Where at{path_, p};
  if (value.find('\0') != std::string::npos) {
    fail(path_, p + ": attribute '" + name + "'", "value contains a NUL character");
  }
  Handle type = vlen_utf8(at);
  const char* c = value.c_str();
  write_attr(file_of(p), path_, p, name, type.get(), type.get(), &c);
}

void StoreWriter::set_attr(const std::string& obj, const std::string& name, std::int64_t value) {
  prepare(normalize(obj));
  write_attr(file_of(obj), path_, normalize(obj), name, H5T_STD_I64LE, H5T_NATIVE_INT64, &value);
}

void StoreWriter::set_attr(const std::string& obj, const std::string& name, double value) {
  prepare(normalize(obj));
  write_attr(file_of(obj), path_, normalize(obj), name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &value);
}

}  // namespace gaitflow
