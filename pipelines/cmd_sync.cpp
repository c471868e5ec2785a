// `gaitflow sync`.
#include <iomanip>
#include <iostream>

#include "engine/errors.hpp"
#include "pipelines/cli.hpp"
#include "pipelines/sync.hpp"

namespace gaitflow::cli {

/// Adds the options shared by every command that synchronises (sync, train, identify, ...).
void add_sync_options(CLI::App* cmd, SyncParams& p) {
  cmd->add_option("--b", p.b, "PCA dimensions (1..36)")->capture_default_str();
  cmd->add_option("--mu", p.mu, "DSI penalty per unit change of disparity (>= 0)")->capture_default_str();
  cmd->add_option("--D", p.D, "DSI disparity range [-D, D] (< F)")->capture_default_str();
  cmd->add_option("--frames", p.F,
                  "resampled frames F: 3..10000, or 0 = the longest training cycle; refused (exit 2) when the "
                  "estimated memory (6 x cycles x F x b doubles, plus F x (F + 2D) per thread) exceeds 3/4 of "
                  "the machine's (GAITFLOW_MEMORY_LIMIT=bytes sets the limit)")
      ->capture_default_str();
  add_enum_option(cmd, "--boundary", p.boundary, kBoundaryNames);
  add_enum_option(cmd, "--scope", p.scope, kScopeNames);
  add_enum_option(cmd, "--precision", p.precision, kPrecisionNames,
                  "double | float: arithmetic of the all-pairs distances (float: about 2x faster; paths stay double)");
}

void add_sync_commands(CLI::App& app, Action& action) {
  struct Opts {
    SyncOptions o;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand(
      "sync",
      "PCA space, cubic-spline resampling, all-pairs DSI synchronisation, median cycle, and every\n"
      "cycle synchronised to it (SPEC 4-7). Reuses /sync/<key> when the parameters match.\n"
      "Example: gaitflow sync --store paper.h5 --b 10 --mu 0.05 --D 20 --scope subject");
  cmd->add_option("--store", o->o.store, "HDF5 store written by `gaitflow ingest`")->required();
  add_sync_options(cmd, o->o.params);
  add_threads_option(cmd, o->o.threads);
  cmd->add_flag("--force", o->o.force, "recompute even if the same parameters were synchronised before");
  cmd->callback([o, &action] {
    action = [o] {
      const SyncSummary s = run_sync(o->o);
      std::cout << (s.reused ? "reused " : "wrote ") << "/sync/" << s.key << " (F = " << s.F << ", "
                << std::fixed << std::setprecision(3) << s.seconds << " s)\n";
      std::cout << "explained variance (cumulative) b=1..12:";
      for (std::size_t k = 0; k < 12 && k < s.explained.size(); ++k)
        std::cout << " " << std::setprecision(3) << s.explained[k];
      std::cout << "\n";
      for (const auto& [name, row] : s.medians) std::cout << "median of " << name << ": cycle " << row << "\n";
      return 0;
    };
  });
}

}  // namespace gaitflow::cli
