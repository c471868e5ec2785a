// Tests of the HDF5 store (engine/store.hpp). Everything written through the API is also read
// back through the plain HDF5 C API, so a row/column-order or shape bug cannot hide by being
// read back through the same wrong layout.
#include <fcntl.h>
#include <hdf5.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <iterator>
#include <limits>
#include <sstream>
#include <random>
#include <thread>

#include "engine/errors.hpp"
#include "engine/graph.hpp"
#include "engine/memory.hpp"
#include "engine/store.hpp"
#include "tests_common.hpp"

using Catch::Matchers::Contains;
using gaitflow::RowMatrix;
using gaitflow::Store;
using gaitflow::StoreError;
using gaitflow::StoreWriter;
using gaitflow::test::ScopedEnv;
using gaitflow::test::TempDir;
namespace fs = std::filesystem;

namespace {

const std::string kProducer = "gaitflow test (0000)";

// --- independent reader: the plain C API -------------------------------------------------

/// Closes a raw id at scope exit (the test's own, deliberately not gaitflow::Handle).
struct Raw {
  hid_t id;
  herr_t (*closer)(hid_t);
  ~Raw() {
    if (id >= 0) closer(id);
  }
};

/// Dims and flat row-major contents of a dataset, read with the C API into `mem_type`.
template <class T>
struct RawData {
  std::vector<hsize_t> dims;
  std::vector<T> flat;
  bool scalar = false;
};

template <class T>
RawData<T> raw_read(const std::string& file, const std::string& dset, hid_t mem_type) {
  Raw f{H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
  REQUIRE(f.id >= 0);
  Raw d{H5Dopen2(f.id, dset.c_str(), H5P_DEFAULT), H5Dclose};
  REQUIRE(d.id >= 0);
  Raw s{H5Dget_space(d.id), H5Sclose};
  REQUIRE(s.id >= 0);
  RawData<T> out;
  out.scalar = H5Sget_simple_extent_type(s.id) == H5S_SCALAR;
  const int rank = H5Sget_simple_extent_ndims(s.id);
  REQUIRE(rank >= 0);
  out.dims.resize(static_cast<std::size_t>(rank));
  if (rank > 0) REQUIRE(H5Sget_simple_extent_dims(s.id, out.dims.data(), nullptr) == rank);
  const auto n = static_cast<std::size_t>(H5Sget_simple_extent_npoints(s.id));
  out.flat.assign(n, T{});
  if (n > 0) REQUIRE(H5Dread(d.id, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.flat.data()) >= 0);
  return out;
}

/// True when the stored (file) type of `dset` equals `type`, e.g. H5T_IEEE_F64LE.
bool raw_type_is(const std::string& file, const std::string& dset, hid_t type) {
  Raw f{H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
  Raw d{H5Dopen2(f.id, dset.c_str(), H5P_DEFAULT), H5Dclose};
  Raw t{H5Dget_type(d.id), H5Tclose};
  return H5Tequal(t.id, type) > 0;
}

/// Reads a variable-length UTF-8 string dataset [N] with the C API; checks its type on the way.
std::vector<std::string> raw_read_vlen_strings(const std::string& file, const std::string& dset,
                                               std::vector<hsize_t>& dims) {
  Raw f{H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
  Raw d{H5Dopen2(f.id, dset.c_str(), H5P_DEFAULT), H5Dclose};
  REQUIRE(d.id >= 0);
  Raw t{H5Dget_type(d.id), H5Tclose};
  REQUIRE(H5Tget_class(t.id) == H5T_STRING);
  REQUIRE(H5Tis_variable_str(t.id) > 0);
  REQUIRE(H5Tget_cset(t.id) == H5T_CSET_UTF8);
  Raw s{H5Dget_space(d.id), H5Sclose};
  const int rank = H5Sget_simple_extent_ndims(s.id);
  dims.assign(static_cast<std::size_t>(rank), 0);
  if (rank > 0) H5Sget_simple_extent_dims(s.id, dims.data(), nullptr);
  const auto n = static_cast<std::size_t>(H5Sget_simple_extent_npoints(s.id));
  std::vector<std::string> out;
  if (n == 0) return out;
  std::vector<char*> ptrs(n, nullptr);
  REQUIRE(H5Dread(d.id, t.id, H5S_ALL, H5S_ALL, H5P_DEFAULT, ptrs.data()) >= 0);
  for (char* p : ptrs) out.emplace_back(p ? p : "<null>");
  H5Dvlen_reclaim(t.id, s.id, H5P_DEFAULT, ptrs.data());
  return out;
}

/// Reads a scalar attribute of `obj` with the C API into `mem_type`; checks the file type.
template <class T>
T raw_attr(const std::string& file, const std::string& obj, const std::string& name, hid_t mem_type, hid_t file_type) {
  Raw f{H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
  // Through the object, as h5py does: HDF5 1.10's H5Aopen_by_name through an external link reads
  // variable-length strings from the wrong file (docs/store.md, "Files on disk").
  Raw o{H5Oopen(f.id, obj.c_str(), H5P_DEFAULT), H5Oclose};
  Raw a{H5Aopen(o.id, name.c_str(), H5P_DEFAULT), H5Aclose};
  REQUIRE(a.id >= 0);
  Raw t{H5Aget_type(a.id), H5Tclose};
  CHECK(H5Tequal(t.id, file_type) > 0);
  T value{};
  REQUIRE(H5Aread(a.id, mem_type, &value) >= 0);
  return value;
}

std::string raw_attr_string(const std::string& file, const std::string& obj, const std::string& name) {
  Raw f{H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
  // Through the object, as h5py does: HDF5 1.10's H5Aopen_by_name through an external link reads
  // variable-length strings from the wrong file (docs/store.md, "Files on disk").
  Raw o{H5Oopen(f.id, obj.c_str(), H5P_DEFAULT), H5Oclose};
  Raw a{H5Aopen(o.id, name.c_str(), H5P_DEFAULT), H5Aclose};
  REQUIRE(a.id >= 0);
  Raw t{H5Aget_type(a.id), H5Tclose};
  REQUIRE(H5Tget_class(t.id) == H5T_STRING);
  REQUIRE(H5Tis_variable_str(t.id) > 0);
  CHECK(H5Tget_cset(t.id) == H5T_CSET_UTF8);
  char* p = nullptr;
  REQUIRE(H5Aread(a.id, t.id, &p) >= 0);
  std::string s = p ? p : "<null>";
  H5free_memory(p);
  return s;
}

// --- helpers -----------------------------------------------------------------------------

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  REQUIRE(in.good());
  return std::string(std::istreambuf_iterator<char>(in), {});
}

/// Names in `dir` that look like our temp files.
std::vector<std::string> temp_files(const fs::path& dir) {
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (name.find(".tmp.") != std::string::npos) out.push_back(name);
  }
  return out;
}

/// Runs `f`, which must throw StoreError (exit code 4); returns its message.
template <class F>
std::string store_error(F&& f) {
  try {
    f();
  } catch (const StoreError& e) {
    CHECK(e.exit_code() == 4);
    return e.what();
  } catch (const std::exception& e) {
    FAIL("expected StoreError, got: " << e.what());
  }
  FAIL("expected StoreError, nothing was thrown");
  return "";
}

/// A 3x5 matrix with distinct values: m(i, j) = 10 i + j + 0.25.
RowMatrix sample_matrix() {
  RowMatrix m(3, 5);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 5; ++j) m(i, j) = 10.0 * i + j + 0.25;
  return m;
}

/// A large, compressible matrix (200 x 1000 doubles = 1.6 MB).
RowMatrix large_matrix() {
  RowMatrix m(200, 1000);
  for (int i = 0; i < 200; ++i)
    for (int j = 0; j < 1000; ++j) m(i, j) = i * 1000.0 + (j % 37);
  return m;
}

/// Writes one of everything to a new store at `path`.
void write_sample(const std::string& path) {
  StoreWriter w(path, kProducer);
  w.write("/cycles/matrix", sample_matrix());
  w.write("/cycles/large", large_matrix());
  w.write("/cycles/start", std::vector<std::int64_t>{0, 120, 241});
  w.write("/cycles/labels", std::vector<std::string>{"Gonzàlez", "", "walk"});
  w.write("/empty", std::vector<std::int64_t>{}, {0});
  w.write_scalar("/cycles/fps", 120.0);
  w.set_attr("/cycles", "frame", "heading");
  w.set_attr("/cycles", "count", std::int64_t{3});
  w.commit();
}

/// The set-up of most writer tests: the sample store (write_sample) as store.h5 in a temp dir.
struct SampleStore {
  TempDir tmp;
  const std::string path = tmp / "store.h5";
  SampleStore() { write_sample(path); }
};

}  // namespace

// ==========================================================================================
// Round trips

TEST_CASE("prefault leaves memory as it was, whatever the range", "[memory]") {
  std::vector<double> v(200000);
  for (std::size_t i = 0; i < v.size(); ++i) v[i] = static_cast<double>(i) * 0.5;
  gaitflow::prefault(v.data() + 3, (v.size() - 7) * sizeof(double));  // unaligned ends: only whole pages inside
  gaitflow::prefault(v.data(), 100);                                   // below the minimum: nothing
  gaitflow::prefault(nullptr, 1 << 20);                                // nothing
  bool same = true;
  for (std::size_t i = 0; i < v.size(); ++i) same = same && v[i] == static_cast<double>(i) * 0.5;
  CHECK(same);
  std::vector<double> fresh;
  fresh.reserve(300000);
  gaitflow::prefault(fresh.data(), fresh.capacity() * sizeof(double));  // fresh pages, then written
  fresh.assign(300000, 2.0);
  CHECK(std::all_of(fresh.begin(), fresh.end(), [](double x) { return x == 2.0; }));
  gaitflow::warm_heap(std::size_t{1} << 20);  // then allocations as usual
  gaitflow::warm_heap(0);
  std::vector<double> after(100000, 3.0);
  CHECK(after.back() == 3.0);
}

TEST_CASE("ThreadScratch: one holder at a time, kept for the thread's next holder", "[memory]") {
  const double* first = nullptr;
  {
    gaitflow::ThreadScratch a(1000);
    first = a.data();
    for (int i = 0; i < 1000; ++i) a.data()[i] = i;
    gaitflow::ThreadScratch nested(1000);  // held: a nested holder gets its own
    CHECK(nested.data() != a.data());
    nested.data()[999] = -1;
    CHECK(a.data()[999] == 999);
  }
  {
    gaitflow::ThreadScratch again(500);  // smaller: the same memory
    CHECK(again.data() == first);
  }
  {
    gaitflow::ThreadScratch big(1 << 20);  // larger: grown, every element writable
    for (int i = 0; i < (1 << 20); ++i) big.data()[i] = 1.0;
    CHECK(big.data()[(1 << 20) - 1] == 1.0);
  }
  bool other_nested = true;
  gaitflow::ThreadScratch mine(10);
  std::thread([&] {  // another thread: its own scratch, not a nested holder of this thread's
    gaitflow::ThreadScratch t(10);
    gaitflow::ThreadScratch n(10);
    other_nested = t.data() == mine.data() || n.data() == mine.data();
  }).join();
  CHECK(!other_nested);
}

TEST_CASE("a non-square RowMatrix keeps its shape and row-major order", "[store][roundtrip]") {
  TempDir tmp;
  const std::string path = tmp / "store.h5";
  const RowMatrix m = sample_matrix();
  // A column-major Eigen matrix must land with the same element positions.
  Eigen::MatrixXd colmajor(2, 3);
  colmajor << 1, 2, 3, 4, 5, 6;
  {
    StoreWriter w(path, kProducer);
    w.write("/a/b/m", m);
    w.write("/colmajor", colmajor);
    w.commit();
  }

  const Store s = Store::open_read(path);
  const RowMatrix back = s.read_matrix("/a/b/m");
  REQUIRE(back.rows() == 3);
  REQUIRE(back.cols() == 5);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 5; ++j) CHECK(back(i, j) == 10.0 * i + j + 0.25);
  CHECK(s.shape("a/b/m") == std::vector<hsize_t>{3, 5});

  // Independent path: dims [3, 5]; element [i][j] at flat index i*5 + j; stored float64 LE.
  const auto raw = raw_read<double>(path, "/a/b/m", H5T_NATIVE_DOUBLE);
  REQUIRE(raw.dims == std::vector<hsize_t>{3, 5});
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 5; ++j) CHECK(raw.flat[static_cast<std::size_t>(i * 5 + j)] == 10.0 * i + j + 0.25);
  CHECK(raw_type_is(path, "/a/b/m", H5T_IEEE_F64LE));

