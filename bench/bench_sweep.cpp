// Sweep throughput (issue 20): a grid run by the `gaitflow sweep` command on a fresh copy of a
// store, with the fast subsequence scoring and the reference one (GAITFLOW_SCORING=reference)
// in one run, so the before/after is on the same machine under the same load (and, with
// --baseline, another build of the command, e.g. main's, as a third run).
//   build/bench/bench_sweep [--store paper.h5 | --data DIR] [--small | --grid '...'] [--threads 2]
//                           [--scoring fast,reference] [--baseline BINARY] [--rounds 1] [--json FILE]
// Default grid: the 480-point subseq grid of issue 20; --small: its 6 points of one sync
// (alpha x d). Prints per run: wall time, points/s, CPU time (user, sys) and the utilisation
// (user + sys) / (wall x threads). Checks that every run's /sweeps/<key> table (all columns but
// `seconds`) and every /identify/<key> test (true, predicted, cycle, repeat, window, score) are
// bitwise equal to the first run's. Prints the store's size after each run (issue 19: < 50 MB for the
// 480 points without --keep-tests).
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "bench/bench_json.hpp"
#include "engine/store.hpp"
#include "pipelines/identify.hpp"
#include "pipelines/sweep.hpp"

using namespace gaitflow;

namespace {

constexpr const char* kFullGrid = "mu=0,0.01,0.02,0.05,0.1 D=20,30,40,60 b=6,8,10,12 alpha=0,1 d=5,10,20";
constexpr const char* kSmallGrid = "alpha=0,1 d=5,10,20";

struct Run {
  std::string scoring;
  int round = 0;
  double wall = 0, user = 0, sys = 0;
  int rc = -1;
  std::string store;
  std::uintmax_t bytes = 0;  // the store's size on disk after the run
};

/// Runs argv with GAITFLOW_SCORING=`scoring` (stdout/stderr to `log`); wall and CPU of the child.
Run run_child(const std::vector<std::string>& args, const std::string& scoring, const std::string& log) {
  Run r;
  r.scoring = scoring;
  std::fflush(stdout);  // the child must not print this process's buffered output again
  std::fflush(stderr);
  const auto t0 = std::chrono::steady_clock::now();
  const pid_t pid = fork();
  if (pid == 0) {
    setenv("GAITFLOW_SCORING", scoring.c_str(), 1);
    if (FILE* f = std::freopen(log.c_str(), "w", stdout)) dup2(fileno(f), 2);
    std::vector<char*> argv;
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(argv[0], argv.data());
    _exit(127);
  }
  int status = 0;
  rusage ru{};
  wait4(pid, &status, 0, &ru);
  r.wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.user = static_cast<double>(ru.ru_utime.tv_sec) + 1e-6 * static_cast<double>(ru.ru_utime.tv_usec);
  r.sys = static_cast<double>(ru.ru_stime.tv_sec) + 1e-6 * static_cast<double>(ru.ru_stime.tv_usec);
  r.rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

/// "" when b's sweep tables and identify results equal a's (bitwise; the tables' `seconds` aside),
/// else what differs first.
std::string compare_stores(const std::string& a, const std::string& b) {
  const Store sa = Store::open_read(a), sb = Store::open_read(b);
  const auto ta = read_sweep_tables(sa), tb = read_sweep_tables(sb);
  if (ta.size() != 1 || tb.size() != 1) return "not one sweep table in each store";
  const SweepTable &x = ta[0], &y = tb[0];
  if (x.columns != y.columns || x.cells.size() != y.cells.size()) return "sweep tables of different shape";
  std::size_t key_col = x.columns.size();
  for (std::size_t c = 0; c < x.columns.size(); ++c) {
    if (x.columns[c] == "identify_key") key_col = c;
    if (x.columns[c] == "seconds") continue;
    for (std::size_t r = 0; r < x.cells.size(); ++r)
      if (x.cells[r][c] != y.cells[r][c]) return "sweep column " + x.columns[c] + " row " + std::to_string(r);
  }
  if (key_col == x.columns.size()) return "no identify_key column";
  for (std::size_t r = 0; r < x.cells.size(); ++r) {
    const std::string& key = x.cells[r][key_col];
    const IdentifyResult p = read_identify_result(sa, key), q = read_identify_result(sb, key);
    if (p.test_count() != q.test_count() || p.tests.size() != q.tests.size()) return "/identify/" + key + ": test counts";
    if (p.confusion != q.confusion) return "/identify/" + key + ": confusion";
    for (std::size_t i = 0; i < p.tests.size(); ++i) {
      const TestOutcome &s = p.tests[i], &t = q.tests[i];
      if (s.true_subject != t.true_subject || s.predicted != t.predicted || s.cycle != t.cycle ||
          s.repeat != t.repeat || s.window != t.window || !same_bits(s.score, t.score))
        return "/identify/" + key + " test " + std::to_string(i);
    }
  }
  return "";
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"bench_sweep: wall time, points/s and CPU utilisation of `gaitflow sweep`"};
  std::string store, data, grid, protocol = "subseq", json, gaitflow = GAITFLOW_BINARY;
  bool small = false;
  int threads = 2, rounds = 1;
  std::size_t max_in_flight = 0;
  std::vector<std::string> scorings{"fast", "reference"};
  app.add_option("--store", store, "store from `gaitflow ingest` (default: the paper set ingested from --data)");
  app.add_option("--data", data, "CMU data directory (when no --store; default $GAITFLOW_DATA)");
  app.add_option("--grid", grid, "the grid (default: the 480-point grid of issue 20)");
  app.add_flag("--small", small, std::string("the 6-point grid '") + kSmallGrid + "'");
  app.add_option("--protocol", protocol, "sweep protocol")->capture_default_str();
  app.add_option("--threads", threads, "sweep threads")->capture_default_str();
  app.add_option("--max-in-flight", max_in_flight, "passed to the sweep (0: its default)")->capture_default_str();
  app.add_option("--scoring", scorings, "scorings, in run order: fast (default), reference (GAITFLOW_SCORING)")
      ->delimiter(',');
  app.add_option("--rounds", rounds, "runs of each scoring (each on a fresh copy)")->capture_default_str();
  app.add_option("--gaitflow", gaitflow, "the gaitflow binary")->capture_default_str();
  bool keep_tests = false, keep_syncs = false;
  app.add_flag("--keep-tests", keep_tests, "pass --keep-tests to the sweep (per-test arrays stored)");
  app.add_flag("--keep-syncs", keep_syncs, "pass --keep-syncs to the sweep (its syncs and models stored)");
  std::string baseline;
  app.add_option("--baseline", baseline,
                 "another gaitflow binary (e.g. main's build) run as scoring `baseline` after the others");
  app.add_option("--json", json, "also write the results as JSON to FILE");
  CLI11_PARSE(app, argc, argv);
  if (grid.empty()) grid = small ? kSmallGrid : kFullGrid;
  const std::size_t points = parse_grid(grid).points();
  namespace fs = std::filesystem;
  const fs::path tmp = fs::temp_directory_path() / ("gaitflow_bench_sweep_" + std::to_string(getpid()));
  fs::create_directories(tmp);
  if (store.empty()) {
    store = (tmp / "paper.h5").string();
    std::vector<std::string> ing{gaitflow, "ingest", "--trials", "paper", "--store", store, "-q"};
    if (!data.empty()) ing.insert(ing.begin() + 2, {"--data", data});
    if (run_child(ing, "", (tmp / "ingest.log").string()).rc != 0) {
      std::fprintf(stderr, "bench_sweep: ingest failed (%s)\n", (tmp / "ingest.log").c_str());
      return 1;
    }
  }
  std::printf("bench_sweep: %s sweep of %zu points (%s), %d threads, store %s\n", protocol.c_str(), points,
              grid.c_str(), threads, store.c_str());
  const std::uintmax_t input_bytes = store_disk_bytes(store);
  std::printf("input store: %.1f MB\n", static_cast<double>(input_bytes) / 1e6);
  std::printf("%-10s %5s %10s %10s %10s %10s %12s %12s\n", "scoring", "round", "wall (s)", "points/s", "user (s)",
              "sys (s)", "CPU util", "store (MB)");
  if (!baseline.empty()) scorings.push_back("baseline");
  std::vector<Run> runs;
  std::string checks;
  for (int round = 0; round < rounds; ++round)
    for (const auto& scoring : scorings) {
      const std::string copy = (tmp / (scoring + "_" + std::to_string(round) + ".h5")).string();
      copy_store(store, copy);
      const std::string& binary = scoring == "baseline" ? baseline : gaitflow;
      std::vector<std::string> args{binary, "sweep", "--store", copy, "--protocol", protocol,
                                    "--grid", grid, "--threads", std::to_string(threads), "--yes",
                                    "--max-in-flight", std::to_string(max_in_flight), "--progress", "none"};
      if (keep_tests) args.push_back("--keep-tests");
      if (keep_syncs) args.push_back("--keep-syncs");
      Run r = run_child(args, scoring, copy + ".log");
      r.round = round;
      r.store = copy;
      if (r.rc != 0) {
        checks += (checks.empty() ? "" : "; ") + scoring + " exited " + std::to_string(r.rc) + " (" + copy + ".log)";
        runs.push_back(r);
        continue;
      }
      r.bytes = store_disk_bytes(copy);
      std::printf("%-10s %5d %10.2f %10.2f %10.2f %10.2f %11.1f%% %12.1f\n", scoring.c_str(), round, r.wall,
                  static_cast<double>(points) / r.wall, r.user, r.sys, 100 * (r.user + r.sys) / (r.wall * threads),
                  static_cast<double>(r.bytes) / 1e6);
      std::fflush(stdout);
      if (!runs.empty() && runs.front().rc == 0)
        if (const std::string d = compare_stores(runs.front().store, copy); !d.empty())
          checks += (checks.empty() ? "" : "; ") + scoring + " differs from " + runs.front().scoring + ": " + d;
      runs.push_back(r);
    }
  // Ratios of each scoring's best wall time against the first scoring's.
  auto best_wall = [&](const std::string& s) {
    double b = 0;
    for (const auto& r : runs)
      if (r.scoring == s && r.rc == 0 && (b == 0 || r.wall < b)) b = r.wall;
    return b;
  };
  for (std::size_t k = 1; k < scorings.size(); ++k)
    if (best_wall(scorings[0]) > 0 && best_wall(scorings[k]) > 0)
      std::printf("%s / %s wall time: %.2fx\n", scorings[k].c_str(), scorings[0].c_str(),
                  best_wall(scorings[k]) / best_wall(scorings[0]));
  std::printf("checks: %s\n", checks.empty() ? "ok (every table and identify result bitwise equal)" : checks.c_str());
  if (!json.empty()) {
    bench::JsonRow params;
    params.set("grid", grid).set("points", static_cast<double>(points)).set("protocol", protocol).set("threads", threads);
    params.set("max_in_flight", static_cast<double>(max_in_flight)).set("rounds", rounds);
    params.set("keep_tests", keep_tests ? 1 : 0).set("keep_syncs", keep_syncs ? 1 : 0).set("input_store_mb", static_cast<double>(input_bytes) / 1e6);
    std::vector<bench::JsonRow> rows;
    for (const auto& r : runs) {
      if (r.rc != 0) continue;
      rows.emplace_back();
      rows.back().set("scoring", r.scoring).set("round", r.round).set("wall_s", r.wall);
      rows.back().set("points_per_s", static_cast<double>(points) / r.wall).set("user_s", r.user).set("sys_s", r.sys);
      rows.back().set("cpu_utilisation", (r.user + r.sys) / (r.wall * threads));
      rows.back().set("store_mb", static_cast<double>(r.bytes) / 1e6);
      rows.back().set("store_mb_per_point", static_cast<double>(r.bytes - std::min(r.bytes, input_bytes)) / 1e6 / static_cast<double>(points));
      rows.back().set("vs_first_scoring", best_wall(scorings[0]) > 0 ? r.wall / best_wall(scorings[0]) : 0.0);
    }
    if (!bench::write_bench_json(json, "bench_sweep", GAITFLOW_SOURCE_DIR, params, rows, checks.empty() ? "ok" : checks))
      std::fprintf(stderr, "cannot write %s\n", json.c_str());
  }
  std::error_code ec;
  if (checks.empty()) fs::remove_all(tmp, ec);
  return checks.empty() ? 0 : 1;
}
