// `gaitflow sync`.
#include <iomanip>
#include <iostream>

#include "engine/errors.hpp"
#include "pipelines/cli.hpp"
#include "pipelines/sync.hpp"

namespace gaitflow::cli {

void add_sync_commands(CLI::App& app, Action& action) {
  auto o = std::make_shared<SyncOptions>();
  CLI::App* cmd =
      app.add_subcommand("sync",
                         "PCA space, cubic-spline resampling, all-pairs DSI synchronisation, median cycle, and every\n"
                         "cycle synchronised to it (method.md §4-§7). Reuses /sync/<key> when the parameters match.\n"
                         "Example: gaitflow sync --store paper.h5 --b 10 --mu 0.05 --D 20 --scope subject");
  add_store_option(cmd, o->store, "HDF5 store written by `gaitflow ingest`");
  add_sync_options(cmd, o->params);
  add_threads_option(cmd, o->threads);
  cmd->add_flag("--force", o->force, "recompute even if the same parameters were synchronised before");
  add_enum_option(cmd, "--distances", o->distances, kDistancesNames,
                  "all | none | auto: store the N x N distance matrix of each set (auto: only for sets of at most " +
                      std::to_string(kAutoKeepDistances) +
                      " cycles, 128 MB of float64). The matrix is never held in memory: row sums accumulate as the "
                      "blocks finish and a kept matrix is compressed band by band into a temp file beside the "
                      "store; `identify` recomputes a sync stored without it");
  add_enum_option(cmd, "--median", o->median.method, kMedianMethodNames,
                  "exact | sampled: exact = all N(N-1) pairs; sampled = successive elimination on sampled columns "
                  "with confidence bounds, then the exact row sums of the survivors (docs/method.md §7); "
                  "it keeps no matrix");
  add_enum_option(cmd, "--median-bound", o->median.bound, kMedianBoundNames,
                  "paired | independent: --median sampled eliminates a candidate by the paired differences of its "
                  "distances to a reference's on the same columns (paired, the default) or by its own mean's bound "
                  "against the best upper bound (independent, the first version)");
  cmd->add_option("--confidence", o->median.confidence,
                  "--median sampled: probability that every bound holds, so that the winner is the exact median")
      ->capture_default_str();
  add_enum_option(cmd, "--stream", o->stream, kStreamNames,
                  "auto | on | off: on = the postures read slice by slice, X in a file beside the store (--median "
                  "sampled) or in memory (exact), the synchronised set made in blocks and both [N, F, b] sets "
                  "compressed as they come, never held whole; the store is bitwise the same. Only --scope all in "
                  "one process. auto (the default) streams when the postures and sets the in-memory path holds "
                  "exceed 1 GB (docs/scaling.md)");
  cmd->add_option("--seed", o->median.seed, "--median sampled: seed of the sampled columns")->capture_default_str();
  on_run(cmd, action, [o] {
    if (plan_requested()) {
      if (!sync_run_streams(*o)) return print_stage_plan(*plan_sync(*o, true).plan, "gaitflow sync");
      std::cout << streamed_sync_plan(*o);
      return 0;
    }
    const SyncSummary s = run_sync(*o);
    std::cout << (s.reused ? "reused " : "wrote ") << "/sync/" << s.key << " (F = " << s.F << ", " << std::fixed
              << std::setprecision(3) << s.seconds << " s)\n";
    std::cout << "explained variance (cumulative) b=1..12:";
    for (std::size_t k = 0; k < 12 && k < s.explained.size(); ++k)
      std::cout << " " << std::setprecision(3) << s.explained[k];
    std::cout << "\n";
    for (std::size_t i = 0; i < s.median_names.size(); ++i)
      std::cout << "median of " << s.medians[i].first << ": " << s.median_names[i] << "\n";
    if (!s.reused) std::cout << "median (" << s.median_method << "): " << s.pairs << " ordered pairs computed\n";
    return 0;
  });
}

}  // namespace gaitflow::cli
