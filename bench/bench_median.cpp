// The median of large sets (issue 19 items 1-2): the exact streamed median (row sums, no matrix)
// and the sampled median, with their time, ordered pairs computed and peak RSS.
//
// The cycles are those `gaitflow augment --seed S` makes from the paper set (the same
// augment_cycle() and per-cycle seeds), projected into the paper set's PCA space and resampled
// to F frames in memory (no store: a 100,000-cycle store of postures would take 4 GB), so N is
// limited by X = N x F x b doubles only. Each measurement resets the peak RSS first
// (/proc/self/clear_refs), so it counts X, the search's own memory and the process.
// `--source file` runs the sampled median out of core: X is written in blocks of 4,096 cycles to an
// unlinked scratch file (in --scratch, default the temp directory) and the search reads it in
// tiles of --tile-rows cycles (nodes/cycle_source.hpp), so X is never in memory.
//   build/bench/bench_median [--exact-N 1000] [--sampled-N 5000,20000] [--seeds-N 2000]
//       [--seeds 100] [--bounds paired,independent] [--F 174] [--D 40] [--b 10] [--threads 2]
//       [--source memory|file] [--scratch DIR] [--tile-rows 2048] [--json FILE]
//       [--exact-kernels auto|pair|per-direction,...] [--exact-repeat 1] [--precision double|float]
// `--exact-kernels per-direction,pair --exact-repeat 2` runs the exact row sums with each kernel in
// turn (A B A B) on the same X, and checks that they are the same bit for bit.
// Rows: "exact" (time, process CPU seconds, pairs/s, cells/s/core with F (2D+1) cells a pair, the
// projection to N = 10,000 by N(N-1)), "sampled" (pairs, their
// share of N(N-1), rounds, survivors; `exact_median` is the exact one where this run knows it),
// "seeds" (how many of --seeds seeds gave the exact median at --seeds-N).
#include <CLI/CLI.hpp>
#include <sys/resource.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "bench/bench_json.hpp"
#include "engine/config.hpp"
#include "engine/graph.hpp"
#include "engine/progress.hpp"
#include "engine/store.hpp"
#include "nodes/cycle_source.hpp"
#include "nodes/median.hpp"
#include "nodes/resample.hpp"
#include "pipelines/augment.hpp"
#include "pipelines/ingest.hpp"
#include "pipelines/sync.hpp"

using namespace gaitflow;

