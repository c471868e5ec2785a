#include "pipelines/cli.hpp"

#include <cstdlib>
#include <iostream>

#include "engine/errors.hpp"
#include "engine/progress.hpp"
#include "pipelines/producer.hpp"

namespace gaitflow::cli {

int main(int argc, char** argv) {
  CLI::App app{"gaitflow: gait analysis and identification from 3D motion capture "
               "(parallel dataflow engine)\n\n"
               "Examples:\n"
               "  gaitflow paper --out out/paper             # the paper's experiments end to end\n"
               "  gaitflow ingest --store paper.h5 --trials paper\n"
               "  gaitflow sync --store paper.h5 --scope subject\n"
               "  gaitflow identify --store paper.h5 --protocol subseq\n"};
  app.set_version_flag("--version", producer_string());
  app.require_subcommand(1);
  app.fallthrough();  // the global options below may also follow the command's name
  std::string progress_mode = "auto";
  bool quiet = false;
  app.add_option("--progress", progress_mode,
                 "auto (a bar on stderr when it is a terminal and the command runs over 1 s) | tty | json "
                 "(one JSON object per line on stderr) | none")
      ->capture_default_str();
  app.add_flag("-q,--quiet", quiet, "no progress and no informational messages (errors and results still print)");
  Action action;
  add_ingest_commands(app, action);
  add_sync_commands(app, action);
  add_model_commands(app, action);
  add_plot_commands(app, action);
  add_identify_commands(app, action);
  add_paper_commands(app, action);
  add_sweep_commands(app, action);
  add_augment_commands(app, action);
  add_report_commands(app, action);
  for (CLI::App* sub : app.get_subcommands([](CLI::App*) { return true; }))
    sub->footer("Global options (before or after the command): --progress auto|tty|json|none, -q/--quiet; "
                "see `gaitflow --help`.");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);
    return rc == 0 ? 0 : 2;
  }
  int rc = 0;
  try {
    progress::Settings ps;
    ps.mode = progress::parse_mode(progress_mode);
    ps.quiet = quiet;
    if (const char* d = std::getenv("GAITFLOW_PROGRESS_DELAY"); d && *d) ps.tty_delay = std::atof(d);  // for tests
    for (const CLI::App* sub : app.get_subcommands()) ps.command = sub->get_name();
    progress::configure(ps);
    rc = action ? action() : 0;
  } catch (const Error& e) {
    progress::finish(e.exit_code());
    std::cerr << "gaitflow: error: " << e.what() << "\n";
    return e.exit_code();
  } catch (const std::exception& e) {
    progress::finish(1);
    std::cerr << "gaitflow: internal error: " << e.what() << "\n";
    return 1;
  }
  progress::finish(rc);
  return rc;
}

}  // namespace gaitflow::cli
