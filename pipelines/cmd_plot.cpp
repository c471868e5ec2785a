// `gaitflow plot`: figures from a store, drawn by scripts/plot.py (matplotlib + h5py).
#include <cstdlib>
#include <filesystem>
#include <iostream>

#include "engine/errors.hpp"
#include "pipelines/cli.hpp"

namespace gaitflow::cli {

std::string plot_script_path() {
  if (const char* e = std::getenv("GAITFLOW_PLOT_SCRIPT"); e && *e) return e;
  return std::string(GAITFLOW_SOURCE_DIR) + "/scripts/plot.py";
}

int run_plot(const std::string& store, const std::string& out, bool quiet) {
  const std::string script = plot_script_path();
  if (!std::filesystem::exists(script)) throw UsageError("plot script not found: " + script);
  if (!std::filesystem::exists(store)) throw DataError(store + ": no such store");
  // Debian's python3 has python3-matplotlib and python3-h5py; a pyenv python on PATH may not.
  const std::string python = std::filesystem::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3";
  const std::string cmd = python + " '" + script + "' --store '" + store + "' --out '" + out + "'" +
                          (quiet ? " >/dev/null" : "");
  const int rc = std::system(cmd.c_str());
  if (rc != 0) throw DataError("plot script failed (" + cmd + ")");
  return 0;
}

void add_plot_commands(CLI::App& app, Action& action) {
  struct Opts {
    std::string store, out = "figures";
    bool quiet = false;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand(
      "plot", "Draw the figures (PNG) of a store: PCA before/after sync, the model, the analysis.\n"
              "Example: gaitflow plot --store paper.h5 --out figures");
  cmd->add_option("--store", o->store, "HDF5 store")->required();
  cmd->add_option("--out", o->out, "output directory")->capture_default_str();
  cmd->add_flag("--quiet", o->quiet, "print nothing");
  cmd->callback([o, &action] { action = [o] { return run_plot(o->store, o->out, o->quiet); }; });
}

}  // namespace gaitflow::cli
