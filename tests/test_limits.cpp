// Limits of the command line (review 2026-12-15, section 4 and D6, D8, D9, D13): every bad value is
// a usage error (exit 2) with a short message, before any work and with the store unchanged.
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include <oneapi/tbb/global_control.h>

#include "engine/graph.hpp"
#include "engine/store.hpp"
#include "pipelines/stages.hpp"
#include "pipelines/sweep.hpp"
#include "pipelines/sync.hpp"
#include "synthetic_store.hpp"
#include "tests_common.hpp"

using namespace gaitflow;
namespace fs = std::filesystem;
using test::slurp;

namespace {

/// Subject 10+s gets `per_subject` noisy cycles of gait style styles[s] (one trial per cycle).
void write_synthetic_store(const std::string& path, const std::vector<double>& styles, int per_subject, double noise) {
  test::write_styled_store(path, styles, per_subject, noise, 11, 1);
}

/// Small parameters, so that the synthetic store's commands take a fraction of a second.
const std::string kSync = " --b 6 --D 8";
const std::string kIdentify = kSync + " --d 6 --exclude ''";

bool contains(const std::string& text, const std::string& needle) { return text.find(needle) != std::string::npos; }

/// Most tests' set-up: a temp dir with the synthetic store s.h5 (3 subjects x 3 cycles, noise
/// 0.02) and a log file beside it.
struct SyntheticStore {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5", log = tmp / "log";
  SyntheticStore() { write_synthetic_store(store, {0.0, 0.6, 1.2}, 3, 0.02); }
};

}  // namespace

TEST_CASE_METHOD(SyntheticStore,
                 "CLI: --threads outside 0..4096 is a usage error with a one-line message, on every command",
                 "[cli][threads][errors]") {
  const std::string before = slurp(store);
  const std::vector<std::string> commands = {
      "sync --store " + store + kSync,
      "train --store " + store + kSync + " --d 6",
      "analyze --store " + store + kSync + " --d 6 --cycles 10_01:0,11_01:0",
      "identify --store " + store + kIdentify,
      "sweep --store " + store + " --grid 'b=6 D=8 d=6' --exclude ''",
      "augment --store " + store + " --cycles 4 --out " + (tmp / "aug.h5"),
      "ingest --store " + (tmp / "new.h5") + " --data " + tmp.path.string() + " --trials 10_01"};
  for (const auto& cmd : commands)
    for (const char* bad : {"100000", "70000", "4097", "-1"}) {
      INFO(cmd << " --threads " << bad);
      CHECK(test::run_cli(cmd + " --threads " + bad, log) == 2);
      const std::string out = slurp(log);
      CHECK(contains(out, "--threads must be in 0..4096 (0 = all cores)"));
      CHECK(out.size() < 400);  // no 300-digit range
    }
  // paper runs everything: only the values the old parser already refused are tried on it.
  CHECK(test::run_cli("paper --out " + (tmp / "paper") + " --threads -1", log) == 2);
  CHECK(contains(slurp(log), "--threads must be in 0..4096"));
  CHECK(slurp(store) == before);
  CHECK(!fs::exists(tmp / "aug.h5"));
  CHECK(!fs::exists(tmp / "new.h5"));
}

