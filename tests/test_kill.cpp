// kill -9 at several points of ingest and sync (in memory and streamed): the store is always either exactly what it was
// before the command or exactly what a complete run gives (the root byte for byte; the parts it
// names never change), and the next command runs (the lock dies with its holder). The sweep's
// kill-and-resume test is in test_sweep.cpp.
#include <chrono>
#include <filesystem>
#include <string>
#include <vector>

#include "engine/store.hpp"
#include "tests_common.hpp"

using namespace gaitflow;
namespace fs = std::filesystem;

namespace {

double run_timed(const std::string& args) {
  const auto t0 = std::chrono::steady_clock::now();
  REQUIRE(test::run_cli(args) == 0);
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

/// Starts `gaitflow args`, kills it with SIGKILL after `delay` seconds; returns its exit status
/// as the shell reports it (137 = killed, 0 = it finished first).
int run_and_kill(const std::string& args, double delay, const std::string& dir) {
  const std::string rc_file = (fs::path(dir) / "rc").string();
  char d[32];
  std::snprintf(d, sizeof d, "%.3f", delay);
  const std::string cmd = "sh -c '" + std::string(GAITFLOW_BINARY) + " " + args + " >/dev/null 2>&1 & p=$!; sleep " +
                          d + "; kill -9 $p 2>/dev/null; wait $p; echo $? >" + rc_file + "'";
  REQUIRE(std::system(cmd.c_str()) == 0);
  return std::stoi(test::slurp(rc_file));
}

struct KillCount {
  int points = 0, killed = 0, readable = 0;
};

/// For each fraction f of the command's full run time: restore `baseline`, run and kill at f*T,
/// check the store is the baseline or the complete result, then that the next run completes.
KillCount kill_points(const std::string& store, const std::string& baseline, const std::string& args,
                      const std::string& dir) {
  copy_store(baseline, store);
  // The root's bytes (a store of parts: the root names its parts, which open_read checks are all
  // there; committed parts never change).
  const std::string before = test::slurp(store);
  const double T = run_timed(args);
  const std::string complete = test::slurp(store);
  REQUIRE(complete != before);
  KillCount c;
  for (double f : {0.02, 0.1, 0.2, 0.35, 0.5, 0.65, 0.8, 0.95}) {
    copy_store(baseline, store);
    const int rc = run_and_kill(args, f * T, dir);
    ++c.points;
    if (rc == 137) ++c.killed;
    else CHECK(rc == 0);
    const std::string now = test::slurp(store);
    INFO(args << " killed at " << f << " of " << T << " s (exit " << rc << ")");
    CHECK((now == before || now == complete));
    try {
      const Store st = Store::open_read(store);
      CHECK(st.read_i32("/cycles/subject").data.size() > 0);
      ++c.readable;
    } catch (const std::exception& e) {
      FAIL("unreadable store after kill: " << e.what());
    }
    for (const auto& e : fs::directory_iterator(dir))  // what a killed writer leaves: its temp file
      if (e.path().filename().string().rfind(fs::path(store).filename().string() + ".tmp.", 0) == 0)
        fs::remove(e.path());
  }
  // The killed holders' locks are gone: the same command runs and gives the complete result.
  copy_store(baseline, store);
  REQUIRE(test::run_cli(args) == 0);
  CHECK(test::slurp(store) == complete);
  return c;
}

}  // namespace

TEST_CASE("kill -9 at several points of ingest and sync never leaves a damaged store", "[store][kill]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir dir;
  const std::string store = dir / "k.h5", small = dir / "small.h5", ingested = dir / "ingested.h5";
  const std::string data = " --data " + test::data_dir();
  // Baselines: a store of 3 trials (what ingest replaces) and one of the paper set (what sync updates).
  REQUIRE(test::run_cli("ingest --store " + small + data + " --trials 07_01,07_02,35_01") == 0);
  copy_store(test::shared_paper_store(), ingested);

  const KillCount ingest =
      kill_points(store, small, "ingest --store " + store + data + " --trials paper --threads 1", dir.path.string());
  const KillCount sync = kill_points(store, ingested, "sync --store " + store + " --threads 1", dir.path.string());
  // The streamed sync (issue 19) commits as atomically: its sets wait in unlinked spill files.
  ::setenv("GAITFLOW_SYNC_BLOCK", "16", 1);
  const KillCount streamed =
      kill_points(store, ingested, "sync --store " + store + " --threads 1 --D 10 --stream on", dir.path.string());
  ::unsetenv("GAITFLOW_SYNC_BLOCK");
  CHECK(streamed.readable == streamed.points);
  CHECK(streamed.killed >= 4);
  WARN("kill points: ingest " << ingest.points << " (" << ingest.killed << " killed mid-run), sync " << sync.points
                              << " (" << sync.killed << " killed); readable " << ingest.readable + sync.readable);
  CHECK(ingest.readable == ingest.points);
  CHECK(sync.readable == sync.points);
  CHECK(ingest.killed >= 4);  // most points land inside the run (the last ones may find it done)
  CHECK(sync.killed >= 4);
}
