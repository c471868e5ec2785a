// The identify stages of grid points that differ only in d, alpha and covariance
// (pipelines/identify.hpp, identify_shared_stages()): one in-memory stage runs the protocol's
// units once, each test's posture distances formed once per model and covariance and its windows
// scored for every (d, alpha) from them (score_windows_variants()), or (full cycles, per d) each
// test warped onto each model once and scored for every (alpha, covariance)
// (score_full_cycle_variants()), and each point's own identify stage takes its result from it. A
// subsequence sweep over alpha = 0, 1 and d = 5, 10, 20 draws the units, relearns the left-out
// models and forms the distances once instead of six times (issue 20); every result is bitwise
// that of the point's own run (tests/test_scoring.cpp, tests/test_sweep.cpp).
#include <algorithm>
#include <cstring>
#include <map>
#include <stdexcept>

#include "engine/config.hpp"
#include "engine/store.hpp"
#include "pipelines/detail/identify_units.hpp"
#include "pipelines/identify.hpp"
#include "pipelines/stages.hpp"

namespace gaitflow {

bool identify_runs_shareable(const IdentifyParams& params) { return runs_shareable(params); }

bool identify_plans_shareable(const IdentifyPlan& a, const IdentifyPlan& b) {
  return a.uses_syncs && b.uses_syncs && !a.xformat && !b.xformat && a.sync_key == b.sync_key &&
         a.action_sync_key == b.action_sync_key && a.model.ends == b.model.ends &&
         a.model.splice_window == b.model.splice_window && a.eligible == b.eligible && a.gallery == b.gallery &&
         a.not_testable == b.not_testable && a.test_trials == b.test_trials;
}

namespace {

/// Whether two sets of full models have bitwise the same means and sigmas (all the subsequence
/// scoring reads of them); models learnt for different d do (learn_model()), so this only guards.
bool same_means(const std::map<std::string, ActionModel>& a, const std::map<std::string, ActionModel>& b) {
  if (a.size() != b.size()) return false;
  for (const auto& [name, m] : a) {
    const auto it = b.find(name);
    if (it == b.end()) return false;
    const ActionModel& n = it->second;
    const auto bits = [](const RowMatrix& x, const RowMatrix& y) {
      return x.rows() == y.rows() && x.cols() == y.cols() &&
             std::equal(x.data(), x.data() + x.size(), y.data(),
                        [](double p, double q) { return std::memcmp(&p, &q, sizeof p) == 0; });
    };
    if (m.n_cycles != n.n_cycles || !bits(m.mean, n.mean) || !bits(m.sigma, n.sigma)) return false;
  }
  return true;
}

}  // namespace

std::vector<std::size_t> identify_shared_stages(Stages& st, const std::vector<IdentifyPlan>& plans,
                                                const std::vector<IdentifyOptions>& opts) {
  if (plans.empty() || plans.size() != opts.size()) throw std::logic_error("identify_shared_stages: plans and options");
  if (plans.size() == 1) return {identify_stage(st, plans.front(), opts.front())};
  for (std::size_t k = 0; k < plans.size(); ++k)
    if (!runs_shareable(opts[k].params) || !identify_plans_shareable(plans.front(), plans[k]))
      throw std::logic_error("identify_shared_stages: these points do not share a run");
  const IdentifyPlan& p0 = plans.front();
  // The shared run: in memory only, computed when a point of it is. Its inputs: the labels, the
  // space, and the full models of each distinct d (in first-appearance order).
  Stage g;
  g.family = "identify_shared";
  g.key = "identify_shared:";
  const bool covs = std::any_of(opts.begin(), opts.end(),
                                [&](const IdentifyOptions& o) { return o.params.covariance != opts[0].params.covariance; });
  g.label = "identify " + std::to_string(plans.size()) + " " + protocol_name(opts[0].params.protocol) + " points of " +
            p0.sync_key + (covs ? " (d, alpha, covariance:" : " (d, alpha:");
  g.inputs = {st.labels_stage(), space_stage(st, p0)};
  std::vector<int> ds;
  std::vector<std::size_t> model_input(plans.size());  // point -> its models' input
  for (std::size_t k = 0; k < plans.size(); ++k) {
    g.key += (k ? "," : "") + plans[k].key;
    g.label += " " + std::to_string(opts[k].params.d) + "," + key_number(opts[k].params.alpha) +
               (covs ? std::string(",") + covariance_name(opts[k].params.covariance) : std::string());
    const auto it = std::find(ds.begin(), ds.end(), opts[k].params.d);
    if (it == ds.end()) {
      ds.push_back(opts[k].params.d);
      g.inputs.push_back(st.models(plans[k].sync, plans[k].model));
    }
    model_input[k] = 2 + static_cast<std::size_t>(std::find(ds.begin(), ds.end(), opts[k].params.d) - ds.begin());
  }
  g.label += ")";
  auto shared = std::make_shared<const std::vector<IdentifyPlan>>(plans);
  std::vector<IdentifyParams> params;
  for (const auto& o : opts) params.push_back(o.params);
  IdentifyOptions o0 = opts.front();
  g.compute = [shared, params, model_input, o0](const StageContext& c) {
    IdentifyInputs in;
    const auto& labels = c.input<CycleLabels>(0);
    in.subject = labels.subject;
    in.trial = labels.trial;
    in.space = std::shared_ptr<const identify_detail::Space>(c.inputs[1], &c.input<identify_detail::Space>(1));
    auto models_of = [&](std::size_t input) {
      return std::shared_ptr<const std::map<std::string, ActionModel>>(c.inputs[input],
                                                                       &c.input<SubjectModels>(input).models);
    };
    IdentifyOptions run = o0;
    run.threads = c.threads;
    // One run on the first d's models when every d's means and sigmas are the same (always, by
    // learn_model()) and the scoring reads nothing else of them (subsequences); else one run per
    // d on its own models.
    bool one = runs_share_models_over_d(o0.params);
    for (std::size_t i = 3; i < c.inputs.size(); ++i)
      one = one && same_means(c.input<SubjectModels>(2).models, c.input<SubjectModels>(i).models);
    std::vector<IdentifyResult> out(shared->size());
    for (std::size_t input = 2; input < c.inputs.size(); ++input) {
      std::vector<const IdentifyPlan*> ps;
      std::vector<IdentifyParams> pp;
      std::vector<std::size_t> which;
      for (std::size_t k = 0; k < shared->size(); ++k)
        if (one || model_input[k] == input) {
          ps.push_back(&(*shared)[k]);
          pp.push_back(params[k]);
          which.push_back(k);
        }
      in.models = models_of(input);
      std::vector<IdentifyResult> got = compute_identify_units_shared(in, ps, pp, run, c.cancel, c.progress);
      for (std::size_t j = 0; j < which.size(); ++j) out[which[j]] = std::move(got[j]);
      if (one) break;
    }
    return make_stage_value(std::move(out));
  };
  // The estimate: the dearest point for the distances and models, plus a fifth of each other
  // point's cost for its window sums and decisions.
  std::vector<std::function<double()>> costs;
  for (std::size_t k = 0; k < plans.size(); ++k) costs.push_back(identify_cost_later(st, plans[k], opts[k].params));
  const auto shared_cost = [costs] {
    double most = 0, sum = 0;
    for (const auto& cost : costs) {
      const double c = cost();
      most = std::max(most, c);
      sum += c;
    }
    return most + 0.2 * (sum - most);
  };
  if (st.deferring()) g.deferred_cost = shared_cost;
  else g.cost = shared_cost();
  g.progress_total = 1;  // set to the units when the run starts
  g.progress_name = std::string("identify ") + protocol_name(o0.params.protocol);
  g.progress_unit = "units";
  const std::size_t gi = st.plan().add(std::move(g));

  std::vector<std::size_t> out;
  for (std::size_t k = 0; k < plans.size(); ++k) {
    const std::string& key = plans[k].key;
    Stage s = keyed_stage("identify", key, "/identify/" + key);
    if (auto i = st.plan().find(s.key)) {  // planned already (by another consumer): that stage
      out.push_back(*i);
      continue;
    }
    s.inputs = {gi};
    const bool keep = opts[k].keep_tests;
    s.stored = [key, keep](const Store& store) {
      return store.exists("/identify/" + key + "/accuracy") && (!keep || identify_tests_stored(store, key));
    };
    s.load = [key](const Store& store) { return make_stage_value(read_identify_result(store, key)); };
    s.compute = [k](const StageContext& c) {
      const auto& all = c.input<std::vector<IdentifyResult>>(0);
      return StageValue(c.inputs[0], &all.at(k));  // shares the run's value, no copy
    };
    s.write = [keep](StoreWriter& w, const StageValue& v) { write_identify_group(w, value_as<IdentifyResult>(v), keep); };
    out.push_back(st.plan().add(std::move(s)));
  }
  return out;
}

}  // namespace gaitflow