TEST_CASE("CLI: --threads above the cores runs as many as the cores: one note, no oneTBB warning, same results",
          "[cli][threads]") {
  test::TempDir tmp;
  const std::string a = tmp / "a.h5", b = tmp / "b.h5", log = tmp / "log";
  write_synthetic_store(a, {0.0, 0.6, 1.2}, 3, 0.02);
  copy_store(a, b);
  const int more = hardware_threads() + 3;
  REQUIRE(test::run_cli("sync --store " + a + kSync + " --threads 1", log) == 0);
  REQUIRE(test::run_cli("sync --store " + b + kSync + " --threads " + std::to_string(more), log) == 0);
  const std::string out = slurp(log);
  CHECK(!contains(out, "TBB"));
  CHECK(contains(out, "--threads " + std::to_string(more) + ": this machine runs " +
                          std::to_string(hardware_threads()) + " threads at once"));
  const Store sa = Store::open_read(a), sb = Store::open_read(b);
  REQUIRE(sa.list("/sync").size() == 1);
  const std::string key = "/sync/" + sa.list("/sync").front();
  CHECK(sa.read_f64(key + "/distance").data == sb.read_f64(key + "/distance").data);
  CHECK(sa.read_f64(key + "/synchronized").data == sb.read_f64(key + "/synchronized").data);
  // The sweep and identification (nested arenas, a global_control) are as quiet.
  REQUIRE(test::run_cli(
              "sweep --store " + b + " --grid 'b=6 D=8 d=6 alpha=0,1' --exclude '' --threads " + std::to_string(more),
              log) == 0);
  CHECK(!contains(slurp(log), "TBB"));
  CHECK(effective_threads(0) == hardware_threads());
  CHECK(effective_threads(more) == hardware_threads());
  CHECK(effective_threads(1) == 1);
}

TEST_CASE_METHOD(SyntheticStore,
                 "CLI: --frames above 10000 is a usage error before any work, on every command that takes it",
                 "[cli][frames][errors]") {
  const std::string before = slurp(store);
  for (const std::string cmd : {"sync --store " + store + kSync, "train --store " + store + kSync + " --d 6",
                                "analyze --store " + store + kSync + " --d 6 --cycles 10_01:0,11_01:0",
                                "identify --store " + store + kIdentify})
    for (const char* F : {"100000", "10001"}) {
      INFO(cmd << " --frames " << F);
      CHECK(test::run_cli(cmd + " --frames " + F, log) == 2);
      CHECK(contains(slurp(log), "--frames must be at most 10000 (got " + std::string(F) + ")"));
    }
  CHECK(test::run_cli("sweep --store " + store + " --grid 'b=6 D=8 d=6 F=45,10001' --exclude ''", log) == 2);
  CHECK(contains(slurp(log), "--frames must be at most 10000"));
  CHECK(slurp(store) == before);
}

TEST_CASE_METHOD(SyntheticStore,
                 "CLI: --frames whose estimated memory exceeds the limit is refused, naming the estimate and the limit",
                 "[cli][frames][errors]") {
  const std::string before = slurp(store);
  // 9 cycles at F = 3000, b = 6 with one thread: 8 x (6 x 9 x 3000 x 6 + ...) + 8 x 3000 x 3056, about 81 MB.
  SyncParams p;
  p.b = 6;
  p.D = 8;
  p.F = 3000;
  const double need = sync_memory_estimate(p, 9, 1);
  CHECK(need > 8.0 * 3000 * 3000);
  CHECK(need < 1e8);
  CHECK(sync_memory_estimate(p, 9, 2) > need);
  const auto run_env = [&](const std::string& env, const std::string& args) {
    const std::string cmd = env + " " + GAITFLOW_BINARY + " " + args + " >" + log + " 2>&1";
    const int rc = std::system(cmd.c_str());
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  };
  for (const std::string cmd : {"sync --store " + store + kSync, "identify --store " + store + kIdentify,
                                "sweep --store " + store + " --grid 'b=6 D=8 d=6 F=3000' --exclude ''"}) {
    INFO(cmd);
    const std::string frames = cmd.rfind("sweep", 0) == 0 ? "" : " --frames 3000";
    CHECK(run_env("GAITFLOW_MEMORY_LIMIT=50e6", cmd + frames + " --threads 1") == 2);
    const std::string out = slurp(log);
    CHECK(contains(out, "needs about 81 MB of memory"));
    CHECK(contains(out, "more than the 50 MB allowed"));
  }
  CHECK(run_env("GAITFLOW_MEMORY_LIMIT=lots", "sync --store " + store + kSync) == 2);
  CHECK(slurp(store) == before);
  CHECK(run_env("GAITFLOW_MEMORY_LIMIT=200e6", "sync --store " + store + kSync + " --frames 3000 --threads 1") == 0);
  CHECK(memory_limit() > 1e8);  // 3/4 of this machine's memory
}