  const auto rawc = raw_read<double>(path, "/colmajor", H5T_NATIVE_DOUBLE);
  REQUIRE(rawc.dims == std::vector<hsize_t>{2, 3});
  CHECK(rawc.flat == std::vector<double>{1, 2, 3, 4, 5, 6});
}

TEST_CASE("read_matrix_rows reads a range of rows, chunked or not, as read_matrix does", "[store][roundtrip]") {
  TempDir tmp;
  const std::string path = tmp / "store.h5";
  RowMatrix big(5000, 36);  // chunked and compressed (> 64 KiB)
  for (Eigen::Index i = 0; i < big.size(); ++i) big.data()[i] = std::sin(0.001 * static_cast<double>(i)) * 1e3;
  {
    StoreWriter w(path, kProducer);
    w.write("/big", big);
    w.write("/small", sample_matrix());
    w.commit();
  }
  const Store s = Store::open_read(path);
  for (const auto& [r0, n] : std::vector<std::pair<hsize_t, hsize_t>>{{0, 5000}, {0, 1}, {1234, 2000}, {4999, 1}, {5000, 0}}) {
    CAPTURE(r0, n);
    const RowMatrix part = s.read_matrix_rows("/big", r0, n);
    REQUIRE(part.rows() == static_cast<Eigen::Index>(n));
    REQUIRE(part.cols() == 36);
    CHECK(part == big.middleRows(static_cast<Eigen::Index>(r0), static_cast<Eigen::Index>(n)));
  }
  CHECK(s.read_matrix_rows("/small", 1, 2) == sample_matrix().middleRows(1, 2));
  // Into the caller's buffer: the same rows, nothing written past them.
  std::vector<double> buf(2001 * 36, -7.0);
  s.read_matrix_rows("/big", 1234, 2000, 36, buf.data());
  CHECK(Eigen::Map<const RowMatrix>(buf.data(), 2000, 36) == big.middleRows(1234, 2000));
  CHECK(buf[2000 * 36] == -7.0);
  CHECK_THROWS_AS(s.read_matrix_rows("/big", 4000, 1001, 36, buf.data()), gaitflow::StoreError);
  // A buffer sized for other rows is refused before anything is written into it.
  std::vector<double> narrow(10 * 35, -7.0);
  CHECK_THROWS_WITH(s.read_matrix_rows("/big", 0, 10, 35, narrow.data()),
                    Contains("/big") && Contains("36 columns where 35"));
  CHECK(std::all_of(narrow.begin(), narrow.end(), [](double v) { return v == -7.0; }));
  CHECK_THROWS_AS(s.read_matrix_rows("/big", 4000, 1001), gaitflow::StoreError);
  CHECK_THROWS_AS(s.read_matrix_rows("/big", 5001, 0), gaitflow::StoreError);
  CHECK_THROWS_AS(s.read_matrix_rows("/nothing", 0, 1), gaitflow::StoreError);
}

TEST_CASE("chunked rows are decoded in parallel into the bytes H5Dread gives, for any thread count, and a damaged "
          "chunk is an error naming the store, the dataset and the chunk",
          "[store][roundtrip][determinism][errors]") {
  TempDir tmp;
  const std::string path = tmp / "store.h5";
  RowMatrix big(12000, 36);  // 12000 x 36 doubles in a part: several whole-row chunks, shuffle + deflate
  std::mt19937_64 rng(11);
  std::normal_distribution<double> normal;
  for (Eigen::Index i = 0; i < big.size(); ++i) big.data()[i] = i % 3 ? normal(rng) : std::round(normal(rng) * 8);
  {
    // Normal deviates deflate too little for `auto` (a store written before that rule, or with
    // GAITFLOW_STORE_COMPRESSION=always, has its postures filtered like this).
    const ScopedEnv always("GAITFLOW_STORE_COMPRESSION", "always");
    StoreWriter w(path, kProducer);
    w.write("/cycles/big", big);
    w.commit();
  }
  std::vector<fs::path> parts;
  for (const auto& e : fs::directory_iterator(tmp.path / "store.h5.parts")) parts.push_back(e.path());
  REQUIRE(parts.size() == 1);
  // HDF5's own read of the part (its filter pipeline), the reference.
  std::vector<double> ref(static_cast<std::size_t>(big.size()));
  hsize_t chunks = 0, size1 = 0;
  haddr_t addr1 = 0;
  {
    Raw f{H5Fopen(parts[0].c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
    Raw d{H5Dopen2(f.id, "/cycles/big", H5P_DEFAULT), H5Dclose};
    REQUIRE(d.id >= 0);
    REQUIRE(H5Dread(d.id, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, ref.data()) >= 0);
    Raw sp{H5Dget_space(d.id), H5Sclose};
    REQUIRE(H5Dget_num_chunks(d.id, sp.id, &chunks) >= 0);
    hsize_t offset[2] = {0, 0};
    unsigned mask = 0;
    REQUIRE(H5Dget_chunk_info(d.id, sp.id, 1, offset, &mask, &addr1, &size1) >= 0);
  }
  REQUIRE(chunks >= 3);
  REQUIRE(std::memcmp(ref.data(), big.data(), ref.size() * sizeof(double)) == 0);
  {
    const Store s = Store::open_read(path);
    for (int threads : {1, 2, 4})
      gaitflow::run_in_arena(threads, [&] {
        CAPTURE(threads);
        const RowMatrix all = s.read_matrix("/cycles/big");
        CHECK(std::memcmp(all.data(), ref.data(), ref.size() * sizeof(double)) == 0);
        // Ranges inside one chunk, across chunk edges, up to the last (edge) chunk.
        for (const auto& [r0, n] : std::vector<std::pair<hsize_t, hsize_t>>{{0, 12000}, {1, 1}, {100, 5000}, {9000, 3000}, {11999, 1}}) {
          CAPTURE(r0, n);
          const RowMatrix part = s.read_matrix_rows("/cycles/big", r0, n);
          REQUIRE(part.rows() == static_cast<Eigen::Index>(n));
          CHECK(std::memcmp(part.data(), ref.data() + r0 * 36, n * 36 * sizeof(double)) == 0);
        }
      });
  }
  // Damage chunk 1's deflate stream: the read names the store, the dataset and the chunk.
  {
    std::fstream f(parts[0], std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(addr1 + size1 / 2));
    const std::string junk(64, '\x5a');
    f.write(junk.data(), static_cast<std::streamsize>(junk.size()));
  }
  const Store s = Store::open_read(path);
  CHECK_THROWS_WITH(s.read_matrix("/cycles/big"), Contains("store.h5") && Contains("/cycles/big (chunk 1)"));  // outside an arena
  for (int threads : {1, 2})
    gaitflow::run_in_arena(threads, [&] {
      CHECK_THROWS_WITH(s.read_matrix_rows("/cycles/big", 0, 12000), Contains("store.h5") && Contains("/cycles/big (chunk 1)"));
      CHECK_NOTHROW(s.read_matrix_rows("/cycles/big", 0, 10));  // chunk 0 alone is intact
    });
}

TEST_CASE("a rank-3 float64 array keeps its shape [2,3,4]", "[store][roundtrip]") {
  TempDir tmp;
  const std::string path = tmp / "store.h5";
  auto value = [](int i, int j, int k) { return 100.0 * i + 10.0 * j + k + 0.5; };
  std::vector<double> data(24);
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 4; ++k) data[static_cast<std::size_t>((i * 3 + j) * 4 + k)] = value(i, j, k);
  {
    StoreWriter w(path, kProducer);
    w.write("/basis", data, {2, 3, 4});
    w.commit();
  }
  const Store s = Store::open_read(path);
  const gaitflow::ArrayD a = s.read_f64("/basis");
  CHECK(a.shape == std::vector<hsize_t>{2, 3, 4});
  CHECK(a.data == data);

  const auto raw = raw_read<double>(path, "/basis", H5T_NATIVE_DOUBLE);
  REQUIRE(raw.dims == std::vector<hsize_t>{2, 3, 4});
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 4; ++k) CHECK(raw.flat[static_cast<std::size_t>(i * 12 + j * 4 + k)] == value(i, j, k));
}