namespace {

double since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

/// User + system CPU seconds of this process so far.
double cpu_seconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

/// Resets the peak RSS (Linux: "5" to clear_refs) so that the next peak_rss_mb() is this step's.
void reset_peak() {
  std::ofstream f("/proc/self/clear_refs");
  f << "5";
}
double peak_rss_mb() {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::stod(line.substr(6)) / 1024.0;
  return -1;
}

/// splitmix64 as pipelines/augment.cpp seeds its cycles.
std::uint64_t cycle_seed(std::uint64_t seed, std::size_t i) {
  std::uint64_t z = (seed ^ (0xD1B54A32D192ED03ull * (i + 1))) + 0x9E3779B97F4A7C15ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

/// Cycles [i0, i0 + X.rows()) of the N augmented cycles of the paper set, in its PCA space,
/// resampled to F frames, into X.
void augmented_rows(const TrainingSet& set, const Pca& pca, std::size_t N, std::size_t i0, int b, int F, int threads,
                    RowMatrix& X) {
  const AugmentOptions ao;  // the command's defaults: warp, tempo, noise
  const std::size_t M = set.postures.size();
  run_in_arena(threads, [&] {
    graph_for_each(static_cast<std::size_t>(X.rows()), 64, [&](std::size_t k) {
      const std::size_t i = i0 + k;
      const RowMatrix p = augment_cycle(set.postures[i * M / N], cycle_seed(1, i), ao.warp, ao.tempo, ao.noise);
      const RowMatrix r = project_and_resample(pca, p, b, F);
      X.row(static_cast<Eigen::Index>(k)) = Eigen::Map<const Eigen::RowVectorXd>(r.data(), r.size());
    });
  });
}

/// N augmented cycles of the paper set, in its PCA space, resampled to F frames: [N, F*b].
RowMatrix augmented_set(const TrainingSet& set, const Pca& pca, std::size_t N, int b, int F, int threads) {
  RowMatrix X(static_cast<Eigen::Index>(N), static_cast<Eigen::Index>(F) * b);
  augmented_rows(set, pca, N, 0, b, F, threads, X);
  return X;
}

/// The same cycles written to a FileSource in `dir` in blocks of 4,096 (never all in memory).
std::unique_ptr<FileSource> augmented_file(const TrainingSet& set, const Pca& pca, std::size_t N, int b, int F,
                                           int threads, const std::string& dir) {
  auto file = std::make_unique<FileSource>(static_cast<std::size_t>(F) * static_cast<std::size_t>(b), dir);
  constexpr std::size_t kBlock = 4096;
  RowMatrix X;
  for (std::size_t i0 = 0; i0 < N; i0 += kBlock) {
    X.resize(static_cast<Eigen::Index>(std::min(kBlock, N - i0)), static_cast<Eigen::Index>(F) * b);
    augmented_rows(set, pca, N, i0, b, F, threads, X);
    file->append(X.data(), static_cast<std::size_t>(X.rows()));
  }
  return file;
}

std::vector<std::string> parse_names(const std::string& s) {
  std::vector<std::string> v;
  std::stringstream in(s);
  for (std::string item; std::getline(in, item, ',');)
    if (!item.empty()) v.push_back(item);
  return v;
}

/// The 1-minute load average (/proc/loadavg), -1 where unknown.
double load_average() {
  std::ifstream f("/proc/loadavg");
  double l = -1;
  f >> l;
  return l;
}

std::vector<std::size_t> parse_list(const std::string& s) {
  std::vector<std::size_t> v;
  std::stringstream in(s);
  for (std::string item; std::getline(in, item, ',');)
    if (!item.empty()) v.push_back(std::stoull(item));
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"bench_median: exact streamed and sampled medians of augmented sets"};
  std::string data, json, sampled_list = "5000,20000", bounds_list = "paired", source = "memory", scratch;
  std::string kernels_list = "auto", precision = "double";
  int exact_repeat = 1;
  std::size_t tile_rows = kMedianTileRows;
  std::size_t exact_N = 1000, seeds_N = 2000;
  int D = 40, b = 10, F = 174, threads = 2, seeds = 100;
  double confidence = MedianOptions{}.confidence;
  app.add_option("--data", data, "CMU data directory (else GAITFLOW_DATA)");
  app.add_option("--exact-N", exact_N, "cycles of the exact streamed median (0: none)");
  app.add_option("--sampled-N", sampled_list, "cycle counts of the sampled median, comma separated");
  app.add_option("--exact-kernels", kernels_list, "kernels of the exact row sums, comma separated, run in turn: "
                 "auto, pair, per-direction");
  app.add_option("--precision", precision, "DSI precision: double or float");
  app.add_option("--exact-repeat", exact_repeat, "rounds of --exact-kernels (A B A B ...)");
  app.add_option("--seeds-N", seeds_N, "cycles of the seeds check (0: none)");
  app.add_option("--seeds", seeds, "seeds of the seeds check");
  app.add_option("--bounds", bounds_list, "bounds of the sampled median, comma separated: paired, independent");
  app.add_option("--confidence", confidence, "the sampled median's confidence");
  app.add_option("--F", F, "resampled frames");
  app.add_option("--D", D, "disparity range");
  app.add_option("--b", b, "PCA dimensions");
  app.add_option("--threads", threads, "worker threads");
  app.add_option("--source", source, "where the sampled median reads X: memory, or file (out of core: X written "
                 "in blocks to an unlinked scratch file and read back in tiles)")
      ->check(CLI::IsMember({"memory", "file"}));
  app.add_option("--scratch", scratch, "directory of the scratch file (default: the system temp directory)");
  app.add_option("--tile-rows", tile_rows, "out of core: cycles a tile reads at once, each side");
  app.add_option("--json", json, "also write the figures as JSON to this file");
  CLI11_PARSE(app, argc, argv);
  progress::Settings quiet;
  quiet.quiet = true;
  progress::configure(quiet);
  const std::vector<std::size_t> sampled_N = parse_list(sampled_list);
  std::vector<MedianBound> bounds;
  {
    std::stringstream in(bounds_list);
    for (std::string item; std::getline(in, item, ',');)
      if (!item.empty()) bounds.push_back(parse_enum(kMedianBoundNames, item, "--bounds"));
  }

  const std::string paper = "/tmp/gaitflow_bench_median_" + std::to_string(::getpid()) + ".h5";
  TrainingSet set;
  Pca pca;
  {
    IngestOptions io;
    io.store = paper;
    io.data_dir = resolve_data_dir(data);
    for (const auto& id : paper_trials()) io.trials.push_back(locate_trial(id, io.data_dir, Format::Auto));
    run_ingest(io);
    set = read_training_set(Store::open_read(paper));
    pca = fit_training_pca(set);
    std::error_code ec;  // the store is its file, its parts directory (schema_version 2) and its lock
    std::filesystem::remove(paper, ec);
    std::filesystem::remove_all(paper + ".parts", ec);
    std::filesystem::remove(paper + ".lock", ec);
  }
  const DsiParams P{D, 0.05, Boundary::Cyclic, parse_precision(precision)};
  const int cores = effective_threads(threads);
  std::vector<bench::JsonRow> rows;
  std::map<std::size_t, std::int64_t> exact_of;  // N -> exact median, where computed
  std::string checks = "ok";
  std::vector<AllPairsKernel> kernels;
  for (const std::string& k : parse_names(kernels_list)) {
    if (k == "auto") kernels.push_back(AllPairsKernel::Auto);
    else if (k == "pair") kernels.push_back(AllPairsKernel::Pair);
    else if (k == "per-direction") kernels.push_back(AllPairsKernel::PerDirection);
    else {
      std::fprintf(stderr, "--exact-kernels: unknown kernel '%s' (auto, pair, per-direction)\n", k.c_str());
      return 2;
    }
  }
  std::printf("median bench: augmented paper set, F=%d b=%d D=%d mu=0.05 cyclic, %s, %d threads\n", F, b, D,
              precision.c_str(), cores);

  // The exact row sums of N cycles with each kernel in turn, exact_repeat rounds; returns the last
  // pairs/s.
  auto exact_rows = [&](std::size_t N) {
    RowMatrix X = augmented_set(set, pca, N, b, F, threads);
    std::vector<double> first;
    double rate = 0;
    for (int round = 0; round < exact_repeat; ++round)
      for (AllPairsKernel kernel : kernels) {
        const AllPairsKernel ran = all_pairs_kernel(b, P, kernel);
        const char* kn = ran == AllPairsKernel::Pair ? "pair" : "per-direction";
        reset_peak();
        const double c0 = cpu_seconds();
        const auto t0 = std::chrono::steady_clock::now();
        const MedianResult r = exact_median(X, F, b, P, threads, {}, 0, {}, kernel);
        const double s = since(t0), cpu = cpu_seconds() - c0, rss = peak_rss_mb();
        exact_of[N] = r.median;
        if (first.empty()) first = r.row_sums;
        else if (std::memcmp(first.data(), r.row_sums.data(), first.size() * sizeof(double)) != 0)
          checks = "the exact row sums differ between kernels at N = " + std::to_string(N);
        const double pairs = static_cast<double>(r.pairs);
        rate = pairs / s;
        const double projected = 1e4 * 9999 / rate, cells = pairs * F * (2.0 * D + 1);
        std::printf("exact   N=%-7zu %-13s %9.1f s  %8.1f CPU-s  %12.0f pairs  %9.0f pairs/s  %.3g cells/s/core  "
                    "peak RSS %7.1f MB (X %6.1f MB)  projected N=10000: %.0f s  (load %.2f)\n",
                    N, kn, s, cpu, pairs, rate, cells / s / cores, rss, 8e-6 * static_cast<double>(X.size()), projected,
                    load_average());
        std::fflush(stdout);
        bench::JsonRow row;
        row.set("what", "exact").set("kernel", kn).set("N", N).set("seconds", s).set("cpu_s", cpu).set("pairs", pairs).set(
            "pairs_per_s", rate).set("cells_per_s_per_core", cells / s / cores).set("cells_per_cpu_s", cells / cpu).set(
            "peak_rss_mb", rss).set("x_mb", 8e-6 * static_cast<double>(X.size())).set("projected_s_N10000", projected).set(
            "load", load_average());
        rows.push_back(row);
      }
    return rate;
  };
  double exact_rate = 0;
  if (exact_N > 1) exact_rate = exact_rows(exact_N);

  if (seeds_N > 1 && seeds > 0) {
    const RowMatrix X = augmented_set(set, pca, seeds_N, b, F, threads);
    const MedianResult e = exact_median(X, F, b, P, threads);
    for (MedianBound bound : bounds) {
      int equal = 0;
      double pairs = 0, secs = 0, survivors = 0;
      for (int k = 1; k <= seeds; ++k) {
        MedianOptions o;
        o.method = MedianMethod::Sampled;
        o.confidence = confidence;
        o.bound = bound;
        o.seed = static_cast<std::uint64_t>(k);
        const auto t0 = std::chrono::steady_clock::now();
        const MedianResult r = sampled_median(X, F, b, P, threads, o);
        secs += since(t0);
        pairs += static_cast<double>(r.pairs);
        survivors += static_cast<double>(r.survivors);
        equal += r.median == e.median && r.row_sum == e.row_sum;
      }
      const char* bn = name_of(kMedianBoundNames, bound);
      std::printf("seeds   N=%-7zu %-11s %d of %d seeds gave the exact median; mean %.0f pairs (%.4f of N(N-1)), "
                  "%.1f survivors, %.2f s\n",
                  seeds_N, bn, equal, seeds, pairs / seeds, pairs / seeds / static_cast<double>(e.pairs),
                  survivors / seeds, secs / seeds);
      bench::JsonRow row;
      row.set("what", "seeds").set("bound", bn).set("N", seeds_N).set("seeds", seeds).set("equal", equal).set(
          "pairs", pairs / seeds).set("pair_share", pairs / seeds / static_cast<double>(e.pairs)).set(
          "survivors", survivors / seeds).set("seconds", secs / seeds);
      rows.push_back(row);
      if (equal < seeds - seeds / 100)
        checks = std::string("sampled median (") + bn + ") differs from the exact one on more than 1% of seeds";
    }
  }

  for (std::size_t N : sampled_N) {
    const bool on_disk = source == "file";
    const auto tg = std::chrono::steady_clock::now();
    RowMatrix X;
    std::unique_ptr<FileSource> file;
    if (on_disk) file = augmented_file(set, pca, N, b, F, threads, scratch);
    else X = augmented_set(set, pca, N, b, F, threads);
    const double make_s = since(tg);
    const double x_mb = 8e-6 * static_cast<double>(N) * F * b;
    for (MedianBound bound : bounds) {
      MedianOptions o;
      o.method = MedianMethod::Sampled;
      o.confidence = confidence;
      o.bound = bound;
      reset_peak();
      const auto t0 = std::chrono::steady_clock::now();
      const MedianResult r = on_disk ? sampled_median(*file, F, b, P, threads, o, {}, tile_rows)
                                     : sampled_median(X, F, b, P, threads, o);
      const double s = since(t0), rss = peak_rss_mb();
      const double all = static_cast<double>(N) * static_cast<double>(N - 1);
      const auto known = exact_of.find(N);
      const std::string same = known == exact_of.end() ? "unknown" : known->second == r.median ? "yes" : "NO";
      const char* bn = name_of(kMedianBoundNames, bound);
      if (same == "NO") checks = std::string("sampled median (") + bn + ") differs from the exact one at N = " + std::to_string(N);
      std::printf("sampled N=%-7zu %-11s %9.1f s  %12zu pairs (%.5f of N(N-1)), %d rounds, %zu survivors, peak RSS "
                  "%7.1f MB (X %6.1f MB %s), median %lld, row sum %.17g, exact median: %s\n",
                  N, bn, s, r.pairs, static_cast<double>(r.pairs) / all, r.rounds, r.survivors, rss, x_mb,
                  on_disk ? "on disk" : "in memory", static_cast<long long>(r.median), r.row_sum, same.c_str());
      std::fflush(stdout);
      bench::JsonRow row;
      row.set("what", "sampled").set("bound", bn).set("N", N).set("seconds", s).set("pairs", r.pairs).set(
          "pair_share", static_cast<double>(r.pairs) / all).set("rounds", r.rounds).set("survivors", r.survivors).set(
          "median", static_cast<long long>(r.median)).set("row_sum", r.row_sum).set("peak_rss_mb", rss).set(
          "x_mb", x_mb).set("exact_median", same).set("source", source).set("make_x_s", make_s);
      if (on_disk) row.set("tile_rows", tile_rows).set("scratch_bytes", file->bytes());
      if (exact_rate > 0) row.set("projected_s_at_exact_rate", static_cast<double>(r.pairs) / exact_rate);
      rows.push_back(row);
    }
  }
  std::printf("checks: %s\n", checks.c_str());

  bench::JsonRow params;
  params.set("exact_N", exact_N).set("sampled_N", sampled_list).set("seeds_N", seeds_N).set("seeds", seeds).set(
      "confidence", confidence).set("bounds", bounds_list).set("exact_kernels", kernels_list).set("exact_repeat", exact_repeat).set("precision", precision).set("source", source).set("F", F).set("b", b).set("D", D).set("threads", cores);
  if (!json.empty() && !bench::write_bench_json(json, "bench_median", GAITFLOW_SOURCE_DIR, params, rows, checks)) {
    std::fprintf(stderr, "cannot write %s\n", json.c_str());
    return 1;
  }
  return checks == "ok" ? 0 : 1;
}
