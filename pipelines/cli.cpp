#include "pipelines/cli.hpp"

#include <algorithm>
#include <cstdlib>
#include <iostream>

#include "engine/distributed.hpp"
#include "engine/errors.hpp"
#include "engine/graph.hpp"
#include "engine/progress.hpp"
#include "pipelines/stages.hpp"
#include "pipelines/producer.hpp"

namespace gaitflow::cli {

void add_threads_option(CLI::App* cmd, int& threads, const std::string& what) {
  const std::string range = "0.." + std::to_string(kMaxThreads);
  cmd->add_option_function<int>(
         "--threads",
         [&threads, range](const int& n) {
           if (n < 0 || n > kMaxThreads)
             throw CLI::ValidationError("--threads must be in " + range + " (0 = all cores), got " + std::to_string(n));
           threads = n;
         },
         what + " (0 = all cores; at most " + std::to_string(kMaxThreads) +
             "; more than the cores run as many as the cores, results never depend on it)")
      ->type_name("INT")
      ->default_str("0");
}

namespace {

bool g_plan = false, g_dot = false;

/// `gaitflow [global options] plan COMMAND ...` -> `gaitflow [global options] COMMAND --plan ...`.
std::vector<std::string> rewrite_plan_command(int argc, char** argv) {
  std::vector<std::string> args(argv, argv + argc);
  for (std::size_t k = 1; k < args.size(); ++k) {
    const std::string& a = args[k];
    if (a == "--progress") {
      ++k;
      continue;
    }
    if (!a.empty() && a[0] == '-') continue;
    if (a != "plan") break;
    if (k + 1 >= args.size() || args[k + 1].empty() || args[k + 1][0] == '-')
      throw UsageError(
          "plan: name the command to plan: sync, train, analyze, identify, sweep or paper "
          "(e.g. gaitflow plan identify --store S --protocol subseq)");
    args.erase(args.begin() + static_cast<std::ptrdiff_t>(k));
    args.insert(args.begin() + static_cast<std::ptrdiff_t>(k) + 1, "--plan");
    break;
  }
  return args;
}

}  // namespace

bool plan_requested() { return g_plan; }
bool plan_dot() { return g_dot; }

int print_stage_plan(const StagePlan& plan, const std::string& title) {
  print_plan(plan, g_dot, title);
  return 0;
}

CLI::Option* add_store_option(CLI::App* cmd, std::string& store, const std::string& help) {
  return cmd->add_option("--store", store, help)->required();
}

void add_data_option(CLI::App* cmd, std::string& data) {
  cmd->add_option("--data", data, "CMU data directory (else $GAITFLOW_DATA, data/cmu, ../shared/data/cmu)");
}

CLI::Option* add_markers_option(CLI::App* cmd, std::string& markers, const std::string& what) {
  return cmd
      ->add_option("--markers", markers,
                   "C3D marker map (JSON, docs/data.md), or a built-in set: cmu (SPEC's: the joints as the markers) | "
                   "cmu-anatomical (joint centres, issue 17) | plugin-gait | anatomical (cmu-anatomical where the "
                   "file has its markers, else detect); " + what)
      ->check(CLI::ExistingFile | CLI::IsMember({"cmu-anatomical", "cmu", "plugin-gait", "anatomical"}, CLI::ignore_case));
}

void on_run(CLI::App* cmd, Action& action, Action run) {
  cmd->callback([&action, run = std::move(run)] { action = run; });
}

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

void add_model_options(CLI::App* cmd, ModelOptions& m) {
  cmd->add_option("--d", m.d, "direction window (postures)")->capture_default_str();
  add_enum_option(cmd, "--ends", m.ends, kEndsNames,
                  "periodic | splice (the paper's splice-and-spline of the cycle ends)");
  cmd->add_option("--splice-window", m.splice_window, "frames re-splined each side of the junction (splice)")
      ->capture_default_str();
}

void add_subject_options(CLI::App* cmd, std::string& exclude, bool& skip_ineligible) {
  cmd->add_option("--exclude", exclude, "subjects left out of the protocols, comma separated ('' = none)")
      ->capture_default_str();
  cmd->add_flag("--skip-ineligible", skip_ineligible,
                "leave out subjects with a single cycle (holdout trial: a single trial) instead of stopping "
                "with an error (method.md §10 leaves them out silently)");
}

std::vector<int> parse_exclude(const std::string& list) {
  std::vector<int> out;
  for (std::size_t pos = 0; pos < list.size();) {
    const std::size_t c = std::min(list.find(',', pos), list.size());
    const std::string item = list.substr(pos, c - pos);
    std::size_t used = 0;
    int v = 0;
    try {
      v = std::stoi(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used == 0 || used != item.size()) throw UsageError("--exclude: '" + item + "' is not a subject number");
    out.push_back(v);
    pos = c + 1;
  }
  return out;
}

int main(int argc, char** argv) {
  g_plan = g_dot = false;
  std::vector<std::string> args;
  try {
    args = rewrite_plan_command(argc, argv);
  } catch (const Error& e) {
    std::cerr << "gaitflow: " << e.what() << "\n";
    return e.exit_code();
  }
  std::vector<char*> argp;
  for (auto& a : args) argp.push_back(a.data());
  argc = static_cast<int>(argp.size());
  argv = argp.data();
  CLI::App app{
      "gaitflow: gait analysis and identification from 3D motion capture "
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
  app.add_flag("--plan", g_plan,
               "print the command's stage plan (each stage, its key, computed or reused, estimated cost) "
               "instead of running it; also `gaitflow plan COMMAND ...`");
  app.add_flag("--dot", g_dot, "with --plan: the plan as Graphviz DOT (render with `dot -Tpng`)");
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
  add_format_commands(app, action);
  for (CLI::App* sub : app.get_subcommands([](CLI::App*) { return true; }))
    sub->footer(
        "Global options (before or after the command): --progress auto|tty|json|none, -q/--quiet, --plan [--dot]; "
        "see `gaitflow --help`.");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);
    return rc == 0 ? 0 : 2;
  }
  // Distributed runs (mpirun -np K): sync splits its all-pairs pass and sweep its grid over the
  // ranks; every other command runs on rank 0 alone. Only rank 0 prints results and progress.
  std::string command;
  for (const CLI::App* sub : app.get_subcommands()) command = sub->get_name();
  const bool distributed_command = command == "sync" || command == "sweep";
  if (g_dot && !g_plan) {
    std::cerr << "gaitflow: --dot needs --plan (or `gaitflow plan " << command << " ...`)\n";
    return 2;
  }
  if (g_plan && command != "sync" && command != "train" && command != "analyze" && command != "identify" &&
      command != "sweep" && command != "paper") {
    std::cerr << "gaitflow: " << command << " has no stage plan (--plan works with sync, train, analyze, identify, "
              << "sweep and paper)\n";
    return 2;
  }
  if (!dist::is_root()) {
    if (!distributed_command) return 0;
    std::cout.setstate(std::ios::failbit);
  }
  const auto fail = [&](int code, const std::string& what) {
    if (dist::size() > 1) {
      std::cerr << "gaitflow: rank " << dist::rank() << " of " << dist::size() << ": " << what
                << (dist::work().empty() ? "" : " (it held " + dist::work() + ")")
                << "; ending every rank, the store is unchanged\n";
      dist::abort_all(code);
    }
    std::cerr << "gaitflow: " << what << "\n";
    return code;
  };
  int rc = 0;
  try {
    progress::Settings ps;
    ps.mode = progress::parse_mode(progress_mode);
    ps.quiet = quiet;
    if (const char* d = std::getenv("GAITFLOW_PROGRESS_DELAY"); d && *d) ps.tty_delay = std::atof(d);  // for tests
    ps.command = command;
    if (!dist::is_root()) ps.mode = progress::Mode::None;
    progress::configure(ps);
    for (const CLI::App* sub : app.get_subcommands())
      if (const CLI::Option* t = sub->get_option_no_throw("--threads"); t && t->count() && dist::is_root())
        if (const int n = t->as<int>(); n > hardware_threads())
          progress::note("gaitflow: --threads " + std::to_string(n) + ": this machine runs " +
                         std::to_string(hardware_threads()) + " threads at once, so " +
                         std::to_string(hardware_threads()) + " are used (results do not depend on the count)");
    rc = action ? action() : 0;
  } catch (const Error& e) {
    progress::finish(e.exit_code());
    return fail(e.exit_code(), std::string("error: ") + e.what());
  } catch (const std::exception& e) {
    progress::finish(1);
    return fail(1, std::string("internal error: ") + e.what());
  }
  progress::finish(rc);
  return rc;
}

}  // namespace gaitflow::cli