TEST_CASE("int32 and int64 arrays round-trip with their full range", "[store][roundtrip]") {
  TempDir tmp;
  const std::string path = tmp / "store.h5";
  const std::vector<std::int32_t> i32 = {std::numeric_limits<std::int32_t>::min(), -7, 0, 1, 65536,
                                         std::numeric_limits<std::int32_t>::max()};
  const std::vector<std::int64_t> i64 = {std::numeric_limits<std::int64_t>::min(), -1, (std::int64_t{1} << 40) + 3,
                                         std::numeric_limits<std::int64_t>::max()};
  {
    StoreWriter w(path, kProducer);
    w.write("/i32", i32, {2, 3});
    w.write("/i64", i64);
    w.commit();
  }
  const Store s = Store::open_read(path);
  const gaitflow::ArrayI32 a = s.read_i32("/i32");
  CHECK(a.shape == std::vector<hsize_t>{2, 3});
  CHECK(a.data == i32);
  const gaitflow::ArrayI64 b = s.read_i64("/i64");
  CHECK(b.shape == std::vector<hsize_t>{4});
  CHECK(b.data == i64);
  CHECK(s.read_i64("/i32").data == std::vector<std::int64_t>(i32.begin(), i32.end()));  // widening

  const auto raw32 = raw_read<std::int32_t>(path, "/i32", H5T_NATIVE_INT32);
  CHECK(raw32.dims == std::vector<hsize_t>{2, 3});
  CHECK(raw32.flat == i32);
  CHECK(raw_type_is(path, "/i32", H5T_STD_I32LE));
  const auto raw64 = raw_read<std::int64_t>(path, "/i64", H5T_NATIVE_INT64);
  CHECK(raw64.dims == std::vector<hsize_t>{4});
  CHECK(raw64.flat == i64);
  CHECK(raw_type_is(path, "/i64", H5T_STD_I64LE));
}

TEST_CASE("strings are variable-length UTF-8, including non-ASCII and empty", "[store][roundtrip]") {
  TempDir tmp;
  const std::string path = tmp / "store.h5";
  const std::vector<std::string> names = {"Gonzàlez", "", "07_01", "歩行", "too short"};
  {
    StoreWriter w(path, kProducer);
    w.write("/names", names);
    w.commit();
  }
  const Store s = Store::open_read(path);
  CHECK(s.read_strings("/names") == names);
  CHECK(s.shape("/names") == std::vector<hsize_t>{5});
  std::vector<hsize_t> dims;
  CHECK(raw_read_vlen_strings(path, "/names", dims) == names);
  CHECK(dims == std::vector<hsize_t>{5});
}

TEST_CASE("scalars are rank-0 datasets", "[store][roundtrip]") {
  TempDir tmp;
  const std::string path = tmp / "store.h5";
  const std::int64_t big = (std::int64_t{1} << 53) + 7;
  {
    StoreWriter w(path, kProducer);
    w.write_scalar("/n", big);
    w.write_scalar("/x", -2.5e-7);
    w.write_scalar("/k", 42);  // int goes to int64
    w.commit();
  }
  const Store s = Store::open_read(path);
  CHECK(s.read_scalar_i64("/n") == big);
  CHECK(s.read_scalar_double("/x") == -2.5e-7);
  CHECK(s.read_scalar_i64("/k") == 42);
  CHECK(s.shape("/n").empty());

  const auto rn = raw_read<std::int64_t>(path, "/n", H5T_NATIVE_INT64);
  CHECK(rn.scalar);
  CHECK(rn.dims.empty());
  CHECK(rn.flat == std::vector<std::int64_t>{big});
  const auto rx = raw_read<double>(path, "/x", H5T_NATIVE_DOUBLE);
  CHECK(rx.scalar);
  CHECK(rx.flat == std::vector<double>{-2.5e-7});
  CHECK(raw_type_is(path, "/k", H5T_STD_I64LE));
}

TEST_CASE("attributes on the root, a group and a dataset", "[store][roundtrip][attr]") {
  TempDir tmp;
  const std::string path = tmp / "store.h5";
  {
    StoreWriter w(path, kProducer);
    w.create_group("/model/pca");
    w.write("/model/pca/mean", std::vector<double>{1.0, 2.0});
    w.set_attr("/", "note", "Gonzàlez");
    w.set_attr("/model/pca", "components", std::int64_t{-12});
    w.set_attr("/model/pca", "variance_kept", 0.95);
    w.set_attr("/model/pca/mean", "units", "m");
    w.set_attr("/model/pca/mean", "units", "metres");  // replaced, not duplicated
    w.set_attr("/model/pca", "frames", std::size_t{240});
    w.commit();
  }
  const Store s = Store::open_read(path);
  CHECK(s.read_attr_string("/", "note") == "Gonzàlez");
  CHECK(s.read_attr_i64("/model/pca", "components") == -12);
  CHECK(s.read_attr_double("/model/pca", "variance_kept") == 0.95);
  CHECK(s.read_attr_string("/model/pca/mean", "units") == "metres");
  CHECK(s.read_attr_i64("/model/pca", "frames") == 240);
  CHECK(s.has_attr("/model/pca", "components"));
  CHECK_FALSE(s.has_attr("/model/pca", "nope"));
  CHECK_FALSE(s.has_attr("/missing", "components"));
  CHECK(s.list_attrs("/model/pca") == std::vector<std::string>{"components", "frames", "variance_kept"});
  CHECK(s.list_attrs("/") == std::vector<std::string>{"note", "producer", "schema", "schema_version"});

  // Independent path, with the stored types.
  CHECK(raw_attr_string(path, "/", "note") == "Gonzàlez");
  CHECK(raw_attr_string(path, "/model/pca/mean", "units") == "metres");
  CHECK(raw_attr<std::int64_t>(path, "/model/pca", "components", H5T_NATIVE_INT64, H5T_STD_I64LE) == -12);
  CHECK(raw_attr<double>(path, "/model/pca", "variance_kept", H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE) == 0.95);
  // The schema attributes of a new store.
  CHECK(raw_attr_string(path, "/", "schema") == "gaitflow");
  CHECK(raw_attr<std::int64_t>(path, "/", "schema_version", H5T_NATIVE_INT64, H5T_STD_I64LE) == 2);
  CHECK(raw_attr_string(path, "/", "producer") == kProducer);
}

TEST_CASE("groups: intermediate creation, exists, sorted list", "[store][structure]") {
  TempDir tmp;
  const std::string path = tmp / "store.h5";
  {
    StoreWriter w(path, kProducer);
    w.create_group("/trials/07_02");
    w.create_group("trials/07_01/");  // relative, trailing slash
    w.create_group("/trials/07_01");  // existing: fine
    w.write("/trials/10_04/joints", RowMatrix::Zero(2, 45));
    w.write("/trials/b", std::vector<double>{1});
    w.write("/trials/a", std::vector<double>{1});
    w.commit();
  }
  const Store s = Store::open_read(path);
  CHECK(s.list("/trials") == std::vector<std::string>{"07_01", "07_02", "10_04", "a", "b"});
  CHECK(s.list("/") == std::vector<std::string>{"trials"});
  CHECK(s.exists("/"));
  CHECK(s.exists("/trials/10_04/joints"));
  CHECK(s.exists("trials/07_01"));
  CHECK_FALSE(s.exists("/trials/99_99"));
  CHECK_FALSE(s.exists("/nothing/below/here"));
  CHECK_FALSE(s.exists("/trials/a/below"));  // parent is a dataset
  CHECK(s.is_group("/trials/07_02"));
  CHECK_FALSE(s.is_group("/trials/a"));
  CHECK(s.is_dataset("/trials/a"));
  CHECK_FALSE(s.is_dataset("/trials"));
  CHECK_THAT(store_error([&] { (void)s.list("/trials/a"); }), Contains("/trials/a: is not a group"));
  CHECK_THAT(store_error([&] { (void)s.list("/zzz"); }), Contains("/zzz: no such group"));
}

