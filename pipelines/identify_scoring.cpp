// Scoring a test cycle against the models of a protocol unit (method.md §10): the full-cycle test
// (warp onto each mean, score) and the subsequence test (every window of d postures against every
// cyclic window of every mean). score_windows_reference() is the subsequence scoring as it was
// before issue 20, kept as the reference the fast one is tested (and benchmarked) against.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <stdexcept>

#include "nodes/discriminant.hpp"
#include "nodes/similarity.hpp"
#include "pipelines/detail/identify_units.hpp"

namespace gaitflow {
namespace identify_detail {

double comparable(double score) { return std::isnan(score) ? -std::numeric_limits<double>::infinity() : score; }

namespace {
std::atomic<bool>& reference_flag() {
  static std::atomic<bool> on = [] {
    const char* e = std::getenv("GAITFLOW_SCORING");
    return e && std::strcmp(e, "reference") == 0;
  }();
  return on;
}
}  // namespace

bool reference_scoring_selected() { return reference_flag().load(std::memory_order_relaxed); }
void select_reference_scoring(bool on) { reference_flag().store(on, std::memory_order_relaxed); }

TestOutcome score_full_cycle(const Context& ctx, const Space& sp, const double* x,
                             const std::vector<ScoredModel>& models) {
  return std::move(score_full_cycle_variants(ctx, sp, x, {&models}, {ctx.params.alpha}).front());
}

std::vector<TestOutcome> score_full_cycle_variants(const Context& ctx, const Space& sp, const double* x,
                                                   const std::vector<const std::vector<ScoredModel>*>& models,
                                                   const std::vector<double>& alphas) {
  if (models.empty() || models.size() != alphas.size())
    throw std::logic_error("score_full_cycle_variants: models and alphas");
  const std::vector<ScoredModel>& first = *models.front();
  for (const auto* m : models)
    if (m->size() != first.size() ||
        !std::equal(m->begin(), m->end(), first.begin(),
                    [](const ScoredModel& a, const ScoredModel& b) { return a.subject == b.subject && a.model == b.model; }))
      throw std::logic_error("score_full_cycle_variants: the variants score different models");
  std::vector<TestOutcome> out(models.size());
  for (auto& o : out) o.score = -std::numeric_limits<double>::infinity();
  std::vector<int> path;
  ThreadDsiWorkspace tws;
  DsiWorkspace& ws = tws.get();
  RowMatrix xs(sp.F, sp.b);
  for (std::size_t m = 0; m < first.size(); ++m) {
    const ActionModel& model = *first[m].model;
    dsi_path(model.mean.data(), x, sp.F, sp.b, ctx.dsi, path, ws);
    synchronize(x, path, sp.F, sp.b, ctx.dsi.boundary, xs.data());
    const RowMatrix v = direction_vectors(xs, ctx.params.d);
    for (std::size_t k = 0; k < models.size(); ++k) {
      const ScoredModel& sm = (*models[k])[m];
      const double s = comparable(sequence_log_similarity(xs, model.mean, v, model.direction, sm.inv_c, alphas[k]));
      TestOutcome& o = out[k];
      o.scores.push_back(s);
      if (m == 0 || s > o.score) {
        o.score = s;
        o.predicted = sm.subject;
      }
    }
  }
  return out;
}

namespace {

/// The W outcomes of a test cycle before any model is scored (score -inf).
std::vector<TestOutcome> fresh_outcomes(int W) {
  std::vector<TestOutcome> out(static_cast<std::size_t>(W));
  for (int w = 0; w < W; ++w) {
    out[w].window = w;
    out[w].score = -std::numeric_limits<double>::infinity();
  }
  return out;
}

/// Directions of the test windows: (last − first), normalised (zero stays zero).
RowMatrix window_directions(const Eigen::Map<const RowMatrix>& X, int W, int d) {
  RowMatrix u(W, X.cols());
  for (int w = 0; w < W; ++w) {
    u.row(w) = X.row(w + d - 1) - X.row(w);
    const double n = u.row(w).norm();
    if (n > 0) u.row(w) /= n;
  }
  return u;
}

/// The inverse variances of the model per time step [F, b].
void per_step_weights(const ScoredModel& sm, int F, RowMatrix& Wt) {
  for (int t = 0; t < F; ++t) Wt.row(t) = sm.inv_c.row(sm.inv_c.rows() == 1 ? 0 : t);
}

/// Directions of the model's cyclic windows: (M_{t+d−1 mod F} − M_t), normalised.
void mean_directions(const RowMatrix& M, int d, RowMatrix& v) {
  const int F = static_cast<int>(M.rows());
  for (int t = 0; t < F; ++t) {
    v.row(t) = M.row((t + d - 1) % F) - M.row(t);
    const double n = v.row(t).norm();
    if (n > 0) v.row(t) /= n;
  }
}

/// δ(p, t) = sqrt(Σ_k (x_pk − m_tk)² w_tk) through two matrix products (the expression, and so
/// the rounding, of the reference).
RowMatrix posture_distances(const Eigen::Map<const RowMatrix>& X, const RowMatrix& X2, const RowMatrix& M,
                            const RowMatrix& Wt) {
  const RowMatrix MW = M.cwiseProduct(Wt);
  const Eigen::VectorXd B = M.cwiseProduct(MW).rowwise().sum();
  RowMatrix delta = X2 * Wt.transpose() - 2.0 * (X * MW.transpose());
  delta.rowwise() += B.transpose();
  return delta.cwiseMax(0.0).cwiseSqrt();
}

}  // namespace

std::vector<TestOutcome> score_windows_reference(const Context& ctx, const Space& sp, const double* x,
                                                 const std::vector<ScoredModel>& models) {
  const int d = ctx.params.d, b = sp.b, F = sp.F, W = F - d + 1;
  const double alpha = ctx.params.alpha;
  std::vector<TestOutcome> out = fresh_outcomes(W);
  const Eigen::Map<const RowMatrix> X(x, F, b);
  const RowMatrix X2 = X.cwiseAbs2();
  const RowMatrix u = window_directions(X, W, d);
  RowMatrix Wt(F, b), v(F, b), S(W, F);
  for (const auto& sm : models) {
    per_step_weights(sm, F, Wt);
    const RowMatrix delta = posture_distances(X, X2, sm.model->mean, Wt);
    mean_directions(sm.model->mean, d, v);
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

namespace {

/// The window sums of one model, S(w, t) = Σ_j δ(w+j, t+j mod F), as the reference forms them
/// (the first row summed in j order, the others slid along the diagonals: S(w, t) = S(w−1, t−1)
/// − δ(w−1, t−1) + δ(w−1+d, t−1+d)), so bitwise equal to it; but from δ laid out cyclically
/// extended (columns F..F+d−1 repeat 0..d−1), so the inner loops have no modulo and vectorise.
/// Also returns per row w the smallest S (NaN ignored), in `row_min`.
void window_sums(const RowMatrix& delta, int d, RowMatrix& ext, RowMatrix& S, Eigen::VectorXd& row_min);

/// δ laid out cyclically extended by `d` columns (columns F..F+d−1 repeat 0..d−1).
void extend_cyclically(const RowMatrix& delta, int d, RowMatrix& ext) {
  const int F = static_cast<int>(delta.rows()), E = F + d;
  ext.resize(F, E);
  for (int p = 0; p < F; ++p) {
    ext.row(p).head(F) = delta.row(p);
    ext.row(p).segment(F, d) = delta.row(p).head(d);
  }
}

/// window_sums() from δ already extended by at least d columns (extend_cyclically(); the sums
/// read columns 0..F+d−2 only, so a longer extension gives the same bits).
void window_sums_extended(const RowMatrix& ext, int d, RowMatrix& S, Eigen::VectorXd& row_min);

void window_sums(const RowMatrix& delta, int d, RowMatrix& ext, RowMatrix& S, Eigen::VectorXd& row_min) {
  extend_cyclically(delta, d, ext);
  window_sums_extended(ext, d, S, row_min);
}

void window_sums_extended(const RowMatrix& ext, int d, RowMatrix& S, Eigen::VectorXd& row_min) {
  const int F = static_cast<int>(ext.rows()), W = F - d + 1;
  S.resize(W, F);
  row_min.resize(W);
  for (int t = 0; t < F; ++t) S(0, t) = 0;
  for (int j = 0; j < d; ++j) {
    const double* __restrict e = ext.row(j).data() + j;
    double* __restrict s = S.row(0).data();
    for (int t = 0; t < F; ++t) s[t] += e[t];
  }
  for (int w = 1; w < W; ++w) {
    const double* __restrict prev = S.row(w - 1).data();
    const double* __restrict out_ = ext.row(w - 1).data();
    const double* __restrict in_ = ext.row(w - 1 + d).data() + d;
    double* __restrict s = S.row(w).data();
    s[0] = prev[F - 1] - out_[F - 1] + in_[F - 1];
    for (int t = 1; t < F; ++t) s[t] = prev[t - 1] - out_[t - 1] + in_[t - 1];
  }
  for (int w = 0; w < W; ++w) row_min[w] = S.row(w).minCoeff<Eigen::PropagateNumbers>();
}

}  // namespace

namespace {

/// One model's cells into the outcomes `out` of one alpha (score_windows()'s decision; S, row_min
/// and cosines as score_windows_variants() forms them, cosines only read at alpha != 0).
void decide_model(std::vector<TestOutcome>& out, double alpha, bool first, int subject, const RowMatrix& S,
                  const Eigen::VectorXd& row_min, const RowMatrix& cosines) {
  const int W = static_cast<int>(S.rows()), F = static_cast<int>(S.cols());
  if (alpha == 0) {
    for (int w = 0; w < W; ++w) {
      TestOutcome& o = out[w];
      if (first) {
        o.score = comparable(-S(w, 0));
        o.predicted = subject;
      }
      if (-row_min[w] > o.score) {  // NaN (no number in the row) never wins
        o.score = -row_min[w];
        o.predicted = subject;
      }
    }
    return;
  }
  // The bound −S >= score needs alpha >= 0 (validate() keeps it so; else every cell is scored).
  const bool bounded = alpha >= 0;
  for (int w = 0; w < W; ++w) {
    TestOutcome& o = out[w];
    if (!first && bounded && !(-row_min[w] > o.score)) continue;
    const double* s = S.row(w).data();
    const double* c = cosines.row(w).data();
    for (int t = 0; t < F; ++t) {
      const bool forced = first && t == 0;
      if (!forced && bounded && !(-s[t] > o.score)) continue;
      double score = -s[t];
      score += alpha * direction_log_term(c[t]);
      score = comparable(score);
      if (forced || score > o.score) {
        o.score = score;
        o.predicted = subject;
      }
    }
  }
}

}  // namespace

/// The reference's scores and argmax, faster: S as window_sums() forms it, and since the
/// direction term is never positive (log of at most 1, times alpha >= 0) a cell scores at most
/// −S(w, t): a window's cells are looked at only where −S can still beat the window's best so
/// far, and the log is taken only there (at alpha 0: the row's smallest S alone decides). The
/// cells that are looked at are scored by the reference's expression, in the reference's order,
/// so every score and prediction is bitwise the reference's (tests/test_scoring.cpp).
std::vector<TestOutcome> score_windows(const Context& ctx, const Space& sp, const double* x,
                                       const std::vector<ScoredModel>& models) {
  if (reference_scoring_selected()) return score_windows_reference(ctx, sp, x, models);
  return std::move(score_windows_variants(ctx, sp, x, models, {{ctx.params.d, ctx.params.alpha}}).front());
}

std::vector<std::vector<TestOutcome>> score_windows_variants(const Context& ctx, const Space& sp, const double* x,
                                                             const std::vector<ScoredModel>& models,
                                                             const std::vector<ScoringVariant>& variants) {
  const int b = sp.b, F = sp.F;
  std::vector<std::vector<TestOutcome>> outs(variants.size());
  if (reference_scoring_selected()) {
    for (std::size_t k = 0; k < variants.size(); ++k) {
      Context c = ctx;
      c.params.d = variants[k].d;
      c.params.alpha = variants[k].alpha;
      outs[k] = score_windows_reference(c, sp, x, models);
    }
    return outs;
  }
  // The distinct d (first appearance order); per d the test's window directions, and whether an
  // alpha != 0 needs the cosines.
  struct PerD {
    int d;
    bool directions = false;
    RowMatrix u;
  };
  std::vector<PerD> per_d;
  std::vector<std::size_t> d_of(variants.size());
  const Eigen::Map<const RowMatrix> X(x, F, b);
  for (std::size_t k = 0; k < variants.size(); ++k) {
    std::size_t i = 0;
    while (i < per_d.size() && per_d[i].d != variants[k].d) ++i;
    if (i == per_d.size()) per_d.push_back({variants[k].d, false, {}});
    d_of[k] = i;
    per_d[i].directions = per_d[i].directions || variants[k].alpha != 0;
    outs[k] = fresh_outcomes(F - variants[k].d + 1);
  }
  int d_max = 0;
  for (auto& pd : per_d) {
    if (pd.directions) pd.u = window_directions(X, F - pd.d + 1, pd.d);
    d_max = std::max(d_max, pd.d);
  }
  const RowMatrix X2 = X.cwiseAbs2();
  RowMatrix Wt(F, b), v(F, b), S, ext, cosines;
  Eigen::VectorXd row_min;
  for (const auto& sm : models) {
    const bool first = &sm == &models.front();
    per_step_weights(sm, F, Wt);
    // δ, and its cyclic extension by the largest d, are the same for every d.
    extend_cyclically(posture_distances(X, X2, sm.model->mean, Wt), d_max, ext);
    for (std::size_t i = 0; i < per_d.size(); ++i) {
      const PerD& pd = per_d[i];
      window_sums_extended(ext, pd.d, S, row_min);
      if (pd.directions) {
        mean_directions(sm.model->mean, pd.d, v);
        cosines = (pd.u * v.transpose()).cwiseMax(-1.0).cwiseMin(1.0);
      }
      for (std::size_t k = 0; k < variants.size(); ++k)
        if (d_of[k] == i) decide_model(outs[k], variants[k].alpha, first, sm.subject, S, row_min, cosines);
    }
  }
  return outs;
}

std::vector<TestOutcome> score_windows_all(const Context& ctx, const Space& sp, const double* x,
                                           const std::vector<ScoredModel>& models) {
  const int d = ctx.params.d, b = sp.b, F = sp.F, W = F - d + 1;
  const double alpha = ctx.params.alpha;
  std::vector<TestOutcome> out = fresh_outcomes(W);
  for (auto& o : out) o.scores.reserve(models.size());
  const Eigen::Map<const RowMatrix> X(x, F, b);
  const RowMatrix X2 = X.cwiseAbs2();
  const RowMatrix u = window_directions(X, W, d);
  RowMatrix Wt(F, b), v(F, b), S, ext, cosines;
  Eigen::VectorXd row_min;
  const bool bounded = alpha >= 0;
  for (const auto& sm : models) {
    per_step_weights(sm, F, Wt);
    window_sums(posture_distances(X, X2, sm.model->mean, Wt), d, ext, S, row_min);
    if (alpha != 0) {
      mean_directions(sm.model->mean, d, v);
      cosines = (u * v.transpose()).cwiseMax(-1.0).cwiseMin(1.0);
    }
    for (int w = 0; w < W; ++w) {
      // This model's best over the phases t, as score_windows() scores a cell (t = 0 taken first).
      double best = comparable(alpha == 0 ? -S(w, 0) : -S(w, 0) + alpha * direction_log_term(cosines(w, 0)));
      if (alpha == 0) {
        if (-row_min[w] > best) best = -row_min[w];
      } else {
        const double* s = S.row(w).data();
        const double* c = cosines.row(w).data();
        for (int t = 1; t < F; ++t) {
          if (bounded && !(-s[t] > best)) continue;
          double score = -s[t];
          score += alpha * direction_log_term(c[t]);
          score = comparable(score);
          if (score > best) best = score;
        }
      }
      TestOutcome& o = out[w];
      if (&sm == &models.front() || best > o.score) {
        o.score = best;
        o.predicted = sm.subject;
      }
      o.scores.push_back(best);
    }
  }
  return out;
}

namespace {
/// A row of the space in the PCA metric: coordinate k of every frame times 1/sqrt(λ_k).
Eigen::RowVectorXd pca_metric(const Space& sp, std::int64_t row) {
  Eigen::RowVectorXd v = sp.resampled.row(row);
  for (int t = 0; t < sp.F; ++t)
    for (int k = 0; k < sp.b; ++k) v[t * sp.b + k] *= std::sqrt(sp.inv_lambda[k]);
  return v;
}
}  // namespace

void discriminant_training(const Context& ctx, const Space& sp, const std::set<std::int64_t>& removed, Rows& rows,
                           std::vector<int>& subjects) {
  rows.clear();
  subjects.clear();
  for (int s : ctx.candidates())
    for (auto r : sp.members.at(s))
      if (!removed.count(r)) rows.push_back(r);
  std::sort(rows.begin(), rows.end());
  for (auto r : rows) subjects.push_back(ctx.subject[static_cast<std::size_t>(r)]);
}

std::vector<TestOutcome> run_unit_discriminant(const Context& ctx, const Space& sp, const Rows& tests,
                                               const std::set<std::int64_t>& removed, int repeat) {
  Rows rows;
  std::vector<int> label;
  discriminant_training(ctx, sp, removed, rows, label);
  RowMatrix X(static_cast<Eigen::Index>(rows.size()), sp.resampled.cols());
  for (std::size_t i = 0; i < rows.size(); ++i) X.row(static_cast<Eigen::Index>(i)) = pca_metric(sp, rows[i]);
  const Method m = ctx.params.method;
  const bool project = m == Method::Lda || m == Method::LdaNn;
  Discriminant dis;
  if (project) dis = fit_mmc(X, label);
  const RowMatrix Y = project ? dis.project(X) : X;
  const std::vector<int>& classes = ctx.candidates();
  std::vector<TestOutcome> out;
  for (auto row : tests) {
    RowMatrix x = pca_metric(sp, row);
    if (project) x = dis.project(x);
    TestOutcome o;
    o.scores = nearest_scores(Y, label, classes, x.row(0), m == Method::Lda);
    o.score = -std::numeric_limits<double>::infinity();
    for (std::size_t k = 0; k < classes.size(); ++k)
      if (k == 0 || o.scores[k] > o.score) {
        o.score = o.scores[k];
        o.predicted = classes[k];
      }
    o.true_subject = ctx.subject[static_cast<std::size_t>(row)];
    o.cycle = row;
    o.repeat = repeat;
    out.push_back(std::move(o));
  }
  return out;
}

}  // namespace identify_detail
}  // namespace gaitflow
