#pragma once
// The gaitflow command line: one registration function per command family.
#include <CLI/CLI.hpp>
#include <functional>
#include <string>
#include <vector>

#include "engine/enum_names.hpp"
#include "engine/errors.hpp"
#include "pipelines/paper.hpp"
#include "pipelines/sync.hpp"
#include "nodes/model.hpp"
#include "pipelines/python_scripts.hpp"

namespace gaitflow::cli {

/// A command's action, run after parsing; returns the exit code.
using Action = std::function<int()>;

/// Each command family adds its subcommands to `app` and sets `action` when chosen.
void add_ingest_commands(CLI::App& app, Action& action);    // ingest, info
void add_sync_commands(CLI::App& app, Action& action);      // sync
void add_model_commands(CLI::App& app, Action& action);     // train, analyze, export
void add_plot_commands(CLI::App& app, Action& action);      // plot
void add_identify_commands(CLI::App& app, Action& action);  // identify, openset
void add_openset_command(CLI::App& app, Action& action);     // openset (pipelines/cmd_openset.cpp)
void add_paper_commands(CLI::App& app, Action& action);     // paper
void add_sweep_commands(CLI::App& app, Action& action);     // sweep
void add_augment_commands(CLI::App& app, Action& action);   // augment
void add_report_commands(CLI::App& app, Action& action);    // report
void add_format_commands(CLI::App& app, Action& action);    // compare-formats, ingest-xformat

/// Adds --format (one of `formats`) and --dpi to `cmd`; a bad value is refused at parse time (exit 2).
void add_figure_format_options(CLI::App* cmd, FigureFormat& f, const std::vector<std::string>& formats);

/// An option naming one value of an enum's table (engine/enum_names.hpp): sets `value` when
/// given, shows its current name as the default, and refuses any other name at parse time
/// (exit 2) with parse_enum's message. `help` empty: the table's names, "a | b | c".
template <class E, std::size_t N>
CLI::Option* add_enum_option(CLI::App* cmd, const std::string& name, E& value, const EnumTable<E, N>& table,
                             const std::string& help = "") {
  return cmd
      ->add_option_function<std::string>(
          name,
          [&value, &table, name](const std::string& s) {
            try {
              value = parse_enum(table, s, name);
            } catch (const UsageError& e) {
              throw CLI::ValidationError(e.what());
            }
          },
          help.empty() ? enum_choices(table, " | ") : help)
      ->default_str(name_of(table, value));
}

/// --store, required; `help` says which store the command wants.
CLI::Option* add_store_option(CLI::App* cmd, std::string& store, const std::string& help = "HDF5 store");

/// --data of the commands that read CMU trials (ingest, paper).
void add_data_option(CLI::App* cmd, std::string& data);
/// --markers: the marker set C3D files are read with (a map file or a built-in set's name);
/// `what` ends the help (the default, or what the option is for).
CLI::Option* add_markers_option(CLI::App* cmd, std::string& markers, const std::string& what);

/// Makes `run` the action when `cmd` is the command given (CLI11 calls back after parsing).
void on_run(CLI::App* cmd, Action& action, Action run);

/// --threads of every parallel command: 0 = all cores; 1..kMaxThreads (engine/graph.hpp), more
/// than the cores running as many as the cores; anything else is a usage error (exit 2).
void add_threads_option(CLI::App* cmd, int& threads, const std::string& what = "worker threads");

/// The options every synchronising command shares (--b, --mu, --D, --frames, --boundary, --scope,
/// --precision); the defaults shown are p's.
void add_sync_options(CLI::App* cmd, SyncParams& p);

/// The options of commands that learn models (--d, --ends, --splice-window).
void add_model_options(CLI::App* cmd, ModelOptions& m);

/// --exclude and --skip-ineligible of the identification protocols (identify, sweep).
void add_subject_options(CLI::App* cmd, std::string& exclude, bool& skip_ineligible);
/// "55,12" -> {55, 12}; "" -> {}; throws UsageError naming a bad item.
std::vector<int> parse_exclude(const std::string& list);

/// `gaitflow plan <command> ...` or `--plan` (with `--dot`): print the command's stage plan instead
/// of running it (sync, train, analyze, identify, sweep, paper).
bool plan_requested();
/// Prints `plan` as text (with `title`) or, with --dot, as Graphviz DOT; returns 0.
int print_stage_plan(const StagePlan& plan, const std::string& title);
/// --dot was given.
bool plan_dot();
/// `paper --plan`: the stage graph after the ingest (against OUT/paper.h5 when it exists, else a
/// temporary ingest of the trials to size it).
int print_paper_plan(const PaperOptions& opt);

/// Entry point used by main() (and by tests): parses, runs, maps errors to exit codes.
int main(int argc, char** argv);

}  // namespace gaitflow::cli