TEST_CASE("zero-size datasets", "[store][roundtrip]") {
  TempDir tmp;
  const std::string path = tmp / "store.h5";
  {
    StoreWriter w(path, kProducer);
    w.write("/discarded/start", std::vector<std::int64_t>{}, {0});
    w.write("/discarded/reason", std::vector<std::string>{});
    w.write("/nocycles", RowMatrix(0, 36));
    w.write("/d", std::vector<double>{}, {2, 0, 3});
    w.commit();
  }
  const Store s = Store::open_read(path);
  const auto a = s.read_i64("/discarded/start");
  CHECK(a.shape == std::vector<hsize_t>{0});
  CHECK(a.data.empty());
  CHECK(s.read_strings("/discarded/reason").empty());
  CHECK(s.shape("/discarded/reason") == std::vector<hsize_t>{0});
  const RowMatrix m = s.read_matrix("/nocycles");
  CHECK(m.rows() == 0);
  CHECK(m.cols() == 36);
  CHECK(s.read_f64("/d").shape == std::vector<hsize_t>{2, 0, 3});

  CHECK(raw_read<std::int64_t>(path, "/discarded/start", H5T_NATIVE_INT64).dims == std::vector<hsize_t>{0});
  CHECK(raw_read<double>(path, "/nocycles", H5T_NATIVE_DOUBLE).dims == std::vector<hsize_t>{0, 36});
  std::vector<hsize_t> dims;
  CHECK(raw_read_vlen_strings(path, "/discarded/reason", dims).empty());
  CHECK(dims == std::vector<hsize_t>{0});
}

// ==========================================================================================
// Layout: chunking, compression, no timestamps

