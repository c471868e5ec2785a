#include "nodes/model.hpp"

#include <cmath>
#include <limits>

#include "engine/errors.hpp"
#include "nodes/resample.hpp"

namespace gaitflow {

const char* ends_name(ModelEnds e) { return name_of(kEndsNames, e); }
ModelEnds parse_ends(const std::string& s) { return parse_enum(kEndsNames, s, "--ends"); }

void ModelOptions::validate(int F) const {
  if (d < 1 || d >= F)
    throw UsageError("--d must be in 1.." + std::to_string(F - 1) + " (got " + std::to_string(d) + ")");
  if (ends == ModelEnds::Splice && (splice_window < 1 || 4 * splice_window + 4 > F))
    throw UsageError("--splice-window must be in 1..(F-4)/4 (got " + std::to_string(splice_window) + ")");
}

RowMatrix direction_vectors(const RowMatrix& X, int d) {
  const Eigen::Index F = X.rows();
  RowMatrix V(F, X.cols());
  for (Eigen::Index t = 0; t < F; ++t) {
    const Eigen::Index last = ((t - 1) % F + F) % F, first = ((t - d - 1) % F + F) % F;
    Eigen::RowVectorXd v = (X.row(last) - X.row(first)) / static_cast<double>(d);
    const double n = v.norm();
    V.row(t) = n > 0 ? Eigen::RowVectorXd(v / n) : Eigen::RowVectorXd::Zero(X.cols());
  }
  return V;
}

namespace {

/// Re-interpolates the w frames on each side of the wrap (F-w..F-1, 0..w-1) with a natural
/// cubic spline (nodes/resample.hpp natural_spline) through the 2w frames outside that window on
/// each side, so the mean has no jump where the cycle's end meets its start.
RowMatrix splice_ends(const RowMatrix& M, int w) {
  const int F = static_cast<int>(M.rows());
  const auto at = [&](int t) { return ((t % F) + F) % F; };
  // Knots: frames F-3w..F-w-1 (as -3w..-w-1) and w..3w-1, on a continuous axis (a gap of 2w).
  std::vector<double> x, xs;
  RowMatrix Y(4 * w, M.cols());
  for (int t = -3 * w; t < 3 * w; ++t) {
    if (t >= -w && t < w) continue;
    Y.row(static_cast<Eigen::Index>(x.size())) = M.row(at(t));
    x.push_back(t);
  }
  for (int t = -w; t < w; ++t) xs.push_back(t);
  const RowMatrix S = natural_spline(x, Y, xs);
  RowMatrix out = M;
  for (int t = -w; t < w; ++t) out.row(at(t)) = S.row(t + w);
  return out;
}

}  // namespace

ActionModel learn_model(const Eigen::Ref<const RowMatrix>& synchronized, int F, int b, const ModelOptions& opt) {
  opt.validate(F);
  const Eigen::Index I = synchronized.rows();
  if (I < 1) throw DataError("cannot learn a model from an empty set of cycles");
  if (synchronized.cols() != static_cast<Eigen::Index>(F) * b)
    throw DataError("model: synchronised set has the wrong width");
  ActionModel m;
  m.F = F;
  m.b = b;
  m.d = opt.d;
  m.n_cycles = I;
  Eigen::RowVectorXd sum = Eigen::RowVectorXd::Zero(synchronized.cols());
  for (Eigen::Index i = 0; i < I; ++i) sum += synchronized.row(i);  // fixed order
  const Eigen::RowVectorXd mean = sum / static_cast<double>(I);
  Eigen::RowVectorXd var = Eigen::RowVectorXd::Zero(synchronized.cols());
  for (Eigen::Index i = 0; i < I; ++i) var += (synchronized.row(i) - mean).cwiseAbs2();
  var /= static_cast<double>(I);
  m.mean = Eigen::Map<const RowMatrix>(mean.data(), F, b);
  m.sigma = Eigen::Map<const RowMatrix>(var.data(), F, b).cwiseSqrt();
  if (opt.ends == ModelEnds::Splice) m.mean = splice_ends(m.mean, opt.splice_window);
  m.direction = direction_vectors(m.mean, opt.d);
  return m;
}

double sigma_floor(const ActionModel& m) {
  const double s = m.sigma.size() ? m.sigma.mean() : 0.0;
  return s > 0 ? kSigmaFloorRel * s : std::numeric_limits<double>::min();
}

RowMatrix deviation_sigma(const ActionModel& m, const RowMatrix& X) {
  if (X.rows() != m.F || X.cols() != m.b) throw DataError("deviation: cycle shape does not match the model");
  const double floor = sigma_floor(m);
  return (X - m.mean).cwiseQuotient(m.sigma.cwiseMax(floor));
}

Eigen::VectorXd mahalanobis_per_step(const ActionModel& m, const RowMatrix& X) {
  return deviation_sigma(m, X).rowwise().norm();
}

double posture_distance(const ActionModel& m, const Eigen::Ref<const Eigen::RowVectorXd>& y, int* phase) {
  if (y.size() != m.b) throw DataError("posture has the wrong number of dimensions for the model");
  const double floor = sigma_floor(m);
  double best = std::numeric_limits<double>::infinity();
  int arg = 0;
  for (int t = 0; t < m.F; ++t) {
    const double dist = (y - m.mean.row(t)).cwiseQuotient(m.sigma.row(t).cwiseMax(floor)).norm();
    if (dist < best) {
      best = dist;
      arg = t;
    }
  }
  if (phase) *phase = arg;
  return best;
}

}  // namespace gaitflow
