// The enrolled gallery of query mode and the open-set evaluation (pipelines/detail/gallery.hpp).
#include "pipelines/detail/gallery.hpp"

#include <algorithm>
#include <set>

#include "engine/store.hpp"
#include "pipelines/stages.hpp"

namespace gaitflow {
namespace identify_detail {

Gallery load_gallery(const std::string& store, const SyncParams& sync, const ModelOptions& model,
                     const IdentifyParams& params, int threads, bool with_world) {
  Gallery g;
  IdentifyOptions io;
  io.store = store;
  io.sync = sync;
  io.model = model;
  // Only what scoring uses (alpha, d, covariance) from `params`: the plan's key then names the
  // gallery and its scoring alone (the open-set calibration is stored under it).
  io.params = IdentifyParams{};
  io.params.alpha = params.alpha;
  io.params.d = params.d;
  io.params.covariance = params.covariance;
  io.params.protocol = Protocol::FullCycle;
  io.params.holdout = Holdout::Cycle;
  io.params.exclude.clear();  // every subject of the training set with >= 2 cycles is enrolled
  io.params.skip_ineligible = true;
  io.threads = threads;
  StagePlan plan;
  std::size_t t_space = 0, t_models = 0, t_pca = 0;
  CycleLabels labels;
  {
    const Store in = Store::open_read(store);
    g.plan = plan_identify(in, io);
    g.plan.uses_syncs = true;
    if (with_world && g.plan.action_sync_key.empty()) {  // the all-scope distances of the world model
      SyncParams all = g.plan.sync;
      all.scope = SyncScope::All;
      g.plan.action_sync_key = sync_key(all);
    }
    Stages st(plan, in);
    t_space = space_stage(st, g.plan);
    t_models = st.models(g.plan.sync, g.plan.model);
    t_pca = st.pca();
    for (std::size_t t : {t_space, t_models, t_pca}) plan.target(t);
    plan.resolve(in);
    labels = read_cycle_labels(in);
    std::map<std::string, std::string> fmt;
    for (const auto& t : labels.trial)
      if (!fmt.count(t)) {
        const std::string grp = "/trials/" + t;
        fmt[t] = in.exists(grp) && in.has_attr(grp, "format") ? in.read_attr_string(grp, "format") : "amc";
      }
    std::set<std::string> distinct;
    for (const auto& t : labels.trial) {
      g.cycle_format.push_back(fmt.at(t));
      distinct.insert(fmt.at(t));
    }
    g.formats.assign(distinct.begin(), distinct.end());
  }
  g.runner = run_and_commit(plan, store, threads);
  g.space = &g.runner->get<Space>(t_space);
  g.pca = &g.runner->get<Pca>(t_pca);
  Context& ctx = g.ctx;
  ctx.params = io.params;
  ctx.mopt = g.plan.model;
  ctx.dsi = g.plan.sync.dsi();
  ctx.need_action = params.covariance != Covariance::Pca;
  ctx.subject = labels.subject;
  ctx.trial = labels.trial;
  for (const auto& [s, rows] : g.space->members)
    if (std::find(g.plan.eligible.begin(), g.plan.eligible.end(), s) != g.plan.eligible.end())
      ctx.eligible.push_back(s);
  for (const auto& [name, m] : g.runner->get<SubjectModels>(t_models).models) {
    const int s = std::stoi(name);
    if (std::find(ctx.eligible.begin(), ctx.eligible.end(), s) != ctx.eligible.end()) g.full.emplace(s, m);
  }
  if (ctx.need_action) {
    Rows all(static_cast<std::size_t>(g.space->resampled.rows()));
    for (std::size_t i = 0; i < all.size(); ++i) all[i] = static_cast<std::int64_t>(i);
    g.action = std::make_unique<ActionModel>(model_without(ctx, *g.space, g.space->action_dist, all, {}));
  }
  for (int s : ctx.eligible)
    g.models.push_back({s, &g.full.at(s), inverse_variance(ctx, *g.space, g.full.at(s), g.action.get())});
  if (with_world) {
    g.world = std::make_unique<ActionModel>(world_without(g, {}));
    g.world_inv_c = inverse_variance(ctx, *g.space, *g.world, g.world.get());
  }
  return g;
}

ActionModel world_without(const Gallery& g, const std::set<std::int64_t>& removed) {
  Rows all(static_cast<std::size_t>(g.space->resampled.rows()));
  for (std::size_t i = 0; i < all.size(); ++i) all[i] = static_cast<std::int64_t>(i);
  return model_without(g.ctx, *g.space, g.space->action_dist, all, removed);
}

double world_score(const Gallery& g, const ActionModel& w, const double* x) {
  // 1/c as for a subject's model: 1/λ (pca), the world model's own σ_t (model, action).
  const RowMatrix inv_c = inverse_variance(g.ctx, *g.space, w, &w);
  return score_full_cycle(g.ctx, *g.space, x, {ScoredModel{0, &w, inv_c}}).score;
}

std::vector<double> gallery_scores(const Gallery& g, const double* x) {
  return score_full_cycle(g.ctx, *g.space, x, g.models).scores;
}

}  // namespace identify_detail
}  // namespace gaitflow
