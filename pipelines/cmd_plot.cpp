// `gaitflow plot`: figures from a store, drawn by scripts/plot.py (matplotlib + h5py).
#include <cstdlib>
#include <filesystem>
#include <iostream>

#include "engine/errors.hpp"
#include "engine/progress.hpp"
#include "pipelines/cli.hpp"

namespace gaitflow::cli {

int run_plot(const std::string& store, const std::string& out, bool quiet) {
  const std::string script = script_path("plot.py", "GAITFLOW_PLOT_SCRIPT");
  if (!std::filesystem::exists(store)) throw DataError(store + ": no such store");
  const int status = run_python_script(script, {"--store", store, "--out", out}, quiet);
  if (status != 0) throw DataError("plot script " + script + " failed (exit " + std::to_string(status) + ")");
  return 0;
}

void add_plot_commands(CLI::App& app, Action& action) {
  struct Opts {
    std::string store, out = "figures";
  };
  auto o = std::make_shared<Opts>();
  CLI::App* cmd =
      app.add_subcommand("plot",
                         "Draw the figures (PNG) of a store: PCA before/after sync, the model, the analysis.\n"
                         "Example: gaitflow plot --store paper.h5 --out figures");
  add_store_option(cmd, o->store);
  cmd->add_option("--out", o->out, "output directory")->capture_default_str();
  on_run(cmd, action, [o] { return run_plot(o->store, o->out, progress::quiet()); });
}

}  // namespace gaitflow::cli