TEST_CASE("CLI: --alpha above 1e300 is a usage error, at 1e300 every test still names an eligible subject",
          "[cli][alpha][errors]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5", log = tmp / "log";
  // Noisy cycles: the direction term sums to well below -1 over a cycle, so alpha = 1.7e308 made
  // every score -inf and the run ended in `internal error: map::at` (review D9).
  write_synthetic_store(store, {0.0, 0.6, 1.2}, 3, 0.3);
  REQUIRE(test::run_cli("sync --store " + store + kSync + " --scope subject") == 0);
  const std::string before = slurp(store);
  for (const char* alpha : {"1.7e308", "1e308", "1e301"}) {
    INFO(alpha);
    CHECK(test::run_cli("identify --store " + store + kIdentify + " --alpha " + alpha, log) == 2);
    CHECK(contains(slurp(log), "--alpha must be a finite number in 0..1e300 (got "));
    CHECK(test::run_cli("sweep --store " + store + " --grid 'b=6 D=8 d=6 alpha=1," + alpha + "' --exclude ''", log) ==
          2);
    CHECK(contains(slurp(log), "--alpha must be a finite number in 0..1e300"));
  }
  CHECK(slurp(store) == before);
  for (const char* protocol : {"fullcycle", "subseq-all"}) {
    INFO(protocol);
    REQUIRE(test::run_cli("identify --store " + store + kIdentify + " --alpha 1e300 --protocol " + protocol, log) == 0);
    CHECK(contains(slurp(log), "accuracy"));
  }
  const Store st = Store::open_read(store);
  for (const auto& key : st.list("/identify")) {
    INFO(key);
    for (int s : st.read_i32("/identify/" + key + "/predicted").data) CHECK((s >= 10 && s <= 12));
    for (double v : st.read_f64("/identify/" + key + "/score").data) CHECK(std::isfinite(v));
  }
}

TEST_CASE_METHOD(SyntheticStore, "CLI: identify --reject-below needs a finite number", "[cli][query][errors]") {
  GAITFLOW_REQUIRE_DATA();
  const std::string query = test::data_dir() + "/asfamc/07/07_01.amc";
  REQUIRE(fs::exists(query));
  const std::string before = slurp(store);
  for (const char* bad : {"nan", "inf", "-inf", "NaN"}) {
    INFO(bad);
    CHECK(test::run_cli("identify --store " + store + kIdentify + " --query " + query + " --reject-below " + bad,
                        log) == 2);
    CHECK(contains(slurp(log), "--reject-below must be a finite number"));
  }
  CHECK(slurp(store) == before);
  REQUIRE(test::run_cli("identify --store " + store + kIdentify + " --query " + query + " --reject-below 1e9", log) ==
          0);
  CHECK(contains(slurp(log), "trial 07_01: unknown"));
}

TEST_CASE_METHOD(SyntheticStore, "CLI: a sweep of more than 1000 points to compute needs --yes, --grid '' is refused",
                 "[cli][sweep][errors]") {
  const std::string before = slurp(store);
  CHECK(test::run_cli("sweep --store " + store + " --grid 'b=6 D=8 d=6 mu=0:1:0.01 alpha=0:9:1' --exclude ''", log) ==
        2);
  std::string out = slurp(log);
  CHECK(contains(out, "sweep: 1010 points to compute (of 1010), estimated "));
  CHECK(contains(out, "needs --yes"));
  for (const char* grid : {"", " ", "\t"}) {
    INFO("'" << grid << "'");
    CHECK(test::run_cli("sweep --store " + store + " --grid '" + grid + "' --exclude ''", log) == 2);
    CHECK(contains(slurp(log), "--grid is empty"));
  }
  CHECK(slurp(store) == before);
  // A small sweep prints its size and estimate first, and --yes is accepted.
  REQUIRE(test::run_cli("sweep --store " + store + " --grid 'b=6 D=8 d=6 mu=0,0.05 alpha=0,1' --exclude '' --yes",
                        log) == 0);
  out = slurp(log);
  CHECK(contains(out, "sweep: 4 points: 4 to compute (0 stored), 2 synchronisations; estimated "));
  CHECK(out.find("sweep: 4 points:") < out.find("(id /sweeps/"));
}

