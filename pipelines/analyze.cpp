#include "pipelines/analyze.hpp"

#include <algorithm>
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
#include "pipelines/naming.hpp"
#include "pipelines/producer.hpp"
#include "pipelines/stages.hpp"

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
std::int64_t find_cycle(const CycleLabels& labels, const std::string& path, const std::string& spec) {
  const std::string trial = spec.substr(0, spec.find(':'));
  const int k = std::stoi(spec.substr(spec.find(':') + 1));
  int seen = 0;
  for (std::size_t i = 0; i < labels.trial.size(); ++i)
    if (labels.trial[i] == trial && seen++ == k) return static_cast<std::int64_t>(i);
  if (seen == 0) throw DataError("--cycles: trial " + trial + " has no kept cycles in " + path);
  throw DataError("--cycles: trial " + trial + " has " + std::to_string(seen) + " kept cycles, no cycle " +
                  std::to_string(k));
}

/// What the analyze stage computes: the summary and the arrays of /analysis/<key>.
struct AnalyzeResult {
  AnalyzeSummary sum;
  std::string model_key, sync_key, cycles_spec, limbs_spec;
  std::size_t P = 0, L = 0;
  int b = 0;
  std::vector<std::int64_t> rows, pairs;
  std::vector<double> cosines, angles, deviation, dev_norm;
  std::vector<std::int32_t> disparity;
};

AnalyzeResult analyze(const AnalyzeOptions& opt, const std::vector<int>& limbs, const std::vector<std::int64_t>& rows,
                      const CycleLabels& labels, const TrainingSet& set, const Pca& pca, const ActionModel& action,
                      const TrialJoints& joints, const DsiParams& dsi) {
  const int F = action.F, b = action.b;
  const std::size_t P = rows.size(), L = limbs.size();
  AnalyzeResult r;
  r.P = P;
  r.L = L;
  r.b = b;
  r.rows = rows;
  r.cosines.resize(P * L * F * 3);
  r.deviation.resize(P * F * b);
  r.dev_norm.resize(P * F);
  r.disparity.resize(P * F);
  AnalyzeSummary& sum = r.sum;
  sum.F = F;
  for (std::size_t i = 0; i < P; ++i) {
    const std::int64_t row = rows[i];
    // Synchronise the cycle onto the action's mean performance (the mean is the base, §6).
    const RowMatrix x = project_and_resample(pca, set.postures[static_cast<std::size_t>(row)], b, F);
    std::vector<int> path;
    dsi_path(action.mean.data(), x.data(), F, b, dsi, path);
    RowMatrix xs(F, b);
    synchronize(x.data(), path, F, b, dsi.boundary, xs.data());
    const RowMatrix z = deviation_sigma(action, xs);
    double mean_norm = 0;
    for (int t = 0; t < F; ++t) {
      r.disparity[i * F + t] = path[t];
      r.dev_norm[i * F + t] = z.row(t).norm();
      mean_norm += z.row(t).norm() / std::sqrt(static_cast<double>(b)) / F;
      for (int k = 0; k < b; ++k) r.deviation[(i * F + t) * b + k] = z(t, k);
    }
    sum.mean_deviation_sigma.push_back(mean_norm);
    sum.cycle_names.push_back(cycle_name(labels, row));
    // World-frame direction cosines of the same frames, resampled and warped the same way.
    const std::size_t c = static_cast<std::size_t>(row);
    const RowMatrix world = compute_postures(joints.at(labels.trial[c]), static_cast<int>(labels.start[c]),
                                             static_cast<int>(labels.stop[c]), world_frame());
    const RowMatrix wr = resample_cycle(world, F);
    RowMatrix ws(F, kPostureDim);
    synchronize(wr.data(), path, F, kPostureDim, dsi.boundary, ws.data());
    for (std::size_t l = 0; l < L; ++l)
      for (int t = 0; t < F; ++t) {
        Eigen::Vector3d u = ws.row(t).segment<3>(3 * limbs[l]).transpose();
        u.normalize();  // splines do not keep unit length exactly
        for (int k = 0; k < 3; ++k) r.cosines[((i * L + l) * F + t) * 3 + k] = u[k];
      }
  }
  // Angles between corresponding limbs of each pair of performances, per phase.
  for (std::size_t a = 0; a < P; ++a)
    for (std::size_t c = a + 1; c < P; ++c) {
      r.pairs.push_back(static_cast<std::int64_t>(a));
      r.pairs.push_back(static_cast<std::int64_t>(c));
      for (std::size_t l = 0; l < L; ++l) {
        LimbDifference diff{opt.limbs[l], opt.cycles[a], opt.cycles[c], 0, 0, 0};
        for (int t = 0; t < F; ++t) {
          const Eigen::Map<const Eigen::Vector3d> u(&r.cosines[((a * L + l) * F + t) * 3]);
          const Eigen::Map<const Eigen::Vector3d> v(&r.cosines[((c * L + l) * F + t) * 3]);
          // atan2 keeps small angles accurate (acos of a dot product near 1 does not)
          const double deg = std::atan2(u.cross(v).norm(), u.dot(v)) * 180.0 / kPi;
          r.angles.push_back(deg);
          diff.mean_deg += deg / F;
          if (deg > diff.max_deg) {
            diff.max_deg = deg;
            diff.at_phase = t;
          }
        }
        sum.differences.push_back(diff);
      }
    }
  return r;
}