TEST_CASE("a large dataset is chunked with shuffle + deflate(4) and a small one is contiguous", "[store][layout]") {
  TempDir tmp;
  const std::string path = tmp / "store.h5";
  const RowMatrix big = large_matrix();
  {
    StoreWriter w(path, kProducer);
    w.write("/big", big);
    w.write("/small", sample_matrix());
    w.commit();
  }
  const Store s = Store::open_read(path);
  CHECK(s.read_matrix("/big") == big);
  const auto raw = raw_read<double>(path, "/big", H5T_NATIVE_DOUBLE);
  REQUIRE(raw.dims == std::vector<hsize_t>{200, 1000});
  CHECK(raw.flat[static_cast<std::size_t>(123 * 1000 + 456)] == 123 * 1000.0 + (456 % 37));
  CHECK(raw.flat[static_cast<std::size_t>(199 * 1000 + 999)] == 199 * 1000.0 + (999 % 37));

  Raw f{H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
  {
    Raw d{H5Dopen2(f.id, "/big", H5P_DEFAULT), H5Dclose};
    Raw dcpl{H5Dget_create_plist(d.id), H5Pclose};
    CHECK(H5Pget_layout(dcpl.id) == H5D_CHUNKED);
    REQUIRE(H5Pget_nfilters(dcpl.id) == 2);
    unsigned flags = 0, cd[4] = {0, 0, 0, 0};
    std::size_t ncd = 4;
    char name[64];
    CHECK(H5Pget_filter2(dcpl.id, 0, &flags, &ncd, cd, sizeof name, name, nullptr) == H5Z_FILTER_SHUFFLE);
    ncd = 4;
    CHECK(H5Pget_filter2(dcpl.id, 1, &flags, &ncd, cd, sizeof name, name, nullptr) == H5Z_FILTER_DEFLATE);
    REQUIRE(ncd >= 1);
    CHECK(cd[0] == 4);
    // It really is compressed.
    CHECK(H5Dget_storage_size(d.id) < 200u * 1000u * sizeof(double) / 2);
  }
  {
    Raw d{H5Dopen2(f.id, "/small", H5P_DEFAULT), H5Dclose};
    Raw dcpl{H5Dget_create_plist(d.id), H5Pclose};
    CHECK(H5Pget_layout(dcpl.id) == H5D_CONTIGUOUS);
    CHECK(H5Pget_nfilters(dcpl.id) == 0);
  }
}

namespace {

/// Datasets of several ranks, types and edge chunks: compressible, random (shuffle + deflate
/// still gains) and incompressible (random bits: larger after deflate).
void write_chunk_cases(StoreWriter& w) {
  std::mt19937_64 rng(7);
  std::vector<double> smooth(603 * 174 * 10), noisy(70001);
  for (std::size_t i = 0; i < smooth.size(); ++i) smooth[i] = std::sin(0.001 * static_cast<double>(i));
  std::normal_distribution<double> normal;
  for (auto& v : noisy) v = normal(rng);
  std::vector<std::int64_t> bits(300001);
  for (auto& v : bits) v = static_cast<std::int64_t>(rng());
  std::vector<std::int32_t> small(20000);
  for (std::size_t i = 0; i < small.size(); ++i) small[i] = static_cast<std::int32_t>(i % 97);
  w.write("/c/smooth3d", smooth, {603, 174, 10});
  w.write("/c/noisy", noisy, {70001});
  w.write("/c/bits", bits, {300001});
  w.write("/c/small", small, {20000});  // 80 kB: chunked, one chunk
  w.write("/c/big2d", large_matrix());
}

/// Every chunk of dataset `name` of `file`: its offset, filter mask and stored bytes.
std::vector<std::string> raw_chunks(const std::string& file, const std::string& name) {
  Raw f{H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
  Raw d{H5Dopen2(f.id, name.c_str(), H5P_DEFAULT), H5Dclose};
  REQUIRE(d.id >= 0);
  Raw sp{H5Dget_space(d.id), H5Sclose};
  hsize_t n = 0;
  REQUIRE(H5Dget_num_chunks(d.id, sp.id, &n) >= 0);
  std::vector<std::string> out;
  for (hsize_t i = 0; i < n; ++i) {
    hsize_t offset[3] = {0, 0, 0}, size = 0;
    unsigned mask = 0;
    haddr_t addr = 0;
    REQUIRE(H5Dget_chunk_info(d.id, sp.id, i, offset, &mask, &addr, &size) >= 0);
    std::string bytes(static_cast<std::size_t>(size), '\0');
    std::uint32_t read_mask = 0;
    REQUIRE(H5Dread_chunk(d.id, H5P_DEFAULT, offset, &read_mask, bytes.data()) >= 0);
    // A short description (offset, mask, size, hash of the bytes) so that a failure prints legibly.
    out.push_back(std::to_string(offset[0]) + "," + std::to_string(offset[1]) + "," + std::to_string(offset[2]) +
                  " mask " + std::to_string(read_mask) + " size " + std::to_string(size) + " hash " +
                  std::to_string(std::hash<std::string>{}(bytes)));
  }
  return out;
}

}  // namespace

TEST_CASE("compressed chunks filtered in parallel: byte-identical for any thread count and to HDF5's own filters",
          "[store][layout][determinism]") {
  const ScopedEnv always("GAITFLOW_STORE_COMPRESSION", "always");  // every large dataset filtered
  TempDir tmp;
  for (int threads : {1, 2, 4}) {
    gaitflow::run_in_arena(threads, [&] {
      StoreWriter w(tmp / ("t" + std::to_string(threads) + ".h5"), kProducer);
      write_chunk_cases(w);
      w.commit();
    });
  }
  // The datasets' part (its name is the same in the three stores; the roots name their own).
  const auto part = [&](int threads) {
    const fs::path dir = tmp.path / ("t" + std::to_string(threads) + ".h5.parts");
    std::vector<fs::path> files;
    for (const auto& e : fs::directory_iterator(dir)) files.push_back(e.path());
    REQUIRE(files.size() == 1);
    return std::make_pair(files[0].filename().string(), slurp(files[0].string()));
  };
  const auto one = part(1);
  CHECK(one == part(2));
  CHECK(one == part(4));

  // The same datasets written by HDF5's filter pipeline (H5Dwrite, the same creation lists):
  // every chunk's stored bytes and filter mask are the same, and the values read back equal.
  const std::string ours = tmp / "t1.h5", theirs = tmp / "hdf5.h5";
  const std::vector<std::pair<std::string, hid_t>> names{{"/c/smooth3d", H5T_NATIVE_DOUBLE},
                                                         {"/c/noisy", H5T_NATIVE_DOUBLE},
                                                         {"/c/bits", H5T_NATIVE_INT64},
                                                         {"/c/small", H5T_NATIVE_INT32},
                                                         {"/c/big2d", H5T_NATIVE_DOUBLE}};
  {
    Raw in{H5Fopen(ours.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
    Raw out{H5Fcreate(theirs.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose};
    Raw grp{H5Gcreate2(out.id, "/c", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose};
    for (const auto& [name, mem] : names) {
      Raw d{H5Dopen2(in.id, name.c_str(), H5P_DEFAULT), H5Dclose};
      Raw type{H5Dget_type(d.id), H5Tclose};
      Raw space{H5Dget_space(d.id), H5Sclose};
      Raw dcpl{H5Dget_create_plist(d.id), H5Pclose};
      REQUIRE(H5Pget_layout(dcpl.id) == H5D_CHUNKED);
      std::vector<unsigned char> buf(static_cast<std::size_t>(H5Sget_simple_extent_npoints(space.id)) * H5Tget_size(type.id));
      REQUIRE(H5Dread(d.id, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()) >= 0);
      Raw copy{H5Dcreate2(out.id, name.c_str(), type.id, space.id, H5P_DEFAULT, dcpl.id, H5P_DEFAULT), H5Dclose};
      REQUIRE(H5Dwrite(copy.id, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()) >= 0);
    }
  }
  for (const auto& [name, mem] : names) {
    INFO(name);
    const auto a = raw_chunks(ours, name), b = raw_chunks(theirs, name);
    CHECK(a.size() == b.size());
    CHECK(a == b);
  }
  // Even the incompressible chunks (random bits, larger after deflate) are stored deflated, as
  // HDF5 stores them, and every chunk of a multi-chunk dataset is there.
  for (const char* name : {"/c/bits", "/c/smooth3d"}) {
    const auto chunks = raw_chunks(ours, name);
    CHECK(chunks.size() > 2);
    CHECK(std::all_of(chunks.begin(), chunks.end(),
                      [](const std::string& c) { return c.find(" mask 0 ") != std::string::npos; }));
  }
  // And gaitflow reads back what it wrote.
  const Store s = Store::open_read(ours);
  CHECK(s.read_i64("/c/bits").data.size() == 300001);
  CHECK(s.read_matrix("/c/big2d") == large_matrix());
}

TEST_CASE("deflate only where it pays: large datasets that hardly deflate are chunked without filters", "[store][layout]") {
  TempDir tmp;
  const auto layout = [](const std::string& file, const char* name) {
    Raw f{H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
    Raw d{H5Dopen2(f.id, name, H5P_DEFAULT), H5Dclose};
    Raw dcpl{H5Dget_create_plist(d.id), H5Pclose};
    return std::make_pair(H5Pget_layout(dcpl.id), H5Pget_nfilters(dcpl.id));
  };
  const auto write = [&](const std::string& name, int threads) {
    gaitflow::run_in_arena(threads, [&] {
      StoreWriter w(tmp / name, kProducer);
      write_chunk_cases(w);
      w.commit();
    });
    const fs::path dir = tmp.path / (name + ".parts");
    std::vector<std::string> files;
    for (const auto& e : fs::directory_iterator(dir)) files.push_back(e.path().string());
    REQUIRE(files.size() == 1);
    return files[0];
  };
  const std::string a = write("auto.h5", 1);
  // Normal deviates deflate about 1.1x, random bits not at all: chunked, no filters.
  for (const char* name : {"/c/noisy", "/c/bits"}) {
    INFO(name);
    CHECK(layout(a, name) == std::make_pair(H5D_CHUNKED, 0));
  }
  // Repeating integers and the structured matrix deflate many times: chunked and filtered.
  for (const char* name : {"/c/small", "/c/big2d"}) {
    INFO(name);
    CHECK(layout(a, name) == std::make_pair(H5D_CHUNKED, 2));
  }
  // What is read back is what was written, and the file is the same for any thread count.
  const Store s = Store::open_read(tmp / "auto.h5");
  CHECK(s.read_matrix("/c/big2d") == large_matrix());
  const auto bits = s.read_i64("/c/bits").data;
  {  // the draws of write_chunk_cases again
    std::mt19937_64 rng(7);
    std::normal_distribution<double> normal;
    std::vector<double> noisy(70001);
    for (auto& v : noisy) v = normal(rng);
    CHECK(s.read_f64("/c/noisy").data == noisy);
    std::vector<std::int64_t> expected(300001);
    for (auto& v : expected) v = static_cast<std::int64_t>(rng());
    CHECK(bits == expected);
  }
  CHECK(slurp(a) == slurp(write("auto2.h5", 2)));
  {
    const ScopedEnv always("GAITFLOW_STORE_COMPRESSION", "always");
    const std::string b = write("always.h5", 1);
    for (const char* name : {"/c/noisy", "/c/bits", "/c/small", "/c/big2d"}) {
      INFO(name);
      CHECK(layout(b, name) == std::make_pair(H5D_CHUNKED, 2));
    }
    CHECK(Store::open_read(tmp / "always.h5").read_i64("/c/bits").data == bits);
  }
  {
    const ScopedEnv bad("GAITFLOW_STORE_COMPRESSION", "sometimes");
    StoreWriter w(tmp / "bad.h5", kProducer);
    CHECK_THROWS_WITH(write_chunk_cases(w), Catch::Contains("GAITFLOW_STORE_COMPRESSION='sometimes'") &&
                                                Catch::Contains("expected auto or always"));
  }
}

TEST_CASE_METHOD(SampleStore, "no object records its modification time", "[store][layout][determinism]") {
  Raw f{H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
  const auto tracks_times = [](const Raw& create_plist) {
    hbool_t track = true;
    REQUIRE(H5Pget_obj_track_times(create_plist.id, &track) >= 0);
    return track;
  };
  for (const char* group : {"/", "/cycles"}) {
    INFO(group);
    Raw g{H5Gopen2(f.id, group, H5P_DEFAULT), H5Gclose};
    CHECK_FALSE(tracks_times(Raw{H5Gget_create_plist(g.id), H5Pclose}));
  }
  for (const char* dset : {"/cycles/matrix", "/cycles/large", "/cycles/labels", "/cycles/fps"}) {
    INFO(dset);
    Raw d{H5Dopen2(f.id, dset, H5P_DEFAULT), H5Dclose};
    CHECK_FALSE(tracks_times(Raw{H5Dget_create_plist(d.id), H5Pclose}));
  }
}

TEST_CASE("the same content written twice gives byte-identical files", "[store][determinism]") {
  TempDir tmp;
  fs::create_directories(tmp.path / "a");
  fs::create_directories(tmp.path / "b");
  write_sample(tmp / "a/s.h5");
  // Object timestamps have 1 s resolution: a later second would show in the bytes.
  std::this_thread::sleep_for(std::chrono::milliseconds(1100));
  write_sample(tmp / "b/s.h5");
  // The root and each part (the root names its parts after the store's name: same names here).
  std::vector<std::string> files{"s.h5"};
  for (const auto& e : fs::directory_iterator(tmp.path / "a/s.h5.parts"))
    files.push_back("s.h5.parts/" + e.path().filename().string());
  CHECK(files.size() == 2);  // the root and the part of /cycles (/empty is a dataset in the root)
  std::size_t total = 0;
  for (const std::string& name : files) {
    INFO(name);
    const std::string a = slurp(tmp / ("a/" + name)), b = slurp(tmp / ("b/" + name));
    total += a.size();
    CHECK(a.size() == b.size());
    const auto diff = std::mismatch(a.begin(), a.end(), b.begin(), b.end());
    INFO("first differing byte at offset " << (diff.first - a.begin()));
    CHECK((diff.first == a.end() && diff.second == b.end()));
  }
  CHECK(total > 10000);  // the large dataset is in there (compressed)
}

// ==========================================================================================
// Atomic writes

TEST_CASE("a new store appears only on commit", "[store][atomic]") {
  TempDir tmp;
  const std::string path = tmp / "new.h5";
  {
    StoreWriter w(path, kProducer);
    w.write("/x", std::vector<double>{1, 2, 3});
    // <store>.tmp.<pid>.<8 random characters>: not predictable from the pid alone
    const std::string prefix = path + ".tmp." + std::to_string(::getpid()) + ".";
    CHECK(w.temp_path().rfind(prefix, 0) == 0);
    CHECK(w.temp_path().size() == prefix.size() + 8);
    CHECK(fs::exists(w.temp_path()));
    CHECK_FALSE(fs::exists(path));
  }  // destroyed without commit
  CHECK_FALSE(fs::exists(path));
  CHECK(temp_files(tmp.path).empty());
}

TEST_CASE_METHOD(SampleStore, "an uncommitted writer leaves an existing store byte-identical", "[store][atomic]") {
  const std::string before = slurp(path);

  SECTION("writer destroyed without commit") {
    {
      StoreWriter w(path, kProducer);
      w.write("/pca/mean", std::vector<double>{1, 2});
      w.remove("/cycles");
      w.set_attr("/", "producer", "someone else");
      CHECK(fs::exists(w.temp_path()));
      CHECK(slurp(path) == before);  // the target is untouched while writing, too
    }
  }
  SECTION("an exception unwinds through the writer") {
    try {
      StoreWriter w(path, kProducer);
      w.write("/pca/mean", std::vector<double>{1, 2});
      w.write("/pca/mean", std::vector<double>{3});  // already exists: throws
      FAIL("second write of /pca/mean did not throw");
    } catch (const StoreError& e) {
      CHECK_THAT(e.what(), Contains("/pca/mean: already exists"));
    }
  }
  CHECK(slurp(path) == before);
  CHECK(temp_files(tmp.path).empty());
}

TEST_CASE_METHOD(SampleStore, "commit replaces the target, keeping the old content", "[store][atomic]") {
  {
    StoreWriter w(path, "gaitflow later (1111)");
    CHECK(w.read_matrix("/cycles/matrix") == sample_matrix());  // the copy is readable
    w.write("/pca/mean", std::vector<double>{1, 2});
    w.commit();
    CHECK(w.committed());
    CHECK_THAT(store_error([&] { w.write("/more", std::vector<double>{1}); }), Contains("store is closed"));
    CHECK_THAT(store_error([&] { w.commit(); }), Contains("already committed"));
  }
  CHECK(temp_files(tmp.path).empty());
  const Store s = Store::open_read(path);
  CHECK(s.read_f64("/pca/mean").data == std::vector<double>{1, 2});  // new
  CHECK(s.read_matrix("/cycles/matrix") == sample_matrix());         // old
  CHECK(s.read_matrix("/cycles/large") == large_matrix());
  CHECK(s.read_strings("/cycles/labels") == std::vector<std::string>{"Gonzàlez", "", "walk"});
  CHECK(s.read_attr_i64("/cycles", "count") == 3);
  CHECK(s.read_attr_string("/", "producer") == kProducer);  // an existing store keeps its own
  CHECK(s.list("/") == std::vector<std::string>{"cycles", "empty", "pca"});
}

TEST_CASE_METHOD(SampleStore, "remove lets a command replace a group it rewrites", "[store][atomic]") {
  {
    StoreWriter w(path, kProducer);
    w.remove("/cycles");
    CHECK_FALSE(w.exists("/cycles/matrix"));
    w.write("/cycles/matrix", RowMatrix::Constant(2, 2, 7.0));
    CHECK_THAT(store_error([&] { w.remove("/cycles/nope"); }), Contains("/cycles/nope") && Contains("no such object"));
    w.commit();
  }
  const Store s = Store::open_read(path);
  CHECK(s.list("/cycles") == std::vector<std::string>{"matrix"});
  CHECK(s.read_matrix("/cycles/matrix") == RowMatrix::Constant(2, 2, 7.0));
}

TEST_CASE("a moved writer still commits once", "[store][atomic]") {
  TempDir tmp;
  const std::string path = tmp / "store.h5";
  {
    StoreWriter a(path, kProducer);
    a.write("/x", std::vector<std::int32_t>{5});
    StoreWriter b(std::move(a));
    CHECK(fs::exists(b.temp_path()));
    b.commit();
  }  // a's destructor must not delete anything
  CHECK(Store::open_read(path).read_i32("/x").data == std::vector<std::int32_t>{5});
  CHECK(temp_files(tmp.path).empty());
}

TEST_CASE_METHOD(SampleStore, "Mode::Create starts empty and replaces only a gaitflow store", "[store][atomic]") {
  const std::string before = slurp(path);
  {
    StoreWriter w(path, "gaitflow new (2222)", StoreWriter::Mode::Create);
    CHECK_FALSE(w.exists("/cycles"));  // empty, not a copy
    w.write("/trials/x", std::vector<double>{9});
    CHECK(slurp(path) == before);  // untouched until commit
    w.commit();
  }
  const Store s = Store::open_read(path);
  CHECK(s.list("/") == std::vector<std::string>{"trials"});
  CHECK(s.read_attr_string("/", "producer") == "gaitflow new (2222)");
  CHECK(s.read_attr_i64("/", "schema_version") == 2);

  SECTION("a foreign HDF5 file is not replaced") {
    const std::string foreign = tmp / "foreign.h5";
    {
      Raw f{H5Fcreate(foreign.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose};
      REQUIRE(f.id >= 0);
    }
    const std::string foreign_bytes = slurp(foreign);
    CHECK_THAT(store_error([&] { StoreWriter w(foreign, kProducer, StoreWriter::Mode::Create); }),
               Contains(foreign + ": exists but is not a gaitflow store"));
    CHECK(slurp(foreign) == foreign_bytes);
  }
  SECTION("a store of a newer schema_version is replaced only when asked (ingest --force)") {
    {
      StoreWriter w(path, kProducer);
      w.set_attr("/", "schema_version", std::int64_t{99});
      w.commit();
    }
    const std::string newer = slurp(path);
    CHECK_THAT(store_error([&] { StoreWriter w(path, kProducer, StoreWriter::Mode::Create); }),
               Contains("written by a newer gaitflow (schema_version 99 > 2); not replacing it"));
    CHECK(slurp(path) == newer);
    StoreWriter w(path, kProducer, StoreWriter::Mode::CreateReplacingNewer);
    w.commit();
    CHECK(Store::open_read(path).read_attr_i64("/", "schema_version") == 2);
  }
  CHECK(temp_files(tmp.path).empty());
}

TEST_CASE_METHOD(SampleStore, "a second writer of the same store in one process is refused", "[store][atomic]") {
  {
    StoreWriter first(path, kProducer);
    first.write("/pca/mean", std::vector<double>{1, 2});
    CHECK_THAT(store_error([&] { StoreWriter second(tmp / "./store.h5", kProducer); }),
               Contains("another writer of this store is already open"));
    CHECK(fs::exists(first.temp_path()));  // the refused writer did not delete its temp file
    first.commit();
  }
  StoreWriter again(path, kProducer);  // free again after commit
  CHECK(again.read_f64("/pca/mean").data == std::vector<double>{1, 2});
}

// ==========================================================================================
// Refusals

TEST_CASE("open_read refuses what is not a usable gaitflow store", "[store][errors]") {
  TempDir tmp;
  SECTION("missing file") {
    const std::string path = tmp / "missing.h5";
    CHECK_THAT(store_error([&] { (void)Store::open_read(path); }), Contains(path + ": no such file"));
  }
  SECTION("a text file") {
    const std::string path = tmp / "notes.h5";
    std::ofstream(path) << "this is not HDF5\n";
    CHECK_THAT(store_error([&] { (void)Store::open_read(path); }), Contains(path + ": not an HDF5 file"));
  }
  SECTION("HDF5 without the schema attribute") {
    const std::string path = tmp / "foreign.h5";
    {
      Raw f{H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose};
      REQUIRE(f.id >= 0);
    }
    CHECK_THAT(store_error([&] { (void)Store::open_read(path); }),
               Contains(path) && Contains("not a gaitflow store") && Contains("schema"));
  }
  SECTION("another schema") {
    const std::string path = tmp / "other.h5";
    {
      StoreWriter w(path, kProducer);
      w.set_attr("/", "schema", "otherflow");
      w.commit();
    }
    CHECK_THAT(store_error([&] { (void)Store::open_read(path); }),
               Contains(path) && Contains("not a gaitflow store (schema = 'otherflow')"));
  }
  SECTION("a newer schema_version") {
    const std::string path = tmp / "future.h5";
    {
      StoreWriter w(path, kProducer);
      w.set_attr("/", "schema_version", std::int64_t{99});
      w.commit();
    }
    CHECK_THAT(store_error([&] { (void)Store::open_read(path); }),
               Contains(path + ": store written by a newer gaitflow (schema_version 99 > 2)"));
    // A writer refuses to update it too, and leaves it alone.
    const std::string before = slurp(path);
    CHECK_THAT(store_error([&] { StoreWriter w(path, kProducer); }), Contains("schema_version 99 > 2"));
    CHECK(slurp(path) == before);
    CHECK(temp_files(tmp.path).empty());
  }
}

TEST_CASE("a writer refuses to overwrite a file that is not a store", "[store][errors]") {
  TempDir tmp;
  const std::string path = tmp / "notes.txt";
  std::ofstream(path) << "keep me\n";
  CHECK_THAT(store_error([&] { StoreWriter w(path, kProducer); }), Contains(path) && Contains("not an HDF5 file"));
  CHECK(slurp(path) == "keep me\n");
  CHECK(temp_files(tmp.path).empty());
}

TEST_CASE("reads check type and rank, naming file and object", "[store][errors]") {
  TempDir tmp;
  const std::string path = tmp / "store.h5";
  {
    StoreWriter w(path, kProducer);
    w.write("/i32", std::vector<std::int32_t>{1, 2, 3});
    w.write("/i64", std::vector<std::int64_t>{1, 2, 3});
    w.write("/cube", std::vector<double>(8, 0.0), {2, 2, 2});
    w.write("/names", std::vector<std::string>{"a"});
    w.write_scalar("/fps", 120.0);
    w.set_attr("/", "n", std::int64_t{1});
    w.create_group("/g");
    w.commit();
  }
  const Store s = Store::open_read(path);
  auto err = [&](auto f) { return store_error(f); };
  CHECK_THAT(err([&] { (void)s.read_matrix("/i32"); }),
             Contains(path + ": /i32: expected a rank-2 float64 dataset, found int32 [3]"));
  CHECK_THAT(err([&] { (void)s.read_matrix("/cube"); }), Contains("/cube") && Contains("found float64 [2, 2, 2]"));
  CHECK_THAT(err([&] { (void)s.read_strings("/cube"); }), Contains("expected a rank-1 string dataset"));
  CHECK_THAT(err([&] { (void)s.read_f64("/names"); }), Contains("/names") && Contains("found string [1]"));
  CHECK_THAT(err([&] { (void)s.read_i32("/i64"); }), Contains("/i64: expected a int32 dataset, found int64"));
  CHECK_THAT(err([&] { (void)s.read_f64("/i32"); }), Contains("found int32"));
  CHECK_THAT(err([&] { (void)s.read_scalar_double("/cube"); }), Contains("expected a scalar float64 dataset"));
  CHECK_THAT(err([&] { (void)s.read_scalar_i64("/fps"); }),
             Contains("expected a scalar int64 dataset, found float64 scalar"));
  CHECK_THAT(err([&] { (void)s.read_f64("/cycles/start"); }), Contains(path + ": /cycles/start: no such dataset"));
  CHECK_THAT(err([&] { (void)s.read_f64("/g"); }), Contains("/g: is not a dataset"));
  CHECK_THAT(err([&] { (void)s.read_attr_string("/", "n"); }),
             Contains("/: attribute 'n': expected one string value, found int64 scalar"));
  CHECK_THAT(err([&] { (void)s.read_attr_i64("/", "missing"); }), Contains("attribute 'missing': not found"));
  CHECK_THAT(err([&] { (void)s.read_attr_i64("/nope", "n"); }), Contains("/nope: no such object"));
}

TEST_CASE("writes check shape and existing objects", "[store][errors]") {
  TempDir tmp;
  const std::string path = tmp / "store.h5";
  StoreWriter w(path, kProducer);
  CHECK_THAT(store_error([&] {
               w.write("/x", std::vector<double>{1, 2, 3}, {2, 2});
             }),
             Contains("/x: shape [2, 2] holds 4 elements but the data has 3"));
  CHECK_FALSE(w.exists("/x"));
  w.write("/x", std::vector<double>{1, 2, 3, 4}, {2, 2});
  CHECK_THAT(store_error([&] { w.write("/x", RowMatrix::Zero(1, 1)); }), Contains("/x: already exists"));
  CHECK_THAT(store_error([&] { w.write("/x/y", std::vector<double>{1}); }), Contains("/x: exists and is not a group"));
  CHECK_THAT(store_error([&] { w.write("/s", std::vector<std::string>{std::string("a\0b", 3)}); }), Contains("NUL"));
  CHECK_THAT(store_error([&] { w.set_attr("/nope", "a", 1.0); }), Contains("/nope: no such object"));
}

TEST_CASE_METHOD(SampleStore, "HDF5's own error stack is not printed", "[store][errors]") {
  const Store s = Store::open_read(path);
  // exists() below makes HDF5 fail internally (a link lookup under a dataset). Capture stderr.
  const std::string log = tmp / "stderr.txt";
  std::fflush(stderr);
  const int saved = ::dup(2);
  const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  REQUIRE(fd >= 0);
  ::dup2(fd, 2);
  const bool found = s.exists("/cycles/matrix/below");
  (void)store_error([&] { (void)s.read_f64("/cycles/matrix/below"); });
  std::fflush(stderr);
  ::dup2(saved, 2);
  ::close(fd);
  ::close(saved);
  CHECK_FALSE(found);
  CHECK(slurp(log).empty());
}

TEST_CASE("A second process writing the same store waits for the first", "[store][lock]") {
  GAITFLOW_REQUIRE_DATA();
  gaitflow::test::TempDir tmp;
  const std::string path = tmp / "locked.h5";
  const std::string log = tmp / "child.log";
  // The first writer lives in a forked child, so that the ingest started below does not inherit
  // its open HDF5 file (HDF5 flocks files it has open; an inherited descriptor would hold that).
  const pid_t holder = fork();
  REQUIRE(holder >= 0);
  if (holder == 0) {
    {
      gaitflow::StoreWriter first(path, "test", gaitflow::StoreWriter::Mode::Create);
      first.write("/first", std::vector<double>{1.0, 2.0});
      std::this_thread::sleep_for(std::chrono::milliseconds(1500));
      first.commit();
    }
    _exit(0);
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // the holder has the lock by now
  const auto t0 = std::chrono::steady_clock::now();
  const std::string cmd = std::string(GAITFLOW_BINARY) + " ingest --store " + path + " --data " +
                          gaitflow::test::data_dir() + " --trials 02_01 >" + log + " 2>&1";
  const int rc = std::system(cmd.c_str());
  const double waited = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  int status = 0;
  REQUIRE(waitpid(holder, &status, 0) == holder);
  CHECK(WIFEXITED(status));
  const std::string text = gaitflow::test::slurp(log);
  INFO(text);
  CHECK(rc == 0);
  CHECK(text.find("is being written by another gaitflow process; waiting") != std::string::npos);
  CHECK(text.find("ingested 1 trials") != std::string::npos);
  CHECK(waited > 0.8);  // it waited for the holder's commit
  // The ingest (Mode::Create) replaced the holder's committed store; nothing was interleaved.
  const gaitflow::Store s = gaitflow::Store::open_read(path);
  CHECK(s.exists("/cycles/start"));
  CHECK_FALSE(s.exists("/first"));
}

// ==========================================================================================
// Stale temp files

TEST_CASE("remove_stale_store_temp_files removes only what dead processes left", "[store][atomic]") {
  TempDir tmp;
  const std::string store = tmp / "store.h5";
  write_sample(store);
  // A pid that no longer exists: a child that has exited and been reaped.
  const pid_t child = ::fork();
  REQUIRE(child >= 0);
  if (child == 0) ::_exit(0);
  int status = 0;
  REQUIRE(::waitpid(child, &status, 0) == child);
  const std::string dead = std::to_string(child), mine = std::to_string(::getpid());
  const std::vector<std::string> stale{
      "store.h5.tmp." + dead + ".a1b2c3d4",  // a writer's temp file
      "store.h5.tmp." + dead,                // the older name
  };
  const std::vector<std::string> kept{
      "store.h5.tmp." + mine + ".a1b2c3d4",  // this process's own
      "store.h5.tmp." + dead + ".A1B2C3D4",  // not a tag of ours
      "store.h5.tmp." + dead + ".abc",
      "store.h5.tmp.x" + dead,
      "other.h5.tmp." + dead + ".a1b2c3d4",  // another store's
      "store.h5.lock",
  };
  for (const auto& n : stale) std::ofstream(tmp / n) << "x";
  for (const auto& n : kept) std::ofstream(tmp / n) << "x";
  std::vector<std::string> removed = gaitflow::remove_stale_store_temp_files(store);
  std::sort(removed.begin(), removed.end());
  std::vector<std::string> expected;
  for (const auto& n : stale) expected.push_back(tmp / n);
  std::sort(expected.begin(), expected.end());
  CHECK(removed == expected);
  for (const auto& n : stale) CHECK_FALSE(fs::exists(tmp / n));
  for (const auto& n : kept) CHECK(fs::exists(tmp / n));
  CHECK(Store::open_read(store).exists("/cycles/start"));
  CHECK(gaitflow::remove_stale_store_temp_files(store).empty());
}

// ==========================================================================================
// Eigen vectors and matrices

TEST_CASE("Eigen vectors and matrices round-trip without copies through std::vector", "[store][roundtrip][eigen]") {
  TempDir tmp;
  const std::string path = tmp / "store.h5";
  Eigen::VectorXd v(4);
  v << 0.5, -1.25, 3.0, 1e-300;
  RowMatrix cube(2, 12);  // [2, 3, 4] flattened: element [i][j][k] at column 4 j + k
  for (int i = 0; i < 2; ++i)
    for (int c = 0; c < 12; ++c) cube(i, c) = 100.0 * i + c + 0.5;
  const RowMatrix m = sample_matrix();
  {
    StoreWriter w(path, kProducer);
    w.write("/pca/mean", v);
    w.write("/empty", Eigen::VectorXd());
    w.write("/sync/resampled", cube, {2, 3, 4});
    w.write("/head", v.head(2));  // a vector expression: rank 1
    w.write("/col", m.col(1));
    w.write("/transposed", m.transpose());  // a matrix expression: rank 2, evaluated first
    w.commit();
  }
  const Store s = Store::open_read(path);
  CHECK(s.shape("/pca/mean") == std::vector<hsize_t>{4});
  CHECK(s.read_vector("/pca/mean") == v);
  CHECK(s.read_vector("/pca/mean", 4) == v);
  CHECK(s.read_f64("/pca/mean").data == std::vector<double>{0.5, -1.25, 3.0, 1e-300});
  CHECK(raw_type_is(path, "/pca/mean", H5T_IEEE_F64LE));
  CHECK(s.read_vector("/empty").size() == 0);
  CHECK(s.shape("/empty") == std::vector<hsize_t>{0});

  CHECK(s.shape("/sync/resampled") == std::vector<hsize_t>{2, 3, 4});
  const auto raw = raw_read<double>(path, "/sync/resampled", H5T_NATIVE_DOUBLE);
  REQUIRE(raw.flat.size() == 24);
  CHECK(raw.flat[static_cast<std::size_t>(1 * 12 + 2 * 4 + 3)] == 100.0 + 11 + 0.5);
  CHECK(s.read_rows("/sync/resampled") == cube);
  CHECK(s.read_rows("/sync/resampled", 12) == cube);
  const RowMatrix as_column = s.read_rows("/pca/mean");  // [4] -> 4 x 1
  REQUIRE(as_column.rows() == 4);
  REQUIRE(as_column.cols() == 1);
  CHECK(as_column.col(0) == v);
  CHECK(s.read_rows("/transposed") == m.transpose());

  CHECK(s.shape("/head") == std::vector<hsize_t>{2});
  CHECK(s.read_vector("/head") == v.head(2));
  CHECK(s.shape("/col") == std::vector<hsize_t>{3});
  CHECK(s.read_vector("/col") == m.col(1));
  CHECK(s.shape("/transposed") == std::vector<hsize_t>{5, 3});
  CHECK(s.read_matrix("/transposed") == m.transpose());
}

TEST_CASE("Eigen reads and writes check the shape, naming file and object", "[store][errors][eigen]") {
  TempDir tmp;
  const std::string path = tmp / "store.h5";
  {
    StoreWriter w(path, kProducer);
    w.write("/m", sample_matrix());
    w.write("/v", Eigen::VectorXd::LinSpaced(3, 0.0, 1.0));
    w.write("/i64", std::vector<std::int64_t>{1, 2, 3});
    w.write_scalar("/fps", 120.0);
    CHECK_THAT(store_error([&] {
                 w.write("/x", sample_matrix(), {2, 2});
               }),
               Contains(path + ": /x: shape [2, 2] holds 4 elements but the data has 15"));
    CHECK_FALSE(w.exists("/x"));
    CHECK_THAT(store_error([&] { w.write("/v", Eigen::VectorXd(2)); }), Contains("/v: already exists"));
    w.commit();
  }
  const Store s = Store::open_read(path);
  auto err = [&](auto f) { return store_error(f); };
  CHECK_THAT(err([&] { (void)s.read_vector("/m"); }),
             Contains(path + ": /m: expected a rank-1 float64 dataset, found float64 [3, 5]"));
  CHECK_THAT(err([&] { (void)s.read_vector("/v", 36); }),
             Contains(path + ": /v: expected a [36] float64 dataset, found float64 [3]"));
  CHECK_THAT(err([&] { (void)s.read_vector("/i64"); }),
             Contains("/i64: expected a rank-1 float64 dataset, found int64 [3]"));
  CHECK_THAT(err([&] { (void)s.read_vector("/nope"); }), Contains(path + ": /nope: no such dataset"));
  CHECK_THAT(err([&] { (void)s.read_rows("/m", 4); }),
             Contains(path + ": /m: expected a float64 dataset of 4 values per row, found float64 [3, 5]"));
  CHECK_THAT(err([&] { (void)s.read_rows("/fps"); }),
             Contains("/fps: expected a float64 dataset of rank 1 or more, found float64 scalar"));
  CHECK_THAT(err([&] { (void)s.read_rows("/i64"); }), Contains("found int64 [3]"));
}

// ==========================================================================================
// The parts layout (schema_version 2, issue 19 item 3): a root file and one part per group

namespace {

/// The part files of `store`, by name.
std::vector<std::string> part_files(const std::string& store) {
  std::vector<std::string> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(store + ".parts", ec)) out.push_back(e.path().filename().string());
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace

TEST_CASE_METHOD(SampleStore, "a store is a small root and a part per group and a commit writes only what it adds",
                 "[store][parts]") {
  {
    const Store s = Store::open_read(path);
    CHECK(s.read_attr_i64("/", "schema_version") == 2);
    CHECK(s.read_matrix("/cycles/matrix") == sample_matrix());  // through the external link
  }
  // The plain C API (and so h5py) follows the links: the store reads as one file.
  CHECK(raw_read<double>(path, "/cycles/large", H5T_NATIVE_DOUBLE).flat.size() == 200000);
  const std::vector<std::string> before = part_files(path);
  REQUIRE(before.size() == 1);
  const std::string cycles_part = path + ".parts/" + before[0];
  const std::string cycles_bytes = slurp(cycles_part);
  CHECK(fs::file_size(path) < 16 * 1024);  // the root: attributes and links only
  {
    StoreWriter w(path, kProducer);
    w.write("/identify/run/confusion", large_matrix());
    w.set_attr("/identify/run", "protocol", "fullcycle");
    w.commit();
  }
  const std::vector<std::string> after = part_files(path);
  CHECK(after.size() == 2);  // one new part; the /cycles part untouched, byte for byte
  CHECK(slurp(cycles_part) == cycles_bytes);
  {
    const Store s = Store::open_read(path);
    CHECK(s.list("/identify") == std::vector<std::string>{"run"});
    CHECK(s.read_attr_string("/identify/run", "protocol") == "fullcycle");
    CHECK(s.read_matrix("/identify/run/confusion") == large_matrix());
    CHECK(s.read_matrix("/cycles/matrix") == sample_matrix());
  }
  // Changing a group copies its part (committed parts never change); the old part goes after.
  {
    StoreWriter w(path, kProducer);
    w.set_attr("/cycles", "frame", "world");
    w.commit();
  }
  CHECK(part_files(path).size() == 2);
  CHECK_FALSE(fs::exists(cycles_part));  // replaced by a copy with the new attribute
  CHECK(Store::open_read(path).read_attr_string("/cycles", "frame") == "world");
  // Removing a group drops its part at the commit.
  {
    StoreWriter w(path, kProducer);
    w.remove("/identify/run");
    w.commit();
  }
  CHECK(part_files(path).size() == 1);
  CHECK_FALSE(Store::open_read(path).exists("/identify/run"));
}

TEST_CASE("a version-1 single-file store is read as is and migrated by its next write", "[store][parts][migrate]") {
  TempDir tmp;
  const std::string path = tmp / "old.h5";
  {
    ScopedEnv env("GAITFLOW_STORE_LAYOUT", "single");
    write_sample(path);
    StoreWriter w(path, kProducer);  // a version-1 store stays one under the switch
    w.write("/sync/k/x", sample_matrix());
    w.commit();
  }
  CHECK_FALSE(fs::exists(path + ".parts"));
  {
    const Store s = Store::open_read(path);
    CHECK(s.read_attr_i64("/", "schema_version") == 1);
    CHECK(s.read_matrix("/sync/k/x") == sample_matrix());
  }
  {
    StoreWriter w(path, kProducer);
    w.write("/identify/new/accuracy", std::vector<double>{0.5});
    w.commit();
  }
  const Store s = Store::open_read(path);
  CHECK(s.read_attr_i64("/", "schema_version") == 2);
  CHECK(s.read_attr_string("/", "producer") == kProducer);
  CHECK(s.read_matrix("/cycles/matrix") == sample_matrix());
  CHECK(s.read_matrix("/cycles/large") == large_matrix());
  CHECK(s.read_strings("/cycles/labels") == std::vector<std::string>{"Gonzàlez", "", "walk"});
  CHECK(s.read_attr_i64("/cycles", "count") == 3);
  CHECK(s.read_matrix("/sync/k/x") == sample_matrix());
  CHECK(s.read_f64("/identify/new/accuracy").data == std::vector<double>{0.5});
  CHECK(s.read_i64("/empty").data.empty());
  CHECK(part_files(path).size() == 3);  // /cycles, /sync/k, /identify/new
}

TEST_CASE("a part name in the current directory is never read instead of the store's", "[store][parts][cwd]") {
  TempDir tmp;
  fs::create_directories(tmp.path / "a");
  fs::create_directories(tmp.path / "cwd");
  const std::string real = tmp / "a/s.h5", decoy = tmp / "cwd/s.h5";
  write_sample(real);
  {  // a store of the same name and layout, other numbers: its parts have the same names
    StoreWriter w(decoy, kProducer);
    w.write("/cycles/matrix", RowMatrix(sample_matrix() * 2.0));
    w.commit();
  }
  REQUIRE(part_files(real) == part_files(decoy));
  const fs::path cwd = fs::current_path();
  fs::current_path(tmp.path / "cwd");
  const auto restore = [&] { fs::current_path(cwd); };
  try {
    CHECK(Store::open_read(real).read_matrix("/cycles/matrix") == sample_matrix());
    // A link out of the store's directory is refused too (HDF5 would open whatever it names).
    {
      const std::string odd = tmp / "a/odd.h5";
      write_sample(odd);
      Raw f{H5Fopen(odd.c_str(), H5F_ACC_RDWR, H5P_DEFAULT), H5Fclose};
      REQUIRE(H5Ldelete(f.id, "/cycles", H5P_DEFAULT) >= 0);
      const std::string elsewhere = "../cwd/s.h5.parts/" + part_files(decoy).at(0);
      REQUIRE(H5Lcreate_external(elsewhere.c_str(), "/cycles", f.id, "/cycles", H5P_DEFAULT, H5P_DEFAULT) >= 0);
    }
    CHECK_THAT(store_error([&] { (void)Store::open_read(tmp / "a/odd.h5"); }), Contains("outside the store's directory"));
    // Its part missing, HDF5 would look in the current directory: open_read refuses instead.
    for (const std::string& name : part_files(real)) fs::remove(real + ".parts/" + name);
    CHECK_THAT(store_error([&] { (void)Store::open_read(real); }), Contains("is missing"));
  } catch (...) {
    restore();
    throw;
  }
  restore();
}

TEST_CASE_METHOD(SampleStore, "copy_store copies root and parts and pack_store makes one self-contained file",
                 "[store][parts][copy]") {
  fs::create_directories(tmp.path / "elsewhere");
  const std::string copy = tmp / "elsewhere/copy.h5", packed = tmp / "packed.h5";
  gaitflow::copy_store(path, copy);
  gaitflow::pack_store(path, packed, kProducer);
  fs::remove_all(path + ".parts");  // the original's parts gone: the copies stand alone
  fs::remove(path);
  for (const std::string& p : {copy, packed}) {
    INFO(p);
    const Store s = Store::open_read(p);
    CHECK(s.read_matrix("/cycles/matrix") == sample_matrix());
    CHECK(s.read_matrix("/cycles/large") == large_matrix());
    CHECK(s.read_attr_string("/cycles", "frame") == "heading");
  }
  CHECK(Store::open_read(packed).read_attr_i64("/", "schema_version") == 1);
  CHECK_FALSE(fs::exists(packed + ".parts"));
  CHECK(part_files(copy).size() == 1);
}