TEST_CASE("Kernels timed ahead give the plan its costs, also without a worker thread", "[sweep][estimate]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_synthetic_store(store, {0.0, 0.6, 1.2}, 3, 0.02);
  const Store in = Store::open_read(store);
  SyncParams p;
  p.b = 6;
  p.D = 8;
  p = resolve_frames(in, p);
  REQUIRE(p.F > p.D);
  for (const std::size_t threads : {std::size_t{1}, std::size_t{2}}) {
    INFO(threads << " threads");
    // One thread: no worker takes the timing task, kernel_cost's wait runs it (no deadlock).
    const oneapi::tbb::global_control limit(oneapi::tbb::global_control::max_allowed_parallelism, threads);
    StagePlan plan;
    Stages st(plan, in, true, {p, p});
    const KernelCost k = st.kernel_cost(p);
    CHECK(k.dist > 0);
    CHECK(k.path > 0);
    CHECK(k.window > 0);
    CHECK(st.kernel_cost(p).dist == k.dist);  // timed once
    SyncParams q = p;
    q.D = 5;  // not timed ahead: timed when asked
    CHECK(st.kernel_cost(q).dist > 0);
    Stages unused(plan, in, true, {p});  // never asked: its destructor waits for the task
    Stages none(plan, in, false, {p});   // no estimate: nothing timed, zero costs
    CHECK(none.kernel_cost(p).dist == 0);
  }
}

TEST_CASE("The sweep estimate leaves out what the store holds, over an hour needs --yes", "[sweep][estimate]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_synthetic_store(store, {0.0, 0.6, 1.2}, 3, 0.02);
  SweepOptions o;
  o.store = store;
  o.grid = parse_grid("mu=0,0.05 alpha=0,1");
  o.base_sync.b = 6;
  o.base_sync.D = 8;
  o.base.d = 6;
  o.base.exclude = {};
  o.threads = 1;
  const std::string before = slurp(store);
  const SweepEstimate e = estimate_sweep(o);
  CHECK(slurp(store) == before);
  CHECK(e.points == 4);
  CHECK(e.to_compute == 4);
  CHECK(e.syncs == 2);
  CHECK(e.workers == 1);
  CHECK(e.seconds > 0);
  CHECK(e.seconds < 60);
  const SweepSummary s = run_sweep(o);
  REQUIRE(s.rows.size() == 4);
  const SweepEstimate again = estimate_sweep(o);
  CHECK(again.to_compute == 0);
  CHECK(again.syncs == 0);
  CHECK(again.seconds == 0);
  o.grid = parse_grid("mu=0,0.05,0.1 alpha=0,1");  // a resumed, larger sweep: only the new points count
  const SweepEstimate more = estimate_sweep(o);
  CHECK(more.points == 6);
  CHECK(more.to_compute == 2);
  CHECK(more.syncs == 1);
  CHECK(more.seconds > 0);
  CHECK(estimate_sweep(o, 2).workers == 2);
  o.keep_syncs = true;  // the new synchronisation is then written too
  CHECK(estimate_sweep(o).seconds > more.seconds);

  SweepEstimate big;
  big.points = big.to_compute = 10;
  big.seconds = 2 * kConfirmSeconds;
  CHECK_THROWS_WITH(check_sweep_size(big, false), Catch::Contains("estimated 2:00:00") && Catch::Contains("--yes"));
  CHECK_NOTHROW(check_sweep_size(big, true));
  big.seconds = 10;
  CHECK_NOTHROW(check_sweep_size(big, false));
  big.to_compute = kConfirmPoints + 1;
  CHECK_THROWS_AS(check_sweep_size(big, false), UsageError);
}
