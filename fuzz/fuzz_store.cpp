// libFuzzer target for the store reader (engine/store.cpp): the input is written to a file,
// opened with Store::open_read, and every object reachable from "/" is listed and read with
// every reader (each read may fail with StoreError on its own; the walk goes on).
//
// Seeds: with GAITFLOW_FUZZ_STORE_SEED=DIR set, the target writes a few small, valid stores
// into DIR (with the real StoreWriter) and exits; scripts/fuzz.sh does this.
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "engine/store.hpp"
#include "fuzz/fuzz_common.hpp"
#include "fuzz/seed_store.hpp"

using namespace gaitflow;

namespace {

std::string temp_path() {
  static const std::string p =
      (std::filesystem::temp_directory_path() / ("gaitflow-fuzz-store-" + std::to_string(::getpid()) + ".h5")).string();
  return p;
}

void write_seeds(const std::string& dir) {
  std::filesystem::create_directories(dir);
  fuzz::write_small_seed_store(dir + "/small.h5");
  {
    // One chunked + deflated dataset (> kStoreChunkThreshold bytes, compressible).
    StoreWriter w(dir + "/chunked.h5", "gaitflow fuzz seed", StoreWriter::Mode::Create);
    std::vector<double> big(10000);
    for (std::size_t i = 0; i < big.size(); ++i) big[i] = static_cast<double>(i % 7);
    w.write("/big", big, {100, 100});
    w.commit();
  }
  std::fprintf(stderr, "fuzz_store: seeds written to %s\n", dir.c_str());
}

/// Reads every attribute of `obj` with every attribute reader.
void read_attrs(const Store& s, const std::string& obj) {
  std::vector<std::string> names;
  fuzz::expect_only_gaitflow_errors([&] { names = s.list_attrs(obj); });
  for (const std::string& a : names) {
    fuzz::expect_only_gaitflow_errors([&] { (void)s.has_attr(obj, a); });
    fuzz::expect_only_gaitflow_errors([&] { (void)s.read_attr_string(obj, a); });
    fuzz::expect_only_gaitflow_errors([&] { (void)s.read_attr_i64(obj, a); });
    fuzz::expect_only_gaitflow_errors([&] { (void)s.read_attr_double(obj, a); });
  }
}

/// Lists `group` and reads what is in it; `budget` bounds the walk (hard links can make the
/// group graph cyclic, and the walk is the harness's, not the library's).
void walk(const Store& s, const std::string& group, int depth, int& budget) {
  if (depth > 8 || --budget < 0) return;
  read_attrs(s, group);
  std::vector<std::string> names;
  fuzz::expect_only_gaitflow_errors([&] { names = s.list(group); });
  for (const std::string& n : names) {
    const std::string obj = (group == "/" ? "" : group) + "/" + n;
    if (--budget < 0) return;
    bool is_group = false, is_dataset = false;
    fuzz::expect_only_gaitflow_errors([&] {
      (void)s.exists(obj);
      is_group = s.is_group(obj);
      is_dataset = s.is_dataset(obj);
    });
    if (is_group) {
      walk(s, obj, depth + 1, budget);
    } else if (is_dataset) {
      read_attrs(s, obj);
      fuzz::expect_only_gaitflow_errors([&] { (void)s.shape(obj); });
      fuzz::expect_only_gaitflow_errors([&] { (void)s.read_matrix(obj); });
      fuzz::expect_only_gaitflow_errors([&] { (void)s.read_f64(obj); });
      fuzz::expect_only_gaitflow_errors([&] { (void)s.read_i32(obj); });
      fuzz::expect_only_gaitflow_errors([&] { (void)s.read_i64(obj); });
      fuzz::expect_only_gaitflow_errors([&] { (void)s.read_strings(obj); });
      fuzz::expect_only_gaitflow_errors([&] { (void)s.read_scalar_i64(obj); });
      fuzz::expect_only_gaitflow_errors([&] { (void)s.read_scalar_double(obj); });
    }
  }
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  if (const char* d = std::getenv("GAITFLOW_FUZZ_STORE_SEED"); d && *d) {
    write_seeds(d);
    std::exit(0);
  }
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = temp_path();
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  }
  fuzz::expect_only_gaitflow_errors([&] {
    const Store s = Store::open_read(path);
    int budget = 256;
    walk(s, "/", 0, budget);
  });
  std::remove(path.c_str());
  return 0;
}
