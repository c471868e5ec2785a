// `gaitflow train`, `gaitflow analyze`, `gaitflow export`.
#include <iomanip>
#include <iostream>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "pipelines/analyze.hpp"
#include "pipelines/angles.hpp"
#include "pipelines/cli.hpp"
#include "pipelines/export.hpp"
#include "pipelines/openset.hpp"
#include "pipelines/train.hpp"

namespace gaitflow::cli {

void add_model_commands(CLI::App& app, Action& action) {
  {
    struct TrainExtra {
      double far = -1;
      bool no_calibrate = false;
      Covariance covariance = kQueryCovariance;
    };
    auto o = std::make_shared<TrainOptions>();
    auto x = std::make_shared<TrainExtra>();
    CLI::App* cmd =
        app.add_subcommand("train",
                           "Learn action models (mean performance, sigma_t, direction vectors; method.md §8) from a\n"
                           "synchronised set, running or reusing the sync it needs.\n"
                           "Example: gaitflow train --store paper.h5 --scope subject --d 10");
    add_store_option(cmd, o->store, "HDF5 store written by `gaitflow ingest`");
    add_sync_options(cmd, o->sync);
    add_model_options(cmd, o->model);
    cmd->add_option("--far", x->far,
                    "calibrate the open-set threshold `identify --query` uses at this false-accept rate "
                    "(0..1; default: at the equal error rate; see `gaitflow openset`)");
    cmd->add_flag("--no-calibrate", x->no_calibrate, "do not calibrate the open-set threshold");
    add_enum_option(cmd, "--covariance", x->covariance, kCovarianceNames,
                    "the covariance the open-set threshold is calibrated for: model (the query default: the lower "
                    "equal error rate, docs/method.md) | pca (the paper's; query with `identify --query --covariance "
                    "pca`) | action");
    add_threads_option(cmd, o->threads);
    on_run(cmd, action, [o, x] {
      if (plan_requested()) return print_stage_plan(*plan_train(*o, true).plan, "gaitflow train");
      if (x->far >= 0 && !(x->far <= 1)) throw UsageError("--far must be between 0 and 1");
      const TrainSummary s = run_train(*o);
      std::cout << (s.model_reused ? "reused " : "wrote ") << "/models/" << s.model_key << " (" << s.n_cycles.size()
                << " models, sync " << (s.sync_reused ? "reused" : "computed") << ", " << std::fixed
                << std::setprecision(3) << s.seconds << " s)\n";
      for (const auto& [name, n] : s.n_cycles) std::cout << "  " << name << ": " << n << " cycles\n";
      if (!x->no_calibrate) print_calibration(calibrate_open_set(o->store, o->sync, o->model, x->far, o->threads, x->covariance), std::cout);
      return 0;
    });
  }
  {
    struct Opts {
      AnalyzeOptions o;
      std::string cycles, limbs = "hip,shoulders,right_arm,right_thigh";
    };
    auto o = std::make_shared<Opts>();
    CLI::App* cmd = app.add_subcommand(
        "analyze",
        "Gait analysis (method.md §9): synchronise chosen cycles to the action's time pattern and compare\n"
        "their limbs' world-frame direction cosines phase by phase.\n"
        "Example: gaitflow analyze --store paper.h5 --cycles 02_01:0,05_01:0,07_02:0 "
        "--limbs hip,shoulders,right_arm,right_thigh");
    add_store_option(cmd, o->o.store);
    cmd->add_option("--cycles", o->cycles, "SS_TT:k,... (k-th kept cycle of trial SS_TT)")->required();
    cmd->add_option("--limbs", o->limbs, "limb names, comma separated")->capture_default_str();
    add_sync_options(cmd, o->o.sync);
    add_model_options(cmd, o->o.model);
    add_threads_option(cmd, o->o.threads);
    on_run(cmd, action, [o] {
      if (o->o.sync.scope != SyncScope::All)
        throw UsageError("analyze uses the action's time pattern: --scope must be all");
      o->o.cycles = parse_cycle_list(o->cycles);
      o->o.limbs = split(o->limbs);
      if (plan_requested()) return print_stage_plan(*plan_analyze(o->o, true).plan, "gaitflow analyze");
      const AnalyzeSummary s = run_analyze(o->o);
      std::cout << "wrote /analysis/" << s.key << " (F = " << s.F << ")\n";
      std::cout << "  cycles:";
      for (std::size_t i = 0; i < s.cycle_names.size(); ++i)
        std::cout << (i ? "," : "") << " " << o->o.cycles[i] << " = " << s.cycle_names[i];
      std::cout << "\n";
      std::cout << "  largest angle between corresponding limbs (degrees, phase p of F):\n";
      for (const auto& d : s.differences)
        std::cout << "    " << std::left << std::setw(14) << d.limb << std::right << d.a << " vs " << d.b << ": max "
                  << std::fixed << std::setprecision(1) << d.max_deg << " at p=" << d.at_phase << ", mean "
                  << d.mean_deg << "\n";
      std::cout << "  mean deviation from the action model (sigma per dimension):";
      for (std::size_t i = 0; i < s.mean_deviation_sigma.size(); ++i)
        std::cout << " " << o->o.cycles[i] << "=" << std::setprecision(2) << s.mean_deviation_sigma[i];
      std::cout << "\n";
      return 0;
    });
  }
  {
    struct Opts {
      AnglesOptions o;
      std::string compare;
    };
    auto o = std::make_shared<Opts>();
    CLI::App* cmd = app.add_subcommand(
        "angles",
        "Sagittal joint angles (method.md §9): hip and knee flexion, ankle dorsiflexion where the trials have\n"
        "feet, of every kept cycle over the synchronised phase (the median cycle's, scope all); per subject\n"
        "mean +- s.d., peak knee flexion in swing, range of motion, and where two walkers differ most.\n"
        "Example: gaitflow angles --store paper.h5 --compare 02,05");
    add_store_option(cmd, o->o.store);
    cmd->add_option("--compare", o->compare, "two subjects SS,SS whose mean curves are compared (default: the first two)");
    add_sync_options(cmd, o->o.sync);
    add_threads_option(cmd, o->o.threads);
    on_run(cmd, action, [o] {
      if (o->o.sync.scope != SyncScope::All)
        throw UsageError("angles uses the phase of the scope-all synchronisation: --scope must be all");
      std::vector<int> pick;
      if (!o->compare.empty()) {
        for (const auto& s : split(o->compare)) {
          try {
            pick.push_back(std::stoi(s));
          } catch (const std::exception&) {
            throw UsageError("--compare: '" + s + "' is not a subject number");
          }
        }
        if (pick.size() != 2) throw UsageError("--compare: give two subjects, e.g. 02,05");
      }
      if (plan_requested()) return print_stage_plan(*plan_angles(o->o, true).plan, "gaitflow angles");
      const AnglesResult r = run_angles(o->o);
      print_angles_summary(r, pick, std::cout);
      return 0;
    });
  }
  {
    struct Opts {
      std::string store, what = "/", dir, format = "csv", trials;
      bool raw = false;
    };
    auto o = std::make_shared<Opts>();
    CLI::App* cmd = app.add_subcommand(
        "export",
        "Write the store as tidy CSV tables, one per table, with named columns (trial, cycle within the\n"
        "trial, subject, frame or phase, hip_x ... right_forearm_z, pc1 ...) and subject and trial names\n"
        "(docs/outputs.md lists every table and column). --raw writes each dataset as it is stored.\n"
        "Examples: gaitflow export --store paper.h5 --what identify --csv out/csv\n"
        "          gaitflow export --store paper.h5 --what /sync --raw --csv out/raw");
    add_store_option(cmd, o->store);
    cmd->add_option("--what", o->what,
                    "a store path or: cycles, postures, pca, trials, sync, models, analysis, identify, sweeps, "
                    "augment (/ = everything)")
        ->capture_default_str();
    cmd->add_option("--csv,--out", o->dir, "output directory")->required();
    cmd->add_flag("--raw", o->raw, "one CSV per dataset, as stored (columns c0.., leading indices i0..)");
    cmd->add_option("--format", o->format,
                    "csv | trc (OpenSim markers: the 15 joints, and heels/toes where stored, per trial) | mot "
                    "(OpenSim motion: sagittal joint angles per frame, per trial)")
        ->check(CLI::IsMember({"csv", "trc", "mot"}))
        ->capture_default_str();
    cmd->add_option("--trials", o->trials, "trc/mot: trials SS_TT,... (default: every trial of the store)");
    on_run(cmd, action, [o] {
      if (o->format != "csv") {
        if (o->raw) throw UsageError("--raw is for --format csv");
        const std::vector<std::string> trials = o->trials.empty() ? std::vector<std::string>{} : split(o->trials);
        const auto files = o->format == "trc" ? export_trc(o->store, trials, o->dir) : export_mot(o->store, trials, o->dir);
        std::cout << "wrote " << files.size() << " " << o->format << " files to " << o->dir << "\n";
        return 0;
      }
      const auto files = o->raw ? export_raw(o->store, o->what, o->dir) : export_tables(o->store, o->what, o->dir);
      std::cout << "wrote " << files.size() << " CSV files to " << o->dir << "\n";
      return 0;
    });
  }
}

}  // namespace gaitflow::cli
