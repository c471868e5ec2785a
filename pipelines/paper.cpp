#include "pipelines/paper.hpp"

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iomanip>
#include <iostream>
#include <sstream>

#include "engine/config.hpp"
#include "engine/progress.hpp"
#include "engine/store.hpp"
#include "pipelines/analyze.hpp"
#include "pipelines/cli.hpp"
#include "pipelines/identify.hpp"
#include "pipelines/info.hpp"
#include "pipelines/ingest.hpp"
#include "pipelines/producer.hpp"
#include "pipelines/report_text.hpp"

namespace fs = std::filesystem;

namespace gaitflow {

std::string run_paper(const PaperOptions& opt) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  fs::create_directories(opt.out);
  const std::string store = (fs::path(opt.out) / "paper.h5").string();
  std::vector<std::pair<std::string, double>> stages;
  auto stage = [&](const std::string& name, const std::function<void()>& fn) {
    const auto t0 = std::chrono::steady_clock::now();
    {
      progress::Stage st(name);
      fn();
    }
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    char secs[32];
    std::snprintf(secs, sizeof secs, "%.2f s", s);
    progress::note("paper: " + name + ": " + secs);
    stages.emplace_back(name, s);
  };
  const auto t_start = std::chrono::steady_clock::now();

  IngestSummary ing;
  stage("ingest (67 trials: parse, joints, cycles, postures)", [&] {
    IngestOptions io;
    io.store = store;
    io.data_dir = opt.data_dir;
    io.threads = opt.threads;
    for (const auto& id : paper_trials()) io.trials.push_back(locate_trial(id, opt.data_dir, Format::Auto));
    ing = run_ingest(io);
  });
  SyncParams sp;  // the defaults: b = 10, mu, D, F = longest cycle, cyclic
  SyncSummary sync_all, sync_subj;
  stage("sync, scope all (PCA, resampling, all pairs, median)", [&] {
    sync_all = run_sync({store, sp, opt.threads, false});
  });
  stage("sync, scope subject", [&] {
    SyncParams p = sp;
    p.scope = SyncScope::Subject;
    sync_subj = run_sync({store, p, opt.threads, false});
  });
  TrainSummary model_all, model_subj;
  stage("action model and subject models", [&] {
    TrainOptions to;
    to.store = store;
    to.sync = sp;
    to.threads = opt.threads;
    model_all = run_train(to);
    to.sync.scope = SyncScope::Subject;
    model_subj = run_train(to);
  });
  AnalyzeSummary an;
  stage("gait analysis 02_01:0, 05_01:0, 07_02:0", [&] {
    AnalyzeOptions ao;
    ao.store = store;
    ao.cycles = {"02_01:0", "05_01:0", "07_02:0"};
    ao.limbs = {"hip", "shoulders", "right_arm", "right_thigh"};
    ao.sync = sp;
    ao.threads = opt.threads;
    an = run_analyze(ao);
  });
  IdentifyResult full, sub;
  std::vector<IdentifyResult> results;  // written to the store in one update
  auto identify = [&](Protocol p, double alpha, Covariance c) {
    IdentifyOptions o;
    o.store = store;
    o.sync = sp;
    o.threads = opt.threads;
    o.params.protocol = p;
    o.params.alpha = alpha;
    o.params.covariance = c;
    results.push_back(run_identify(o, false));
    return results.back();
  };
  stage("identification, full cycles (leave-one-out)", [&] { full = identify(Protocol::FullCycle, 1.0, Covariance::Pca); });
  stage("identification, subsequences (R = 10)", [&] { sub = identify(Protocol::Subseq, 1.0, Covariance::Pca); });
  struct Cell {
    Protocol p;
    double alpha;
    Covariance c;
    double acc, mca;
  };
  std::vector<Cell> table;
  if (opt.table)
    stage("identification table: alpha x covariance, both protocols", [&] {
      for (Protocol p : {Protocol::FullCycle, Protocol::Subseq})
        for (Covariance c : {Covariance::Pca, Covariance::Model, Covariance::Action})
          for (double a : {0.0, 1.0, 4.0}) {
            const IdentifyResult r = identify(p, a, c);
            table.push_back({p, a, c, r.accuracy, r.mean_class_accuracy});
          }
    });
  stage("store identification results", [&] { write_identify_results(store, results); });
  // The report draws every figure (scripts/plot.py's and its own) into OUT/figures and embeds
  // them in OUT/report.html.
  if (opt.figures) stage("figures and report.html", [&] { cli::run_report(store, opt.out, true); });
  const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();

