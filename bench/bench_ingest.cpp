// Ingest throughput on the paper set: parsing + processing (joints, cycles, postures) of all 67
// trials, and the full ingest with the store write, for 1 and 2 threads.
//   build/bench/bench_ingest [--data DIR] [--rounds 5]
#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <vector>

#include "engine/config.hpp"
#include "engine/graph.hpp"
#include "pipelines/ingest.hpp"

using namespace gaitflow;

int main(int argc, char** argv) {
  CLI::App app{"bench_ingest: ingest time of the paper set"};
  std::string data;
  int rounds = 5;
  app.add_option("--data", data, "CMU data directory");
  app.add_option("--rounds", rounds, "repetitions (the best is reported)");
  CLI11_PARSE(app, argc, argv);
  const std::string dir = resolve_data_dir(data);
  std::vector<TrialSpec> specs;
  for (const auto& id : paper_trials()) specs.push_back(locate_trial(id, dir, Format::Auto));
  const std::string store = (std::filesystem::temp_directory_path() / "gaitflow_bench_ingest.h5").string();
  std::printf("paper set: %zu trials from %s, best of %d rounds\n", specs.size(), dir.c_str(), rounds);
  std::printf("%-8s %22s %22s\n", "threads", "parse+process (s)", "ingest with store (s)");
  double t1 = 0;
  for (int threads : {1, 2}) {
    double best_proc = 1e9, best_full = 1e9;
    for (int r = 0; r < rounds; ++r) {
      auto t0 = std::chrono::steady_clock::now();
      std::vector<TrialResult> out(specs.size());
      run_in_arena(threads, [&] {
        graph_for_each(specs.size(), 2 * static_cast<std::size_t>(threads),
                       [&](std::size_t i) { out[i] = process_trial(specs[i], PostureFrame::Heading); });
      });
      best_proc = std::min(best_proc, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      IngestOptions opt;
      opt.store = store;
      opt.data_dir = dir;
      opt.trials = specs;
      opt.threads = threads;
      best_full = std::min(best_full, run_ingest(opt).seconds);
    }
    if (threads == 1) t1 = best_proc;
    std::printf("%-8d %22.3f %22.3f   (speed-up of parse+process vs 1 thread: %.2fx)\n", threads, best_proc, best_full,
                t1 / best_proc);
  }
  std::filesystem::remove(store);
}
