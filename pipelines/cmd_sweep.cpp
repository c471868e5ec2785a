// `gaitflow sweep` (parameter sweeps, stored tables, best points) and `gaitflow augment`.
#include <signal.h>

#include <atomic>
#include <cstdio>
#include <iomanip>
#include <iostream>
#include <map>
#include <optional>
#include <set>
#include <sstream>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "pipelines/augment.hpp"
#include "pipelines/cli.hpp"
#include "engine/json.hpp"
#include "engine/progress.hpp"
#include "pipelines/naming.hpp"
#include "pipelines/sweep.hpp"

namespace gaitflow::cli {

namespace {

std::atomic<bool> g_stop{false};  // lock-free: safe to set from a signal handler
static_assert(std::atomic<bool>::is_always_lock_free);

extern "C" void on_stop_signal(int sig) {
  g_stop.store(true);
  ::signal(sig, SIG_DFL);  // a second Ctrl-C kills at once (the store stays consistent anyway)
}

/// Installs the handlers for SIGINT and SIGTERM for its lifetime.
struct StopSignals {
  struct sigaction old_int {
  }, old_term{};
  StopSignals() {
    g_stop.store(false);
    struct sigaction sa {};
    sa.sa_handler = on_stop_signal;
    sigemptyset(&sa.sa_mask);
    ::sigaction(SIGINT, &sa, &old_int);
    ::sigaction(SIGTERM, &sa, &old_term);
  }
  ~StopSignals() {
    ::sigaction(SIGINT, &old_int, nullptr);
    ::sigaction(SIGTERM, &old_term, nullptr);
  }
  StopSignals(const StopSignals&) = delete;
  StopSignals& operator=(const StopSignals&) = delete;
};

std::string num(double v, int prec = 10) {
  std::ostringstream s;
  s << std::setprecision(prec) << v;
  return s.str();
}

std::string point_json(const SweepPoint& p) {
  return "{\"mu\": " + num(p.sync.mu) + ", \"D\": " + std::to_string(p.sync.D) +
         ", \"b\": " + std::to_string(p.sync.b) + ", \"F\": " + std::to_string(p.sync.F) + ", \"boundary\": \"" +
         boundary_name(p.sync.boundary) + "\", \"alpha\": " + num(p.params.alpha) +
         ", \"d\": " + std::to_string(p.params.d) + ", \"covariance\": \"" + covariance_name(p.params.covariance) +
         "\", \"pca_scope\": \"" + pca_scope_name(p.params.pca_scope) + "\", \"holdout\": \"" +
         holdout_name(p.params.holdout) + "\"}";
}

std::string stage_counts_text(const StageCounts& c) {
  std::string s;
  for (std::size_t k = 0; k < kSweepStages; ++k)
    s += (k ? ", " : "") + std::string(sweep_stage_name(static_cast<SweepStage>(k))) + " " +
         std::to_string(c.computed[k]) + "/" + std::to_string(c.reused[k]);
  return s;
}

/// The progress reporter: on a terminal the engine's bar (engine/progress.hpp), one step per
/// point, or one JSON line per finished point.
struct Reporter {
  using Mode = progress::Mode;
  Mode mode = Mode::None;
  progress::Stage* bar = nullptr;  ///< Tty
  std::string last_stage;

