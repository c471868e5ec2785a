// Open-set identification (pipelines/openset.hpp, method.md "Open-set identification").
#include "pipelines/openset.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <map>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <limits>
#include <ostream>
#include <set>
#include <sstream>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "engine/graph.hpp"
#include "engine/store.hpp"
#include "nodes/resample.hpp"
#include "pipelines/detail/csv.hpp"
#include "pipelines/detail/gallery.hpp"
#include "pipelines/ingest.hpp"
#include "pipelines/naming.hpp"
#include "pipelines/producer.hpp"
#include "pipelines/stages.hpp"

namespace gaitflow {

using namespace identify_detail;

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

/// One query: the scores against every enrolled model (NaN: that model is not in its gallery).
struct Query {
  std::string id, trial;
  int subject = 0;  ///< true subject (0: stranger)
  std::vector<double> scores;
  std::string format;  ///< of the query file
  double world = kNaN;  ///< score against the world model without the query's trial (genuine) or subject
  std::int64_t row = -1;  ///< an enrolled cycle's row (genuine, leave-one-subject-out)
  /// Its windows of d postures (OpensetOptions::windows): [W x S] row-major, each window's best
  /// score over the phases of every model (NaN: not in its gallery), against the same models.
  std::vector<double> windows;
};

/// score_windows_all() as one [W x S] row-major matrix.
std::vector<double> window_matrix(const Context& ctx, const Space& sp, const double* x,
                                  const std::vector<ScoredModel>& models) {
  std::vector<double> m;
  for (const TestOutcome& o : score_windows_all(ctx, sp, x, models)) m.insert(m.end(), o.scores.begin(), o.scores.end());
  return m;
}

/// Sum, sum of squares and count of the scores of subject j's cycles against model k.
struct CohortSums {
  std::size_t S = 0;
  std::vector<std::map<int, std::array<double, 3>>> by_model;  ///< [k] -> subject -> sums
  CohortStats without(int q, const std::vector<int>& eligible) const {
    CohortStats c;
    for (std::size_t k = 0; k < S; ++k) {
      double n = 0, s = 0, ss = 0;
      for (const auto& [j, a] : by_model[k])
        if (j != q && j != eligible[k]) {
          s += a[0];
          ss += a[1];
          n += a[2];
        }
      const double mean = n > 0 ? s / n : 0.0;
      c.mean.push_back(mean);
      c.sd.push_back(n > 1 ? std::sqrt(std::max(ss / n - mean * mean, 0.0)) : 1.0);
    }
    return c;
  }
};

/// Sums of each subject's genuine (trial-disjoint) scores against its own model, per trial.
struct GenuineSums {
  std::map<int, std::map<std::string, std::array<double, 3>>> by_subject;
  void add(int s, const std::string& trial, double v) {
    auto& a = by_subject[s][trial];
    a[0] += v;
    a[1] += v * v;
    a[2] += 1;
  }
  /// Per model: mean and sd of its subject's genuine scores, without trial `trial` (the query's
  /// own); a model with fewer than 2 such scores gets the pooled ones of every subject.
  CohortStats without(const std::string& trial, const std::vector<int>& eligible) const {
    auto stats = [](double n, double s, double ss, double& mean, double& sd) {
      mean = n > 0 ? s / n : 0.0;
      sd = n > 1 ? std::sqrt(std::max(ss / n - mean * mean, 0.0)) : 1.0;
    };
    double pn = 0, ps = 0, pss = 0;
    for (const auto& [subj, trials] : by_subject)
      for (const auto& [t, a] : trials)
        if (t != trial) {
          ps += a[0];
          pss += a[1];
          pn += a[2];
        }
    double pm = 0, psd = 1;
    stats(pn, ps, pss, pm, psd);
    CohortStats c;
    for (int k : eligible) {
      double n = 0, s = 0, ss = 0;
      const auto it = by_subject.find(k);
      if (it != by_subject.end())
        for (const auto& [t, a] : it->second)
          if (t != trial) {
            s += a[0];
            ss += a[1];
            n += a[2];
          }
      double m = pm, sd = psd;
      if (n >= 2) stats(n, s, ss, m, sd);
      c.mean.push_back(m);
      c.sd.push_back(sd);
    }
    return c;
  }
};

/// The statistic and named model of one query's scores: models outside its gallery (NaN) are
/// dropped; znorm standardises by the cohort without the query's own subject.
struct Decision {
  double statistic = 0;
  int named = 0;  ///< subject
  int rank = 0;   ///< rank of the true subject (genuine queries)
};
Decision decide(const Query& q, ScoreNorm norm, int F, const CohortSums& sums, const GenuineSums& gsums,
                const std::vector<int>& eligible) {
  const CohortStats all = norm == ScoreNorm::ZNorm   ? sums.without(q.subject, eligible)
                          : norm == ScoreNorm::GNorm ? gsums.without(q.trial, eligible)
                                                     : CohortStats{};
  CohortStats cohort;
  std::vector<double> v;
  std::vector<int> who;
  std::size_t truth = 0;
  for (std::size_t k = 0; k < q.scores.size(); ++k) {
    if (std::isnan(q.scores[k])) continue;
    if (!all.mean.empty()) {
      cohort.mean.push_back(all.mean[k]);
      cohort.sd.push_back(all.sd[k]);
    }
    if (eligible[k] == q.subject) truth = v.size();
    v.push_back(q.scores[k]);
    who.push_back(eligible[k]);
  }
  const NormalisedScore n = normalise_scores(v, norm, F, &cohort, q.world);
  Decision d;
  d.statistic = n.statistic;
  d.named = n.best >= 0 ? who[static_cast<std::size_t>(n.best)] : 0;
  d.rank = q.subject && std::find(who.begin(), who.end(), q.subject) != who.end() ? rank_of(v, truth) : 0;
  return d;
}

/// Trial queries: the mean of the score vectors of each trial's cycles (order of first cycle).
std::vector<Query> fuse_trials(const std::vector<Query>& cycles) {
  std::vector<Query> out;
  std::map<std::string, std::size_t> at;
  std::vector<double> n;
  for (const auto& c : cycles) {
    auto [it, fresh] = at.emplace(c.trial, out.size());
    if (fresh) {
      out.push_back({c.trial, c.trial, c.subject, std::vector<double>(c.scores.size(), 0.0), c.format, 0.0, -1, {}});
      n.push_back(0);
    }
    for (std::size_t k = 0; k < c.scores.size(); ++k) out[it->second].scores[k] += c.scores[k];
    out[it->second].windows.insert(out[it->second].windows.end(), c.windows.begin(), c.windows.end());
    out[it->second].world += c.world;
    n[it->second] += 1;
  }
  for (std::size_t t = 0; t < out.size(); ++t) {
    for (auto& s : out[t].scores) s /= n[t];
    out[t].world /= n[t];
  }
  return out;
}

/// The statistic, named subject and true subject's rank of one query from its windows (NaN: a
/// model outside its gallery).
Decision decide_windows(const Query& q, WindowStat stat, const std::vector<int>& eligible) {
  std::vector<double> mean;
  const NormalisedScore n = window_statistic(q.windows, eligible.size(), stat, &mean);
  Decision d;
  d.statistic = n.statistic;
  d.named = n.best >= 0 ? eligible[static_cast<std::size_t>(n.best)] : 0;
  const auto truth = std::find(eligible.begin(), eligible.end(), q.subject);
  if (q.subject && truth != eligible.end() && !std::isnan(q.windows[static_cast<std::size_t>(truth - eligible.begin())]))
    d.rank = rank_of(mean, static_cast<std::size_t>(truth - eligible.begin()));
  return d;
}

template <class Decide>
OpensetLevel evaluate(const std::vector<Query>& genuine, const std::vector<Query>& loso,
                      const std::vector<Query>& strangers, const Decide& decide_one, double far) {
  OpensetLevel L;
  std::vector<int> ranks;
  for (const auto& q : genuine) {
    const Decision d = decide_one(q);
    L.genuine.push_back(d.statistic);
    L.genuine_id.push_back(q.id);
    L.genuine_subject.push_back(q.subject);
    L.genuine_correct.push_back(d.named == q.subject ? 1 : 0);
    L.genuine_rank.push_back(d.rank);
  }
  for (const auto& q : loso) {
    L.loso.push_back(decide_one(q).statistic);
    L.loso_id.push_back(q.id);
    L.loso_subject.push_back(q.subject);
  }
  for (const auto& q : strangers) {
    L.stranger.push_back(decide_one(q).statistic);
    L.stranger_id.push_back(q.id);
  }
  if (L.genuine.empty() || L.loso.empty())
    throw DataError("open set: needs genuine (a subject with >= 2 trials) and impostor queries (>= 2 subjects)");
  std::vector<double> impostors = L.loso;
  impostors.insert(impostors.end(), L.stranger.begin(), L.stranger.end());
  L.roc = roc_curve(L.genuine, impostors);
  L.roc_training = roc_curve(L.genuine, L.loso);
  L.threshold = far < 0 ? L.roc_training.eer_threshold : threshold_at_far(L.loso, far);
  L.cmc = cmc_curve(L.genuine_rank, 5);
  L.stranger_rejected = L.stranger.empty() ? 0.0 : 1.0 - fraction_at_least(L.stranger, L.threshold);
  L.loso_rejected = 1.0 - fraction_at_least(L.loso, L.threshold);
  std::size_t named = 0;
  for (std::size_t i = 0; i < L.genuine.size(); ++i) named += L.genuine[i] >= L.threshold && L.genuine_correct[i];
  L.genuine_named = static_cast<double>(named) / static_cast<double>(L.genuine.size());
  L.nested = nested_rates(L.genuine, L.genuine_subject, L.genuine_correct, L.loso, L.loso_subject, far);
  return L;
}

OpensetLevel evaluate(const std::vector<Query>& genuine, const std::vector<Query>& loso,
                      const std::vector<Query>& strangers, ScoreNorm norm, int F, const CohortSums& sums,
                      const GenuineSums& gsums, const std::vector<int>& eligible, double far) {
  return evaluate(
      genuine, loso, strangers, [&](const Query& q) { return decide(q, norm, F, sums, gsums, eligible); }, far);
}

void write_level(StoreWriter& w, const std::string& g, const std::string& level, const OpensetLevel& L) {
  auto put = [&](const std::string& name, const std::vector<double>& v) {
    if (!v.empty()) w.write(g + "/" + name + "_" + level, v);
  };
  put("genuine", L.genuine);
  put("loso", L.loso);
  put("stranger", L.stranger);
  put("roc_threshold", L.roc.threshold);
  put("roc_far", L.roc.far);
  put("roc_frr", L.roc.frr);
  put("cmc", L.cmc);
  w.set_attr(g, level + "_threshold", L.threshold);
  w.set_attr(g, level + "_eer", L.roc.eer);
  w.set_attr(g, level + "_eer_training", L.roc_training.eer);
  w.set_attr(g, level + "_stranger_rejected", L.stranger_rejected);
  w.set_attr(g, level + "_loso_rejected", L.loso_rejected);
  w.set_attr(g, level + "_genuine_named", L.genuine_named);
  if (L.nested.valid) {
    w.set_attr(g, level + "_genuine_named_nested", L.nested.genuine_named);
    w.set_attr(g, level + "_loso_rejected_nested", L.nested.impostor_rejected);
  }
}

/// `openset --queries-csv`: one row per cycle query, with its scores and its vector in the PCA
/// metric (the vectors of genuine and leave-one-subject-out queries are the enrolled cycles').
void write_queries_csv(const std::string& file, const std::vector<int>& el, const Space& sp,
                       const std::vector<std::pair<const char*, const std::vector<Query>*>>& groups,
                       const std::vector<const double*>& vectors) {
  std::vector<std::string> cols{"kind", "id", "trial", "subject", "format", "world"};
  for (int s : el) cols.push_back("score_" + subject_name(s));
  const int n = sp.F * sp.b;
  for (int k = 0; k < n; ++k) cols.push_back("x" + std::to_string(k));
  csv::Table t(file, cols);
  std::size_t at = 0;
  for (const auto& [kind, qs] : groups)
    for (const Query& q : *qs) {
      t.text(kind).text(q.id).text(q.trial).num(q.subject).text(q.format).num(q.world);
      for (double v : q.scores) t.num(v);
      const double* x = vectors.at(at++);
      for (int k = 0; k < n; ++k) t.num(x[k] * std::sqrt(sp.inv_lambda[k % sp.b]));
      t.row();
    }
  t.close();
}

/// `openset --windows-csv`: one row per window of every cycle query, its score against every model.
void write_windows_csv(const std::string& file, const std::vector<int>& el,
                       const std::vector<std::pair<const char*, const std::vector<Query>*>>& groups) {
  std::vector<std::string> cols{"kind", "id", "trial", "subject", "window"};
  for (int s : el) cols.push_back("score_" + subject_name(s));
  csv::Table t(file, cols);
  for (const auto& [kind, qs] : groups)
    for (const Query& q : *qs)
      for (std::size_t w = 0; w * el.size() < q.windows.size(); ++w) {
        t.text(kind).text(q.id).text(q.trial).num(q.subject).num(static_cast<std::int64_t>(w));
        for (std::size_t k = 0; k < el.size(); ++k) t.num(q.windows[w * el.size() + k]);
        t.row();
      }
  t.close();
}

std::string joined(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : ",") + x;
  return s;
}

}  // namespace

