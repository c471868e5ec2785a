// The units of a protocol run (method.md §10): the Space of the cycles, left-out models, full-cycle
// and subsequence scoring, the k-fold deal, and the summary (confusion, accuracies). In memory
// only: the identify stage (pipelines/identify.cpp) hands it its inputs.
#include <oneapi/tbb/parallel_for.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <iterator>
#include <limits>
#include <memory>
#include <optional>
#include <random>
#include <set>
#include <stdexcept>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "engine/graph.hpp"
#include "engine/memory.hpp"
#include "engine/progress.hpp"
#include "nodes/allpairs.hpp"
#include "nodes/loo_model.hpp"
#include "nodes/resample.hpp"
#include "pipelines/detail/identify_units.hpp"
#include "pipelines/identify_protocols.hpp"

namespace gaitflow {
namespace identify_detail {

RowMatrix gather(const RowMatrix& X, const Rows& rows) {
  RowMatrix out(static_cast<Eigen::Index>(rows.size()), X.cols());
  for (std::size_t k = 0; k < rows.size(); ++k) out.row(static_cast<Eigen::Index>(k)) = X.row(rows[k]);
  return out;
}

/// The model of the cycles `rows` without those in `removed`.
ActionModel model_without(const Context& ctx, const Space& sp, const RowMatrix& dist, const Rows& rows,
                          const std::set<std::int64_t>& removed) {
  std::vector<char> keep(rows.size());
  for (std::size_t k = 0; k < rows.size(); ++k) keep[k] = removed.count(rows[k]) ? 0 : 1;
  const RowMatrix X = gather(sp.resampled, rows);
  if (!ctx.naive) return model_from_subset(X, dist, keep, sp.F, sp.b, ctx.dsi, ctx.mopt);
  // Naive: synchronise the reduced set from scratch.
  Rows kept;
  for (std::size_t k = 0; k < rows.size(); ++k)
    if (keep[k]) kept.push_back(static_cast<std::int64_t>(k));
  const RowMatrix Xk = gather(X, kept);
  const RowMatrix Dk = all_pairs_distance_serial(Xk, sp.F, sp.b, ctx.dsi);
  return model_from_subset(Xk, Dk, std::vector<char>(kept.size(), 1), sp.F, sp.b, ctx.dsi, ctx.mopt);
}

/// 1/c for scoring against `target` (method.md §10 covariance options).
RowMatrix inverse_variance(const Context& ctx, const Space& sp, const ActionModel& target, const ActionModel* action) {
  return inverse_variance(ctx.params.covariance, sp, target, action);
}

RowMatrix inverse_variance(Covariance c, const Space& sp, const ActionModel& target, const ActionModel* action) {
  if (c == Covariance::Pca) return sp.inv_lambda;
  const ActionModel& m = c == Covariance::Action || target.n_cycles < 2 ? *action : target;
  const double floor = sigma_floor(m);
  return m.sigma.cwiseMax(floor).cwiseAbs2().cwiseInverse();
}

namespace {

/// The models a unit scores against: those of the subjects it removes cycles from relearnt, the
/// others the full ones (`relearnt` and `action` own what `models` points to).
struct UnitModels {
  std::map<int, ActionModel> relearnt;
  std::unique_ptr<ActionModel> action;
  std::vector<ScoredModel> models;
};

/// The scored models of a unit for covariance `c` (the relearnt ones where a set lost a cycle).
std::vector<ScoredModel> scored_models(const Context& ctx, const Space& sp, const std::map<int, ActionModel>& full,
                                       const UnitModels& um, Covariance c) {
  std::vector<ScoredModel> models;
  for (int s : ctx.candidates()) {
    const ActionModel* m = um.relearnt.count(s) ? &um.relearnt.at(s) : &full.at(s);
    models.push_back({s, m, inverse_variance(c, sp, *m, um.action.get())});
  }
  return models;
}

void unit_models(const Context& ctx, const Space& sp, const std::map<int, ActionModel>& full,
                 const std::set<std::int64_t>& removed, UnitModels& um) {
  std::vector<int> hit;  // the candidates whose sets lose a cycle: relearnt, in parallel
  for (int s : ctx.candidates()) {
    bool h = false;
    for (auto r : sp.members.at(s)) h = h || removed.count(r);
    if (h) hit.push_back(s);
  }
  std::vector<ActionModel> learnt(hit.size());
  oneapi::tbb::parallel_for(std::size_t{0}, hit.size(), [&](std::size_t k) {
    learnt[k] = model_without(ctx, sp, sp.dist.at(hit[k]), sp.members.at(hit[k]), removed);
  });
  for (std::size_t k = 0; k < hit.size(); ++k) um.relearnt.emplace(hit[k], std::move(learnt[k]));
  if (ctx.need_action) {
    Rows all(static_cast<std::size_t>(sp.resampled.rows()));
    for (std::size_t i = 0; i < all.size(); ++i) all[i] = static_cast<std::int64_t>(i);
    um.action = std::make_unique<ActionModel>(model_without(ctx, sp, sp.action_dist, all, removed));
  }
  um.models = scored_models(ctx, sp, full, um, ctx.params.covariance);
}

void label_outcomes(const Context& ctx, std::vector<TestOutcome>& got, std::int64_t row, int repeat,
                    std::vector<TestOutcome>& out) {
  for (auto& o : got) {
    o.true_subject = ctx.subject[static_cast<std::size_t>(row)];
    o.cycle = row;
    o.repeat = repeat;
    out.push_back(std::move(o));
  }
}

/// run_unit() of a subsequence or full-cycle unit for several (d, alpha, covariance) at once: the
/// left-out models once, each covariance's 1/c of them; subsequences: score_windows_variants() per
/// covariance, full cycles: score_full_cycle_variants() (one d). One outcome list per variant.
std::vector<std::vector<TestOutcome>> run_unit_variants(const Context& ctx, const Space& sp,
                                                        const std::map<int, ActionModel>& full, const Rows& tests,
                                                        const Rows& left_out, int repeat,
                                                        const std::vector<ScoringVariant>& variants) {
  const std::set<std::int64_t> removed(left_out.begin(), left_out.end());
  UnitModels um;
  unit_models(ctx, sp, full, removed, um);
  // Each covariance's 1/c of the same models (model and action share a run).
  std::map<Covariance, std::vector<ScoredModel>> by_cov;
  for (const auto& v : variants)
    if (!by_cov.count(v.covariance))
      by_cov.emplace(v.covariance, v.covariance == ctx.params.covariance ? um.models
                                                                          : scored_models(ctx, sp, full, um, v.covariance));
  const bool full_cycle = ctx.params.protocol == Protocol::FullCycle;
  // The tests scored in parallel (each into its own slot: the outcomes do not depend on the
  // schedule), so a unit's tail does not leave a core idle.
  std::vector<std::vector<std::vector<TestOutcome>>> got(tests.size());
  oneapi::tbb::parallel_for(std::size_t{0}, tests.size(), [&](std::size_t i) {
    const double* x = sp.resampled.row(tests[i]).data();
    got[i].resize(variants.size());
    if (full_cycle) {
      std::vector<const std::vector<ScoredModel>*> lists;
      std::vector<double> alphas;
      for (const auto& v : variants) {
        lists.push_back(&by_cov.at(v.covariance));
        alphas.push_back(v.alpha);
      }
      std::vector<TestOutcome> o = score_full_cycle_variants(ctx, sp, x, lists, alphas);
      for (std::size_t k = 0; k < variants.size(); ++k) got[i][k].push_back(std::move(o[k]));
      return;
    }
    for (const auto& [cov, models] : by_cov) {
      std::vector<ScoringVariant> vs;
      std::vector<std::size_t> which;
      for (std::size_t k = 0; k < variants.size(); ++k)
        if (variants[k].covariance == cov) {
          vs.push_back(variants[k]);
          which.push_back(k);
        }
      std::vector<std::vector<TestOutcome>> o = score_windows_variants(ctx, sp, x, models, vs);
      for (std::size_t j = 0; j < which.size(); ++j) got[i][which[j]] = std::move(o[j]);
    }
  });
  std::vector<std::vector<TestOutcome>> out(variants.size());
  for (std::size_t i = 0; i < tests.size(); ++i)
    for (std::size_t k = 0; k < variants.size(); ++k) label_outcomes(ctx, got[i][k], tests[i], repeat, out[k]);
  return out;
}

}  // namespace

/// Runs one unit of a protocol: the test cycles `tests` are removed at once from their sets,
/// the affected models relearnt, and every test cycle scored against every eligible subject.
std::vector<TestOutcome> run_unit(const Context& ctx, const Space& sp, const std::map<int, ActionModel>& full,
                                  const Rows& tests, const Rows& left_out, int repeat) {
  const std::set<std::int64_t> removed(left_out.begin(), left_out.end());
  if (ctx.params.method != Method::Mean) return run_unit_discriminant(ctx, sp, tests, removed, repeat);
  UnitModels um;
  unit_models(ctx, sp, full, removed, um);
  const std::vector<ScoredModel>& models = um.models;
  std::vector<TestOutcome> out;
  for (auto row : tests) {
    const double* x = sp.resampled.row(row).data();
    std::vector<TestOutcome> got;
    if (ctx.params.protocol == Protocol::FullCycle || ctx.params.protocol == Protocol::KFold)
      got.push_back(score_full_cycle(ctx, sp, x, models));
    else if (ctx.params.fusion != Fusion::None) got = score_windows_all(ctx, sp, x, models);  // every model's score
    else got = score_windows(ctx, sp, x, models);
    label_outcomes(ctx, got, row, repeat, out);
  }
  return out;
}

std::map<int, ActionModel> full_models(const Context& ctx, const Space& sp) {
  std::map<int, ActionModel> full;
  for (int s : ctx.candidates()) full.emplace(s, model_without(ctx, sp, sp.dist.at(s), sp.members.at(s), {}));
  return full;
}

Space space_from_syncs(std::size_t cycles, const SyncResult& subj, const SyncResult* all, const Pca& pca) {
  Space sp;
  sp.F = subj.params.F;
  sp.b = subj.params.b;
  sp.resampled.resize(static_cast<Eigen::Index>(cycles), static_cast<Eigen::Index>(sp.F) * sp.b);
  prefault(sp.resampled.data(), static_cast<std::size_t>(sp.resampled.size()) * sizeof(double));
  for (const auto& [name, set] : subj.sets) {
    for (std::size_t k = 0; k < set.cycles.size(); ++k)
      sp.resampled.row(set.cycles[k]) = set.resampled.row(static_cast<Eigen::Index>(k));
    const int s = std::stoi(name);
    sp.members[s] = set.cycles;  // every subject's set: which are tested is decided per run (ctx.eligible)
    sp.dist[s] = set.distance;
  }
  sp.inv_lambda.resize(sp.b);
  for (int k = 0; k < sp.b; ++k) sp.inv_lambda[k] = 1.0 / std::max(pca.eigenvalues[k], 1e-300);
  if (all) sp.action_dist = all->sets.at(0).second.distance;
  return sp;
}

/// A space whose Ω is fitted without the cycles `excluded` (pca-scope fold).
Space fold_space(const Context& ctx, const TrainingSet& set, const SyncParams& p, const Rows& excluded) {
  TrainingSet reduced;
  const std::set<std::int64_t> ex(excluded.begin(), excluded.end());
  for (std::size_t i = 0; i < set.postures.size(); ++i)
    if (!ex.count(static_cast<std::int64_t>(i))) reduced.postures.push_back(set.postures[i]);
  const Pca pca = fit_training_pca(reduced);
  Space sp;
  sp.F = p.F;
  sp.b = p.b;
  sp.resampled.resize(static_cast<Eigen::Index>(set.postures.size()), static_cast<Eigen::Index>(p.F) * p.b);
  for (std::size_t i = 0; i < set.postures.size(); ++i) {
    const RowMatrix r = project_and_resample(pca, set.postures[i], p.b, p.F);
    sp.resampled.row(static_cast<Eigen::Index>(i)) = Eigen::Map<const Eigen::RowVectorXd>(r.data(), r.size());
  }
  sp.inv_lambda.resize(p.b);
  for (int k = 0; k < p.b; ++k) sp.inv_lambda[k] = 1.0 / std::max(pca.eigenvalues[k], 1e-300);
  for (int s : ctx.candidates()) {
    Rows rows;
    for (std::size_t i = 0; i < ctx.subject.size(); ++i)
      if (ctx.subject[i] == s) rows.push_back(static_cast<std::int64_t>(i));
    sp.dist[s] = all_pairs_distance_serial(gather(sp.resampled, rows), p.F, p.b, ctx.dsi);
    sp.members[s] = std::move(rows);
  }
  if (ctx.need_action) sp.action_dist = all_pairs_distance_serial(sp.resampled, p.F, p.b, ctx.dsi);
  return sp;
}

void summarise(IdentifyResult& r, const std::vector<int>& eligible) {
  const std::size_t S = eligible.size();
  r.subjects.assign(eligible.begin(), eligible.end());
  std::map<int, std::size_t> index;
  for (std::size_t k = 0; k < S; ++k) index[eligible[k]] = k;
  RowMatrix counts = RowMatrix::Zero(static_cast<Eigen::Index>(S), static_cast<Eigen::Index>(S));
  std::size_t correct = 0;
  for (const auto& t : r.tests) {
    const auto truth = index.find(t.true_subject), guess = index.find(t.predicted);
    if (truth == index.end() || guess == index.end())
      throw std::logic_error("identification: cycle " + std::to_string(t.cycle) + " of subject " +
                             std::to_string(t.true_subject) + " was named " + std::to_string(t.predicted) +
                             ", not an eligible subject");
    counts(static_cast<Eigen::Index>(truth->second), static_cast<Eigen::Index>(guess->second)) += 1;
    correct += t.true_subject == t.predicted;
  }
  r.confusion = counts;
  double diag = 0;
  std::size_t tested = 0;  // rows with tests: every row in the paper's protocol, not so in the honest ones
  for (Eigen::Index i = 0; i < counts.rows(); ++i) {
    const double n = counts.row(i).sum();
    if (n > 0) {
      r.confusion.row(i) *= 100.0 / n;
      ++tested;
    }
    diag += r.confusion(i, i);
  }
  r.accuracy = r.tests.empty() ? 0.0 : static_cast<double>(correct) / static_cast<double>(r.tests.size());
  r.mean_class_accuracy = tested ? diag / 100.0 / static_cast<double>(tested) : 0.0;
}

/// The random test cycle of each eligible subject for repetition r (deterministic for a seed).
Rows draw_tests(const Context& ctx, const Space& sp, std::uint64_t seed, int r) {
  std::mt19937_64 rng(seed * 0x9E3779B97F4A7C15ull + static_cast<std::uint64_t>(r));
  Rows tests;
  for (int s : ctx.eligible) {
    const Rows& rows = sp.members.at(s);
    tests.push_back(rows[static_cast<std::size_t>(rng() % rows.size())]);
  }
  return tests;
}

/// The units of kfold: every eligible subject's cycles (holdout cycle) or trials (holdout trial)
/// shuffled with the seed and dealt round-robin to K folds, the deal continuing across subjects so
/// folds are balanced and a subject's units land in different folds. Returns the K folds' cycle
/// rows (ascending; a fold may be empty when there are fewer units than folds).
std::vector<Rows> kfold_folds(const Context& ctx) {
  const auto K = static_cast<std::size_t>(ctx.params.folds);
  std::mt19937_64 rng(ctx.params.seed * 0x9E3779B97F4A7C15ull + 0x6B666F6C64ull);  // "kfold"
  std::vector<Rows> folds(K);
  std::size_t next = 0;
  for (int s : ctx.eligible) {
    std::vector<Rows> units;  // in order of first appearance
    std::map<std::string, std::size_t> unit_of_trial;
    for (std::size_t i = 0; i < ctx.subject.size(); ++i) {
      if (ctx.subject[i] != s) continue;
      if (ctx.params.holdout == Holdout::Cycle) {
        units.push_back({static_cast<std::int64_t>(i)});
        continue;
      }
      auto [it, fresh] = unit_of_trial.emplace(ctx.trial[i], units.size());
      if (fresh) units.emplace_back();
      units[it->second].push_back(static_cast<std::int64_t>(i));
    }
    for (std::size_t i = units.size(); i > 1; --i) std::swap(units[i - 1], units[static_cast<std::size_t>(rng() % i)]);
    for (const auto& u : units) {
      Rows& f = folds[next++ % K];
      f.insert(f.end(), u.begin(), u.end());
    }
  }
  for (auto& f : folds) std::sort(f.begin(), f.end());
  return folds;
}

}  // namespace identify_detail

bool runs_shareable(const IdentifyParams& p) {
  return p.method == Method::Mean &&
         (p.protocol == Protocol::Subseq || p.protocol == Protocol::SubseqAll || p.protocol == Protocol::FullCycle) &&
         p.fusion == Fusion::None && !identify_detail::reference_scoring_selected();
}

bool runs_share_models_over_d(const IdentifyParams& p) { return p.protocol != Protocol::FullCycle; }

namespace {

/// compute_identify_units() for plans[k] with params[k] (one entry: the plain run of plans[0] with
/// opt.params; several: runs_shareable(), one shared run of the units, opt.params = params[0]).
std::vector<IdentifyResult> identify_units_impl(const IdentifyInputs& in, const std::vector<const IdentifyPlan*>& plans,
                                                const IdentifyOptions& opt, const std::vector<IdentifyParams>& params,
                                                const std::atomic<bool>* cancel, bool naive, progress::Stage* bar) {
  const IdentifyPlan& plan = *plans.front();
  const bool multi = params.size() > 1;
  std::vector<identify_detail::ScoringVariant> variants;
  for (const auto& p : params) variants.push_back({p.d, p.alpha, p.covariance});
  using namespace identify_detail;
  const auto t0 = std::chrono::steady_clock::now();
  Context ctx;
  ctx.params = opt.params;
  ctx.naive = naive;
  ctx.mopt = plan.model;
  ctx.need_action = opt.params.covariance != Covariance::Pca;
  ctx.subject = in.subject;
  ctx.trial = in.trial;
  ctx.eligible = plan.eligible;
  ctx.gallery = plan.gallery;
  ctx.dsi = plan.sync.dsi();
  const bool fold = opt.params.pca_scope == PcaScope::Fold;
  if (fold ? !in.training : !in.space) throw DataError("identification inputs not loaded for this plan");

  std::map<int, ActionModel> global_full;
  if (!fold) {
    const std::vector<int>& el = ctx.candidates();
    if (in.models && !naive) {
      for (int s : el) {
        const std::string name = subject_name(s);
        const auto it = in.models->find(name);
        if (it == in.models->end()) throw DataError("/models/" + plan.model_key + " has no model " + name);
        global_full.emplace(s, it->second);
      }
    } else {
      std::vector<ActionModel> models(el.size());
      run_in_arena(opt.threads, [&] {
        graph_for_each(el.size(), 2 * static_cast<std::size_t>(effective_threads(opt.threads)), [&](std::size_t k) {
          models[k] = model_without(ctx, *in.space, in.space->dist.at(el[k]), in.space->members.at(el[k]), {});
        });
      });
      for (std::size_t k = 0; k < el.size(); ++k) global_full.emplace(el[k], std::move(models[k]));
    }
  }

  // Holdout xformat: the second-format test cycles, projected with the store's Ω and resampled
  // like every training cycle, become rows N.. of a copy of the space (no subject's member list
  // holds them: they enter no model); their trial ids are the AMC trials' ids, so leaving a test's
  // trial out removes that trial's AMC cycles from its model.
  const Holdout holdout = opt.params.holdout;
  const std::size_t n_store = ctx.subject.size();
  std::shared_ptr<const Space> space = in.space;
  if (holdout == Holdout::Xformat) {
    if (fold || !in.pca || !plan.xformat) throw DataError("holdout xformat: inputs not loaded for this plan");
    auto sp = std::make_shared<Space>(*in.space);
    const XformatCycles& xf = *plan.xformat;
    const auto M = static_cast<Eigen::Index>(xf.postures.size());
    sp->resampled.conservativeResize(sp->resampled.rows() + M, Eigen::NoChange);
    for (Eigen::Index k = 0; k < M; ++k) {
      const RowMatrix x = project_and_resample(*in.pca, xf.postures[static_cast<std::size_t>(k)], sp->b, sp->F);
      sp->resampled.row(static_cast<Eigen::Index>(n_store) + k) = Eigen::Map<const Eigen::RowVectorXd>(x.data(), x.size());
      ctx.subject.push_back(xf.subject[static_cast<std::size_t>(k)]);
      ctx.trial.push_back(xf.trial[static_cast<std::size_t>(k)]);
    }
    space = sp;
  }
  // Which rows can be tested: every cycle of a tested subject (cycle, trial), the cycles of its
  // slower trials (speed), the second-format rows (xformat).
  auto testable = [&](std::size_t i) {
    switch (holdout) {
      case Holdout::Cycle:
      case Holdout::Trial: return i < n_store;
      case Holdout::Speed: return i < n_store && plan.test_trials.count(ctx.trial[i]) > 0;
      case Holdout::Xformat: return i >= n_store;
    }
    return false;
  };
  // The units: one per test cycle (fullcycle, subseq-all), per repetition (subseq), per fold (kfold).
  std::vector<Rows> units, left_out;
  std::vector<int> unit_repeat;
  // What a unit leaves out of the models: its test cycles; (trial, xformat) every cycle of their
  // trials; (speed) every test trial of the tested subjects, so a subject's model holds only its
  // faster trials.
  auto leave_out = [&](const Rows& tests) {
    if (holdout == Holdout::Cycle) return tests;
    Rows out;
    for (std::size_t i = 0; i < ctx.trial.size(); ++i)
      for (auto t : tests) {
        const auto k = static_cast<std::size_t>(t);
        const bool hit = holdout == Holdout::Speed
                             ? ctx.subject[i] == ctx.subject[k] && plan.test_trials.count(ctx.trial[i]) > 0
                             : ctx.trial[i] == ctx.trial[k];
        if (hit) {
          out.push_back(static_cast<std::int64_t>(i));
          break;
        }
      }
    return out;
  };
  if (opt.params.protocol == Protocol::Subseq) {
    // Draws use the member lists of the testable rows, which do not depend on the PCA space.
    Space members_only;
    for (int s : ctx.eligible)
      for (std::size_t i = 0; i < ctx.subject.size(); ++i)
        if (ctx.subject[i] == s && testable(i)) members_only.members[s].push_back(static_cast<std::int64_t>(i));
    for (int r = 0; r < opt.params.repeats; ++r) {
      units.push_back(draw_tests(ctx, members_only, opt.params.seed, r));
      left_out.push_back(leave_out(units.back()));
      unit_repeat.push_back(r);
    }
  } else if (opt.params.protocol == Protocol::KFold) {
    if (holdout == Holdout::Speed || holdout == Holdout::Xformat)
      throw UsageError(std::string("--protocol kfold does not combine with --holdout ") + holdout_name(holdout) +
                       " (its test set is fixed)");
    const std::vector<Rows> folds = kfold_folds(ctx);
    for (std::size_t k = 0; k < folds.size(); ++k)
      if (!folds[k].empty()) {
        units.push_back(folds[k]);
        left_out.push_back(leave_out(folds[k]));
        unit_repeat.push_back(static_cast<int>(k));
      }
  } else {
    for (int s : ctx.eligible)
      for (std::size_t i = 0; i < ctx.subject.size(); ++i)
        if (ctx.subject[i] == s && testable(i)) {
          units.push_back({static_cast<std::int64_t>(i)});
          left_out.push_back(leave_out(units.back()));
          unit_repeat.push_back(0);
        }
  }
  std::vector<std::vector<std::vector<TestOutcome>>> results(units.size());  // [unit][point]
  std::atomic<bool> cancelled{false};
  if (bar) bar->set_total(units.size());
  run_in_arena(opt.threads, [&] {
    graph_for_each(units.size(), 2 * static_cast<std::size_t>(effective_threads(opt.threads)), [&](std::size_t u) {
      if (cancel && cancel->load()) {  // a task boundary: stop before starting a unit
        cancelled = true;
        return;
      }
      std::optional<Space> fsp;
      if (fold) fsp.emplace(fold_space(ctx, *in.training, plan.sync, left_out[u]));
      const Space& sp = fold ? *fsp : *space;
      const std::map<int, ActionModel> fold_full = fold ? full_models(ctx, sp) : std::map<int, ActionModel>{};
      const std::map<int, ActionModel>& full = fold ? fold_full : global_full;
      if (multi) results[u] = run_unit_variants(ctx, sp, full, units[u], left_out[u], unit_repeat[u], variants);
      else results[u] = {run_unit(ctx, sp, full, units[u], left_out[u], unit_repeat[u])};
      if (bar) bar->advance();
    });
  });
  if (cancelled) throw Interrupted();
  std::vector<IdentifyResult> all(params.size());
  // Each point's result assembled on its own (in parallel: a sweep's shared run ends here, and
  // its units' outcomes, moved into one fresh vector per point, are most of the run's last
  // page faults); every point's tests in unit order, whatever the schedule.
  const auto assemble = [&](std::size_t a) {
    IdentifyResult& res = all[a];
    res.key = plans[a]->key;
    std::size_t count = 0;
    for (const auto& r : results) count += r[a].size();
    res.tests.reserve(count);
    prefault(res.tests.data(), count * sizeof(TestOutcome));
    for (auto& r : results) {
      res.tests.insert(res.tests.end(), std::make_move_iterator(r[a].begin()), std::make_move_iterator(r[a].end()));
      std::vector<TestOutcome>().swap(r[a]);
    }
    std::vector<std::string> trial_of;  // --fusion: each test's trial (xformat: the reading, trial:format)
    if (opt.params.fusion != Fusion::None)
      for (const auto& t : res.tests) {
        const auto c = static_cast<std::size_t>(t.cycle);
        std::string id = c < n_store ? ctx.trial[c] : ctx.trial[c] + ":" + plan.xformat->format.at(c - n_store);
        if (opt.params.fusion_unit == FusionUnit::Cycle)
          id += "@" + std::to_string(c < n_store ? t.cycle : plan.xformat->row.at(c - n_store));
        trial_of.push_back(std::move(id));
      }
    if (holdout == Holdout::Xformat) {  // the tests' rows point into /xformat
      for (auto& t : res.tests)
        t.cycle = plan.xformat->row.at(static_cast<std::size_t>(t.cycle - static_cast<std::int64_t>(n_store)));
      res.test_cycles = "/xformat";
    }
    summarise(res, ctx.candidates());
    if (opt.params.fusion != Fusion::None) {
      res.trials = fuse_trials(res.tests, trial_of, res.subjects, opt.params.fusion);
      summarise_trials(res);
      // Windows keep only their best, as without fusion: the per-trial vectors are what is stored.
      for (auto& t : res.tests)
        if (t.window >= 0) t.scores.clear();
    }
    res.not_testable = plan.not_testable;
    res.not_testable_reason = plan.not_testable_reason;
    res.params = params[a];
    res.sync = plan.sync;
    res.sync_key = plan.sync_key;
  };
  if (all.size() == 1) assemble(0);
  else
    run_in_arena(opt.threads, [&] {
      graph_for_each(all.size(), static_cast<std::size_t>(effective_threads(opt.threads)), assemble);
    });
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  for (auto& r : all) r.seconds = seconds / static_cast<double>(all.size());
  return all;
}

}  // namespace

IdentifyResult compute_identify_units(const IdentifyInputs& in, const IdentifyPlan& plan, const IdentifyOptions& opt,
                                      const std::atomic<bool>* cancel, bool naive, progress::Stage* bar) {
  return std::move(identify_units_impl(in, {&plan}, opt, {opt.params}, cancel, naive, bar).front());
}

std::vector<IdentifyResult> compute_identify_units_shared(const IdentifyInputs& in,
                                                          const std::vector<const IdentifyPlan*>& plans,
                                                          const std::vector<IdentifyParams>& params,
                                                          const IdentifyOptions& opt, const std::atomic<bool>* cancel,
                                                          progress::Stage* bar) {
  if (plans.size() != params.size() || params.empty())
    throw std::logic_error("compute_identify_units_shared: plans and parameters");
  if (params.size() > 1 && !runs_shareable(params.front()))
    throw std::logic_error("compute_identify_units_shared: these parameters do not share a run");
  for (const auto& p : params)  // one d for full cycles (their models' directions depend on it); one kind of 1/c
    if ((!runs_share_models_over_d(p) && p.d != params.front().d) ||
        (p.covariance == Covariance::Pca) != (params.front().covariance == Covariance::Pca))
      throw std::logic_error("compute_identify_units_shared: these parameters do not share a run");
  IdentifyOptions o = opt;
  o.params = params.front();
  return identify_units_impl(in, plans, o, params, cancel, false, bar);
}

}  // namespace gaitflow
