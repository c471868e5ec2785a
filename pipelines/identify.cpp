#include "pipelines/identify.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <random>
#include <set>
#include <stdexcept>

#include "engine/config.hpp"
#include "engine/errors.hpp"
#include "engine/graph.hpp"
#include "engine/progress.hpp"
#include "engine/store.hpp"
#include "nodes/allpairs.hpp"
#include "nodes/loo_model.hpp"
#include "nodes/resample.hpp"
#include "pipelines/ingest.hpp"
#include "pipelines/producer.hpp"

namespace gaitflow {

const char* protocol_name(Protocol p) { return name_of(kProtocolNames, p); }
Protocol parse_protocol(const std::string& s) { return parse_enum(kProtocolNames, s, "--protocol"); }

const char* holdout_name(Holdout h) { return name_of(kHoldoutNames, h); }
Holdout parse_holdout(const std::string& s) { return parse_enum(kHoldoutNames, s, "--holdout"); }

const char* pca_scope_name(PcaScope p) { return name_of(kPcaScopeNames, p); }
PcaScope parse_pca_scope(const std::string& s) { return parse_enum(kPcaScopeNames, s, "--pca-scope"); }

void IdentifyParams::validate(int F) const {
  if (!std::isfinite(alpha) || alpha < 0 || alpha > kMaxAlpha)
    throw UsageError("--alpha must be a finite number in 0..1e300 (got " + key_number(alpha) + ")");
  if (d < 1 || d >= F) throw UsageError("--d must be in 1.." + std::to_string(F - 1) + " (got " + std::to_string(d) + ")");
  if (protocol == Protocol::Subseq && repeats < 1) throw UsageError("--repeats must be >= 1");
  if (protocol == Protocol::KFold && folds < 2)
    throw UsageError("--folds must be >= 2 (got " + std::to_string(folds) + ")");
}

std::string identify_key(const std::string& sync_key, const IdentifyParams& p) {
  char buf[256];
  std::snprintf(buf, sizeof buf, "%s_a%s_d%d_%s_%s", protocol_name(p.protocol), key_number(p.alpha).c_str(), p.d,
                covariance_name(p.covariance), pca_scope_name(p.pca_scope));
  std::string k = buf;
  if (p.protocol == Protocol::Subseq) k += "_R" + std::to_string(p.repeats) + "_s" + std::to_string(p.seed);
  if (p.protocol == Protocol::KFold) k += "_K" + std::to_string(p.folds) + "_s" + std::to_string(p.seed);
  if (p.holdout == Holdout::Trial) k += "_holdtrial";
  if (p.exclude != std::vector<int>{55}) {
    k += "_x";
    for (int s : p.exclude) k += std::to_string(s) + ".";
  }
  return k + "__" + sync_key;
}

namespace {

using Rows = std::vector<std::int64_t>;

/// A PCA space with everything the tests need in it.
struct Space {
  int F = 0, b = 0;
  RowMatrix resampled;                 ///< [N, F*b], row = row of /cycles
  Eigen::RowVectorXd inv_lambda;       ///< [b]
  std::map<int, Rows> members;         ///< eligible subject -> its rows
  std::map<int, RowMatrix> dist;       ///< eligible subject -> distances among its rows
  RowMatrix action_dist;               ///< [N, N] when the covariance needs the action model
};

struct Context {
  IdentifyParams params;
  DsiParams dsi;
  ModelOptions mopt;
  std::vector<int> subject;   ///< per cycle
  std::vector<std::string> trial;  ///< per cycle
  std::vector<int> eligible;  ///< ascending
  bool naive = false;         ///< relearn left-out models by a full re-synchronisation
  bool need_action = false;
};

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

/// 1/c for scoring against `target` (SPEC §10 covariance options).
RowMatrix inverse_variance(const Context& ctx, const Space& sp, const ActionModel& target, const ActionModel* action) {
  if (ctx.params.covariance == Covariance::Pca) return sp.inv_lambda;
  const ActionModel& m =
      ctx.params.covariance == Covariance::Action || target.n_cycles < 2 ? *action : target;
  const double floor = sigma_floor(m);
  return m.sigma.cwiseMax(floor).cwiseAbs2().cwiseInverse();
}

struct ScoredModel {
  int subject;
  const ActionModel* model;
  RowMatrix inv_c;
};

/// A score as the argmax compares it: NaN (never expected: validate() keeps the arithmetic
/// finite) counts as -inf, the lowest score.
double comparable(double score) { return std::isnan(score) ? -std::numeric_limits<double>::infinity() : score; }

/// Full-cycle test: warp x onto each model's mean, score, best wins (ties: the first subject; the
/// first model is taken whatever its score, so a test always names an eligible subject).
TestOutcome score_full_cycle(const Context& ctx, const Space& sp, const double* x, const std::vector<ScoredModel>& models) {
  TestOutcome o;
  o.score = -std::numeric_limits<double>::infinity();
  std::vector<int> path;
  DsiWorkspace ws;
  RowMatrix xs(sp.F, sp.b);
  for (const auto& sm : models) {
    dsi_path(sm.model->mean.data(), x, sp.F, sp.b, ctx.dsi, path, ws);
    synchronize(x, path, sp.F, sp.b, ctx.dsi.boundary, xs.data());
    const RowMatrix v = direction_vectors(xs, ctx.params.d);
    const double s =
        comparable(sequence_log_similarity(xs, sm.model->mean, v, sm.model->direction, sm.inv_c, ctx.params.alpha));
    if (&sm == &models.front() || s > o.score) {
      o.score = s;
      o.predicted = sm.subject;
    }
  }
  return o;
}

/// Subsequence test: every window of d postures of x against every cyclic window of every mean.
/// Per model, the posture distances δ(p, t) = sqrt(Σ_k (x_pk − m_tk)² w_tk) come from two matrix
/// products (Σ x²w − 2 Σ x m w + Σ m²w), and the window sums S(w, t) = Σ_j δ(w+j, t+j) slide
/// along the diagonals: S(w, t) = S(w−1, t−1) − δ(w−1, t−1) + δ(w−1+d, t−1+d). The same
/// similarity as window_log_similarity() up to rounding (tested), O(F²·b) per model instead of
/// O(F²·d·b).
std::vector<TestOutcome> score_windows(const Context& ctx, const Space& sp, const double* x,
                                       const std::vector<ScoredModel>& models) {
  const int d = ctx.params.d, b = sp.b, F = sp.F, W = F - d + 1;
  const double alpha = ctx.params.alpha;
  std::vector<TestOutcome> out(static_cast<std::size_t>(W));
  for (int w = 0; w < W; ++w) {
    out[w].window = w;
    out[w].score = -std::numeric_limits<double>::infinity();
  }
  const Eigen::Map<const RowMatrix> X(x, F, b);
  const RowMatrix X2 = X.cwiseAbs2();
  // Directions of the test windows: (last − first), normalised (zero stays zero).
  RowMatrix u(W, b);
  for (int w = 0; w < W; ++w) {
    u.row(w) = X.row(w + d - 1) - X.row(w);
    const double n = u.row(w).norm();
    if (n > 0) u.row(w) /= n;
  }
  RowMatrix Wt(F, b), v(F, b), S(W, F);
  for (const auto& sm : models) {
    const RowMatrix& M = sm.model->mean;
    for (int t = 0; t < F; ++t) Wt.row(t) = sm.inv_c.row(sm.inv_c.rows() == 1 ? 0 : t);
    const RowMatrix MW = M.cwiseProduct(Wt);
    const Eigen::VectorXd B = M.cwiseProduct(MW).rowwise().sum();
    RowMatrix delta = X2 * Wt.transpose() - 2.0 * (X * MW.transpose());
    delta.rowwise() += B.transpose();
    delta = delta.cwiseMax(0.0).cwiseSqrt();
    for (int t = 0; t < F; ++t) {
      v.row(t) = M.row((t + d - 1) % F) - M.row(t);
      const double n = v.row(t).norm();
      if (n > 0) v.row(t) /= n;
    }
    for (int t = 0; t < F; ++t) {
      double sum = 0;
      for (int j = 0; j < d; ++j) sum += delta(j, (t + j) % F);
      S(0, t) = sum;
    }
    for (int w = 1; w < W; ++w)
      for (int t = 0; t < F; ++t) {
        const int tp = (t + F - 1) % F;
        S(w, t) = S(w - 1, tp) - delta(w - 1, tp) + delta(w - 1 + d, (tp + d) % F);
      }
    RowMatrix cosines;
    if (alpha != 0) cosines = (u * v.transpose()).cwiseMax(-1.0).cwiseMin(1.0);
    for (int w = 0; w < W; ++w)
      for (int t = 0; t < F; ++t) {
        double score = -S(w, t);
        if (alpha != 0) score += alpha * direction_log_term(cosines(w, t));
        score = comparable(score);
        if ((&sm == &models.front() && t == 0) || score > out[w].score) {
          out[w].score = score;
          out[w].predicted = sm.subject;
        }
      }
  }
  return out;
}

/// Runs one unit of a protocol: the test cycles `tests` are removed at once from their sets,
/// the affected models relearnt, and every test cycle scored against every eligible subject.
std::vector<TestOutcome> run_unit(const Context& ctx, const Space& sp, const std::map<int, ActionModel>& full,
                                  const Rows& tests, const Rows& left_out, int repeat) {
  const std::set<std::int64_t> removed(left_out.begin(), left_out.end());
  std::map<int, ActionModel> relearnt;
  for (int s : ctx.eligible) {
    const Rows& rows = sp.members.at(s);
    bool hit = false;
    for (auto r : rows) hit = hit || removed.count(r);
    if (hit) relearnt.emplace(s, model_without(ctx, sp, sp.dist.at(s), rows, removed));
  }
  std::unique_ptr<ActionModel> action;
  if (ctx.need_action) {
    Rows all(static_cast<std::size_t>(sp.resampled.rows()));
    for (std::size_t i = 0; i < all.size(); ++i) all[i] = static_cast<std::int64_t>(i);
    action = std::make_unique<ActionModel>(model_without(ctx, sp, sp.action_dist, all, removed));
  }
  std::vector<ScoredModel> models;
  for (int s : ctx.eligible) {
    const ActionModel* m = relearnt.count(s) ? &relearnt.at(s) : &full.at(s);
    models.push_back({s, m, inverse_variance(ctx, sp, *m, action.get())});
  }
  std::vector<TestOutcome> out;
  for (auto row : tests) {
    const double* x = sp.resampled.row(row).data();
    std::vector<TestOutcome> got;
    if (ctx.params.protocol == Protocol::FullCycle || ctx.params.protocol == Protocol::KFold)
      got.push_back(score_full_cycle(ctx, sp, x, models));
    else got = score_windows(ctx, sp, x, models);
    for (auto& o : got) {
      o.true_subject = ctx.subject[static_cast<std::size_t>(row)];
      o.cycle = row;
      o.repeat = repeat;
      out.push_back(o);
    }
  }
  return out;
}

std::map<int, ActionModel> full_models(const Context& ctx, const Space& sp) {
  std::map<int, ActionModel> full;
  for (int s : ctx.eligible) full.emplace(s, model_without(ctx, sp, sp.dist.at(s), sp.members.at(s), {}));
  return full;
}

/// The space of the paper (one global Ω) from the store's subject-scope (and all-scope) syncs.
Space global_space(const Context& ctx, const Store& st, const std::string& subj_key, const std::string& all_key) {
  if (!st.exists("/sync/" + subj_key) || !st.exists("/pca/eigenvalues"))
    throw DataError(st.path() + ": no /sync/" + subj_key + " (run `gaitflow sync --scope subject` with these parameters)");
  if (ctx.need_action && !st.exists("/sync/" + all_key))
    throw DataError(st.path() + ": no /sync/" + all_key + " (run `gaitflow sync --scope all` with these parameters)");
  Space sp;
  const std::string g = "/sync/" + subj_key;
  sp.F = static_cast<int>(st.read_attr_i64(g, "F"));
  sp.b = static_cast<int>(st.read_attr_i64(g, "b"));
  const auto N = static_cast<Eigen::Index>(ctx.subject.size());
  sp.resampled.resize(N, static_cast<Eigen::Index>(sp.F) * sp.b);
  for (const auto& name : st.list(g)) {
    const Rows rows = st.read_i64(g + "/" + name + "/cycles").data;
    const auto res = st.read_f64(g + "/" + name + "/resampled").data;
    const Eigen::Map<const RowMatrix> R(res.data(), static_cast<Eigen::Index>(rows.size()), sp.resampled.cols());
    for (std::size_t k = 0; k < rows.size(); ++k) sp.resampled.row(rows[k]) = R.row(static_cast<Eigen::Index>(k));
    const int s = std::stoi(name);
    sp.members[s] = rows;  // every subject's set: which are tested is decided per run (ctx.eligible)
    sp.dist[s] = st.read_matrix(g + "/" + name + "/distance");
  }
  const auto ev = st.read_f64("/pca/eigenvalues").data;
  sp.inv_lambda.resize(sp.b);
  for (int k = 0; k < sp.b; ++k) sp.inv_lambda[k] = 1.0 / std::max(ev[static_cast<std::size_t>(k)], 1e-300);
  if (ctx.need_action) sp.action_dist = st.read_matrix("/sync/" + all_key + "/distance");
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
    const RowMatrix r = resample_cycle(pca.project(set.postures[i], p.b), p.F);
    sp.resampled.row(static_cast<Eigen::Index>(i)) = Eigen::Map<const Eigen::RowVectorXd>(r.data(), r.size());
  }
  sp.inv_lambda.resize(p.b);
  for (int k = 0; k < p.b; ++k) sp.inv_lambda[k] = 1.0 / std::max(pca.eigenvalues[k], 1e-300);
  for (int s : ctx.eligible) {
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
  for (Eigen::Index i = 0; i < counts.rows(); ++i) {
    const double n = counts.row(i).sum();
    if (n > 0) r.confusion.row(i) *= 100.0 / n;
    diag += r.confusion(i, i);
  }
  r.accuracy = r.tests.empty() ? 0.0 : static_cast<double>(correct) / static_cast<double>(r.tests.size());
  r.mean_class_accuracy = S ? diag / 100.0 / static_cast<double>(S) : 0.0;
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

void write_group(StoreWriter& w, const IdentifyResult& res) {
  const IdentifyParams& p = res.params;
  const SyncParams& sp = res.sync;
  const std::string g = "/identify/" + res.key;
  if (w.exists(g)) w.remove(g);
  w.create_group(g);
  w.set_attr(g, "protocol", protocol_name(p.protocol));
  w.set_attr(g, "alpha", p.alpha);
  w.set_attr(g, "d", static_cast<std::int64_t>(p.d));
  w.set_attr(g, "b", static_cast<std::int64_t>(sp.b));
  w.set_attr(g, "mu", sp.mu);
  w.set_attr(g, "D", static_cast<std::int64_t>(sp.D));
  w.set_attr(g, "F", static_cast<std::int64_t>(sp.F));
  w.set_attr(g, "boundary", boundary_name(sp.boundary));
  w.set_attr(g, "repeats", static_cast<std::int64_t>(p.protocol == Protocol::Subseq ? p.repeats : 1));
  if (p.protocol == Protocol::KFold) w.set_attr(g, "folds", static_cast<std::int64_t>(p.folds));
  w.set_attr(g, "seed", static_cast<std::int64_t>(p.seed));
  w.set_attr(g, "covariance", covariance_name(p.covariance));
  w.set_attr(g, "pca_scope", pca_scope_name(p.pca_scope));
  w.set_attr(g, "holdout", holdout_name(p.holdout));
  w.set_attr(g, "sync", res.sync_key);
  std::string ex;
  for (int s : p.exclude) ex += (ex.empty() ? "" : ",") + std::to_string(s);
  w.set_attr(g, "excluded_subjects", ex);
  w.set_attr(g, "seconds", res.seconds);
  w.write(g + "/subjects", res.subjects);
  w.write(g + "/confusion", res.confusion);
  w.write_scalar(g + "/accuracy", res.accuracy);
  w.write_scalar(g + "/mean_class_accuracy", res.mean_class_accuracy);
  std::vector<std::int32_t> tr, pr, rep, win;
  std::vector<std::int64_t> cyc;
  std::vector<double> sc;
  for (const auto& t : res.tests) {
    tr.push_back(t.true_subject);
    pr.push_back(t.predicted);
    cyc.push_back(t.cycle);
    sc.push_back(t.score);
    rep.push_back(t.repeat);
    win.push_back(t.window);
  }
  w.write(g + "/true", tr);
  w.write(g + "/predicted", pr);
  w.write(g + "/cycle", cyc);
  w.write(g + "/score", sc);
  w.write(g + "/repeat", rep);
  w.write(g + "/window", win);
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

}  // namespace

/// What load_identify_inputs() read; parts are shared (shared_ptr) between runs with the same keys.
struct IdentifyInputs {
  std::vector<int> subject;        ///< per cycle
  std::vector<std::string> trial;  ///< per cycle
  std::string space_key;           ///< "<sync_key>|<action_sync_key>" of `space`
  std::shared_ptr<const Space> space;  ///< pca_scope global
  std::string models_key;          ///< model key of `models`
  std::shared_ptr<const std::map<std::string, ActionModel>> models;  ///< stored full models, or null
  std::shared_ptr<const TrainingSet> training;  ///< pca_scope fold
};

IdentifyPlan plan_identify(const Store& in, const IdentifyOptions& opt) {
  IdentifyPlan plan;
  SyncParams sp = opt.sync;
  sp.scope = SyncScope::Subject;
  sp = resolve_sync_params(in, sp, opt.threads);
  opt.params.validate(sp.F);
  plan.model = opt.model;
  plan.model.d = opt.params.d;
  plan.model.validate(sp.F);
  plan.sync = sp;
  plan.sync_key = sync_key(sp);
  plan.key = identify_key(plan.sync_key, opt.params);
  plan.uses_syncs = opt.params.pca_scope == PcaScope::Global;
  if (plan.uses_syncs) {
    plan.model_key = model_key(plan.sync_key, plan.model);
    if (opt.params.covariance != Covariance::Pca) {
      SyncParams all = sp;
      all.scope = SyncScope::All;
      plan.action_sync_key = sync_key(all);
    }
  }
  // Eligible: >= 2 cycles (holdout cycle) or cycles in >= 2 trials (holdout trial), not excluded.
  const auto subject = in.read_i32("/cycles/subject").data;
  const auto trial = in.read_strings("/cycles/trial");
  std::map<int, std::set<std::string>> units_of;
  for (std::size_t i = 0; i < subject.size(); ++i)
    units_of[subject[i]].insert(opt.params.holdout == Holdout::Trial ? trial[i] : std::to_string(i));
  const char* unit = opt.params.holdout == Holdout::Trial ? "trial" : "cycle";
  std::string single;  // subjects neither excluded nor testable
  for (const auto& [s, u] : units_of) {
    if (std::find(opt.params.exclude.begin(), opt.params.exclude.end(), s) != opt.params.exclude.end()) continue;
    if (u.size() >= 2) plan.eligible.push_back(s);
    else if (!opt.params.skip_ineligible) single += (single.empty() ? "" : ", ") + std::to_string(s);
  }
  if (!single.empty())
    throw DataError(in.path() + ": subject(s) " + single + " have a single " + unit + ", so " +
                    protocol_name(opt.params.protocol) + " (leave one " + unit +
                    " out) cannot test them; leave them out with --exclude, or pass --skip-ineligible to skip "
                    "every such subject");
  if (plan.eligible.size() < 2)
    throw DataError(std::string("identification needs at least 2 subjects with >= 2 ") +
                    (opt.params.holdout == Holdout::Trial ? "trials" : "cycles") + " (have " +
                    std::to_string(plan.eligible.size()) + ")");
  return plan;
}

std::shared_ptr<const IdentifyInputs> load_identify_inputs(const Store& st, const IdentifyPlan& plan,
                                                           const std::shared_ptr<const IdentifyInputs>& previous) {
  auto in = std::make_shared<IdentifyInputs>();
  const auto subj = st.read_i32("/cycles/subject").data;
  in->subject.assign(subj.begin(), subj.end());
  in->trial = st.read_strings("/cycles/trial");
  if (plan.uses_syncs) {
    in->space_key = plan.sync_key + "|" + plan.action_sync_key;
    if (previous && previous->space && previous->space_key == in->space_key && previous->subject == in->subject) {
      in->space = previous->space;
    } else {
      Context ctx;
      ctx.subject = in->subject;
      ctx.need_action = !plan.action_sync_key.empty();
      in->space = std::make_shared<const Space>(global_space(ctx, st, plan.sync_key, plan.action_sync_key));
    }
    in->models_key = plan.model_key;
    if (previous && previous->models_key == plan.model_key && previous->models && previous->space_key == in->space_key) {
      in->models = previous->models;
    } else if (st.exists("/models/" + plan.model_key)) {
      auto models = read_models(st, plan.model_key);
      for (const auto& [name, m] : models)
        if (m.F != plan.sync.F || m.b != plan.sync.b || m.d != plan.model.d)
          throw StoreError(st.path() + ": /models/" + plan.model_key + "/" + name + " does not match its key");
      in->models = std::make_shared<const std::map<std::string, ActionModel>>(std::move(models));
    }
  } else {
    if (previous && previous->training) in->training = previous->training;
    else in->training = std::make_shared<const TrainingSet>(read_training_set(st));
  }
  return in;
}

bool inputs_have_stored_models(const IdentifyInputs& in) { return in.models != nullptr; }

namespace {

IdentifyResult compute_impl(const IdentifyInputs& in, const IdentifyPlan& plan, const IdentifyOptions& opt,
                            const std::atomic<bool>* cancel, bool naive) {
  const auto t0 = std::chrono::steady_clock::now();
  Context ctx;
  ctx.params = opt.params;
  ctx.naive = naive;
  ctx.mopt = plan.model;
  ctx.need_action = opt.params.covariance != Covariance::Pca;
  ctx.subject = in.subject;
  ctx.trial = in.trial;
  ctx.eligible = plan.eligible;
  ctx.dsi = plan.sync.dsi();
  const bool fold = opt.params.pca_scope == PcaScope::Fold;
  if (fold ? !in.training : !in.space) throw DataError("identification inputs not loaded for this plan");

  IdentifyResult res;
  res.key = plan.key;
  std::map<int, ActionModel> global_full;
  if (!fold) {
    const std::vector<int>& el = ctx.eligible;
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

  // The units: one per test cycle (fullcycle, subseq-all), per repetition (subseq), per fold (kfold).
  std::vector<Rows> units, left_out;
  std::vector<int> unit_repeat;
  // What a unit leaves out of the models: its test cycles, or (holdout trial) their whole trials.
  auto leave_out = [&](const Rows& tests) {
    if (opt.params.holdout == Holdout::Cycle) return tests;
    Rows out;
    for (std::size_t i = 0; i < ctx.trial.size(); ++i)
      for (auto t : tests)
        if (ctx.trial[i] == ctx.trial[static_cast<std::size_t>(t)]) {
          out.push_back(static_cast<std::int64_t>(i));
          break;
        }
    return out;
  };
  if (opt.params.protocol == Protocol::Subseq) {
    // Draws use the member lists, which do not depend on the PCA space.
    Space members_only;
    for (int s : ctx.eligible)
      for (std::size_t i = 0; i < ctx.subject.size(); ++i)
        if (ctx.subject[i] == s) members_only.members[s].push_back(static_cast<std::int64_t>(i));
    for (int r = 0; r < opt.params.repeats; ++r) {
      units.push_back(draw_tests(ctx, members_only, opt.params.seed, r));
      left_out.push_back(leave_out(units.back()));
      unit_repeat.push_back(r);
    }
  } else if (opt.params.protocol == Protocol::KFold) {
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
        if (ctx.subject[i] == s) {
          units.push_back({static_cast<std::int64_t>(i)});
          left_out.push_back(leave_out(units.back()));
          unit_repeat.push_back(0);
        }
  }
  std::vector<std::vector<TestOutcome>> results(units.size());
  std::atomic<bool> cancelled{false};
  progress::Stage stage(std::string("identify ") + protocol_name(opt.params.protocol), units.size(), "units");
  run_in_arena(opt.threads, [&] {
    graph_for_each(units.size(), 2 * static_cast<std::size_t>(effective_threads(opt.threads)), [&](std::size_t u) {
      if (cancel && cancel->load()) {  // a task boundary: stop before starting a unit
        cancelled = true;
        return;
      }
      if (fold) {
        const Space sp = fold_space(ctx, *in.training, plan.sync, left_out[u]);
        results[u] = run_unit(ctx, sp, full_models(ctx, sp), units[u], left_out[u], unit_repeat[u]);
      } else {
        results[u] = run_unit(ctx, *in.space, global_full, units[u], left_out[u], unit_repeat[u]);
      }
      stage.advance();
    });
  });
  if (cancelled) throw Interrupted();
  for (auto& r : results) res.tests.insert(res.tests.end(), r.begin(), r.end());
  summarise(res, ctx.eligible);
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  res.params = opt.params;
  res.sync = plan.sync;
  res.sync_key = plan.sync_key;
  return res;
}

IdentifyResult identify_impl(const IdentifyOptions& opt, bool naive) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  const auto t0 = std::chrono::steady_clock::now();
  IdentifyPlan plan;
  bool need_subject = false, need_all = false;
  {  // everything validated before any work
    const Store in = Store::open_read(opt.store);
    plan = plan_identify(in, opt);
    const bool pca = in.exists("/pca/explained_variance_ratio");
    need_subject = plan.uses_syncs && (!pca || !in.exists("/sync/" + plan.sync_key));
    need_all = !plan.action_sync_key.empty() && (!pca || !in.exists("/sync/" + plan.action_sync_key));
  }
  // The syncs the protocols reuse (computed here if the store lacks them).
  SyncOptions so{opt.store, plan.sync, opt.threads, false};
  if (need_subject) run_sync(so);
  if (need_all) {
    so.params.scope = SyncScope::All;
    run_sync(so);
  }
  std::shared_ptr<const IdentifyInputs> inputs;
  {
    const Store st = Store::open_read(opt.store);
    inputs = load_identify_inputs(st, plan);
  }
  IdentifyResult res = compute_impl(*inputs, plan, opt, nullptr, naive);
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

}  // namespace

IdentifyResult compute_identify(const IdentifyInputs& in, const IdentifyPlan& plan, const IdentifyOptions& opt,
                                const std::atomic<bool>* cancel) {
  return compute_impl(in, plan, opt, cancel, false);
}

void write_identify_group(StoreWriter& w, const IdentifyResult& r) { write_group(w, r); }

IdentifyResult run_identify(const IdentifyOptions& opt, bool write) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  IdentifyResult r = identify_impl(opt, false);
  if (write) write_identify_results(opt.store, {r});
  return r;
}

void write_identify_results(const std::string& store, const std::vector<IdentifyResult>& results) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  StoreWriter w(store, producer_string());
  for (const auto& r : results) write_identify_group(w, r);
  w.commit();
}
IdentifyResult run_identify_naive(const IdentifyOptions& opt) { return identify_impl(opt, true); }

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

