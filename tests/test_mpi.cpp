// Distributed runs (-DGAITFLOW_WITH_MPI=ON): `mpirun -np 2` gives the single-process store bit
// for bit, and a rank that throws or is killed ends the job with the store unchanged.
// Everything stays on loopback; CI runs as root, hence the OMPI_ALLOW_RUN_AS_ROOT variables.
#include <filesystem>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "engine/store.hpp"
#include "tests_common.hpp"

namespace fs = std::filesystem;
using namespace gaitflow;

namespace {

/// Runs `mpirun -np K gaitflow args` (with `env` in front); returns its exit status.
int run_mpi(int K, const std::string& args, const std::string& log, const std::string& env = "") {
  const std::string cmd =
      "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1 " + env + " " +
      GAITFLOW_MPIEXEC +
      " --oversubscribe --mca btl self,vader,tcp --mca btl_tcp_if_include lo "
      "--mca oob_tcp_if_include lo -np " +
      std::to_string(K) + " " + GAITFLOW_BINARY + " " + args + " >" + log + " 2>&1";
  const int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

struct PaperStore {
  test::TempDir dir;
  std::string ingested = dir / "ingested.h5", log = dir / "log";
  PaperStore() {
    copy_store(test::shared_paper_store(), ingested);
  }
  /// A copy as `<name>/store.h5`: every copy has the same file name, so that their roots (which
  /// name their parts after it) compare byte for byte.
  std::string copy(const std::string& name) const {
    std::filesystem::create_directories(dir.path / name);
    const std::string p = dir / (name + "/store.h5");
    copy_store(ingested, p);
    return p;
  }
};

}  // namespace

TEST_CASE("mpirun -np 2 sync writes the single-process store bit for bit", "[mpi]") {
  GAITFLOW_REQUIRE_DATA();
  PaperStore ps;
  for (const std::string scope : {"all", "subject"}) {
    const std::string one = ps.copy("one.h5"), two = ps.copy("two.h5");
    REQUIRE(test::run_cli("sync --store " + one + " --scope " + scope + " --threads 1") == 0);
    INFO(test::slurp(ps.log));
    REQUIRE(run_mpi(2, "sync --store " + two + " --scope " + scope + " --threads 1", ps.log) == 0);
    CHECK(test::slurp(ps.log).find("median of") != std::string::npos);  // rank 0 printed the results once
    CHECK(test::store_bytes(one) == test::store_bytes(two));
  }
  const std::string three = ps.copy("three.h5"), one = ps.copy("one.h5");
  REQUIRE(test::run_cli("sync --store " + one + " --D 25") == 0);
  REQUIRE(run_mpi(3, "sync --store " + three + " --D 25", ps.log) == 0);  // K does not divide the blocks
  CHECK(test::store_bytes(one) == test::store_bytes(three));
  // Without the matrix (--distances none) the ranks are dealt bands of rows and send their row
  // sums only: the same stored median, row sums and sets, and no /distance.
  const std::string none1 = ps.copy("none1.h5"), none3 = ps.copy("none3.h5");
  REQUIRE(test::run_cli("sync --store " + none1 + " --D 25 --distances none --threads 2") == 0);
  REQUIRE(run_mpi(3, "sync --store " + none3 + " --D 25 --distances none --threads 1", ps.log,
                  "GAITFLOW_DEBUG=1") == 0);
  INFO(test::slurp(ps.log));
  CHECK(test::slurp(ps.log).find("all-pairs row sums") != std::string::npos);
  CHECK(test::store_bytes(none1) == test::store_bytes(none3));
  const Store st = Store::open_read(none3);
  bool found = false;
  for (const auto& key : st.list("/sync")) {
    found = true;
    CHECK_FALSE(st.exists("/sync/" + key + "/distance"));
    CHECK(st.exists("/sync/" + key + "/row_sums"));
  }
  CHECK(found);
}

TEST_CASE("A rank that throws or is killed ends the job, the store is unchanged and a rerun works", "[mpi]") {
  GAITFLOW_REQUIRE_DATA();
  PaperStore ps;
  const std::string store = ps.copy("s.h5"), before = test::store_bytes(store);

  CHECK(run_mpi(2, "sync --store " + store, ps.log, "GAITFLOW_FAULT=1:throw:all-pairs") != 0);
  const std::string out = test::slurp(ps.log);
  CHECK(out.find("rank 1 of 2: error: fault injected") != std::string::npos);
  CHECK(out.find("it held all-pairs blocks (chunks of 8 drawn from rank 0's counter)") != std::string::npos);
  CHECK(test::store_bytes(store) == before);

  CHECK(run_mpi(2, "sync --store " + store, ps.log, "GAITFLOW_FAULT=1:kill:all-pairs") != 0);
  CHECK(test::slurp(ps.log).find("rank 1") != std::string::npos);  // mpirun names the dead rank
  CHECK(test::store_bytes(store) == before);

  REQUIRE(run_mpi(2, "sync --store " + store, ps.log) == 0);
  const std::string one = ps.copy("one.h5");
  REQUIRE(test::run_cli("sync --store " + one) == 0);
  CHECK(test::store_bytes(store) == test::store_bytes(one));
}

TEST_CASE("mpirun -np 2 sweep gives the single-process table and results, a killed rank changes nothing",
          "[mpi][sweep]") {
  GAITFLOW_REQUIRE_DATA();
  PaperStore ps;
  const std::string grid = " --grid 'mu=0.02,0.05 D=20,30 alpha=0,1 d=5' --threads 1 --keep-tests --keep-syncs";
  const std::string one = ps.copy("one.h5"), two = ps.copy("two.h5");
  REQUIRE(test::run_cli("sweep --store " + one + grid) == 0);

  // The committed store: the root and the parts it had. A failed run may leave part files that
  // no root names (the ranks stage theirs before rank 0 commits); the next writer removes them.
  const auto parts = [](const std::string& store) {
    std::map<std::string, std::string> out;
    for (const auto& e : fs::directory_iterator(store + ".parts")) out[e.path().filename().string()] = test::slurp(e.path());
    return out;
  };
  const std::string root = test::slurp(two);
  const auto parts_before = parts(two);
  const auto unchanged = [&] {
    const auto now = parts(two);
    for (const auto& [name, bytes] : parts_before)
      if (!now.count(name) || now.at(name) != bytes) return false;
    return test::slurp(two) == root;
  };
  CHECK(run_mpi(2, "sweep --store " + two + grid, ps.log, "GAITFLOW_FAULT=1:kill:sweep") != 0);
  CHECK(unchanged());
  CHECK(parts(two).size() > parts_before.size());  // rank 1 had staged its parts: orphans now
  CHECK(run_mpi(2, "sweep --store " + two + grid, ps.log, "GAITFLOW_FAULT=0:throw:sweep") != 0);
  CHECK(test::slurp(ps.log).find("rank 0 of 2: error: fault injected") != std::string::npos);
  CHECK(unchanged());

  // What the killed ranks left (their root copies) goes with a later sweep, once their pids are
  // gone; the successful run leaves nothing of its own, and no orphan part.
  std::set<std::string> left;
  for (const auto& e : fs::directory_iterator(fs::path(two).parent_path())) left.insert(e.path().filename().string());
  REQUIRE(run_mpi(2, "sweep --store " + two + grid + " --progress json", ps.log, "GAITFLOW_DEBUG=1") == 0);
  const std::string out = test::slurp(ps.log);
  INFO(out);
  CHECK(out.find("(id /sweeps/") != std::string::npos);
  // Rank 0 reports every point once: its own as it stages them, the other rank's after the commit.
  std::set<std::string> indices;
  for (std::size_t at = out.find("{\"event\": \"point\""); at != std::string::npos;
       at = out.find("{\"event\": \"point\"", at + 1)) {
    const std::size_t k = out.find("\"point\": ", at);
    REQUIRE(k != std::string::npos);
    indices.insert(out.substr(k + 9, out.find_first_of(",}", k) - k - 9));
  }
  CHECK(indices.size() == 8);
  // What each rank sent rank 0 (GAITFLOW_DEBUG): the names of its parts and its rows, not results.
  CHECK(out.find("rank 1 of 2: sweep: ") != std::string::npos);
  for (const auto& e : fs::directory_iterator(fs::path(two).parent_path())) {
    const std::string name = e.path().filename().string();
    INFO(name);
    CHECK((name.find(".tmp.") == std::string::npos || left.count(name) > 0));
  }
  CHECK(parts(two).size() == parts(one).size());  // the orphans are gone, every unit linked once

  const Store a = Store::open_read(one), b = Store::open_read(two);
  REQUIRE(a.list("/sweeps") == b.list("/sweeps"));
  const std::string table = "/sweeps/" + a.list("/sweeps").front();
  for (const char* col : {"mu", "alpha", "accuracy", "mean_class_accuracy"})
    CHECK(a.read_f64(table + "/" + col).data == b.read_f64(table + "/" + col).data);
  CHECK(a.read_i64(table + "/tests").data == b.read_i64(table + "/tests").data);
  CHECK(a.read_strings(table + "/identify_key") == b.read_strings(table + "/identify_key"));
  for (const std::string top : {"/identify", "/sync", "/models"}) CHECK(a.list(top) == b.list(top));
  for (const auto& key : a.list("/identify")) {
    const std::string g = "/identify/" + key;
    CHECK(a.read_i32(g + "/predicted").data == b.read_i32(g + "/predicted").data);
    CHECK(a.read_f64(g + "/score").data == b.read_f64(g + "/score").data);
    CHECK(a.read_attr_string(g, "ingest_id") == b.read_attr_string(g, "ingest_id"));
  }
  for (const auto& key : a.list("/sync"))
    for (const auto& set : a.list("/sync/" + key))
      CHECK(a.read_f64("/sync/" + key + "/" + set + "/synchronized").data ==
            b.read_f64("/sync/" + key + "/" + set + "/synchronized").data);
}
