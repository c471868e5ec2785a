#include "pipelines/cli.hpp"

#include <iostream>

#include "engine/errors.hpp"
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
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);
    return rc == 0 ? 0 : 2;
  }
  try {
    return action ? action() : 0;
  } catch (const Error& e) {
    std::cerr << "gaitflow: error: " << e.what() << "\n";
    return e.exit_code();
  } catch (const std::exception& e) {
    std::cerr << "gaitflow: internal error: " << e.what() << "\n";
    return 1;
  }
}

}  // namespace gaitflow::cli