  SyncParams sp_params = opt.sync;
  sp_params.scope = SyncScope::Subject;
  {
    const Store in = Store::open_read(opt.store);
    sp_params = resolve_sync_params(in, sp_params, opt.threads);
    opt.params.validate(sp_params.F);
  }
  SyncOptions so{opt.store, sp_params, opt.threads, false};
  const SyncSummary ss = run_sync(so);
  const Store st = Store::open_read(opt.store);
  Context ctx;
  ctx.params = opt.params;
  ctx.mopt = opt.model;
  ctx.mopt.d = opt.params.d;
  ctx.dsi = sp_params.dsi();
  ctx.need_action = opt.params.covariance != Covariance::Pca;
  const auto subj = st.read_i32("/cycles/subject").data;
  ctx.subject.assign(subj.begin(), subj.end());
  for (const auto& name : st.list("/sync/" + ss.key)) ctx.eligible.push_back(std::stoi(name));
  std::string all_key;
  if (ctx.need_action) {
    so.params.scope = SyncScope::All;
    all_key = run_sync(so).key;
  }
  const Space sp = global_space(ctx, st, ss.key, all_key);
  const auto full = full_models(ctx, sp);
  std::unique_ptr<ActionModel> action;
  if (ctx.need_action) {
    Rows all(ctx.subject.size());
    for (std::size_t i = 0; i < all.size(); ++i) all[i] = static_cast<std::int64_t>(i);
    action = std::make_unique<ActionModel>(model_without(ctx, sp, sp.action_dist, all, {}));
  }
  std::vector<ScoredModel> models;
  for (int s : ctx.eligible) models.push_back({s, &full.at(s), inverse_variance(ctx, sp, full.at(s), action.get())});
  Pca pca;
  pca.mean = Eigen::Map<const Eigen::VectorXd>(st.read_f64("/pca/mean").data.data(), kPostureDim);
  pca.components = st.read_matrix("/pca/components");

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
      const RowMatrix x = resample_cycle(pca.project(tr.postures[c], sp.b), sp.F);
      const TestOutcome o = score_full_cycle(ctx, sp, x.data(), models);
      QueryCycle qc;
      qc.trial = tr.spec.id;
      qc.start = tr.cycles[c].start;
      qc.stop = tr.cycles[c].stop;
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
