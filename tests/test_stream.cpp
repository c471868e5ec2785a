// Streamed commands at small N (issue 19): `augment` writing its postures in bands and `sync
// --stream on` reading the postures slice by slice, with tiny slices and blocks forced through
// GAITFLOW_AUGMENT_CHUNK, GAITFLOW_SYNC_SLICE_ROWS and GAITFLOW_SYNC_BLOCK. Both store bitwise
// what the in-memory code stores.
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "engine/store.hpp"
#include "engine/store_spill.hpp"
#include "nodes/pca.hpp"
#include "pipelines/augment.hpp"
#include "pipelines/sync.hpp"
#include "tests_common.hpp"

using namespace gaitflow;
using gaitflow::test::ScopedEnv;
namespace fs = std::filesystem;

namespace {

/// Cycle i's seed as `augment` derives it (splitmix64 of seed ^ (0xD1B5...ED03 * (i + 1))): the
/// augment of the in-memory version, restated here so that a change of it fails the test.
std::uint64_t cycle_seed(std::uint64_t seed, std::size_t i) {
  std::uint64_t z = (seed ^ (0xD1B54A32D192ED03ull * (i + 1))) + 0x9E3779B97F4A7C15ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

bool same_f64(const Store& a, const Store& b, const std::string& obj) {
  const ArrayD x = a.read_f64(obj), y = b.read_f64(obj);
  return x.shape == y.shape && x.data.size() == y.data.size() &&
         std::memcmp(x.data.data(), y.data.data(), x.data.size() * sizeof(double)) == 0;
}

/// Every dataset and result attribute of /pca and /sync/<key> (scope all) equal, bit for bit.
void check_same_sync(const std::string& mem, const std::string& str, const std::string& key) {
  const Store a = Store::open_read(mem), b = Store::open_read(str);
  for (const char* d : {"/pca/mean", "/pca/components", "/pca/eigenvalues", "/pca/explained_variance_ratio"}) {
    INFO(d);
    CHECK(same_f64(a, b, d));
  }
  const std::string g = "/sync/" + key;
  REQUIRE(b.exists(g));
  CHECK(a.list(g) == b.list(g));
  for (const char* d : {"/resampled", "/synchronized"}) {
    INFO(d);
    CHECK(a.shape(g + d) == b.shape(g + d));
    CHECK(same_f64(a, b, g + d));
  }
  for (const std::string d : {"/distance", "/row_sums"})
    if (a.exists(g + d)) {
      INFO(d);
      CHECK(same_f64(a, b, g + d));
    }
  CHECK(a.read_i32(g + "/disparity").data == b.read_i32(g + "/disparity").data);
  CHECK(a.read_i64(g + "/cycles").data == b.read_i64(g + "/cycles").data);
  CHECK(a.read_scalar_i64(g + "/median") == b.read_scalar_i64(g + "/median"));
  CHECK(a.list_attrs(g) == b.list_attrs(g));
  for (const std::string at : {"median_method", "distances", "median_bound"})
    if (a.has_attr(g, at)) CHECK(a.read_attr_string(g, at) == b.read_attr_string(g, at));
  for (const std::string at : {"median_pairs", "median_rounds", "median_survivors", "median_seed"})
    if (a.has_attr(g, at)) CHECK(a.read_attr_i64(g, at) == b.read_attr_i64(g, at));
  CHECK(a.read_attr_double(g, "median_row_sum") == b.read_attr_double(g, "median_row_sum"));
}

}  // namespace

TEST_CASE("MatrixSpill of an [N, F, b] dataset: write(data, shape)'s dataset and file, bands in any order",
          "[stream][store]") {
  const test::TempDir dir;
  for (const std::vector<hsize_t>& shape : {std::vector<hsize_t>{3, 4, 5}, std::vector<hsize_t>{301, 60, 10}}) {
    const std::size_t rows = shape[0], cols = shape[1] * shape[2];
    RowMatrix M(static_cast<Eigen::Index>(rows), static_cast<Eigen::Index>(cols));
    std::mt19937_64 rng(rows);
    std::uniform_real_distribution<double> u(-1, 1);
    for (Eigen::Index i = 0; i < M.size(); ++i) M.data()[i] = u(rng);
    MatrixSpill spill(shape, dir.path.string(), "the test set");
    CHECK(spill.shape() == shape);
    CHECK(spill.cols() == cols);
    for (std::size_t r = (rows - 1) / spill.band_rows() * spill.band_rows();; r -= spill.band_rows()) {  // last first
      spill.add_band(r, std::min(spill.band_rows(), rows - r), M.row(static_cast<Eigen::Index>(r)).data());
      if (r == 0) break;
    }
    const std::string a = dir / "a.h5", c = dir / "c.h5";
    {
      StoreWriter w(a, "test", StoreWriter::Mode::Create);
      w.write("/x", spill);
      w.commit();
    }
    {
      StoreWriter w(c, "test", StoreWriter::Mode::Create);
      w.write("/x", M, shape);
      w.commit();
    }
    CHECK(Store::open_read(a).shape("/x") == shape);
    CHECK(test::slurp(a) == test::slurp(c));
    // SpillRows: the same rows handed over 7 at a time (bands split across appends).
    MatrixSpill again(shape, dir.path.string(), "the test set");
    SpillRows in(again);
    for (std::size_t r = 0; r < rows; r += 7)
      in.append(M.row(static_cast<Eigen::Index>(r)).data(), std::min<std::size_t>(7, rows - r));
    CHECK_THROWS(in.append(M.data(), 1));  // past the last row
    in.finish();
    CHECK(again.complete());
    fs::remove(a);
    {
      StoreWriter w(a, "test", StoreWriter::Mode::Create);
      w.write("/x", again);
      w.commit();
    }
    CHECK(test::slurp(a) == test::slurp(c));
    fs::remove(a);
    fs::remove(c);
  }
  MatrixSpill short_of_rows(std::vector<hsize_t>{300, 60, 10}, dir.path.string(), "the test set");
  SpillRows some(short_of_rows);
  std::vector<double> row(600, 1.0);
  some.append(row.data(), 1);
  CHECK_THROWS_AS(some.finish(), std::logic_error);
}

TEST_CASE("fit_pca of blocks handed over one at a time: the vector fit bit for bit", "[stream][pca]") {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> nd(0, 1);
  std::vector<RowMatrix> blocks;
  for (int k = 0; k < 9; ++k) {
    RowMatrix B(5 + k * 3, 6);
    for (Eigen::Index i = 0; i < B.size(); ++i) B.data()[i] = nd(rng) * (1 + i % 6);
    blocks.push_back(B);
  }
  std::vector<const RowMatrix*> ptrs;
  for (const auto& B : blocks) ptrs.push_back(&B);
  for (Eigen::Index skip : {0, 1}) {
    const Pca a = fit_pca(ptrs, skip);
    const Pca b = fit_pca(
        [&](const PcaBlock& f) {
          for (const auto& B : blocks) f(B);
        },
        skip);
    CHECK(a.mean == b.mean);
    CHECK(a.components == b.components);
    CHECK(a.eigenvalues == b.eigenvalues);
    CHECK(a.samples == b.samples);
  }
  blocks[4](2, 3) = std::nan("");
  CHECK_THROWS_WITH(fit_pca(
                        [&](const PcaBlock& f) {
                          for (const auto& B : blocks) f(B);
                        },
                        1),
                    Catch::Contains("block 4 row 2"));
}

TEST_CASE("augment writes its postures in bands: the cycles made one by one, for any chunk",
          "[stream][augment][real]") {
  GAITFLOW_REQUIRE_DATA();
  const test::TempDir dir;
  const std::string src = test::paper_store(), whole = dir / "whole.h5", chunked = dir / "chunked.h5";
  const std::string args = " --cycles 41 --seed 5 --threads 2 --store " + src;
  REQUIRE(test::run_cli("augment" + args + " --out " + whole) == 0);
  {
    const ScopedEnv chunk("GAITFLOW_AUGMENT_CHUNK", "4");  // 4 cycles at a time: bands span chunks
    REQUIRE(test::run_cli("augment" + args + " --out " + chunked) == 0);
    CHECK(test::run_cli("augment" + args + " --out " + (dir / "x.h5")) == 0);
  }
  {
    const ScopedEnv bad("GAITFLOW_AUGMENT_CHUNK", "0");
    CHECK(test::run_cli("augment" + args + " --out " + (dir / "bad.h5")) == 2);
    CHECK(!fs::exists(dir / "bad.h5"));
  }
  // The reference: today's algorithm, every cycle in memory, rows stacked in order.
  const TrainingSet in = read_training_set(Store::open_read(src));
  const std::size_t N = 41, M = in.postures.size();
  std::vector<double> data, closing;
  std::vector<std::int64_t> offsets{0};
  for (std::size_t i = 0; i < N; ++i) {
    const RowMatrix p = augment_cycle(in.postures[i * M / N], cycle_seed(5, i), 0.2, 0.05, 0.01);
    const auto n = static_cast<std::size_t>(p.rows() - 1);
    data.insert(data.end(), p.data(), p.data() + n * kPostureDim);
    closing.insert(closing.end(), p.data() + n * kPostureDim, p.data() + (n + 1) * kPostureDim);
    offsets.push_back(offsets.back() + static_cast<std::int64_t>(n));
  }
  const Store a = Store::open_read(whole), b = Store::open_read(chunked);
  REQUIRE(offsets.back() > 3641);  // more than one band: chunks of at most 1 MiB, 3,641 postures
  CHECK(a.read_f64("/postures/data").data == data);
  CHECK(a.read_f64("/postures/closing").data == closing);
  CHECK(a.read_i64("/postures/offsets").data == offsets);
  for (const char* d : {"/postures/data", "/postures/closing"}) CHECK(same_f64(a, b, d));
  for (const char* d : {"/postures/offsets", "/cycles/start", "/cycles/stop", "/augment/source_cycle"})
    CHECK(a.read_i64(d).data == b.read_i64(d).data);
  CHECK(a.read_strings("/cycles/trial") == b.read_strings("/cycles/trial"));
  CHECK(a.shape("/postures/data") == std::vector<hsize_t>{static_cast<hsize_t>(offsets.back()), 36});
  for (const auto& e : fs::directory_iterator(dir.path))  // the spill file was unlinked at once
    CHECK(e.path().filename().string().rfind(".gaitflow-spill", 0) == std::string::npos);
}

TEST_CASE("sync --stream on stores bitwise what the in-memory path stores: sampled and exact, tiny slices",
          "[stream][sync][real]") {
  GAITFLOW_REQUIRE_DATA();
  const test::TempDir dir;
  const std::string mem = dir / "mem.h5", str = dir / "str.h5", log = dir / "log.txt";
  copy_store(test::paper_store(), mem);
  copy_store(test::paper_store(), str);
  const std::string params = " --b 8 --D 10 --mu 0.05 --threads 2";
  // One cycle a slice (cycles have > 50 postures), blocks of 5 cycles.
  const ScopedEnv slice("GAITFLOW_SYNC_SLICE_ROWS", "50"), block("GAITFLOW_SYNC_BLOCK", "5");
  const std::string sampled = params + " --median sampled --seed 4 --confidence 0.99";
  REQUIRE(test::run_cli("sync --store " + mem + sampled + " --stream off") == 0);
  // --plan says the run streams and what it will do, and writes nothing.
  const std::string plain = test::store_bytes(str);
  REQUIRE(test::run_cli("sync --store " + str + sampled + " --stream on --plan", log) == 0);
  const std::string plan = test::slurp(log);
  CHECK(plan.find("streamed (--stream on; it runs no stage graph)") != std::string::npos);
  CHECK(plan.find("X in a file beside the store") != std::string::npos);
  CHECK(plan.find("sampled median") != std::string::npos);
  CHECK(test::store_bytes(str) == plain);
  REQUIRE(test::run_cli("sync --store " + str + sampled + " --stream off --plan", log) == 0);
  CHECK(test::slurp(log).find("streamed") == std::string::npos);  // the stage graph's plan
  REQUIRE(test::run_cli("sync --store " + str + sampled + " --stream on", log) == 0);
  const std::string out = test::slurp(log);
  CHECK(out.find("wrote /sync/") != std::string::npos);
  const std::string key = out.substr(out.find("/sync/") + 6, out.find(" (F = ") - out.find("/sync/") - 6);
  CAPTURE(key);
  check_same_sync(mem, str, key);
  CHECK(Store::open_read(str).read_attr_string("/sync/" + key, "median_method") == "sampled");
  // A second run reuses the group (as the stage graph does), an exact request recomputes it.
  REQUIRE(test::run_cli("sync --store " + str + sampled + " --stream on", log) == 0);
  CHECK(test::slurp(log).find("reused /sync/") != std::string::npos);
  REQUIRE(test::run_cli("sync --store " + str + sampled + " --stream on --plan", log) == 0);
  CHECK(test::slurp(log).find("is stored and serves this request: reused") != std::string::npos);
  // Exact with the matrix kept (PCA reused from the store), one thread against two.
  const std::string exact = " --b 8 --D 10 --mu 0.05 --median exact --distances all";
  REQUIRE(test::run_cli("sync --store " + mem + exact + " --threads 2 --stream off") == 0);
  REQUIRE(test::run_cli("sync --store " + str + exact + " --threads 1 --stream on") == 0);
  check_same_sync(mem, str, key);
  CHECK(Store::open_read(str).exists("/sync/" + key + "/distance"));
  CHECK(Store::open_read(str).exists("/sync/" + key + "/row_sums"));
  // PCA fitted by the stream too (removed first) and the default F (the longest cycle).
  copy_store(test::paper_store(), mem);
  copy_store(test::paper_store(), str);
  REQUIRE(test::run_cli("sync --store " + mem + " --D 10 --threads 2 --stream off") == 0);
  REQUIRE(test::run_cli("sync --store " + str + " --D 10 --threads 2 --stream on", log) == 0);
  const std::string out2 = test::slurp(log);
  check_same_sync(mem, str, out2.substr(out2.find("/sync/") + 6, out2.find(" (F = ") - out2.find("/sync/") - 6));
  for (const auto& e : fs::directory_iterator(dir.path)) {  // no temp file is left beside the store
    const std::string name = e.path().filename().string();
    CHECK(name.rfind(".gaitflow-", 0) == std::string::npos);
    CHECK(name.find(".tmp.") == std::string::npos);
  }
}

TEST_CASE("sync --stream: bad input and what it cannot stream are errors, the store unchanged",
          "[stream][sync][errors]") {
  const test::TempDir dir;
  CHECK(test::run_cli("sync --store " + (dir / "missing.h5") + " --stream on") == 4);
  CHECK(test::run_cli("sync --store " + (dir / "missing.h5") + " --stream sometimes") != 0);
  GAITFLOW_REQUIRE_DATA();
  const std::string st = dir / "s.h5";
  copy_store(test::paper_store(), st);
  const std::string before = test::store_bytes(st);
  CHECK(test::run_cli("sync --store " + st + " --stream on --scope subject") == 2);
  CHECK(test::run_cli("sync --store " + st + " --stream on --b 40") == 2);
  CHECK(test::run_cli("sync --store " + st + " --stream on --median sampled --distances all") == 2);
  {
    const ScopedEnv bad("GAITFLOW_SYNC_BLOCK", "-3");
    CHECK(test::run_cli("sync --store " + st + " --stream on --D 10") == 2);
  }
  CHECK(test::store_bytes(st) == before);
  // auto keeps the in-memory path for the paper set (far below kStreamAboveBytes).
  SyncOptions o;
  o.store = st;
  const Store in = Store::open_read(st);
  const SyncParams p = resolve_sync_params(in, o.params, 2, false, true);
  CHECK(!sync_streams(o, in, p));
  o.stream = SyncStream::On;
  CHECK(sync_streams(o, in, p));
  o.params.scope = SyncScope::Subject;
  CHECK_THROWS_AS(sync_streams(o, in, resolve_sync_params(in, o.params, 2, false, true)), UsageError);
  o.stream = SyncStream::Auto;
  CHECK(!sync_streams(o, in, resolve_sync_params(in, o.params, 2, false, true)));
}