  // summary.md
  const Store s = Store::open_read(store);
  std::ostringstream md;
  md << "# gaitflow: the paper's experiments on the CMU data\n\n"
     << "Produced by " << producer_string() << " from `" << opt.data_dir << "`; store `" << store << "`.\n\n"
     << "## Data set (SPEC 0-3)\n\n";
  print_subject_table(summarize_subjects(s), md, true);
  md << "\n" << ing.trials << " trials, " << ing.cycles << " cycles kept, " << ing.discarded << " discarded, "
     << ing.postures << " postures.\n\n## PCA space (SPEC 4)\n\n| b |";
  for (int b = 1; b <= 12; ++b) md << " " << b << " |";
  md << "\n|---|";
  for (int b = 1; b <= 12; ++b) md << "---|";
  md << "\n| cumulative explained variance |";
  char buf[256];
  for (int b = 1; b <= 12; ++b) {
    std::snprintf(buf, sizeof buf, " %.3f |", sync_all.explained[static_cast<std::size_t>(b - 1)]);
    md << buf;
  }
  const auto trials = s.read_strings("/cycles/trial");
  const auto starts = s.read_i64("/cycles/start").data;
  const std::int64_t med = sync_all.medians.at(0).second;
  std::snprintf(buf, sizeof buf, "\n\n## Synchronisation (SPEC 5-7)\n\nb = %d, mu = %g, D = %d, F = %d (longest training cycle), boundary cyclic.\nMedian (pattern) cycle of the action: row %lld, trial %s starting at frame %lld.\n\n",
                sp.b, sp.mu, sp.D, sync_all.F, static_cast<long long>(med), trials[static_cast<std::size_t>(med)].c_str(),
                static_cast<long long>(starts[static_cast<std::size_t>(med)]));
  md << buf << "Per-subject medians:";
  for (const auto& [name, row] : sync_subj.medians)
    md << " " << name << ": " << trials[static_cast<std::size_t>(row)] << "@" << starts[static_cast<std::size_t>(row)] << ";";
  md << "\n\n## Gait analysis (SPEC 9): 02_01:0, 05_01:0, 07_02:0\n\n"
     << "Angle between corresponding limbs (world frame) over the common time axis:\n\n"
     << "| limb | pair | max (deg) | at phase p/F | mean (deg) |\n|---|---|---|---|---|\n";
  for (const auto& d : an.differences) {
    std::snprintf(buf, sizeof buf, "| %s | %s vs %s | %.1f | %.2f | %.1f |\n", d.limb.c_str(), d.a.c_str(), d.b.c_str(),
                  d.max_deg, static_cast<double>(d.at_phase) / an.F, d.mean_deg);
    md << buf;
  }
  md << "\nMean deviation from the action model (sigma per dimension):";
  for (std::size_t i = 0; i < an.mean_deviation_sigma.size(); ++i) {
    std::snprintf(buf, sizeof buf, " %.2f", an.mean_deviation_sigma[i]);
    md << buf;
  }
  md << " (02_01:0, 05_01:0, 07_02:0).\n\n## Gait identification (SPEC 10), alpha = 1, covariance pca\n\n";
  print_identify_result(full, "Full cycles, leave-one-out (S55 excluded)", md, true);
  print_identify_result(sub, "Subsequences of d = 10 postures, R = 10 repetitions, seed 1", md, true);
  if (!table.empty()) {
    md << "### Accuracy for alpha and covariance\n\nOverall accuracy / mean per-subject accuracy.\n\n"
       << "| protocol | covariance | alpha = 0 | alpha = 1 | alpha = 4 |\n|---|---|---|---|---|\n";
    for (std::size_t i = 0; i < table.size(); i += 3) {
      md << "| " << protocol_name(table[i].p) << " | " << covariance_name(table[i].c) << " |";
      for (std::size_t k = 0; k < 3; ++k) {
        std::snprintf(buf, sizeof buf, " %.1f%% / %.1f%% |", 100 * table[i + k].acc, 100 * table[i + k].mca);
        md << buf;
      }
      md << "\n";
    }
    md << "\n";
  }
  md << "## Per-stage wall time\n\n| stage | seconds |\n|---|---|\n";
  for (const auto& [name, secs] : stages) {
    std::snprintf(buf, sizeof buf, "| %s | %.2f |\n", name.c_str(), secs);
    md << buf;
  }
  std::snprintf(buf, sizeof buf, "| **total** | **%.2f** |\n", total);
  md << buf;
  if (opt.figures)
    md << "\nFigures: `" << (fs::path(opt.out) / "figures").string() << "/*.png`; report: `"
       << (fs::path(opt.out) / "report.html").string() << "`.\n";
  const std::string path = (fs::path(opt.out) / "summary.md").string();
  std::ofstream(path) << md.str();
  return path;
}

}  // namespace gaitflow