  void operator()(const SweepProgress& e) {
    if (mode == Mode::Json) {
      if (e.kind != SweepProgress::Kind::Point) return;
      const SweepRow& r = *e.row;
      std::cerr << "{\"event\": \"point\", \"point\": " << e.index << ", \"done\": " << e.done
                << ", \"total\": " << e.total << ", \"accuracy\": " << num(r.accuracy)
                << ", \"mean_class_accuracy\": " << num(r.mean_class_accuracy) << ", \"seconds\": " << num(r.seconds, 4)
                << ", \"tests\": " << r.tests << ", \"computed\": " << (r.computed ? "true" : "false")
                << ", \"identify\": \"" << json_escape(r.identify_key) << "\", \"params\": " << point_json(r.point)
                << ", \"stages_computed\": " << e.counts.total_computed()
                << ", \"stages_reused\": " << e.counts.total_reused() << ", \"elapsed\": " << num(e.elapsed, 4)
                << ", \"eta\": " << num(e.eta, 4) << "}" << std::endl;
      return;
    }
    if (mode != Mode::Tty || !bar) return;
    if (e.kind == SweepProgress::Kind::Stage) last_stage = e.stage;
    else last_stage.clear();
    bar->set_total(e.total);
    bar->set_done(e.done);
    bar->set_detail("stages " + std::to_string(e.counts.total_computed()) + " computed / " +
                    std::to_string(e.counts.total_reused()) + " reused" +
                    (last_stage.empty() ? "" : ", " + last_stage));
  }
};

/// A point's result_name, showing every parameter the grid varies.
std::string point_name(const SweepOptions& so, const SweepPoint& p) {
  std::set<std::string> varies;
  for (const auto& a : so.grid.axes)
    if (a.size() > 1) varies.insert(a.name);
  return result_name(p.params, p.sync, so.model.ends, varies);
}

void print_best(const std::string& store, std::ostream& out) {
  const Store st = Store::open_read(store);
  const auto tables = read_sweep_tables(st);
  if (tables.empty()) throw DataError(store + ": no stored sweeps (/sweeps)");
  struct Best {
    const SweepTable* table = nullptr;
    std::size_t row = 0;
  };
  std::map<std::string, Best> best;
  for (const auto& t : tables) {
    const std::ptrdiff_t r = best_row(t);
    if (r < 0) continue;
    const auto row = static_cast<std::size_t>(r);
    Best& b = best[t.protocol];
    if (!b.table || better_point(t.accuracy[row], t.mean_class_accuracy[row], b.table->accuracy[b.row],
                                 b.table->mean_class_accuracy[b.row]))
      b = {&t, row};
  }
  out << "best point per protocol (" << tables.size() << " stored sweeps):\n";
  for (const auto& [protocol, b] : best) {
    const SweepTable& t = *b.table;
    out << "  " << std::left << std::setw(11) << protocol << std::right << " accuracy " << std::fixed
        << std::setprecision(1) << 100 * t.accuracy[b.row] << "% (mean class " << 100 * t.mean_class_accuracy[b.row]
        << "%)  " << sweep_row_names(st, t)[b.row] << "  [" << sweep_name(t.protocol, t.grid) << ", id /sweeps/"
        << t.key << " row " << b.row << "]\n";
    out.unsetf(std::ios::fixed);
  }
}

}  // namespace

void add_sweep_commands(CLI::App& app, Action& action) {
  struct Opts {
    SweepOptions o;
    std::string grid, exclude = "55", csv;
    bool best = false;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand(
      "sweep",
      "Parameter sweep: one identification protocol at every point of a grid, each stage (PCA,\n"
      "resampling, syncs, models, identification) computed once per distinct key and kept in the\n"
      "store; resumable after a kill, stops cleanly on Ctrl-C. The table goes to /sweeps/<key>.\n"
      "Grid parameters: mu D b F alpha d (values or ranges start:stop:step) and boundary,\n"
      "covariance, pca_scope, holdout (names); the others keep their defaults.\n"
      "Before it starts it prints its points (those already stored are not computed again) and an\n"
      "estimate of its time (the DSI kernels timed here, on this thread's CPU clock, x the kernel\n"
      "calls each stage makes; on the paper set within about 20% of the run for grids of 12 to 480\n"
      "points); more than 1000 points to compute or an estimated hour needs --yes.\n"
      "Examples: gaitflow sweep --store paper.h5 --grid 'mu=0,0.02,0.05 D=20,40 alpha=0,1,4' --protocol fullcycle\n"
      "          gaitflow sweep --store paper.h5 --grid 'b=6:12:2 d=5,10' --protocol kfold --folds 5\n"
      "          gaitflow sweep --store paper.h5 --best\n"
      "          gaitflow sweep --store paper.h5 --csv out/sweeps");
  add_store_option(cmd, o->o.store, "HDF5 store written by `gaitflow ingest` (or augment)");
  cmd->add_option("--grid", o->grid,
                  "the grid, e.g. 'mu=0,0.01,0.1 D=25,50 alpha=0:4:1 covariance=pca,action' (at least one "
                  "parameter; to run the defaults alone give one, e.g. 'mu=0.05')");
  cmd->add_flag("--yes", o->o.yes, "run a sweep of more than 1000 points to compute or an estimated hour");
  add_enum_option(cmd, "--protocol", o->o.base.protocol, kProtocolNames);
  cmd->add_option("--folds", o->o.base.folds, "folds K (kfold)")->capture_default_str();
  cmd->add_option("--repeats", o->o.base.repeats, "repetitions R (subseq)")->capture_default_str();
  cmd->add_option("--seed", o->o.base.seed, "seed of the subseq draws and the kfold folds")->capture_default_str();
  add_subject_options(cmd, o->exclude, o->o.base.skip_ineligible);
  add_threads_option(cmd, o->o.threads, "worker threads in all");
  cmd->add_option("--max-in-flight", o->o.max_in_flight, "grid points in flight (0 = max(2, threads/4))")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--commit-points", o->o.commit_points,
                  "commit at the latest every N finished points (what a kill can lose; 0 = 64, or --max-in-flight if "
                  "more; commits also come by time, at most about a fifth of the compute)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_flag("--keep-tests,!--no-keep-tests", o->o.keep_tests,
                "also store each point's per-test arrays in /identify/<key> (default: summaries and confusion only)");
  cmd->add_flag("--keep-syncs,!--no-keep-syncs", o->o.keep_syncs,
                "also store the synchronisations and models the points compute (/sync, /models; default: not, a "
                "later command recomputes those it needs)");
  cmd->add_flag("--best", o->best, "print the best point per protocol of the stored sweeps");
  cmd->add_option("--csv", o->csv, "write every stored sweep table as DIR/sweep_<key>.csv");
  on_run(cmd, action, [o, cmd]() -> int {
    const bool run = cmd->count("--grid") > 0;
    if (!run && !o->best && o->csv.empty()) throw UsageError("sweep: give --grid (run a sweep), --best or --csv");
    // The sweep reports per point (its points run pipelines in parallel): the pipelines' stage
    // bars are off, the global --progress / --quiet choose this reporter's mode.
    Reporter rep;
    rep.mode = progress::mode();
    std::optional<progress::Stage> bar;
    if (run && rep.mode == Reporter::Mode::Tty) rep.bar = &bar.emplace("points", 0, "points");
    progress::set_stages(false);
    if (run) {
      SweepOptions& so = o->o;
      so.grid = parse_grid(o->grid);
      if (so.grid.axes.empty())
        throw UsageError("--grid is empty: name at least one parameter (e.g. --grid 'mu=0.05' runs the defaults)");
      so.base.exclude = parse_exclude(o->exclude);
      if (plan_requested()) {
        std::cout << sweep_plan(so, plan_dot());
        return 0;
      }
      for (const auto& f : remove_stale_store_temp_files(so.store))
        progress::note("sweep: removed " + f + " (left by a killed process)");
      StopSignals signals;
      so.cancel = &g_stop;
      so.progress = [&rep](const SweepProgress& e) { rep(e); };
      const SweepSummary s = run_sweep_distributed(so);  // run_sweep unless under mpirun
      rep.bar = nullptr;
      bar.reset();  // clears the bar's line
      if (s.interrupted) {
        std::cerr << "sweep: interrupted after " << s.finished << " of " << s.rows.size()
                  << " points; every finished stage is stored and the store is consistent; run the same command "
                     "again to resume\n";
        return 130;
      }
      std::cout << sweep_name(protocol_name(so.base.protocol), so.grid.canonical()) << ": " << s.rows.size()
                << " points, " << std::fixed << std::setprecision(2) << s.seconds << " s (id /sweeps/" << s.key
                << ")\n";
      std::cout.unsetf(std::ios::fixed);
      std::cout << "stages computed/reused: " << stage_counts_text(s.counts) << " (total " << s.counts.total_computed()
                << " computed, " << s.counts.total_reused() << " reused)\n";
      std::size_t best = 0;
      for (std::size_t i = 1; i < s.rows.size(); ++i)
        if (s.rows[i].accuracy > s.rows[best].accuracy ||
            (s.rows[i].accuracy == s.rows[best].accuracy &&
             s.rows[i].mean_class_accuracy > s.rows[best].mean_class_accuracy))
          best = i;
      if (!s.rows.empty())
        std::cout << "best: accuracy " << std::fixed << std::setprecision(1) << 100 * s.rows[best].accuracy
                  << "% (mean class " << 100 * s.rows[best].mean_class_accuracy << "%) at point " << best << ": "
                  << point_name(so, s.rows[best].point) << "\n";
      std::cout.unsetf(std::ios::fixed);
    }
    if (o->best) print_best(o->o.store, std::cout);
    if (!o->csv.empty()) {
      const auto files = export_sweep_csv(o->o.store, o->csv);
      std::cout << "wrote " << files.size() << " CSV files to " << o->csv << "\n";
    }
    return 0;
  });
}

void add_augment_commands(CLI::App& app, Action& action) {
  auto o = std::make_shared<AugmentOptions>();
  CLI::App* cmd = app.add_subcommand(
      "augment",
      "A scale data set for benchmarks: a new store of N synthetic cycles made from the real ones\n"
      "(random smooth time warps, small smooth posture noise, unit limb vectors, subject labels kept;\n"
      "deterministic for a seed), with the /cycles and /postures layout of ingest.\n"
      "Example: gaitflow augment --store paper.h5 --cycles 2000 --out scale2000.h5");
  add_store_option(cmd, o->store, "input store (ingested)");
  cmd->add_option("--cycles", o->cycles, "number N of synthetic cycles")->required();
  cmd->add_option("--out", o->out, "output store (created)")->required();
  cmd->add_option("--seed", o->seed, "random seed")->capture_default_str();
  cmd->add_option("--warp", o->warp, "time-warp strength in [0, 1)")->capture_default_str();
  cmd->add_option("--tempo", o->tempo, "relative change of cycle length in [0, 0.5)")->capture_default_str();
  cmd->add_option("--noise", o->noise, "posture noise (standard deviation, about radians)")->capture_default_str();
  add_threads_option(cmd, o->threads);
  on_run(cmd, action, [o] {
    const AugmentSummary s = run_augment(*o);
    std::cout << "augmented " << s.sources << " real cycles -> " << s.cycles << " synthetic cycles (" << s.postures
              << " postures) -> " << o->out << " (" << std::fixed << std::setprecision(3) << s.seconds << " s)\n";
    std::cout << "cycles per subject:";
    for (const auto& [subject, n] : s.per_subject) std::cout << " " << subject_name(subject) << "=" << n;
    std::cout << "\n";
    return 0;
  });
}

}  // namespace gaitflow::cli
