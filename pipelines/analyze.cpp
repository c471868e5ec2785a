#include "pipelines/analyze.hpp"

#include <cmath>
#include <regex>

#include <Eigen/Geometry>

#include "engine/errors.hpp"
#include "engine/store.hpp"
#include "engine/config.hpp"
#include "nodes/body_model.hpp"
#include "nodes/dsi.hpp"
#include "nodes/postures.hpp"
#include "nodes/resample.hpp"
#include "pipelines/producer.hpp"

namespace gaitflow {

std::vector<std::string> parse_cycle_list(const std::string& s) {
  static const std::regex re("^[0-9]{2,3}_[0-9]{2,3}:[0-9]+$");
  std::vector<std::string> out = split(s);
  for (const auto& item : out)
    if (!std::regex_match(item, re)) throw UsageError("--cycles: '" + item + "' is not SS_TT:k");
  if (out.size() < 1) throw UsageError("--cycles: need at least one cycle");
  return out;
}

namespace {

constexpr double kPi = 3.14159265358979323846;

/// Row of /cycles for "SS_TT:k".
std::int64_t find_cycle(const Store& s, const std::string& spec) {
  const std::string trial = spec.substr(0, spec.find(':'));
  const int k = std::stoi(spec.substr(spec.find(':') + 1));
  const auto trials = s.read_strings("/cycles/trial");
  int seen = 0;
  for (std::size_t i = 0; i < trials.size(); ++i)
    if (trials[i] == trial && seen++ == k) return static_cast<std::int64_t>(i);
  if (seen == 0) throw DataError("--cycles: trial " + trial + " has no kept cycles in " + s.path());
  throw DataError("--cycles: trial " + trial + " has " + std::to_string(seen) + " kept cycles, no cycle " +
                  std::to_string(k));
}

}  // namespace

AnalyzeSummary run_analyze(const AnalyzeOptions& opt) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  std::vector<int> limbs;
  for (const auto& l : opt.limbs) limbs.push_back(limb_index(l));
  if (limbs.empty()) throw UsageError("--limbs: need at least one limb");
  if (opt.cycles.empty()) throw UsageError("--cycles: need at least one cycle");

  TrainOptions to;
  to.store = opt.store;
  to.sync = opt.sync;
  to.sync.scope = SyncScope::All;
  to.model = opt.model;
  to.threads = opt.threads;
  {  // validate everything before any work
    const Store s = Store::open_read(opt.store);
    for (const auto& c : opt.cycles) (void)find_cycle(s, c);
  }
  const TrainSummary ts = run_train(to);

  const Store s = Store::open_read(opt.store);
  const ActionModel action = read_models(s, ts.model_key).at("all");
  const int F = action.F, b = action.b;
  const TrainingSet set = read_training_set(s);
  Pca pca;
  pca.mean = Eigen::Map<const Eigen::VectorXd>(s.read_f64("/pca/mean").data.data(), kPostureDim);
  pca.components = s.read_matrix("/pca/components");
  const auto starts = s.read_i64("/cycles/start").data, stops = s.read_i64("/cycles/stop").data;
  const auto trials = s.read_strings("/cycles/trial");
  const std::string sg = "/sync/" + ts.sync_key;
  const DsiParams dsi{static_cast<int>(s.read_attr_i64(sg, "D")), s.read_attr_double(sg, "mu"),
                      parse_boundary(s.read_attr_string(sg, "boundary"))};

