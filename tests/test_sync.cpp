// The synchronisation pipeline (method.md §4–§7) on the real paper set, through the CLI and the store.
#include <hdf5.h>

#include <fstream>
#include <iterator>

#include "engine/store.hpp"
#include "nodes/dsi.hpp"
#include "pipelines/sync.hpp"
#include "tests_common.hpp"

using namespace gaitflow;
namespace fs = std::filesystem;
using test::slurp;

namespace {

std::vector<hsize_t> h5_dims(hid_t f, const std::string& name) {
  hid_t d = H5Dopen2(f, name.c_str(), H5P_DEFAULT);
  REQUIRE(d >= 0);
  hid_t s = H5Dget_space(d);
  std::vector<hsize_t> dims(static_cast<std::size_t>(H5Sget_simple_extent_ndims(s)));
  H5Sget_simple_extent_dims(s, dims.data(), nullptr);
  H5Sclose(s);
  H5Dclose(d);
  return dims;
}

}  // namespace

TEST_CASE("sync on the paper set satisfies the store contract (plain HDF5 C API)", "[sync][store][real]") {
  GAITFLOW_REQUIRE_DATA();
  const std::string store = test::paper_store();
  REQUIRE(test::run_cli("sync --store " + store + " --b 10 --mu 0.05 --D 30 --threads 2") == 0);
  std::string key;
  hsize_t N = 0, F = 0;
  {
    const Store s = Store::open_read(store);
    N = static_cast<hsize_t>(s.shape("/cycles/start")[0]);
    const auto keys = s.list("/sync");
    REQUIRE(!keys.empty());
    for (const auto& k : keys)
      if (s.read_attr_i64("/sync/" + k, "D") == 30) key = k;
    REQUIRE(!key.empty());
    const std::string g = "/sync/" + key;
    CHECK(s.read_attr_i64(g, "b") == 10);
    CHECK(s.read_attr_double(g, "mu") == 0.05);
    CHECK(s.read_attr_string(g, "boundary") == "cyclic");
    CHECK(s.read_attr_string(g, "scope") == "all");
    F = static_cast<hsize_t>(s.read_attr_i64(g, "F"));
    // F defaults to the longest training cycle.
    const auto a = s.read_i64("/cycles/start").data, z = s.read_i64("/cycles/stop").data;
    std::int64_t longest = 0;
    for (std::size_t i = 0; i < a.size(); ++i) longest = std::max(longest, z[i] - a[i]);
    CHECK(static_cast<std::int64_t>(F) == longest);

    // Explained variance sums to 1 and is sorted.
    const auto evr = s.read_f64("/pca/explained_variance_ratio").data;
    REQUIRE(evr.size() == 36);
    double sum = 0;
    for (std::size_t k = 0; k < evr.size(); ++k) {
      sum += evr[k];
      if (k) CHECK(evr[k] <= evr[k - 1]);
    }
    CHECK(sum == Approx(1.0).epsilon(1e-12));

    // The median is the argmin of the row sums; its disparity row is zero; the diagonal is 0.
    const RowMatrix dist = s.read_matrix(g + "/distance");
    const std::int64_t med = s.read_scalar_i64(g + "/median");
    CHECK(med == select_median(dist));
    double best = 1e300;
    std::int64_t arg = -1;
    for (Eigen::Index n = 0; n < dist.rows(); ++n) {
      CHECK(dist(n, n) == 0.0);
      const double r = dist.row(n).sum();
      if (r < best) {
        best = r;
        arg = n;
      }
    }
    CHECK(arg == med);
    CHECK(dist.minCoeff() >= 0.0);
    CHECK((dist - dist.transpose()).cwiseAbs().maxCoeff() > 0);  // not symmetric in general

    // synchronized(m, p) == resampled(m, p + disparity(m, p) mod F).
    const auto res = s.read_f64(g + "/resampled").data, syn = s.read_f64(g + "/synchronized").data;
    const auto disp = s.read_i32(g + "/disparity").data;
    for (hsize_t p = 0; p < F; ++p) CHECK(disp[static_cast<std::size_t>(med) * F + p] == 0);
    for (hsize_t m = 0; m < N; m += 5)
      for (hsize_t p = 0; p < F; p += 3) {
        const std::int64_t d = disp[m * F + p];
        CHECK(std::abs(d) <= 30);
        if (p + 1 < F) CHECK(std::abs(disp[m * F + p + 1] - d) <= 1);
        const hsize_t q = static_cast<hsize_t>((static_cast<std::int64_t>(p) + d + static_cast<std::int64_t>(F)) %
                                               static_cast<std::int64_t>(F));
        for (hsize_t k = 0; k < 10; ++k) CHECK(syn[(m * F + p) * 10 + k] == res[(m * F + q) * 10 + k]);
      }
    // The path's end constraint.
    for (hsize_t m = 0; m < N; ++m) CHECK(disp[m * F + F - 1] == 0);
  }
  // Shapes as h5py sees them.
  hid_t f = H5Fopen(store.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  REQUIRE(f >= 0);
  const std::string g = "/sync/" + key;
  CHECK(h5_dims(f, "/pca/mean") == std::vector<hsize_t>{36});
  CHECK(h5_dims(f, "/pca/components") == std::vector<hsize_t>{36, 36});
  CHECK(h5_dims(f, g + "/cycles") == std::vector<hsize_t>{N});
  CHECK(h5_dims(f, g + "/resampled") == std::vector<hsize_t>{N, F, 10});
  CHECK(h5_dims(f, g + "/synchronized") == std::vector<hsize_t>{N, F, 10});
  CHECK(h5_dims(f, g + "/distance") == std::vector<hsize_t>{N, N});
  CHECK(h5_dims(f, g + "/disparity") == std::vector<hsize_t>{N, F});
  CHECK(h5_dims(f, g + "/median").empty());
  H5Fclose(f);
}

TEST_CASE("read_training_set in slices of cycles gives the postures of the whole read", "[sync][store][real]") {
  GAITFLOW_REQUIRE_DATA();
  const Store st = Store::open_read(test::paper_store());
  const RowMatrix data = st.read_matrix("/postures/data"), closing = st.read_matrix("/postures/closing");
  const auto offsets = st.read_i64("/postures/offsets").data;
  // 1 row: a slice per cycle; 1000 rows: several cycles a slice; 0 (the default): slices of 4096
  // rows into one reused buffer; 2^20: one slice.
  for (std::int64_t slice : {std::int64_t{1}, std::int64_t{1000}, std::int64_t{0}, std::int64_t{1} << 20}) {
    CAPTURE(slice);
    const TrainingSet t = read_training_set(st, slice);
    REQUIRE(t.postures.size() + 1 == offsets.size());
    int longest = 0;
    for (std::size_t i = 0; i < t.postures.size(); ++i) {
      const Eigen::Index a = offsets[i], n = offsets[i + 1] - offsets[i];
      REQUIRE(t.postures[i].rows() == n + 1);
      CHECK(t.postures[i].topRows(n) == data.middleRows(a, n));
      CHECK(t.postures[i].row(n) == closing.row(static_cast<Eigen::Index>(i)));
      longest = std::max(longest, static_cast<int>(n));
    }
    CHECK(t.longest == longest);
    CHECK(t.subject == st.read_i32("/cycles/subject").data);
  }
}

TEST_CASE("sync --scope subject writes one synchronised set per subject", "[sync][real]") {
  GAITFLOW_REQUIRE_DATA();
  const std::string store = test::paper_store();
  REQUIRE(test::run_cli("sync --store " + store + " --scope subject --D 25") == 0);
  const Store s = Store::open_read(store);
  std::string g;
  for (const auto& k : s.list("/sync"))
    if (s.read_attr_string("/sync/" + k, "scope") == "subject" && s.read_attr_i64("/sync/" + k, "D") == 25)
      g = "/sync/" + k;
  REQUIRE(!g.empty());
  const auto subjects = s.list(g);
  CHECK(subjects == std::vector<std::string>{"02", "05", "07", "08", "12", "16", "35", "38", "39", "43", "49", "55"});
  const auto subj = s.read_i32("/cycles/subject").data;
  std::size_t total = 0;
  for (const auto& ss : subjects) {
    const auto rows = s.read_i64(g + "/" + ss + "/cycles").data;
    total += rows.size();
    for (auto r : rows) CHECK(subj[static_cast<std::size_t>(r)] == std::stoi(ss));
    const RowMatrix dist = s.read_matrix(g + "/" + ss + "/distance");
    CHECK(s.read_scalar_i64(g + "/" + ss + "/median") == select_median(dist));
  }
  CHECK(total == subj.size());
}

TEST_CASE("sync gives the same distance matrix, bitwise, for --threads 1 and 2", "[sync][determinism][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string a = tmp / "a.h5", b = tmp / "b.h5";
  copy_store(test::paper_store(), a);
  copy_store(test::paper_store(), b);
  REQUIRE(test::run_cli("sync --store " + a + " --D 15 --threads 1 --force") == 0);
  REQUIRE(test::run_cli("sync --store " + b + " --D 15 --threads 2 --force") == 0);
  const Store sa = Store::open_read(a), sb = Store::open_read(b);
  std::string key;
  for (const auto& k : sa.list("/sync"))
    if (sa.read_attr_i64("/sync/" + k, "D") == 15) key = k;
  REQUIRE(!key.empty());
  const auto da = sa.read_f64("/sync/" + key + "/distance").data, db = sb.read_f64("/sync/" + key + "/distance").data;
  REQUIRE(da.size() == db.size());
  CHECK(std::memcmp(da.data(), db.data(), da.size() * sizeof(double)) == 0);
  CHECK(sa.read_f64("/sync/" + key + "/synchronized").data == sb.read_f64("/sync/" + key + "/synchronized").data);
}

TEST_CASE("sync rejects bad parameters before any work and leaves the store unchanged", "[sync][errors][real]") {
  GAITFLOW_REQUIRE_DATA();
  const std::string store = test::paper_store();
  const std::string before = slurp(store);
  for (const char* bad : {"--b 0", "--b 37", "--D 500", "--D -1", "--mu -0.1", "--frames 100 --D 100",
                          "--boundary wrap", "--scope everyone", "--mu nan"}) {
    INFO(bad);
    CHECK(test::run_cli("sync --store " + store + " " + bad) == 2);
  }
  CHECK(slurp(store) == before);
  CHECK(test::run_cli("sync --store " + store + ".missing") != 0);
}

TEST_CASE("sync reuses a group whose parameters match", "[sync][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  copy_store(test::paper_store(), store);
  const std::string log = tmp / "log";
  REQUIRE(test::run_cli("sync --store " + store + " --D 12", log) == 0);
  CHECK(slurp(log).find("wrote") != std::string::npos);
  const std::string after_first = slurp(store);
  REQUIRE(test::run_cli("sync --store " + store + " --D 12", log) == 0);
  CHECK(slurp(log).find("reused") != std::string::npos);
  CHECK(slurp(store) == after_first);
}
