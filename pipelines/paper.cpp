#include "pipelines/paper.hpp"

#include <algorithm>
#include <chrono>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iomanip>
#include <iostream>
#include <map>
#include <optional>
#include <set>
#include <sstream>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "engine/progress.hpp"
#include "engine/store.hpp"
#include "pipelines/analyze.hpp"
#include "pipelines/angles.hpp"
#include "pipelines/figure_server.hpp"
#include "pipelines/identify.hpp"
#include "pipelines/identify_protocols.hpp"
#include "pipelines/info.hpp"
#include "pipelines/naming.hpp"
#include "pipelines/ingest.hpp"
#include "pipelines/producer.hpp"
#include "pipelines/report_text.hpp"
#include "pipelines/stages.hpp"

namespace fs = std::filesystem;

namespace gaitflow {

namespace {

/// The identification runs of the paper: both protocols at alpha = 1, covariance pca, then (table)
/// alpha in {0, 1, 4} x covariance in {pca, model, action} for both (the first two are among them).
struct PaperRun {
  Protocol protocol;
  double alpha;
  Covariance covariance;
};
std::vector<PaperRun> paper_runs(bool table) {
  std::vector<PaperRun> runs = {{Protocol::FullCycle, 1.0, Covariance::Pca}, {Protocol::Subseq, 1.0, Covariance::Pca}};
  if (table)
    for (Protocol p : {Protocol::FullCycle, Protocol::Subseq})
      for (Covariance c : {Covariance::Pca, Covariance::Model, Covariance::Action})
        for (double a : {0.0, 1.0, 4.0}) runs.push_back({p, a, c});
  return runs;
}

AnalyzeOptions paper_analysis(const std::string& store, const SyncParams& all) {
  AnalyzeOptions ao;
  ao.store = store;
  ao.cycles = {"02_01:0", "05_01:0", "07_02:0"};
  ao.limbs = {"hip", "shoulders", "right_arm", "right_thigh"};
  ao.sync = all;
  return ao;
}

/// The figure step's split, printed and put into summary.md under its stage.
void add_figure_split(const cli::FigureTimings& t, std::vector<std::pair<std::string, double>>& stages) {
  const int n = static_cast<int>(t.figures), p = static_cast<int>(t.processes);
  const std::pair<std::string, double> split[] = {
      {"figures: Python start (imports; from the start of paper, overlapping the ingest)", t.start},
      {"figures: " + std::to_string(n) + " figures in " + std::to_string(p) +
           " processes, CPU seconds: store reads", t.reads},
      {"figures: CPU seconds: drawing", t.drawing},
      {"figures: CPU seconds: savefig (render, PNG)", t.savefig},
      {"figures: drawing after the commit (wall)", t.after_finish},
      {"figures: report.html and figures.json (wall)", t.report}};
  for (const auto& [name, s] : split) {
    char secs[32];
    std::snprintf(secs, sizeof secs, "%.2f s", s);
    progress::note("paper:   " + name + ": " + secs);
    stages.emplace_back("  " + name, s);
  }
}

}  // namespace

IngestOptions paper_ingest_options(const PaperOptions& opt, const std::string& store) {
  IngestOptions io;
  io.store = store;
  io.data_dir = opt.data_dir;
  io.threads = opt.threads;
  io.cycles = opt.cycles;
  for (const auto& id : paper_trials()) io.trials.push_back(locate_trial(id, opt.data_dir, Format::Auto));
  return io;
}

PaperJob plan_paper(const std::string& store, const PaperOptions& opt, bool estimate) {
  PaperJob job;
  job.plan = std::make_unique<StagePlan>();
  const Store in = Store::open_read(store);
  Stages st(*job.plan, in, estimate);
  st.ingest("ingest (" + std::to_string(paper_trials().size()) + " trials)");
  SyncParams all;  // the defaults: b = 10, mu, D, F = longest cycle, cyclic
  all = resolve_sync_params(in, all, opt.threads);
  SyncParams subject = all;
  subject.scope = SyncScope::Subject;
  job.sync_all = st.sync(all);
  job.sync_subject = st.sync(subject);
  job.pca = st.pca();
  job.models_all = st.models(all, ModelOptions{});
  job.models_subject = st.models(subject, ModelOptions{});
  job.analyze = analyze_stage(st, paper_analysis(store, all), store);
  job.angles = angles_stage(st, all);
  for (std::size_t t : {job.pca, job.sync_all, job.sync_subject, job.models_all, job.models_subject, job.angles})
    job.plan->target(t);
  job.plan->target(job.analyze, true);
  const std::vector<PaperRun> runs = paper_runs(opt.table);
  std::vector<IdentifyOptions> run_opts;
  std::vector<IdentifyPlan> run_plans;
  for (const PaperRun& r : runs) {
    IdentifyOptions o;
    o.store = store;
    o.sync = subject;
    o.threads = opt.threads;
    o.params.protocol = r.protocol;
    o.params.alpha = r.alpha;
    o.params.covariance = r.covariance;
    o.keep_tests = opt.keep_tests;
    run_plans.push_back(plan_identify(in, o));
    run_opts.push_back(std::move(o));
  }
  // The runs of one protocol that differ only in alpha and covariance share one run of their units
  // (identify_shared_stages(): the left-out models, and the full cycles' warps, once; bitwise each
  // run's own result), as a sweep's points do: pca at alpha 0, 1, 4, and model and action (one
  // space, with the action distances) at alpha 0, 1, 4, per protocol. Runs of equal keys (the
  // first two are in the table) are one stage.
  std::map<std::string, std::size_t> stage_of;  // identify key -> stage
  for (std::size_t k = 0; k < runs.size(); ++k) {
    if (stage_of.count(run_plans[k].key)) continue;
    std::vector<IdentifyPlan> gp{run_plans[k]};
    std::vector<IdentifyOptions> go{run_opts[k]};
    if (identify_runs_shareable(run_opts[k].params))
      for (std::size_t j = k + 1; j < runs.size(); ++j) {
        const bool same_run = runs[j].protocol == runs[k].protocol;
        const bool seen = std::any_of(gp.begin(), gp.end(), [&](const IdentifyPlan& p) { return p.key == run_plans[j].key; });
        if (same_run && !seen && identify_runs_shareable(run_opts[j].params) &&
            identify_plans_shareable(run_plans[k], run_plans[j])) {
          gp.push_back(run_plans[j]);
          go.push_back(run_opts[j]);
        }
      }
    const std::vector<std::size_t> stages = identify_shared_stages(st, gp, go);
    for (std::size_t g = 0; g < gp.size(); ++g) stage_of.emplace(gp[g].key, stages[g]);
  }
  for (std::size_t k = 0; k < runs.size(); ++k) {
    job.identify.push_back(stage_of.at(run_plans[k].key));
    job.plan->target(job.identify.back(), true);  // recomputed, as `gaitflow identify` does
  }
  for (Holdout h : comparison_holdouts(in))
    if (honest_holdout(h)) job.honest_holdouts.push_back(h);
  for (Protocol p : {Protocol::FullCycle, Protocol::Subseq})
    for (Holdout h : job.honest_holdouts) {
      IdentifyOptions o;
      o.store = store;
      o.sync = subject;
      o.threads = opt.threads;
      o.params.protocol = p;
      o.params.holdout = h;
      // Also one decision per query trial, the majority of its tests (issue 17 item 3c): the
      // per-test results are those without fusion; the windows' score vectors cost little.
      o.params.fusion = Fusion::Vote;
      o.keep_tests = opt.keep_tests;
      job.honest.push_back(identify_stage(st, plan_identify(in, o), o));
      job.plan->target(job.honest.back(), true);
    }
  job.plan->resolve(in);
  return job;
}



std::string run_paper(const PaperOptions& opt) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  fs::create_directories(opt.out);
  const std::string store = (fs::path(opt.out) / "paper.h5").string();
  std::vector<std::pair<std::string, double>> stages;
  // A stage's line (printed, and in summary.md) for the wall time since t0.
  auto note_stage = [&](const std::string& name, std::chrono::steady_clock::time_point t0) {
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    char secs[32];
    std::snprintf(secs, sizeof secs, "%.2f s", s);
    progress::note("paper: " + name + ": " + secs);
    stages.emplace_back(name, s);
  };
  auto timed = [&](const std::string& name, const std::function<void()>& fn) {
    const auto t0 = std::chrono::steady_clock::now();
    {
      progress::Stage st(name);
      fn();
    }
    note_stage(name, t0);
  };
  const auto t_start = std::chrono::steady_clock::now();
  // The figures are drawn while the rest runs: scripts/report.py starts now (its imports overlap
  // the ingest), draws the data set's figures from the ingested store during the stage graph and
  // the rest after the commit (docs/performance.md, "gaitflow paper").
  std::optional<cli::FigureServer> figures;
  if (opt.figures) figures.emplace(store, opt.out, true, opt.threads);  // --threads N: N drawing processes