void write_analysis(StoreWriter& w, const AnalyzeResult& r) {
  const std::string g = "/analysis/" + r.sum.key;
  if (w.exists(g)) w.remove(g);
  const auto hP = static_cast<hsize_t>(r.P), hL = static_cast<hsize_t>(r.L), hF = static_cast<hsize_t>(r.sum.F);
  w.write(g + "/cycles", r.rows);
  w.write(g + "/cosines", r.cosines, {hP, hL, hF, 3});
  w.write(g + "/angles", r.angles, {static_cast<hsize_t>(r.pairs.size() / 2), hL, hF});
  w.write(g + "/pairs", r.pairs, {static_cast<hsize_t>(r.pairs.size() / 2), 2});
  w.write(g + "/deviation", r.deviation, {hP, hF, static_cast<hsize_t>(r.b)});
  w.write(g + "/deviation_norm", r.dev_norm, {hP, hF});
  w.write(g + "/disparity", r.disparity, {hP, hF});
  w.set_attr(g, "cycles_spec", r.cycles_spec);
  w.set_attr(g, "limbs", r.limbs_spec);
  w.set_attr(g, "model", r.model_key);
  w.set_attr(g, "sync", r.sync_key);
  w.set_attr(g, "frame", "world");
  w.set_attr(g, "units",
             "cosines: direction cosines in CMU world axes (x, y up, z); angles: degrees; deviation: sigma units");
}

}  // namespace

std::size_t analyze_stage(Stages& st, const AnalyzeOptions& opt, const std::string& store_path) {
  std::vector<int> limbs;
  for (const auto& l : opt.limbs) limbs.push_back(limb_index(l));
  if (limbs.empty()) throw UsageError("--limbs: need at least one limb");
  if (opt.cycles.empty()) throw UsageError("--cycles: need at least one cycle");
  std::vector<std::int64_t> rows;
  std::vector<std::string> trials;
  for (const auto& c : opt.cycles) {
    rows.push_back(find_cycle(st.labels(), store_path, c));
    const std::string& t = st.labels().trial[static_cast<std::size_t>(rows.back())];
    if (std::find(trials.begin(), trials.end(), t) == trials.end()) trials.push_back(t);
  }
  SyncParams p = opt.sync;  // resolved by the caller, scope all
  const std::string skey = sync_key(p), mkey = model_key(skey, opt.model);
  std::string key;
  for (const auto& c : opt.cycles) key += (key.empty() ? "" : "+") + c;
  std::replace(key.begin(), key.end(), ':', '.');
  key += "__" + mkey;
  Stage s;
  s.family = "analyze";
  s.key = "analyze:" + key;
  s.label = "analyze " + key;
  s.store_path = "/analysis/" + key;
  s.inputs = {st.labels_stage(), st.training(), st.pca(), st.models(p, opt.model), st.joints(trials)};
  s.compute = [opt, limbs, rows, p, key, skey, mkey](const StageContext& c) {
    AnalyzeResult r = analyze(opt, limbs, rows, c.input<CycleLabels>(0), c.input<TrainingSet>(1), c.input<Pca>(2),
                              c.input<SubjectModels>(3).models.at("all"), c.input<TrialJoints>(4), p.dsi());
    r.sum.key = key;
    r.model_key = mkey;
    r.sync_key = skey;
    for (const auto& cy : opt.cycles) r.cycles_spec += (r.cycles_spec.empty() ? "" : ",") + cy;
    for (const auto& l : opt.limbs) r.limbs_spec += (r.limbs_spec.empty() ? "" : ",") + l;
    return make_stage_value(std::move(r));
  };
  s.write = [](StoreWriter& w, const StageValue& v) { write_analysis(w, value_as<AnalyzeResult>(v)); };
  s.cost = 1e-3 * static_cast<double>(rows.size());
  return st.plan().add(std::move(s));
}

const AnalyzeSummary& analyze_summary(const StageRunner& run, std::size_t stage) {
  return run.get<AnalyzeResult>(stage).sum;
}

AnalyzeJob plan_analyze(const AnalyzeOptions& opt, bool estimate) {
  AnalyzeJob job;
  job.plan = std::make_unique<StagePlan>();
  const Store in = Store::open_read(opt.store);
  AnalyzeOptions o = opt;
  o.sync.scope = SyncScope::All;
  o.sync = resolve_sync_params(in, o.sync, opt.threads);
  o.model.validate(o.sync.F);
  Stages st(*job.plan, in, estimate);
  job.target = analyze_stage(st, o, in.path());
  job.plan->target(job.target, true);  // cheap; recomputed so that its limbs are always the ones asked for
  job.plan->resolve(in);
  return job;
}

AnalyzeSummary run_analyze(const AnalyzeOptions& opt) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  const AnalyzeJob job = plan_analyze(opt);
  const auto runner = run_and_commit(*job.plan, opt.store, opt.threads);
  const StageRunner& run = *runner;
  return analyze_summary(run, job.target);
}

}  // namespace gaitflow