OpensetResult run_openset(const OpensetOptions& opt) {
  const auto t0 = std::chrono::steady_clock::now();
  if (opt.far >= 0 && !(opt.far <= 1)) throw UsageError("--far must be between 0 and 1");
  OpensetResult res;
  std::vector<TrialSpec> stranger_specs = collect_motion_files(opt.strangers, opt.format, res.skipped, opt.markers);
  const ReadScope scope;
  Gallery g = load_gallery(opt.store, opt.sync, opt.model, opt.params, opt.threads, opt.world);
  const Space& sp = *g.space;
  const Context& ctx = g.ctx;
  const std::vector<int>& el = ctx.eligible;
  const std::size_t S = el.size();
  res.key = g.plan.key;
  // The world model without each enrolled subject (its leave-one-subject-out queries' background:
  // an impostor must not be in the world model it is normalised by, as a stranger is not). It is
  // also the whole-action model without that subject, whose sigma_t weighs the distances under
  // --covariance action (every model) and model (a model of < 2 cycles): an impostor must not be
  // in the variances it is scored with either.
  const bool need_action = ctx.need_action;
  std::vector<ActionModel> world_minus(opt.world || need_action ? S : 0);
  run_in_arena(opt.threads, [&] {
    graph_for_each(world_minus.size(), 2 * static_cast<std::size_t>(effective_threads(opt.threads)), [&](std::size_t k) {
      std::set<std::int64_t> removed(sp.members.at(el[k]).begin(), sp.members.at(el[k]).end());
      world_minus[k] = world_without(g, removed);
    });
  });
  auto enrolled_index = [&](int s) { return static_cast<std::size_t>(std::find(el.begin(), el.end(), s) - el.begin()); };
  auto world_minus_subject = [&](int s) -> const ActionModel& { return world_minus[enrolled_index(s)]; };
  // The gallery's models with their 1/c from the action model `action` (covariance action, or
  // model for a model of < 2 cycles); with --covariance pca, 1/c is 1/lambda: the gallery's own.
  auto models_with_action = [&](const ActionModel& action) {
    std::vector<ScoredModel> models = g.models;
    if (need_action)
      for (auto& sm : models) sm.inv_c = inverse_variance(ctx, sp, *sm.model, &action);
    return models;
  };
  // Leave-one-subject-out (and cross-format impostor) queries of subject s: the gallery without s
  // in any variance (s's own model is dropped from the gallery afterwards).
  std::vector<std::vector<ScoredModel>> models_minus(need_action ? S : 0);
  for (std::size_t k = 0; k < models_minus.size(); ++k) models_minus[k] = models_with_action(world_minus[k]);
  auto impostor_models = [&](int s) -> const std::vector<ScoredModel>& {
    return need_action ? models_minus[enrolled_index(s)] : g.models;
  };
  auto impostor_scores = [&](int s, const double* x) {
    if (!need_action) return gallery_scores(g, x);
    return score_full_cycle(ctx, sp, x, impostor_models(s)).scores;
  };
  const bool windows = opt.windows || !opt.windows_csv.empty();
  res.subjects.assign(el.begin(), el.end());
  res.formats = g.formats;
  for (const auto& spec : stranger_specs)
    if (std::find(el.begin(), el.end(), spec.subject) != el.end())
      throw UsageError("--strangers: " + spec.path + " is a trial of subject " + subject_name(spec.subject) +
                       ", who is enrolled (a stranger must be a subject the training set lacks)");

  // Every enrolled cycle against every full model; then, per trial of a subject with >= 2
  // trials, its cycles against the models with that subject's model relearnt without the trial.
  Rows enrolled;
  std::map<int, std::vector<std::string>> trials_of;
  for (std::size_t i = 0; i < ctx.subject.size(); ++i)
    if (std::find(el.begin(), el.end(), ctx.subject[i]) != el.end()) {
      enrolled.push_back(static_cast<std::int64_t>(i));
      auto& t = trials_of[ctx.subject[i]];
      if (std::find(t.begin(), t.end(), ctx.trial[i]) == t.end()) t.push_back(ctx.trial[i]);
    }
  std::vector<std::pair<int, std::string>> held;  // (subject, trial) of the trial-disjoint units
  for (const auto& [s, ts] : trials_of)
    if (ts.size() >= 2)
      for (const auto& t : ts) held.emplace_back(s, t);
  // Other-format copies of training trials (--cross-format): their cycles are genuine queries
  // against the gallery with their trial's model left out, and leave-one-subject-out impostors.
  std::vector<TrialSpec> cross_specs;
  for (auto& spec : collect_motion_files(opt.cross_format, opt.format, res.skipped, opt.markers)) {
    const bool known = std::find(ctx.trial.begin(), ctx.trial.end(), spec.id) != ctx.trial.end() &&
                       std::find(el.begin(), el.end(), spec.subject) != el.end();
    const std::string fmt = format_name(spec.format);
    if (!known) res.skipped.push_back(spec.path + ": --cross-format: not a trial of an enrolled subject in the store");
    else if (std::find(g.formats.begin(), g.formats.end(), fmt) != g.formats.end())
      res.skipped.push_back(spec.path + ": --cross-format: " + fmt + " is a format of the training data");
    else cross_specs.push_back(std::move(spec));
  }
  // 1. Load the strangers and the cross-format trials.
  std::vector<TrialSpec> loads = stranger_specs;
  loads.insert(loads.end(), cross_specs.begin(), cross_specs.end());
  std::vector<TrialResult> loaded(loads.size());
  std::vector<std::string> load_error(loads.size());
  run_in_arena(opt.threads, [&] {
    graph_for_each(loads.size(), 2 * static_cast<std::size_t>(effective_threads(opt.threads)), [&](std::size_t j) {
      try {
        loaded[j] = process_trial(loads[j], PostureFrame::Heading);
      } catch (const DataError& e) {
        load_error[j] = e.what();
      }
    });
  });
  std::vector<Query> strangers, cross_cycles;  // cycles, projected into Ω, not yet scored
  std::vector<RowMatrix> stranger_x, cross_x;
  std::vector<std::string> cross_fmt;
  for (std::size_t t = 0; t < loads.size(); ++t) {
    const TrialResult& tr = loaded[t];
    if (!load_error[t].empty() || tr.cycles.empty()) {
      res.skipped.push_back(loads[t].path + ": " +
                            (load_error[t].empty() ? std::string("no walking cycle found") : load_error[t]));
      continue;
    }
    const bool stranger = t < stranger_specs.size();
    for (std::size_t c = 0; c < tr.cycles.size(); ++c) {
      Query q{tr.spec.id + (stranger ? "" : "." + std::string(format_name(tr.spec.format))) + " cycle " +
                  std::to_string(c),
              tr.spec.id, stranger ? 0 : tr.spec.subject, {}, format_name(tr.spec.format), kNaN, -1, {}};
      (stranger ? strangers : cross_cycles).push_back(q);
      (stranger ? stranger_x : cross_x).push_back(project_and_resample(*g.pca, tr.postures[c], sp.b, sp.F));
      if (!stranger) cross_fmt.push_back(format_name(tr.spec.format));
    }
  }

  // 2. Score: every enrolled cycle against every full model; per trial of a subject with >= 2
  // trials, its cycles (and its cross-format copies') against the models with that subject's
  // model relearnt without the trial; strangers and cross-format cycles against the full models.
  std::vector<std::vector<double>> full_scores(enrolled.size()), full_windows(enrolled.size());
  std::vector<double> enrolled_world(enrolled.size(), kNaN), cross_world(cross_cycles.size(), kNaN);
  std::vector<std::vector<Query>> genuine_units(held.size()), cross_genuine_units(held.size());
  std::vector<std::vector<double>> cross_full(cross_cycles.size());
  const std::size_t jobs = enrolled.size() + held.size() + strangers.size() + cross_cycles.size();
  run_in_arena(opt.threads, [&] {
    graph_for_each(jobs, 2 * static_cast<std::size_t>(effective_threads(opt.threads)), [&](std::size_t j) {
      if (j < enrolled.size()) {
        const double* x = sp.resampled.row(enrolled[j]).data();
        full_scores[j] = impostor_scores(ctx.subject[static_cast<std::size_t>(enrolled[j])], x);
        if (windows) full_windows[j] = window_matrix(ctx, sp, x, impostor_models(ctx.subject[static_cast<std::size_t>(enrolled[j])]));
        if (opt.world)
          enrolled_world[j] = world_score(g, world_minus_subject(ctx.subject[static_cast<std::size_t>(enrolled[j])]), x);
        return;
      }
      j -= enrolled.size();
      if (j < held.size()) {
        const auto& [s, trial] = held[j];
        const Rows& rows = sp.members.at(s);
        std::set<std::int64_t> removed;
        for (auto r : rows)
          if (ctx.trial[static_cast<std::size_t>(r)] == trial) removed.insert(r);
        const ActionModel m = model_without(ctx, sp, sp.dist.at(s), rows, removed);
        // Nor in the world model, nor in the action model whose sigma_t may weigh the distances.
        const ActionModel world = opt.world || need_action ? world_without(g, removed) : ActionModel{};
        std::vector<ScoredModel> models = models_with_action(world);
        for (auto& sm : models)
          if (sm.subject == s) sm = {s, &m, inverse_variance(ctx, sp, m, need_action ? &world : nullptr)};
        int k = 0;
        for (auto r : removed) {
          const double* x = sp.resampled.row(r).data();
          const TestOutcome o = score_full_cycle(ctx, sp, x, models);
          genuine_units[j].push_back({trial + " cycle " + std::to_string(k++), trial, s, o.scores,
                                      g.cycle_format[static_cast<std::size_t>(r)],
                                      opt.world ? world_score(g, world, x) : kNaN, r,
                                      windows ? window_matrix(ctx, sp, x, models) : std::vector<double>{}});
        }
        for (std::size_t c = 0; c < cross_cycles.size(); ++c)
          if (cross_cycles[c].trial == trial) {
            Query q = cross_cycles[c];
            q.scores = score_full_cycle(ctx, sp, cross_x[c].data(), models).scores;
            if (opt.world) q.world = world_score(g, world, cross_x[c].data());
            cross_genuine_units[j].push_back(std::move(q));
          }
        return;
      }
      j -= held.size();
      if (j < strangers.size()) {
        strangers[j].scores = gallery_scores(g, stranger_x[j].data());
        if (windows) strangers[j].windows = window_matrix(ctx, sp, stranger_x[j].data(), g.models);
        if (opt.world) strangers[j].world = world_score(g, *g.world, stranger_x[j].data());
        return;
      }
      j -= strangers.size();
      cross_full[j] = impostor_scores(cross_cycles[j].subject, cross_x[j].data());
      if (opt.world) cross_world[j] = world_score(g, world_minus_subject(cross_cycles[j].subject), cross_x[j].data());
    });
  });
  std::vector<Query> genuine, loso;
  for (auto& u : genuine_units) genuine.insert(genuine.end(), u.begin(), u.end());
  CohortSums sums;
  sums.S = S;
  sums.by_model.resize(S);
  std::map<std::string, int> cycle_in_trial;
  for (std::size_t j = 0; j < enrolled.size(); ++j) {
    const auto i = static_cast<std::size_t>(enrolled[j]);
    const int s = ctx.subject[i];
    Query q{ctx.trial[i] + " cycle " + std::to_string(cycle_in_trial[ctx.trial[i]]++), ctx.trial[i], s,
            full_scores[j], g.cycle_format[i], enrolled_world[j], enrolled[j], std::move(full_windows[j])};
    for (std::size_t k = 0; k < S; ++k) {
      if (el[k] == s) {
        q.scores[k] = kNaN;  // leave the subject out of the gallery
        for (std::size_t w = k; w < q.windows.size(); w += S) q.windows[w] = kNaN;
        continue;
      }
      auto& a = sums.by_model[k][s];
      a[0] += full_scores[j][k];
      a[1] += full_scores[j][k] * full_scores[j][k];
      a[2] += 1;
    }
    loso.push_back(std::move(q));
  }
  // Per other format: its genuine and leave-one-subject-out queries.
  std::map<std::string, std::vector<Query>> cross_genuine, cross_loso;
  for (auto& u : cross_genuine_units)
    for (auto& q : u) cross_genuine[q.format].push_back(q);
  for (std::size_t c = 0; c < cross_cycles.size(); ++c) {
    Query q = cross_cycles[c];
    q.scores = cross_full[c];
    q.world = cross_world[c];
    for (std::size_t k = 0; k < S; ++k)
      if (el[k] == q.subject) q.scores[k] = kNaN;
    cross_loso[cross_fmt[c]].push_back(std::move(q));
  }
  GenuineSums gsums;
  for (const auto& q : genuine)
    for (std::size_t k = 0; k < S; ++k)
      if (el[k] == q.subject) gsums.add(q.subject, q.trial, q.scores[k]);
  res.cohort = sums.without(0, el);
  res.genuine_cohort = gsums.without("", el);
  res.default_norm = opt.norm;
  std::ostringstream cal;
  if (opt.far < 0) cal << "eer";
  else cal << "far=" << opt.far;
  res.calibration = cal.str();
  // Strangers count where their format does: the training formats' evaluation, or their own.
  std::vector<Query> strangers_same;
  std::map<std::string, std::vector<Query>> strangers_other;
  for (std::size_t i = 0; i < strangers.size(); ++i) {
    const std::string& fmt = strangers[i].format;
    if (std::find(g.formats.begin(), g.formats.end(), fmt) != g.formats.end()) strangers_same.push_back(strangers[i]);
    else strangers_other[fmt].push_back(strangers[i]);
  }
  for (const auto& [fmt, qs] : strangers_other)
    if (!cross_genuine.count(fmt))
      res.skipped.push_back(std::to_string(fuse_trials(qs).size()) + " stranger trial(s) in " + fmt +
                            ": not evaluated (no " + fmt + " copies of training trials given with --cross-format)");
  res.covariance = covariance_name(ctx.params.covariance);
  if (!opt.queries_csv.empty()) {
    std::vector<const double*> x;
    for (const auto* qs : {&genuine, &loso})
      for (const Query& q : *qs) x.push_back(sp.resampled.row(q.row).data());
    for (std::size_t i = 0; i < strangers.size(); ++i)
      if (std::find(g.formats.begin(), g.formats.end(), strangers[i].format) != g.formats.end())
        x.push_back(stranger_x[i].data());
    write_queries_csv(opt.queries_csv, el, sp, {{"genuine", &genuine}, {"loso", &loso}, {"stranger", &strangers_same}}, x);
  }
  if (!opt.windows_csv.empty())
    write_windows_csv(opt.windows_csv, el, {{"genuine", &genuine}, {"loso", &loso}, {"stranger", &strangers_same}});
  const std::vector<Query> genuine_t = fuse_trials(genuine), loso_t = fuse_trials(loso),
                           strangers_t = fuse_trials(strangers_same);
  for (const auto& e : kScoreNormNames) {
    if (e.value == ScoreNorm::World && !opt.world) continue;
    OpensetNorm n;
    n.norm = e.value;
    n.cycle = evaluate(genuine, loso, strangers_same, e.value, sp.F, sums, gsums, el, opt.far);
    n.trial = evaluate(genuine_t, loso_t, strangers_t, e.value, sp.F, sums, gsums, el, opt.far);
    for (const auto& [fmt, gq] : cross_genuine) {
      const auto& lq = cross_loso.at(fmt);
      const std::vector<Query> st = strangers_other.count(fmt) ? strangers_other.at(fmt) : std::vector<Query>{};
      n.cycle_by_format[fmt] = evaluate(gq, lq, st, e.value, sp.F, sums, gsums, el, opt.far);
      n.trial_by_format[fmt] =
          evaluate(fuse_trials(gq), fuse_trials(lq), fuse_trials(st), e.value, sp.F, sums, gsums, el, opt.far);
    }
    res.norms.push_back(std::move(n));
  }
  if (windows)
    for (const auto& e : kWindowStatNames) {
      auto by = [&](const Query& q) { return decide_windows(q, e.value, el); };
      res.windows.push_back({e.value, evaluate(genuine, loso, strangers_same, by, opt.far),
                             evaluate(genuine_t, loso_t, strangers_t, by, opt.far)});
    }
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (!opt.write) return res;

  StoreWriter w(opt.store, producer_string());
  const std::string grp = "/openset/" + res.key;
  if (w.exists(grp)) w.remove(grp);
  w.create_group(grp);
  w.set_attr(grp, "default_norm", score_norm_name(res.default_norm));
  w.set_attr(grp, "calibration", res.calibration);
  w.set_attr(grp, "formats", joined(res.formats));
  w.set_attr(grp, "sync", g.plan.sync_key);
  w.set_attr(grp, "alpha", ctx.params.alpha);
  w.set_attr(grp, "d", static_cast<std::int64_t>(ctx.params.d));
  w.set_attr(grp, "covariance", covariance_name(ctx.params.covariance));
  w.set_attr(grp, "genuine_cycles", static_cast<std::int64_t>(genuine.size()));
  w.set_attr(grp, "genuine_trials", static_cast<std::int64_t>(genuine_t.size()));
  w.set_attr(grp, "loso_cycles", static_cast<std::int64_t>(loso.size()));
  w.set_attr(grp, "loso_trials", static_cast<std::int64_t>(loso_t.size()));
  w.write(grp + "/subjects", res.subjects);
  w.write(grp + "/cohort_mean", res.cohort.mean);
  w.write(grp + "/cohort_sd", res.cohort.sd);
  w.write(grp + "/genuine_mean", res.genuine_cohort.mean);
  w.write(grp + "/genuine_sd", res.genuine_cohort.sd);
  if (!strangers_t.empty()) {
    std::vector<std::string> ids;
    for (const auto& q : strangers_t) ids.push_back(q.id);
    w.write(grp + "/stranger_trials", ids);
  }
  for (const auto& n : res.norms) {
    const std::string gn = grp + "/" + score_norm_name(n.norm);
    w.create_group(gn);
    write_level(w, gn, "cycle", n.cycle);
    write_level(w, gn, "trial", n.trial);
    for (const auto& [fmt, L] : n.cycle_by_format) {
      w.create_group(gn + "/" + fmt);
      write_level(w, gn + "/" + fmt, "cycle", L);
      write_level(w, gn + "/" + fmt, "trial", n.trial_by_format.at(fmt));
    }
  }
  for (const auto& e : res.windows) {
    const std::string gn = grp + "/" + window_stat_name(e.stat);
    w.create_group(gn);
    write_level(w, gn, "cycle", e.cycle);
    write_level(w, gn, "trial", e.trial);
  }
  std::vector<std::string> cross;
  for (const auto& [fmt, q] : cross_genuine) cross.push_back(fmt);
  w.set_attr(grp, "cross_formats", joined(cross));
  w.commit();
  return res;
}

}  // namespace gaitflow
