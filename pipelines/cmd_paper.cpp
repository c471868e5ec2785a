// `gaitflow paper`: the main job.
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "pipelines/cli.hpp"
#include "pipelines/ingest.hpp"
#include "pipelines/paper.hpp"

namespace fs = std::filesystem;

namespace gaitflow::cli {

int print_paper_plan(const PaperOptions& opt) {
  const ReadScope scope;
  std::string store = (fs::path(opt.out) / "paper.h5").string();
  std::string title = "gaitflow paper (after its ingest; " + store + ")";
  fs::path tmp;
  if (!fs::exists(store)) {
    // Nothing ingested yet: the trials are parsed into a temporary store to size the plan.
    char dir[] = "/tmp/gaitflow-plan-XXXXXX";
    if (!::mkdtemp(dir))
      throw StoreError(std::string("paper --plan: cannot make a temporary directory: ") + std::strerror(errno));
    tmp = dir;
    store = (tmp / "paper.h5").string();
    (void)run_ingest(paper_ingest_options(opt, store));
    title = "gaitflow paper (after its ingest of " + std::to_string(paper_trials().size()) + " trials from " +
            opt.data_dir + ")";
  }
  try {
    const PaperJob job = plan_paper(store, opt, true);
    print_stage_plan(*job.plan, title);
  } catch (...) {
    std::error_code ec;
    if (!tmp.empty()) fs::remove_all(tmp, ec);
    throw;
  }
  std::error_code ec;
  if (!tmp.empty()) fs::remove_all(tmp, ec);
  return 0;
}


void add_paper_commands(CLI::App& app, Action& action) {
  struct Opts {
    PaperOptions o;
    std::string data;
    bool no_figures = false, no_table = false;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* cmd =
      app.add_subcommand("paper",
                         "The paper's experiments end to end: ingest the training set, synchronise, learn the action\n"
                         "and subject models, the gait-analysis example, both identification protocols, figures and\n"
                         "summary.md with the tables and per-stage times.\n"
                         "Example: gaitflow paper --data ~/cmu --out out/paper");
  add_data_option(cmd, o->data);
  cmd->add_option("--out", o->o.out, "output directory (store, figures, summary.md)")->capture_default_str();
  add_threads_option(cmd, o->o.threads);
  add_enum_option(cmd, "--cycles", o->o.cycles.rule, kCycleRuleNames,
                  "cycle boundaries of the ingest: leg-angle (the paper's) | heel-strike (method.md, Gait events)");
  add_enum_option(cmd, "--cycle-foot", o->o.cycles.foot, kFootNames,
                  "the foot whose heel strikes delimit --cycles heel-strike cycles: left | right");
  add_enum_option(cmd, "--gait-events", o->o.cycles.events, kEventMethodNames,
                  "the events the strides (gait parameters) and heel-strike cycles use: zeni (default) | oconnor");
  cmd->add_flag("--no-figures", o->no_figures, "skip the figures");
  cmd->add_flag("--no-table", o->no_table, "skip the alpha x covariance accuracy table");
  cmd->add_flag("--keep-tests,!--no-keep-tests", o->o.keep_tests,
                "store the identifications' per-test arrays (default; the confusion figures' test counts read them)");
  on_run(cmd, action, [o] {
    o->o.data_dir = resolve_data_dir(o->data);
    o->o.figures = !o->no_figures;
    o->o.table = !o->no_table;
    if (plan_requested()) return print_paper_plan(o->o);
    const std::string summary = run_paper(o->o);
    std::cout << "wrote " << summary << "\n";
    return 0;
  });
}

}  // namespace gaitflow::cli