  const std::size_t P = opt.cycles.size(), L = limbs.size();
  std::vector<std::int64_t> rows;
  std::vector<double> cosines(P * L * F * 3), deviation(P * F * b), dev_norm(P * F);
  std::vector<std::int32_t> disparity(P * F);
  AnalyzeSummary sum;
  sum.F = F;
  for (std::size_t i = 0; i < P; ++i) {
    const std::int64_t row = find_cycle(s, opt.cycles[i]);
    rows.push_back(row);
    // Synchronise the cycle onto the action's mean performance (the mean is the base, §6).
    const RowMatrix x = resample_cycle(pca.project(set.postures[row], b), F);
    std::vector<int> path;
    dsi_path(action.mean.data(), x.data(), F, b, dsi, path);
    RowMatrix xs(F, b);
    synchronize(x.data(), path, F, b, dsi.boundary, xs.data());
    const RowMatrix z = deviation_sigma(action, xs);
    double mean_norm = 0;
    for (int t = 0; t < F; ++t) {
      disparity[i * F + t] = path[t];
      dev_norm[i * F + t] = z.row(t).norm();
      mean_norm += z.row(t).norm() / std::sqrt(static_cast<double>(b)) / F;
      for (int k = 0; k < b; ++k) deviation[(i * F + t) * b + k] = z(t, k);
    }
    sum.mean_deviation_sigma.push_back(mean_norm);
    // World-frame direction cosines of the same frames, resampled and warped the same way.
    const std::string trial = trials[row];
    const auto j = s.read_f64("/trials/" + trial + "/joints");
    Joints joints;
    joints.xyz = Eigen::Map<const RowMatrix>(j.data.data(), static_cast<Eigen::Index>(j.shape[0]), 3 * kJoints);
    const RowMatrix world = compute_postures(joints, static_cast<int>(starts[row]), static_cast<int>(stops[row]), world_frame());
    const RowMatrix wr = resample_cycle(world, F);
    RowMatrix ws(F, kPostureDim);
    synchronize(wr.data(), path, F, kPostureDim, dsi.boundary, ws.data());
    for (std::size_t l = 0; l < L; ++l)
      for (int t = 0; t < F; ++t) {
        Eigen::Vector3d u = ws.row(t).segment<3>(3 * limbs[l]).transpose();
        u.normalize();  // splines do not keep unit length exactly
        for (int c = 0; c < 3; ++c) cosines[((i * L + l) * F + t) * 3 + c] = u[c];
      }
  }
  // Angles between corresponding limbs of each pair of performances, per phase.
  std::vector<std::int64_t> pairs;
  std::vector<double> angles;
  for (std::size_t a = 0; a < P; ++a)
    for (std::size_t c = a + 1; c < P; ++c) {
      pairs.push_back(static_cast<std::int64_t>(a));
      pairs.push_back(static_cast<std::int64_t>(c));
      for (std::size_t l = 0; l < L; ++l) {
        LimbDifference diff{opt.limbs[l], opt.cycles[a], opt.cycles[c], 0, 0, 0};
        for (int t = 0; t < F; ++t) {
          const Eigen::Map<const Eigen::Vector3d> u(&cosines[((a * L + l) * F + t) * 3]);
          const Eigen::Map<const Eigen::Vector3d> v(&cosines[((c * L + l) * F + t) * 3]);
          // atan2 keeps small angles accurate (acos of a dot product near 1 does not)
          const double deg = std::atan2(u.cross(v).norm(), u.dot(v)) * 180.0 / kPi;
          angles.push_back(deg);
          diff.mean_deg += deg / F;
          if (deg > diff.max_deg) {
            diff.max_deg = deg;
            diff.at_phase = t;
          }
        }
        sum.differences.push_back(diff);
      }
    }
  std::string key;
  for (const auto& c : opt.cycles) key += (key.empty() ? "" : "+") + c;
  std::replace(key.begin(), key.end(), ':', '.');
  key += "__" + ts.model_key;
  sum.key = key;
  const std::string g = "/analysis/" + key;
  std::string cyc_attr, limb_attr;
  for (const auto& c : opt.cycles) cyc_attr += (cyc_attr.empty() ? "" : ",") + c;
  for (const auto& l : opt.limbs) limb_attr += (limb_attr.empty() ? "" : ",") + l;

  StoreWriter w(opt.store, producer_string());
  if (w.exists(g)) w.remove(g);
  const auto hP = static_cast<hsize_t>(P), hL = static_cast<hsize_t>(L), hF = static_cast<hsize_t>(F);
  w.write(g + "/cycles", rows);
  w.write(g + "/cosines", cosines, {hP, hL, hF, 3});
  w.write(g + "/angles", angles, {static_cast<hsize_t>(pairs.size() / 2), hL, hF});
  w.write(g + "/pairs", pairs, {static_cast<hsize_t>(pairs.size() / 2), 2});
  w.write(g + "/deviation", deviation, {hP, hF, static_cast<hsize_t>(b)});
  w.write(g + "/deviation_norm", dev_norm, {hP, hF});
  w.write(g + "/disparity", disparity, {hP, hF});
  w.set_attr(g, "cycles_spec", cyc_attr);
  w.set_attr(g, "limbs", limb_attr);
  w.set_attr(g, "model", ts.model_key);
  w.set_attr(g, "sync", ts.sync_key);
  w.set_attr(g, "frame", "world");
  w.set_attr(g, "units", "cosines: direction cosines in CMU world axes (x, y up, z); angles: degrees; deviation: sigma units");
  w.commit();
  return sum;
}

}  // namespace gaitflow
