// Parameter sweeps (issue 6): the grid parser, sweep tables equal to running each point alone,
// stage reuse and its counters, kill -9 / SIGINT and resume through the CLI, the kfold protocol,
// stored tables (--best, CSV).
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iterator>
#include <map>
#include <random>
#include <set>
#include <thread>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "pipelines/identify.hpp"
#include "pipelines/producer.hpp"
#include "pipelines/sweep.hpp"
#include "synthetic_store.hpp"
#include "tests_common.hpp"

using namespace gaitflow;
namespace fs = std::filesystem;

namespace {

/// A store with cycles and postures only (what identification needs): subject 10+s gets
/// `per_subject` noisy cycles of gait style styles[s]; cycle c of a subject is in trial c / 2.
void write_synthetic_store(const std::string& path, const std::vector<double>& styles, int per_subject, double noise,
                           unsigned seed = 5) {
  test::write_styled_store(path, styles, per_subject, noise, seed, 2);
}

SweepOptions sweep_options(const std::string& store, const std::string& grid, Protocol p = Protocol::FullCycle) {
  SweepOptions o;
  o.store = store;
  o.grid = parse_grid(grid);
  o.base_sync.b = 6;
  o.base_sync.D = 8;
  o.base.protocol = p;
  o.base.d = 6;
  o.base.repeats = 2;
  o.base.folds = 3;
  o.base.exclude = {};
  o.threads = 2;
  o.keep_syncs = true;  // the reuse tests below count the stored syncs and models
  return o;
}

/// The identification of one sweep row run alone (IdentifyOptions as the sweep builds them).
IdentifyResult run_alone(const std::string& store, const SweepOptions& so, const SweepRow& row) {
  IdentifyOptions io;
  io.store = store;
  io.sync = row.point.sync;
  io.model = so.model;
  io.params = row.point.params;
  io.threads = 1;
  return run_identify(io, false);
}

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

void copy_file(const std::string& from, const std::string& to) {
  copy_store(from, to);
}

/// The stored table of a sweep, column by column.
struct Table {
  std::vector<double> accuracy, mca, mu, alpha;
  std::vector<std::int64_t> D, d;
  std::vector<std::string> key, covariance;
};
Table read_table(const std::string& store, const std::string& key) {
  const Store s = Store::open_read(store);
  const std::string g = "/sweeps/" + key;
  Table t;
  t.accuracy = s.read_f64(g + "/accuracy").data;
  t.mca = s.read_f64(g + "/mean_class_accuracy").data;
  t.mu = s.read_f64(g + "/mu").data;
  t.alpha = s.read_f64(g + "/alpha").data;
  t.D = s.read_i64(g + "/D").data;
  t.d = s.read_i64(g + "/d").data;
  t.key = s.read_strings(g + "/identify_key");
  t.covariance = s.read_strings(g + "/covariance");
  return t;
}
void check_same_table(const Table& a, const Table& b) {
  CHECK(a.accuracy == b.accuracy);
  CHECK(a.mca == b.mca);
  CHECK(a.mu == b.mu);
  CHECK(a.alpha == b.alpha);
  CHECK(a.D == b.D);
  CHECK(a.d == b.d);
  CHECK(a.key == b.key);
  CHECK(a.covariance == b.covariance);
}

/// A CLI child process with stderr to `log`.
struct Child {
  pid_t pid = -1;
  int status = 0;
  Child(const std::vector<std::string>& args, const std::string& log) {
    std::vector<std::string> all{GAITFLOW_BINARY};
    all.insert(all.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (auto& a : all) argv.push_back(a.data());
    argv.push_back(nullptr);
    pid = ::fork();
    REQUIRE(pid >= 0);
    if (pid == 0) {  // only async-signal-safe calls until exec
      const int err = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      const int out = ::open("/dev/null", O_WRONLY);
      if (err < 0 || out < 0) ::_exit(127);
      ::dup2(out, 1);
      ::dup2(err, 2);
      ::execv(argv[0], argv.data());
      ::_exit(127);
    }
  }
  bool running() { return ::waitpid(pid, &status, WNOHANG) == 0; }
  int wait() {
    ::waitpid(pid, &status, 0);
    return status;
  }
};

std::size_t count_lines(const std::string& text, const std::string& needle) {
  std::size_t n = 0;
  for (std::size_t p = text.find(needle); p != std::string::npos; p = text.find(needle, p + 1)) ++n;
  return n;
}

/// The arguments of a fullcycle sweep of `grid` on `store`, JSON progress, two threads.
/// The interrupt tests' sweep: commits every wave of 2 points (--commit-points 2), so that points
/// are stored, and reported, while the sweep runs (by default a quick sweep is one batch).
std::vector<std::string> sweep_args(const std::string& store, const std::string& grid) {
  return {"sweep", "--store", store, "--grid", grid, "--protocol", "fullcycle", "--progress", "json", "--threads", "2",
          "--commit-points", "2"};
}

/// Runs gaitflow with `args` to its end (stderr to `log`); it must exit, not die of a signal.
/// Returns its exit code.
int run_to_exit(const std::vector<std::string>& args, const std::string& log) {
  Child child(args, log);
  const int st = child.wait();
  REQUIRE(WIFEXITED(st));
  return WEXITSTATUS(st);
}

/// Waits until `log` holds a finished point's JSON line (or `seconds` pass); true when it does.
bool wait_for_point(const std::string& log, double seconds) {
  const auto t0 = std::chrono::steady_clock::now();
  while (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() < seconds) {
    if (slurp(log).find("\"event\": \"point\"") != std::string::npos) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return false;
}

std::vector<std::string> temp_files(const std::string& store) {
  std::vector<std::string> out;
  const fs::path p(store);
  for (const auto& e : fs::directory_iterator(p.parent_path()))
    if (e.path().filename().string().rfind(p.filename().string() + ".tmp.", 0) == 0) out.push_back(e.path().string());
  return out;
}

}  // namespace

TEST_CASE("Grid parser: values, ranges, canonical order and point order", "[sweep][grid]") {
  const Grid g = parse_grid("alpha=0,1,4  mu=0:0.1:0.01 D=20:60:20 covariance=pca,action frames=100");
  REQUIRE(g.axes.size() == 5);
  CHECK(g.axes[0].name == "mu");  // canonical order, whatever order the text used
  CHECK(g.axes[1].name == "D");
  CHECK(g.axes[2].name == "F");
  CHECK(g.axes[3].name == "alpha");
  CHECK(g.axes[4].name == "covariance");
  REQUIRE(g.axes[0].numbers.size() == 11);  // inclusive of the stop within rounding
  CHECK(g.axes[0].numbers[7] == 0.07);      // rounded, not 0.07000000000000001
  CHECK(g.axes[0].numbers.back() == 0.1);
  CHECK(g.axes[1].numbers == std::vector<double>{20, 40, 60});
  CHECK(parse_grid("mu=0:0.3:0.1").axes[0].numbers == std::vector<double>{0, 0.1, 0.2, 0.3});
  CHECK(parse_grid("b=6:11:2").axes[0].numbers == std::vector<double>{6, 8, 10});
  CHECK(parse_grid("mu=0.5:0.5:1").axes[0].numbers == std::vector<double>{0.5});
  CHECK(g.points() == 11 * 3 * 1 * 3 * 2);
  CHECK(parse_grid("").points() == 1);
  CHECK(parse_grid("pca-scope=fold D=30").canonical() == "D=30 pca_scope=fold");
  // Points: the last axis varies fastest; parameters not on the grid keep the base values.
  const Grid h = parse_grid("mu=0.1,0.2 d=5,7,9");
  SyncParams bs;
  bs.b = 8;
  IdentifyParams bp;
  const SweepPoint p4 = grid_point(h, 4, bs, bp);
  CHECK(p4.sync.mu == 0.2);
  CHECK(p4.params.d == 7);
  CHECK(p4.sync.b == 8);
  CHECK(p4.sync.scope == SyncScope::Subject);
}

TEST_CASE("Group keys tell every mu and alpha apart", "[sweep][keys]") {
  // Keys once printed mu and alpha with 6 significant digits: sync --mu 0.0500001 then reused
  // the group of mu = 0.05. Now they print the shortest text that reads back exactly.
  SyncParams a;
  a.F = 167;
  CHECK(sync_key(a) == "b10_mu0.05_D40_F167_cyclic_all");  // the usual keys are unchanged
  SyncParams b = a;
  b.mu = 0.0500001;
  CHECK(sync_key(b) == "b10_mu0.0500001_D40_F167_cyclic_all");
  b.mu = std::nextafter(0.05, 1.0);
  CHECK(sync_key(b) != sync_key(a));
  IdentifyParams ia, ib;
  ib.alpha = 1.0000001;
  CHECK(identify_key(sync_key(a), ia) != identify_key(sync_key(a), ib));
  CHECK(identify_key(sync_key(a), ia).find("_a1_") != std::string::npos);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(0.0, 10.0);
  for (int i = 0; i < 1000; ++i) {
    const double v = u(rng);
    CHECK(std::strtod(key_number(v).c_str(), nullptr) == v);
  }
  CHECK(key_number(40) == "40");
  CHECK(key_number(1e-7) == "1e-07");
  // A grid may now hold values that agree to 6 digits; each gets its own sync.
  const Grid g = parse_grid("mu=0.1234567,0.1234568");
  REQUIRE(g.axes.size() == 1);
  REQUIRE(g.axes[0].numbers.size() == 2);
  SyncParams m1 = a, m2 = a;
  m1.mu = g.axes[0].numbers[0];
  m2.mu = g.axes[0].numbers[1];
  CHECK(sync_key(m1) != sync_key(m2));
}

TEST_CASE("Grid parser rejects bad grids with a clear message", "[sweep][grid][errors]") {
  const std::vector<std::pair<std::string, std::string>> bad = {
      {"nu=0,1", "unknown parameter 'nu'"},
      {"mu=", "empty list"},
      {"mu=0,,1", "empty value"},
      {"mu=0.1:0:0.01", "inverted"},
      {"mu=0:1:0", "step > 0"},
      {"mu=0:1:-0.5", "step > 0"},
      {"mu=0:1", "start:stop:step"},
      {"mu=abc", "not a number"},
      {"alpha=1e999", "not a number"},
      {"D=2.5", "not an integer"},
      {"mu=0 D=20 mu=1", "given twice"},
      {"alpha=1,1", "listed twice"},
      {"covariance=pca,diag", "covariance must be pca, model or action, not 'diag'"},
      {"boundary=", "empty list"},
      {"mu0.1", "not name=values"},
      {"=1", "not name=values"},
      {"mu=0:1:0.001 D=0:1000:1", "points; at most"},
      {"D=0:10000:1", "too many values"},
      {"alpha=0:1e9:1", "too many values"},
  };
  for (const auto& [grid, message] : bad) {
    INFO(grid);
    try {
      parse_grid(grid);
      FAIL("accepted");
    } catch (const UsageError& e) {
      CHECK(std::string(e.what()).find(message) != std::string::npos);
    }
  }
}

TEST_CASE("Bad grids and bad points exit 2 before any work, leaving the store untouched", "[sweep][grid][errors]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_synthetic_store(store, {0.0, 0.6, 1.2}, 3, 0.02);
  const std::string before = slurp(store);
  for (const std::string grid :
       {"nu=1", "mu=", "D=1:0:1", "mu=0:1:0", "b=x", "mu=0 mu=1", "D=500", "b=40", "d=0", "alpha=-1", "F=0,41,45"}) {
    INFO(grid);
    CHECK(test::run_cli("sweep --store " + store + " --grid '" + grid + "' --exclude ''") == 2);
  }
  CHECK(test::run_cli("sweep --store " + store + " --grid 'mu=0' --protocol kfold --folds 1 --exclude ''") == 2);
  CHECK(test::run_cli("sweep --store " + store + " --grid 'mu=0' --protocol often") == 2);
  CHECK(test::run_cli("sweep --store " + store) == 2);  // nothing to do
  CHECK(slurp(store) == before);
  CHECK(temp_files(store).empty());
}

TEST_CASE("A sweep's table equals running each grid point alone", "[sweep]") {
  test::TempDir tmp;
  const std::string base = tmp / "base.h5";
  write_synthetic_store(base, {0.0, 0.05, 0.1, 0.15}, 5, 0.25);
  struct Case {
    Protocol protocol;
    std::string grid;
  };
  const std::vector<Case> cases = {
      // shared runs over alpha and (model, action), one per d: full cycles read the models' directions
      {Protocol::FullCycle, "mu=0.02,0.2 D=5,8 alpha=0,2 d=4,8 covariance=pca,model,action"},
      {Protocol::KFold, "mu=0.05 b=4,6 alpha=0,1 holdout=cycle,trial"},
      {Protocol::Subseq, "D=6 alpha=0,4 d=4,8 covariance=model,action"},  // one shared run over d, alpha, covariance
      {Protocol::SubseqAll, "alpha=1 d=5"},
      {Protocol::FullCycle, "mu=0.05 pca_scope=global,fold"},
  };
  bool some_wrong = false;
  for (const auto& c : cases) {
    INFO(protocol_name(c.protocol) << " " << c.grid);
    const std::string store = tmp / "sweep.h5";
    copy_file(base, store);
    SweepOptions so = sweep_options(store, c.grid, c.protocol);
    so.keep_tests = true;  // the stored tests are compared below
    const SweepSummary s = run_sweep(so);
    REQUIRE(!s.interrupted);
    REQUIRE(s.rows.size() == so.grid.points());
    const Table t = read_table(store, s.key);
    REQUIRE(t.accuracy.size() == s.rows.size());
    for (std::size_t i = 0; i < s.rows.size(); ++i) {
      INFO("point " << i << ": " << describe_point(s.rows[i].point));
      const std::string alone_store = tmp / "alone.h5";
      copy_file(base, alone_store);  // nothing stored: run_identify computes its own syncs and models
      const IdentifyResult r = run_alone(alone_store, so, s.rows[i]);
      CHECK(r.key == s.rows[i].identify_key);
      CHECK(t.accuracy[i] == r.accuracy);
      CHECK(t.mca[i] == r.mean_class_accuracy);
      CHECK(s.rows[i].tests == r.tests.size());
      // The stored test outcomes are the same too.
      const Store st = Store::open_read(store);
      const auto predicted = st.read_i32("/identify/" + r.key + "/predicted").data;
      REQUIRE(predicted.size() == r.tests.size());
      const auto score = st.read_f64("/identify/" + r.key + "/score").data;
      REQUIRE(score.size() == r.tests.size());
      std::size_t differ = 0;
      for (std::size_t k = 0; k < predicted.size(); ++k)
        differ += predicted[k] != r.tests[k].predicted || std::memcmp(&score[k], &r.tests[k].score, sizeof score[k]) != 0;
      CHECK(differ == 0);  // bitwise: the points share runs between their alphas and covariances
      some_wrong = some_wrong || r.accuracy < 1.0;
    }
  }
  CHECK(some_wrong);  // a set hard enough that the parameters matter
}

TEST_CASE("Stage reuse: nothing recomputed, alpha only identifies, b reuses the PCA", "[sweep][reuse]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_synthetic_store(store, {0.0, 0.3, 0.6}, 4, 0.1);
  auto idx = [](SweepStage s) { return static_cast<std::size_t>(s); };
  const SweepSummary first = run_sweep(sweep_options(store, "mu=0.02,0.1 D=5,8 alpha=0,1 d=4,8"));
  // Nothing was stored: PCA once, one resampling (b, F), 4 syncs, 8 model sets, 16 identifications.
  CHECK(first.counts.computed[idx(SweepStage::Pca)] == 1);
  CHECK(first.counts.computed[idx(SweepStage::Resample)] == 1);
  CHECK(first.counts.computed[idx(SweepStage::Sync)] == 4);
  CHECK(first.counts.computed[idx(SweepStage::Models)] == 8);
  CHECK(first.counts.computed[idx(SweepStage::Identify)] == 16);
  CHECK(first.counts.total_reused() == 0);

  const SweepSummary again = run_sweep(sweep_options(store, "mu=0.02,0.1 D=5,8 alpha=0,1 d=4,8"));
  CHECK(again.key == first.key);
  CHECK(again.counts.total_computed() == 0);
  CHECK(again.counts.reused[idx(SweepStage::Identify)] == 16);
  CHECK(again.counts.total_reused() == 16);  // stored results read; their inputs not needed
  for (std::size_t i = 0; i < first.rows.size(); ++i) {
    CHECK(again.rows[i].accuracy == first.rows[i].accuracy);
    CHECK(again.rows[i].seconds == first.rows[i].seconds);  // the stage's time, stored with it
    CHECK_FALSE(again.rows[i].computed);
  }

  const SweepSummary more = run_sweep(sweep_options(store, "mu=0.02,0.1 D=5,8 alpha=0,1,3 d=4,8"));
  CHECK(more.key != first.key);
  CHECK(more.counts.computed[idx(SweepStage::Identify)] == 8);  // the new alpha's points
  CHECK(more.counts.total_computed() == 8);                     // nothing but identification
  CHECK(more.counts.reused[idx(SweepStage::Sync)] == 4);
  CHECK(more.counts.reused[idx(SweepStage::Models)] == 8);
  CHECK(more.counts.reused[idx(SweepStage::Identify)] == 16);

  const SweepSummary bs = run_sweep(sweep_options(store, "mu=0.02 D=5 b=4,6,8 alpha=1 d=4"));
  CHECK(bs.counts.reused[idx(SweepStage::Pca)] == 1);  // one Ω whatever b is
  CHECK(bs.counts.computed[idx(SweepStage::Pca)] == 0);
  CHECK(bs.counts.computed[idx(SweepStage::Resample)] == 2);  // b = 4 and 8 (b = 6 is stored)
  CHECK(bs.counts.reused[idx(SweepStage::Resample)] == 0);    // (b = 6's sync is stored: not needed)
  CHECK(bs.counts.computed[idx(SweepStage::Sync)] == 2);
  CHECK(bs.counts.reused[idx(SweepStage::Identify)] == 1);

  // covariance action needs the all-scope sync as well; its resampling is read from a stored sync.
  const SweepSummary act = run_sweep(sweep_options(store, "mu=0.02 D=5 alpha=1 d=4 covariance=action"));
  CHECK(act.counts.computed[idx(SweepStage::Sync)] == 1);  // scope all
  CHECK(act.counts.reused[idx(SweepStage::Sync)] == 1);    // scope subject
  CHECK(act.counts.reused[idx(SweepStage::Resample)] == 1);
  CHECK(act.counts.reused[idx(SweepStage::Models)] == 1);
  CHECK(act.counts.computed[idx(SweepStage::Identify)] == 1);

  // run_identify reuses the stored models too, with the same result.
  IdentifyOptions io;
  io.store = store;
  io.sync = act.rows[0].point.sync;
  io.params = act.rows[0].point.params;
  CHECK(run_identify(io, false).accuracy == act.rows[0].accuracy);
  // Threads and in-flight limits do not change results.
  auto o = sweep_options(store, "mu=0.02,0.1 D=5,8 alpha=0,1 d=4,8");
  o.threads = 1;
  o.max_in_flight = 1;
  const std::string copy = tmp / "fresh.h5";
  write_synthetic_store(copy, {0.0, 0.3, 0.6}, 4, 0.1);
  o.store = copy;
  const SweepSummary serial = run_sweep(o);
  for (std::size_t i = 0; i < first.rows.size(); ++i) CHECK(serial.rows[i].accuracy == first.rows[i].accuracy);
}

TEST_CASE("Per-test arrays: a sweep keeps none by default and a consumer that needs them recomputes", "[sweep][reuse][tests]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_synthetic_store(store, {0.0, 0.3, 0.6}, 4, 0.1);
  auto idx = [](SweepStage s) { return static_cast<std::size_t>(s); };
  const char* grid = "mu=0.02 D=5,8 alpha=0,1 d=4";
  const std::vector<std::string> arrays{"true", "predicted", "cycle", "score", "repeat", "window", "scores"};
  const SweepSummary lean = run_sweep(sweep_options(store, grid));
  REQUIRE(lean.rows.size() == 4);
  CHECK(lean.counts.computed[idx(SweepStage::Identify)] == 4);
  std::vector<std::vector<double>> confusion;
  {
    const Store st = Store::open_read(store);
    for (const SweepRow& r : lean.rows) {
      confusion.push_back(st.read_f64("/identify/" + r.identify_key + "/confusion").data);
      const std::string g = "/identify/" + r.identify_key;
      INFO(g);
      CHECK(st.read_attr_i64(g, "tests_kept") == 0);
      CHECK(st.read_attr_i64(g, "n_tests") == static_cast<std::int64_t>(r.tests));
      CHECK(r.tests == 12);  // fullcycle: every cycle of the 3 x 4 tested once
      for (const auto& a : arrays) CHECK_FALSE(st.exists(g + "/" + a));
      for (const char* a : {"subjects", "confusion", "accuracy", "mean_class_accuracy"}) CHECK(st.exists(g + "/" + a));
      const IdentifyResult back = read_identify_result(st, r.identify_key);
      CHECK_FALSE(back.tests_kept);
      CHECK(back.tests.empty());
      CHECK(back.test_count() == r.tests);
      CHECK(back.accuracy == r.accuracy);
      CHECK_FALSE(identify_tests_stored(st, r.identify_key));
    }
  }
  // Asked again without tests: every point reused.
  CHECK(run_sweep(sweep_options(store, grid)).counts.total_computed() == 0);
  // With --keep-tests the stored groups do not do: recomputed (same keys, same numbers), now with tests.
  SweepOptions keep = sweep_options(store, grid);
  keep.keep_tests = true;
  const SweepSummary full = run_sweep(keep);
  CHECK(full.key == lean.key);
  CHECK(full.counts.computed[idx(SweepStage::Identify)] == 4);
  CHECK(full.counts.reused[idx(SweepStage::Sync)] == 2);  // only the identifications are redone
  CHECK(full.counts.computed[idx(SweepStage::Sync)] == 0);
  const Store st = Store::open_read(store);
  for (std::size_t i = 0; i < full.rows.size(); ++i) {
    const std::string g = "/identify/" + full.rows[i].identify_key;
    CHECK(full.rows[i].identify_key == lean.rows[i].identify_key);
    CHECK(full.rows[i].accuracy == lean.rows[i].accuracy);
    CHECK(st.read_attr_i64(g, "tests_kept") == 1);
    CHECK(st.read_i32(g + "/predicted").data.size() == lean.rows[i].tests);
    CHECK(st.read_f64(g + "/confusion").data == confusion[i]);
  }
  // A group with tests serves a consumer without: reused.
  const SweepSummary again = run_sweep(sweep_options(store, grid));
  CHECK(again.counts.total_computed() == 0);
  CHECK(again.counts.reused[idx(SweepStage::Identify)] == 4);
}

TEST_CASE("A sweep stores no syncs or models unless --keep-syncs: same table and later points recompute them", "[sweep][reuse][size]") {
  test::TempDir tmp;
  const std::string lean_store = tmp / "lean.h5", full_store = tmp / "full.h5";
  write_synthetic_store(lean_store, {0.0, 0.3, 0.6}, 4, 0.1);
  copy_file(lean_store, full_store);
  auto idx = [](SweepStage s) { return static_cast<std::size_t>(s); };
  const char* grid = "mu=0.02 D=5,8 alpha=0,1 d=4";
  SweepOptions lean_opt = sweep_options(lean_store, grid);
  lean_opt.keep_syncs = false;  // the default
  CHECK_FALSE(SweepOptions{}.keep_syncs);
  const SweepSummary lean = run_sweep(lean_opt);
  const SweepSummary full = run_sweep(sweep_options(full_store, grid));
  REQUIRE(lean.rows.size() == full.rows.size());
  CHECK(lean.key == full.key);
  for (std::size_t i = 0; i < lean.rows.size(); ++i) CHECK(lean.rows[i].accuracy == full.rows[i].accuracy);
  check_same_table(read_table(lean_store, lean.key), read_table(full_store, full.key));
  {
    const Store a = Store::open_read(lean_store), b = Store::open_read(full_store);
    CHECK_FALSE(a.exists("/sync"));
    CHECK_FALSE(a.exists("/models"));
    CHECK(b.list("/sync").size() == 2);
    CHECK(a.exists("/pca"));  // one small PCA space, shared by every point: stored
    CHECK(a.list("/identify") == b.list("/identify"));
    CHECK(std::filesystem::file_size(lean_store) < std::filesystem::file_size(full_store));
  }
  // The same grid again: every point reused, nothing recomputed.
  CHECK(run_sweep(lean_opt).counts.total_computed() == 0);
  // A new alpha recomputes the syncs and models its points need (the stored ones would be reused).
  lean_opt.grid = parse_grid("mu=0.02 D=5,8 alpha=0,1,3 d=4");
  const SweepSummary more = run_sweep(lean_opt);
  CHECK(more.counts.computed[idx(SweepStage::Identify)] == 2);
  CHECK(more.counts.computed[idx(SweepStage::Sync)] == 2);
  CHECK(more.counts.reused[idx(SweepStage::Identify)] == 4);
}

TEST_CASE("kfold: folds stratified by subject, every cycle tested once, deterministic for a seed", "[sweep][kfold]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_synthetic_store(store, {0.0, 0.05, 0.1, 0.15}, 7, 0.25);
  IdentifyOptions io;
  io.store = store;
  io.sync.b = 6;
  io.sync.D = 8;
  io.params.protocol = Protocol::KFold;
  io.params.d = 6;
  io.params.folds = 3;
  io.params.exclude = {};
  const IdentifyResult a = run_identify(io);
  REQUIRE(a.tests.size() == 28);
  std::set<std::int64_t> tested;
  std::map<std::pair<int, int>, int> per_fold_subject;
  for (const auto& t : a.tests) {
    CHECK(tested.insert(t.cycle).second);  // once
    CHECK(t.repeat >= 0);
    CHECK(t.repeat < 3);
    per_fold_subject[{t.repeat, t.true_subject}]++;
  }
  for (const auto& [fs_, n] : per_fold_subject) CHECK((n == 2 || n == 3));  // 7 cycles over 3 folds
  CHECK(per_fold_subject.size() == 12);
  CHECK(a.key.find("kfold_") == 0);
  CHECK(a.key.find("_K3_s1") != std::string::npos);
  const IdentifyResult again = run_identify(io, false);
  for (std::size_t i = 0; i < a.tests.size(); ++i) {
    CHECK(again.tests[i].cycle == a.tests[i].cycle);
    CHECK(again.tests[i].score == a.tests[i].score);
  }
  io.params.seed = 2;
  const IdentifyResult other = run_identify(io, false);
  bool differs = false;
  for (std::size_t i = 0; i < a.tests.size(); ++i) differs = differs || other.tests[i].cycle != a.tests[i].cycle;
  CHECK(differs);
  // The fold's cycles are out of every model: a fold of all but one cycle per subject... (K = 7
  // with 7 cycles each: leave-one-out per fold position, still every cycle once.)
  io.params.folds = 7;
  CHECK(run_identify(io, false).tests.size() == 28);
  // holdout trial: whole trials go to one fold.
  io.params.folds = 2;
  io.params.holdout = Holdout::Trial;
  const IdentifyResult tr = run_identify(io, false);
  REQUIRE(tr.tests.size() == 28);
  const Store st = Store::open_read(store);
  const auto trials = st.read_strings("/cycles/trial");
  std::map<std::string, std::set<int>> folds_of_trial;
  for (const auto& t : tr.tests)
    folds_of_trial[trials[static_cast<std::size_t>(t.cycle)] + "/" + std::to_string(t.true_subject)].insert(t.repeat);
  for (const auto& [trial, f] : folds_of_trial) CHECK(f.size() == 1);
  CHECK(test::run_cli("identify --store " + store + " --protocol kfold --folds 3 --exclude '' --b 6 --D 8 --d 6") == 0);
  CHECK(test::run_cli("identify --store " + store + " --protocol kfold --folds 1 --exclude ''") == 2);
}

TEST_CASE("Stored sweeps: --best, sweep --csv and export --what sweeps", "[sweep][export]") {
  test::TempDir tmp;
  const std::string store = tmp / "s.h5";
  write_synthetic_store(store, {0.0, 0.05, 0.1}, 4, 0.25);
  const std::string log = tmp / "out.txt";
  REQUIRE(test::run_cli(
              "sweep --store " + store + " --grid 'mu=0.02,0.2 D=6 alpha=0,2 d=5' --b 6 --exclude '' --progress json",
              log) != 0);  // --b is not a sweep option: the grid carries the parameters
  REQUIRE(test::run_cli(
              "sweep --store " + store + " --grid 'mu=0.02,0.2 D=6 b=6 alpha=0,2 d=5' --exclude '' --progress json",
              log) == 0);
  const std::string out = slurp(log);
  CHECK(count_lines(out, "\"event\": \"point\"") == 4);
  CHECK(out.find("stages computed/reused:") != std::string::npos);
  REQUIRE(test::run_cli("sweep --store " + store +
                            " --grid 'mu=0.02 D=6 b=6 alpha=0:2:1 d=5' --exclude '' --protocol kfold --folds 2",
                        log) == 0);
  REQUIRE(test::run_cli("sweep --store " + store + " --best", log) == 0);
  const std::string best = slurp(log);
  CHECK(best.find("fullcycle") != std::string::npos);
  CHECK(best.find("kfold") != std::string::npos);
  const Store st = Store::open_read(store);
  const auto tables = read_sweep_tables(st);
  REQUIRE(tables.size() == 2);
  for (const auto& t : tables) {
    const auto b = best_row(t);
    REQUIRE(b >= 0);
    for (double a : t.accuracy) CHECK(a <= t.accuracy[static_cast<std::size_t>(b)]);
    char pct[32];
    std::snprintf(pct, sizeof pct, "accuracy %.1f%%", 100 * t.accuracy[static_cast<std::size_t>(b)]);
    CHECK(best.find(pct) != std::string::npos);
  }
  // One CSV per table with every column.
  const std::string dir = tmp / "csv";
  REQUIRE(test::run_cli("sweep --store " + store + " --csv " + dir) == 0);
  std::size_t files = 0;
  for (const auto& e : fs::directory_iterator(dir)) {
    ++files;
    std::ifstream in(e.path());
    std::string header, line;
    std::getline(in, header);
    // Each point named by its parameters (those the grid varies always shown); the key only an id.
    CHECK(header ==
          "name,mu,D,b,F,boundary,alpha,d,covariance,pca_scope,holdout,accuracy,mean_class_accuracy,seconds,tests,"
          "identify_key");
    std::size_t rows = 0;
    std::set<std::string> names;
    while (std::getline(in, line)) {
      ++rows;
      const std::string name = line.substr(0, line.find(','));
      CHECK((name.rfind("fullcycle b6 D6 mu0.", 0) == 0 || name.rfind("kfold b6 D6 mu0.02 alpha", 0) == 0));
      names.insert(name);
    }
    CHECK(names.size() == rows);  // the names of one table differ
    CHECK((rows == 4 || rows == 3));
  }
  CHECK(files == 2);
  // The raw export works for the table's group too (one CSV per column).
  const std::string dir2 = tmp / "csv2";
  REQUIRE(test::run_cli("export --store " + store + " --what sweeps --raw --csv " + dir2) == 0);
  const std::string key = tables[0].key;
  const std::string acc = slurp(dir2 + "/sweeps." + key + ".accuracy.csv");
  CHECK(count_lines(acc, "\n") == tables[0].accuracy.size() + 1);
}

TEST_CASE("kill -9 mid-sweep, then the same command finishes with the uninterrupted table", "[sweep][resume][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string store = tmp / "killed.h5", clean = tmp / "clean.h5";
  copy_file(test::paper_store(), store);
  copy_file(test::paper_store(), clean);
  const std::vector<std::string> args = sweep_args(store, "mu=0.01,0.03,0.06,0.1 D=20,30 alpha=0,1,4");
  const std::string log1 = tmp / "run1.log";
  Child child(args, log1);
  REQUIRE(wait_for_point(log1, 120));
  const bool killed_mid_sweep = child.running();
  ::kill(child.pid, SIGKILL);
  child.wait();
  REQUIRE(killed_mid_sweep);
  CHECK(WIFSIGNALED(child.status));
  const std::size_t reported = count_lines(slurp(log1), "\"event\": \"point\"");
  INFO("points reported before the kill: " << reported);
  CHECK(reported < 24);
  std::string key;
  {  // the store opens fine, holds the reported points' results and no table yet
    const Store s = Store::open_read(store);
    CHECK(s.exists("/cycles/subject"));
    CHECK(s.list("/identify").size() >= reported);
    CHECK_FALSE(s.exists("/sweeps"));
  }
  // Run again to completion: every reported point is reused, nothing finished is recomputed.
  const std::string log2 = tmp / "run2.log";
  REQUIRE(run_to_exit(args, log2) == 0);
  const std::string out2 = slurp(log2);
  CHECK(count_lines(out2, "\"event\": \"point\"") == 24);
  CHECK(count_lines(out2, "\"computed\": false") >= reported);
  CHECK(count_lines(out2, "\"computed\": true") <= 24 - reported);
  CHECK(temp_files(store).empty());  // the killed run's temp file was cleaned up
  // The uninterrupted run, on a copy of the same store.
  const std::string log3 = tmp / "run3.log";
  std::vector<std::string> clean_args = args;
  clean_args[2] = clean;
  REQUIRE(run_to_exit(clean_args, log3) == 0);
  {
    const Store s = Store::open_read(clean);
    REQUIRE(s.list("/sweeps").size() == 1);
    key = s.list("/sweeps")[0];
  }
  check_same_table(read_table(store, key), read_table(clean, key));
  // Resumed again: nothing at all is computed.
  SweepOptions so;
  so.store = store;
  so.grid = parse_grid(args[4]);
  so.threads = 2;
  CHECK(sweep_key(so) == key);
  CHECK(run_sweep(so).counts.total_computed() == 0);
}

TEST_CASE("SIGINT stops a sweep at a task boundary with a consistent store, rerun completes", "[sweep][resume][real]") {
  GAITFLOW_REQUIRE_DATA();
  test::TempDir tmp;
  const std::string store = tmp / "int.h5";
  copy_file(test::paper_store(), store);
  const std::vector<std::string> args = sweep_args(store, "mu=0.015,0.04,0.08 D=25,35 alpha=0,2");
  const std::string log1 = tmp / "run1.log";
  Child child(args, log1);
  REQUIRE(wait_for_point(log1, 120));
  REQUIRE(child.running());
  ::kill(child.pid, SIGINT);
  const int st = child.wait();
  REQUIRE(WIFEXITED(st));
  CHECK(WEXITSTATUS(st) == 130);
  CHECK(slurp(log1).find("interrupted after") != std::string::npos);
  CHECK(temp_files(store).empty());
  {
    const Store s = Store::open_read(store);
    CHECK_FALSE(s.exists("/sweeps"));
    for (const auto& k : s.list("/identify")) CHECK(s.exists("/identify/" + k + "/accuracy"));
  }
  const std::string log2 = tmp / "run2.log";
  CHECK(run_to_exit(args, log2) == 0);
  CHECK(count_lines(slurp(log2), "\"event\": \"point\"") == 12);
}