  IngestSummary ing;
  timed("ingest (67 trials: parse, joints, cycles, postures)", [&] {
    ing = run_ingest(paper_ingest_options(opt, store));
  });
  // The second-format readings of the same trials (cgspeed BVH, C3D where present): the test
  // cycles of the cross-format protocol, never trained on.
  XformatIngestSummary xing;
  timed("ingest-xformat (BVH, C3D readings of the trials: test cycles only)", [&] {
    XformatIngestOptions xo;
    xo.store = store;
    xo.data_dir = opt.data_dir;
    xo.threads = opt.threads;
    try {
      xing = run_ingest_xformat(xo);
    } catch (const DataError& e) {  // no second-format file: the cross-format protocol is left out
      progress::note(std::string("paper: no cross-format protocol: ") + e.what());
    }
  });
  if (figures) figures->draw({"data", "gait"});  // the ingest is committed: trials, cycles, leg angles
  // Everything after the ingest is one stage graph: the two syncs, the models, the analysis and
  // the identification runs run concurrently where they can, and are stored in one commit.
  const PaperJob job = plan_paper(store, opt);
  StageRunner run(*job.plan, store, command_run_options(opt.threads));
  timed("stage graph: syncs, models, analysis, " +
            std::to_string(std::set<std::size_t>(job.identify.begin(), job.identify.end()).size()) +
            " identification runs",
        [&] { run.run(); });
  for (std::size_t i = 0; i < job.plan->size(); ++i)
    if (job.plan->status(i) == StageStatus::Compute)
      stages.emplace_back("  " + job.plan->stage(i).label, run.seconds(i));
  timed("store the results (one commit)", [&] { run.commit(); });
  // The figure server draws the rest of the figures (scripts/plot.py's list) into OUT/figures and
  // embeds them all in OUT/report.html, while summary.md (but its per-stage table) is written here.
  const auto t_rest = std::chrono::steady_clock::now();
  if (figures) figures->draw_rest();
  const Pca& pca = run.get<Pca>(job.pca);
  const std::vector<double> explained = pca.cumulative_explained();
  auto medians = [&](std::size_t t) {
    std::vector<std::pair<std::string, std::int64_t>> m;
    for (const auto& [name, set] : run.get<SyncResult>(t).sets)
      m.emplace_back(name, set.cycles[static_cast<std::size_t>(set.median)]);
    return m;
  };
  const auto medians_all = medians(job.sync_all), medians_subject = medians(job.sync_subject);
  const int F = run.get<SyncResult>(job.sync_all).params.F;
  const AnalyzeSummary& an = analyze_summary(run, job.analyze);
  const IdentifyResult& full = run.get<IdentifyResult>(job.identify[0]);
  const IdentifyResult& sub = run.get<IdentifyResult>(job.identify[1]);
  struct Cell {
    Protocol p;
    double alpha;
    Covariance c;
    double acc, mca;
  };
  std::vector<Cell> table;
  const auto runs = paper_runs(opt.table);
  for (std::size_t k = 2; k < runs.size(); ++k) {
    const IdentifyResult& r = run.get<IdentifyResult>(job.identify[k]);
    table.push_back({runs[k].protocol, runs[k].alpha, runs[k].covariance, r.accuracy, r.mean_class_accuracy});
  }
  const SyncParams sp;

