// `gaitflow openset`: the open-set evaluation and threshold calibration (pipelines/openset.hpp).
#include <iostream>

#include "engine/errors.hpp"
#include "pipelines/cli.hpp"
#include "pipelines/openset.hpp"

namespace gaitflow::cli {

void add_openset_command(CLI::App& app, Action& action) {
  auto o = std::make_shared<OpensetOptions>();
  o->sync.scope = SyncScope::Subject;
  CLI::App* cmd = app.add_subcommand(
      "openset",
      "Open-set identification (method.md \"Open-set identification\"): genuine trial-disjoint queries of the\n"
      "enrolled subjects against leave-one-subject-out impostors and strangers (trials of subjects never\n"
      "enrolled); per score normalisation the ROC/DET, equal error rate, CMC and the rates at a threshold\n"
      "calibrated on the training data alone. Stores /openset/<key>, the threshold `identify --query` uses.\n"
      "Example: gaitflow openset --store paper.h5 --strangers data/asfamc/03 data/asfamc/06");
  add_store_option(cmd, o->store, "HDF5 store written by `gaitflow ingest` (the enrolled subjects)");
  cmd->add_option("--strangers", o->strangers, "trial files or directories of subjects not in the store");
  cmd->add_option("--cross-format", o->cross_format,
                  "training trials in another format (files or directories, e.g. data/bvh): calibrates a "
                  "threshold for queries in that format");
  add_enum_option(cmd, "--format", o->format, kFormatNames, "stranger file format: " + enum_choices(kFormatNames, " | "));
  add_markers_option(cmd, o->markers, "the set of C3D strangers and --cross-format trials")->capture_default_str();
  add_enum_option(cmd, "--norm", o->norm, kScoreNormNames, "the normalisation stored as the query default");
  cmd->add_option("--far", o->far,
                  "calibrate the thresholds at this false-accept rate of the leave-one-subject-out impostors "
                  "(0..1; default: at the equal error rate)");
  cmd->add_option("--alpha", o->params.alpha, "direction weight alpha")->capture_default_str();
  add_enum_option(cmd, "--covariance", o->params.covariance, kCovarianceNames);
  add_sync_options(cmd, o->sync);
  add_model_options(cmd, o->model);
  add_threads_option(cmd, o->threads);
  cmd->add_option("--queries-csv", o->queries_csv,
                  "write every cycle query (kind, scores against every model, its vector in the PCA metric) to this "
                  "CSV, e.g. for scripts/openset_stats.py");
  cmd->add_flag("--windows", o->windows,
               "also evaluate open-set statistics of the queries' windows of d postures (win-mean, win-median, "
               "win-vote; per cycle and per trial: every window of its cycles)");
  cmd->add_option("--windows-csv", o->windows_csv,
                  "write every cycle query's windows of d postures (their best score against every model) to this CSV");
  auto per_subject = std::make_shared<ScoreNorm>(ScoreNorm::Raw);
  add_enum_option(cmd, "--per-subject", *per_subject, kScoreNormNames,
                  "also print, for this normalisation, every subject's genuine and leave-one-subject-out queries "
                  "(counts, medians, rejected / accepted at the threshold)");
  on_run(cmd, action, [o, cmd, per_subject] {
    if (o->sync.scope != SyncScope::Subject) throw UsageError("openset uses per-subject models: --scope must be subject");
    o->params.d = o->model.d;
    const OpensetResult r = run_openset(*o);
    print_openset(r, std::cout);
    if (cmd->count("--per-subject")) print_openset_subjects(r, *per_subject, std::cout);
    return 0;
  });
}

}  // namespace gaitflow::cli
