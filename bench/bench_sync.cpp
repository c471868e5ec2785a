// Whole-command throughput of `gaitflow sync` against the all-pairs pass alone (issue 20 item 2).
//
// Makes N synthetic cycles from the paper set (`gaitflow augment`), then, alternating within
// each repetition: the whole sync command (read the store, PCA, resampling, all pairs, median,
// paths, the store commit) on a fresh copy of that store, and all_pairs_distance() alone on the
// resampled set the command stored. Both are counted in DP cells, N(N-1) F (2D+1): the ratio
// "command / all-pairs" is the share of the kernel's throughput the whole command keeps.
//   build/bench/bench_sync [--N 600] [--D 100] [--b 10] [--threads 2] [--repeat 3] [--json FILE]
#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "bench/bench_json.hpp"
#include "engine/config.hpp"
#include "engine/graph.hpp"
#include "engine/progress.hpp"
#include "engine/store.hpp"
#include "nodes/allpairs.hpp"
#include "pipelines/augment.hpp"
#include "pipelines/ingest.hpp"
#include "pipelines/sync.hpp"

using namespace gaitflow;
namespace fs = std::filesystem;

namespace {

double since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"bench_sync: whole `gaitflow sync` command vs its all-pairs pass"};
  std::string data, json;
  std::size_t N = 600;
  int D = 100, b = 10, threads = 2, repeat = 3;
  app.add_option("--data", data, "CMU data directory (else GAITFLOW_DATA)");
  app.add_option("--N", N, "synthetic cycles (gaitflow augment)");
  app.add_option("--D", D, "disparity range");
  app.add_option("--b", b, "PCA dimensions");
  app.add_option("--threads", threads, "worker threads");
  app.add_option("--repeat", repeat, "repetitions (best of each is reported)");
  app.add_option("--json", json, "also write the figures as JSON to this file");
  CLI11_PARSE(app, argc, argv);
  progress::Settings quiet;
  quiet.quiet = true;
  progress::configure(quiet);

  const fs::path dir = fs::temp_directory_path() / ("gaitflow_bench_sync_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const std::string paper = (dir / "paper.h5").string(), base = (dir / "base.h5").string(),
                    work = (dir / "work.h5").string();
  {
    IngestOptions io;
    io.store = paper;
    io.data_dir = resolve_data_dir(data);
    for (const auto& id : paper_trials()) io.trials.push_back(locate_trial(id, io.data_dir, Format::Auto));
    run_ingest(io);
    AugmentOptions ao;
    ao.store = paper;
    ao.out = base;
    ao.cycles = N;
    run_augment(ao);
  }
  SyncOptions so;
  so.store = work;
  so.params.b = b;
  so.params.D = D;
  so.threads = threads;
  so.force = true;

  double best_cmd = 1e300, best_pass = 1e300;
  // The command's steps one by one, as its stages run them (best of the repetitions each).
  double best_read = 1e300, best_pca = 1e300, best_resample = 1e300, best_sync_set = 1e300;
  int F = 0;
  bool equal = true;
  for (int r = 0; r < repeat; ++r) {
    {
      const Store in = Store::open_read(base);
      const SyncParams p = resolve_sync_params(in, so.params, threads);
      auto t = std::chrono::steady_clock::now();
      const TrainingSet set = read_training_set(in);
      best_read = std::min(best_read, since(t));
      t = std::chrono::steady_clock::now();
      const Pca pca = fit_training_pca(set);
      best_pca = std::min(best_pca, since(t));
      t = std::chrono::steady_clock::now();
      const RowMatrix X = resample_set(set, pca, p.b, p.F, threads);
      best_resample = std::min(best_resample, since(t));
      std::vector<std::int64_t> rows(set.subject.size());
      for (std::size_t i = 0; i < rows.size(); ++i) rows[i] = static_cast<std::int64_t>(i);
      t = std::chrono::steady_clock::now();
      (void)synchronize_set(X, rows, p.F, p.b, p.dsi(), threads, {}, false);
      best_sync_set = std::min(best_sync_set, since(t));
    }
    copy_store(base, work);
    const auto t0 = std::chrono::steady_clock::now();
    const SyncSummary sum = run_sync(so);
    best_cmd = std::min(best_cmd, since(t0));
    F = sum.F;
    const Store st = Store::open_read(work);
    const std::string g = "/sync/" + sum.key;
    const RowMatrix X = st.read_rows(g + "/resampled", static_cast<Eigen::Index>(F) * b);
    const RowMatrix stored = st.read_matrix(g + "/distance");
    const auto t1 = std::chrono::steady_clock::now();
    const RowMatrix dist = all_pairs_distance(X, F, b, so.params.dsi(), threads);
    best_pass = std::min(best_pass, since(t1));
    equal = equal && dist == stored;
  }
  fs::remove_all(dir);

  const double cells = static_cast<double>(N) * static_cast<double>(N - 1) * F * (2.0 * D + 1);
  const int cores = effective_threads(threads);
  const double cmd_rate = cells / best_cmd, pass_rate = cells / best_pass;
  std::printf("sync bench: N=%zu synthetic cycles (augment of the paper set), F=%d b=%d D=%d, %d threads, best of %d\n",
              N, F, b, D, cores, repeat);
  std::printf("%-34s %10s %14s %16s\n", "", "seconds", "cells/s", "cells/s/core");
  std::printf("%-34s %10.3f %14.3e %16.3e\n", "all_pairs_distance (the pass)", best_pass, pass_rate, pass_rate / cores);
  std::printf("%-34s %10.3f %14.3e %16.3e\n", "gaitflow sync (whole command)", best_cmd, cmd_rate, cmd_rate / cores);
  std::printf("whole command / pass throughput: %.3f (the rest: %.3f s)\n", cmd_rate / pass_rate, best_cmd - best_pass);
  std::printf("steps: read postures %.3f s, PCA %.3f s, resample %.3f s, all pairs + median + paths %.3f s "
              "(median + paths %.3f s), the rest of the command (plan, store commit) %.3f s\n",
              best_read, best_pca, best_resample, best_sync_set, best_sync_set - best_pass,
              best_cmd - best_read - best_pca - best_resample - best_sync_set);
  std::printf("checks: the pass's matrix equals the stored /distance bit for bit: %s\n", equal ? "ok" : "FAILED");

  bench::JsonRow params;
  params.set("N", static_cast<double>(N)).set("F", F).set("b", b).set("D", D).set("threads", cores).set("repeat", repeat);
  std::vector<bench::JsonRow> rows(3);
  rows[2].set("what", "steps").set("read_s", best_read).set("pca_s", best_pca).set("resample_s", best_resample).set(
      "median_paths_s", best_sync_set - best_pass).set("commit_s", best_cmd - best_read - best_pca - best_resample - best_sync_set);
  rows[0].set("what", "all_pairs_distance").set("seconds", best_pass).set("cells_per_s", pass_rate).set(
      "cells_per_s_per_core", pass_rate / cores);
  rows[1].set("what", "gaitflow sync").set("seconds", best_cmd).set("cells_per_s", cmd_rate).set(
      "cells_per_s_per_core", cmd_rate / cores).set("share_of_pass", cmd_rate / pass_rate);
  if (!json.empty() &&
      !bench::write_bench_json(json, "bench_sync", GAITFLOW_SOURCE_DIR, params, rows, equal ? "ok" : "distance matrix differs")) {
    std::fprintf(stderr, "cannot write %s\n", json.c_str());
    return 1;
  }
  return equal ? 0 : 1;
}