  // summary.md
  const Store s = Store::open_read(store);
  std::ostringstream md;
  md << "# gaitflow: the paper's experiments on the CMU data\n\n"
     << "Produced by " << producer_string() << " from `" << opt.data_dir << "`; store `" << store << "`.\n\n"
     << "## Data set (method.md §1-§3)\n\n";
  print_subject_table(summarize_subjects(s), md, true);
  md << "\n"
     << ing.trials << " trials, " << ing.cycles << " cycles kept, " << ing.discarded << " discarded, " << ing.postures
     << " postures.\n\n## PCA space (method.md §4)\n\n| b |";
  for (int b = 1; b <= 12; ++b) md << " " << b << " |";
  md << "\n|---|";
  for (int b = 1; b <= 12; ++b) md << "---|";
  md << "\n| cumulative explained variance |";
  char buf[512];
  for (int b = 1; b <= 12; ++b) {
    std::snprintf(buf, sizeof buf, " %.3f |", explained[static_cast<std::size_t>(b - 1)]);
    md << buf;
  }
  const CycleLabels labels = read_cycle_labels(s);
  const std::int64_t med = medians_all.at(0).second;
  std::snprintf(buf, sizeof buf,
                "\n\n## Synchronisation (method.md §5-§7)\n\nb = %d, mu = %g, D = %d, F = %d (longest training cycle), "
                "boundary cyclic.\nMedian (pattern) cycle of the action: %s (row %lld of /cycles).\n\n",
                sp.b, sp.mu, sp.D, F, cycle_name(labels, med).c_str(), static_cast<long long>(med));
  md << buf << "Per-subject medians:";
  for (const auto& [name, row] : medians_subject) md << " " << name << ": " << cycle_name(labels, row) << ";";
  md << "\n\n## Gait analysis (method.md §9): 02_01:0, 05_01:0, 07_02:0\n\n"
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
  md << " (02_01:0, 05_01:0, 07_02:0).\n\n## Gait identification (method.md §10), alpha = 1, covariance pca\n\n";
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
  if (!job.honest.empty()) {
    md << "## Honest protocols, side by side with the paper's (issue 17; method.md §10)\n\n"
       << "alpha = 1, covariance pca. *trial-disjoint*: the tested cycle's whole trial leaves its model; "
          "*speed-stratified*: each subject's slower trials are tested against a model of its faster ones; "
          "*cross-format*: the cgspeed BVH / C3D readings of a trial are tested against models without that "
          "trial's AMC cycles. The gallery is every subject but S55 in every protocol; subjects that cannot be "
          "tested stay candidates and are named. Mean per subject: over the tested subjects. *Trials, vote*: "
          "one decision per query trial (per repetition for subseq), the majority of its tests' names "
          "(`identify --fusion vote`).\n\n";
    std::vector<IdentifyResult> rows = {full};
    const std::size_t H = job.honest_holdouts.size();
    for (std::size_t k = 0; k < H; ++k) rows.push_back(run.get<IdentifyResult>(job.honest[k]));
    rows.push_back(sub);
    for (std::size_t k = 0; k < H; ++k) rows.push_back(run.get<IdentifyResult>(job.honest[H + k]));
    print_protocol_table(rows, md, true);
    md << "\nSecond-format readings: " << xing.readings << " (" << xing.cycles << " test cycles)";
    if (!xing.skipped.empty()) md << "; " << xing.skipped.size() << " skipped (no file or no cycle)";
    md << ".\n\n";
    for (std::size_t k = 0; k < job.honest.size(); ++k) {
      const IdentifyResult& r = run.get<IdentifyResult>(job.honest[k]);
      if (const std::string x = xformat_breakdown(s, r); !x.empty())
        md << "Cross-format " << protocol_name(r.params.protocol) << " per format: " << x << ".\n\n";
    }
    {  // the speed split the speed-stratified rows used
      IdentifyOptions o;
      o.store = store;
      o.sync = SyncParams{};
      o.sync.scope = SyncScope::Subject;
      o.params.holdout = Holdout::Speed;
      const IdentifyPlan speed_plan = plan_identify(s, o);
      const auto speeds = trial_speeds(s);
      md << "Speed-stratified test trials (the slower half of each subject's trials; median stride speed, m/s):";
      for (const auto& t : speed_plan.test_trials) {
        std::snprintf(buf, sizeof buf, " %s %.2f;", t.c_str(), speeds.count(t) ? speeds.at(t) : 0.0);
        md << buf;
      }
      md << " the other trials of those subjects train their models.\n\n";
    }
    for (std::size_t k = 0; k < H; ++k)
      print_identify_result(run.get<IdentifyResult>(job.honest[k]),
                            std::string("Full cycles, holdout ") + holdout_name(job.honest_holdouts[k]), md, true);
  }
  if (figures) {  // what the figures add after the commit
    const std::string name = "figures and report.html (what is left after the commit)";
    cli::FigureTimings ft;
    {
      progress::Stage st(name);
      ft = figures->finish();
    }
    note_stage(name, t_rest);
    add_figure_split(ft, stages);
  }
  const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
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
