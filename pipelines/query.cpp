// Query mode (`identify --query`, method.md §10): new trials named against the per-subject models
// of the whole training set, planned through the stage graph like every other command.
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "engine/graph.hpp"
#include "engine/store.hpp"
#include "nodes/resample.hpp"
#include "pipelines/detail/identify_units.hpp"
#include "pipelines/ingest.hpp"
#include "pipelines/naming.hpp"
#include "pipelines/producer.hpp"

namespace gaitflow {

using namespace identify_detail;

QueryResult run_query(const QueryOptions& opt) {
  namespace fs = std::filesystem;
  if (opt.has_reject && !std::isfinite(opt.reject_below))
    throw UsageError("--reject-below must be a finite number (a score; got " + key_number(opt.reject_below) + ")");
  // The query trials: files, or every motion file in a directory.
  std::vector<TrialSpec> specs;
  for (const auto& p : opt.paths) {
    if (fs::is_directory(p)) {
      std::vector<fs::path> files;
      for (auto& e : fs::recursive_directory_iterator(p)) {
        const std::string ext = e.path().extension().string();
        if (e.is_regular_file() && (ext == ".amc" || ext == ".bvh" || ext == ".c3d") &&
            e.path().string().find(".daz.") == std::string::npos)
          files.push_back(e.path());
      }
      std::sort(files.begin(), files.end());
      for (const auto& f : files) specs.push_back(trial_from_path(f.string(), opt.format));
    } else {
      specs.push_back(trial_from_path(p, opt.format));
    }
  }
  if (specs.empty()) throw DataError("--query: no motion files found");

  const ReadScope scope;  // what this command reads must still hold when it writes
  // The plan: the subject models and the PCA space of the whole training set (reused or computed).
  IdentifyOptions io;
  io.store = opt.store;
  io.sync = opt.sync;
  io.model = opt.model;
  io.params = opt.params;
  io.params.protocol = Protocol::FullCycle;
  io.params.exclude.clear();  // every subject of the training set can be named
  io.params.skip_ineligible = true;
  io.threads = opt.threads;
  StagePlan plan;
  std::size_t t_space = 0, t_models = 0, t_pca = 0;
  IdentifyPlan ip;
  {
    const Store in = Store::open_read(opt.store);
    ip = plan_identify(in, io);
    ip.uses_syncs = true;
    Stages st(plan, in);
    t_space = space_stage(st, ip);
    t_models = st.models(ip.sync, ip.model);
    t_pca = st.pca();
    for (std::size_t t : {t_space, t_models, t_pca}) plan.target(t);
    plan.resolve(in);
  }
  const auto runner = run_and_commit(plan, opt.store, opt.threads);
  const StageRunner& run = *runner;
  const Space& sp = run.get<Space>(t_space);
  const Pca& pca = run.get<Pca>(t_pca);
  Context ctx;
  ctx.params = opt.params;
  ctx.mopt = ip.model;
  ctx.dsi = ip.sync.dsi();
  ctx.need_action = opt.params.covariance != Covariance::Pca;
  for (const auto& [s, rows] : sp.members) ctx.eligible.push_back(s);
  std::map<int, ActionModel> full;
  for (const auto& [name, m] : run.get<SubjectModels>(t_models).models) full.emplace(std::stoi(name), m);
  std::unique_ptr<ActionModel> action;
  if (ctx.need_action) {
    Rows all(static_cast<std::size_t>(sp.resampled.rows()));
    for (std::size_t i = 0; i < all.size(); ++i) all[i] = static_cast<std::int64_t>(i);
    action = std::make_unique<ActionModel>(model_without(ctx, sp, sp.action_dist, all, {}));
  }
  std::vector<ScoredModel> models;
  for (int s : ctx.eligible) models.push_back({s, &full.at(s), inverse_variance(ctx, sp, full.at(s), action.get())});

  QueryResult out;
  std::vector<TrialResult> trials(specs.size());
  run_in_arena(opt.threads, [&] {
    graph_for_each(specs.size(), 2 * static_cast<std::size_t>(effective_threads(opt.threads)),
                   [&](std::size_t i) { trials[i] = process_trial(specs[i], PostureFrame::Heading); });
  });
  for (const auto& tr : trials) {
    QueryTrial qt;
    qt.trial = tr.spec.id;
    for (std::size_t c = 0; c < tr.cycles.size(); ++c) {
      const RowMatrix x = project_and_resample(pca, tr.postures[c], sp.b, sp.F);
      const TestOutcome o = score_full_cycle(ctx, sp, x.data(), models);
      QueryCycle qc;
      qc.trial = tr.spec.id;
      qc.start = tr.cycles[c].start;
      qc.stop = tr.cycles[c].stop;
      qc.index = static_cast<int>(c);
      qc.name = cycle_name(qc.trial, qc.index, qc.start, qc.stop);
      qc.score = o.score;
      qc.predicted = opt.has_reject && o.score < opt.reject_below ? "unknown" : subject_name(o.predicted);
      if (qc.predicted != "unknown") qt.votes[qc.predicted]++;
      out.cycles.push_back(qc);
    }
    int best = 0;
    qt.predicted = tr.cycles.empty() ? "none" : "unknown";
    for (const auto& [name, n] : qt.votes)
      if (n > best) {
        best = n;
        qt.predicted = name;
      }
    out.trials.push_back(qt);
  }
  return out;
}

}  // namespace gaitflow
