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
#include "pipelines/detail/identify_units.hpp"
#include "pipelines/identify_protocols.hpp"
#include "pipelines/producer.hpp"
#include "pipelines/stages.hpp"

namespace gaitflow {

const char* protocol_name(Protocol p) { return name_of(kProtocolNames, p); }
Protocol parse_protocol(const std::string& s) { return parse_enum(kProtocolNames, s, "--protocol"); }

const char* holdout_name(Holdout h) { return name_of(kHoldoutNames, h); }
Holdout parse_holdout(const std::string& s) { return parse_enum(kHoldoutNames, s, "--holdout"); }

const char* pca_scope_name(PcaScope p) { return name_of(kPcaScopeNames, p); }
PcaScope parse_pca_scope(const std::string& s) { return parse_enum(kPcaScopeNames, s, "--pca-scope"); }
const char* method_name(Method m) { return name_of(kMethodNames, m); }
Method parse_method(const std::string& s) { return parse_enum(kMethodNames, s, "--method"); }
const char* fusion_name(Fusion f) { return name_of(kFusionNames, f); }
Fusion parse_fusion(const std::string& s) { return parse_enum(kFusionNames, s, "--fusion"); }
const char* fusion_unit_name(FusionUnit u) { return name_of(kFusionUnitNames, u); }
FusionUnit parse_fusion_unit(const std::string& s) { return parse_enum(kFusionUnitNames, s, "--fusion-unit"); }

void IdentifyParams::validate(int F) const {
  if (!std::isfinite(alpha) || alpha < 0 || alpha > kMaxAlpha)
    throw UsageError("--alpha must be a finite number in 0..1e300 (got " + key_number(alpha) + ")");
  if (d < 1 || d >= F)
    throw UsageError("--d must be in 1.." + std::to_string(F - 1) + " (got " + std::to_string(d) + ")");
  if (protocol == Protocol::Subseq && repeats < 1) throw UsageError("--repeats must be >= 1");
  if (protocol == Protocol::KFold && folds < 2)
    throw UsageError("--folds must be >= 2 (got " + std::to_string(folds) + ")");
  if (method != Method::Mean && protocol != Protocol::FullCycle && protocol != Protocol::KFold)
    throw UsageError(std::string("--method ") + method_name(method) +
                     " names full cycles: use --protocol fullcycle or kfold (got " + protocol_name(protocol) + ")");
  if (fusion != Fusion::None && fusion_unit == FusionUnit::Cycle && protocol != Protocol::Subseq &&
      protocol != Protocol::SubseqAll)
    throw UsageError(std::string("--fusion-unit cycle fuses the windows of a test cycle: use --protocol subseq or "
                                 "subseq-all (got ") +
                     protocol_name(protocol) + ")");
  if (fusion != Fusion::None && fusion_unit == FusionUnit::Trial && !honest_holdout(holdout))
    throw UsageError(std::string("--fusion ") + fusion_name(fusion) +
                     " fuses the tests of a query trial, which needs a holdout that leaves the whole trial out: "
                     "under --holdout cycle the trial's other cycles are in the models; use --holdout trial, "
                     "speed or xformat (or fuse a cycle's windows: --fusion-unit cycle)");
}

std::string identify_key(const std::string& sync_key, const IdentifyParams& p, const ModelOptions& m) {
  char buf[256];
  std::snprintf(buf, sizeof buf, "%s_a%s_d%d_%s_%s", protocol_name(p.protocol), key_number(p.alpha).c_str(), p.d,
                covariance_name(p.covariance), pca_scope_name(p.pca_scope));
  std::string k = buf;
  if (p.protocol == Protocol::Subseq) k += "_R" + std::to_string(p.repeats) + "_s" + std::to_string(p.seed);
  if (p.protocol == Protocol::KFold) k += "_K" + std::to_string(p.folds) + "_s" + std::to_string(p.seed);
  if (p.holdout != Holdout::Cycle) k += std::string("_hold") + holdout_name(p.holdout);
  if (p.method != Method::Mean) k += std::string("_m") + method_name(p.method);
  if (p.fusion != Fusion::None)
    k += std::string("_f") + fusion_name(p.fusion) + (p.fusion_unit == FusionUnit::Cycle ? "cycle" : "");
  if (p.exclude != std::vector<int>{55}) {
    k += "_x";
    for (int s : p.exclude) k += std::to_string(s) + ".";
  }
  // The models' ends are an input of the result: part of the key when not the default.
  if (m.ends != ModelEnds::Periodic) {
    k += std::string("_") + ends_name(m.ends);
    if (m.ends == ModelEnds::Splice) k += std::to_string(m.splice_window);
  }
  return k + "__" + sync_key;
}

namespace {

void write_group(StoreWriter& w, const IdentifyResult& res, bool keep_tests) {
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
  if (p.method != Method::Mean) w.set_attr(g, "method", method_name(p.method));
  w.set_attr(g, "sync", res.sync_key);
  std::string ex;
  for (int s : p.exclude) ex += (ex.empty() ? "" : ",") + std::to_string(s);
  w.set_attr(g, "excluded_subjects", ex);
  w.set_attr(g, "seconds", res.seconds);
  w.write(g + "/subjects", res.subjects);
  w.write(g + "/confusion", res.confusion);
  w.write_scalar(g + "/accuracy", res.accuracy);
  w.write_scalar(g + "/mean_class_accuracy", res.mean_class_accuracy);
  // A result read back without its tests cannot write them again.
  const bool kept = keep_tests && res.tests_kept;
  w.set_attr(g, "tests_kept", static_cast<std::int64_t>(kept ? 1 : 0));
  w.set_attr(g, "n_tests", static_cast<std::int64_t>(res.test_count()));
  if (honest_holdout(p.holdout)) {
    w.write(g + "/not_testable", res.not_testable);
    w.write(g + "/not_testable_reason", res.not_testable_reason);
    w.set_attr(g, "test_cycles", res.test_cycles);
  }
  if (p.fusion != Fusion::None) {  // the fused decisions, one per query trial (repetition)
    w.set_attr(g, "fusion", fusion_name(p.fusion));
    w.set_attr(g, "fusion_unit", fusion_unit_name(p.fusion_unit));
    const TrialColumns t = trial_columns(res.trials);
    const std::vector<hsize_t> dims{static_cast<hsize_t>(res.trials.size()), static_cast<hsize_t>(res.subjects.size())};
    w.write(g + "/trial_id", t.id);
    w.write(g + "/trial_true", t.true_subject);
    w.write(g + "/trial_predicted", t.predicted);
    w.write(g + "/trial_repeat", t.repeat);
    w.write(g + "/trial_tests", t.tests);
    w.write(g + "/trial_scores", t.scores, dims);
    w.write(g + "/trial_votes", t.votes, dims);
    w.write(g + "/trial_confusion", res.trial_confusion);
    w.write_scalar(g + "/trial_accuracy", res.trial_accuracy);
    w.write_scalar(g + "/trial_mean_class_accuracy", res.trial_mean_class_accuracy);
  }
  if (!kept) return;
  const TestColumns c = test_columns(res.tests);
  w.write(g + "/true", c.true_subject);
  w.write(g + "/predicted", c.predicted);
  w.write(g + "/cycle", c.cycle);
  w.write(g + "/score", c.score);
  w.write(g + "/repeat", c.repeat);
  w.write(g + "/window", c.window);
  if (!c.scores.empty())
    w.write(g + "/scores", c.scores, {static_cast<hsize_t>(c.cycle.size()), static_cast<hsize_t>(res.subjects.size())});
}

}  // namespace

TrialColumns trial_columns(const std::vector<TrialOutcome>& trials) {
  TrialColumns c;
  for (const TrialOutcome& t : trials) {
    c.id.push_back(t.trial);
    c.true_subject.push_back(t.true_subject);
    c.predicted.push_back(t.predicted);
    c.repeat.push_back(t.repeat);
    c.tests.push_back(t.tests);
    c.scores.insert(c.scores.end(), t.scores.begin(), t.scores.end());
    c.votes.insert(c.votes.end(), t.votes.begin(), t.votes.end());
  }
  return c;
}

TestColumns test_columns(const std::vector<TestOutcome>& tests) {
  TestColumns c;
  for (const TestOutcome& t : tests) {
    c.true_subject.push_back(t.true_subject);
    c.predicted.push_back(t.predicted);
    c.cycle.push_back(t.cycle);
    c.repeat.push_back(t.repeat);
    c.window.push_back(t.window);
    c.score.push_back(t.score);
  }
  // Every subject's score per test: only when every test has one per subject (full cycles).
  bool all = !tests.empty();
  for (const TestOutcome& t : tests) all = all && !t.scores.empty() && t.scores.size() == tests.front().scores.size();
  if (all)
    for (const TestOutcome& t : tests) c.scores.insert(c.scores.end(), t.scores.begin(), t.scores.end());
  return c;
}

bool identify_tests_stored(const Store& st, const std::string& key) {
  const std::string g = "/identify/" + key;
  return !st.has_attr(g, "tests_kept") || st.read_attr_i64(g, "tests_kept") != 0;
}

IdentifyResult read_identify_result(const Store& st, const std::string& key) {
  const std::string g = "/identify/" + key;
  IdentifyResult r;
  r.key = key;
  IdentifyParams& p = r.params;
  p.protocol = parse_protocol(st.read_attr_string(g, "protocol"));
  p.alpha = st.read_attr_double(g, "alpha");
  p.d = static_cast<int>(st.read_attr_i64(g, "d"));
  p.repeats = static_cast<int>(st.read_attr_i64(g, "repeats"));
  if (st.has_attr(g, "folds")) p.folds = static_cast<int>(st.read_attr_i64(g, "folds"));
  p.seed = static_cast<std::uint64_t>(st.read_attr_i64(g, "seed"));
  p.covariance = parse_covariance(st.read_attr_string(g, "covariance"));
  p.pca_scope = parse_pca_scope(st.read_attr_string(g, "pca_scope"));
  p.holdout = parse_holdout(st.read_attr_string(g, "holdout"));
  if (st.has_attr(g, "method")) p.method = parse_method(st.read_attr_string(g, "method"));
  if (st.has_attr(g, "fusion")) p.fusion = parse_fusion(st.read_attr_string(g, "fusion"));
  if (st.has_attr(g, "fusion_unit")) p.fusion_unit = parse_fusion_unit(st.read_attr_string(g, "fusion_unit"));
  p.exclude.clear();
  const std::string ex = st.read_attr_string(g, "excluded_subjects");
  for (std::size_t pos = 0; pos < ex.size();) {
    const std::size_t comma = std::min(ex.find(',', pos), ex.size());
    p.exclude.push_back(std::stoi(ex.substr(pos, comma - pos)));
    pos = comma + 1;
  }
  r.sync = read_sync_params(st, g);
  r.sync.scope = SyncScope::Subject;
  r.sync_key = st.read_attr_string(g, "sync");
  r.seconds = st.has_attr(g, "seconds") ? st.read_attr_double(g, "seconds") : 0.0;
  r.subjects = st.read_i32(g + "/subjects").data;
  r.confusion = st.read_matrix(g + "/confusion");
  r.accuracy = st.read_scalar_double(g + "/accuracy");
  r.mean_class_accuracy = st.read_scalar_double(g + "/mean_class_accuracy");
  if (st.exists(g + "/not_testable")) {
    r.not_testable = st.read_i32(g + "/not_testable").data;
    r.not_testable_reason = st.read_strings(g + "/not_testable_reason");
  }
  if (st.has_attr(g, "test_cycles")) r.test_cycles = st.read_attr_string(g, "test_cycles");
  if (!identify_tests_stored(st, key)) {
    r.tests_kept = false;
    r.n_tests = st.read_attr_i64(g, "n_tests");
    if (r.n_tests < 0) throw StoreError(st.path() + ": " + g + ": attribute n_tests is negative (damaged store?)");
    return r;
  }
  const auto tr = st.read_i32(g + "/true").data, pr = st.read_i32(g + "/predicted").data;
  const auto rep = st.read_i32(g + "/repeat").data, win = st.read_i32(g + "/window").data;
  const auto cyc = st.read_i64(g + "/cycle").data;
  const auto sc = st.read_f64(g + "/score").data;
  if (pr.size() != tr.size() || rep.size() != tr.size() || win.size() != tr.size() || cyc.size() != tr.size() ||
      sc.size() != tr.size())
    throw StoreError(st.path() + ": the test datasets of " + g + " differ in length (damaged store?)");
  r.tests.resize(tr.size());
  for (std::size_t i = 0; i < tr.size(); ++i) r.tests[i] = TestOutcome{tr[i], pr[i], cyc[i], rep[i], win[i], sc[i], {}};
  if (st.exists(g + "/scores")) {  // every subject's score per test (full cycles; stores before issue 17 lack it)
    const RowMatrix m = st.read_matrix(g + "/scores");
    if (static_cast<std::size_t>(m.rows()) != tr.size() || static_cast<std::size_t>(m.cols()) != r.subjects.size())
      throw StoreError(st.path() + ": " + g + "/scores is not [tests, subjects] (damaged store?)");
    for (std::size_t i = 0; i < tr.size(); ++i)
      r.tests[i].scores.assign(m.row(static_cast<Eigen::Index>(i)).data(), m.row(static_cast<Eigen::Index>(i)).data() + m.cols());
  }
  if (p.fusion != Fusion::None) {
    const auto id = st.read_strings(g + "/trial_id");
    const auto ttr = st.read_i32(g + "/trial_true").data, tpr = st.read_i32(g + "/trial_predicted").data;
    const auto trep = st.read_i32(g + "/trial_repeat").data, tn = st.read_i32(g + "/trial_tests").data;
    const RowMatrix tsc = st.read_matrix(g + "/trial_scores");
    const auto tv = st.read_i32(g + "/trial_votes").data;
    const std::size_t T = id.size(), S = r.subjects.size();
    if (ttr.size() != T || tpr.size() != T || trep.size() != T || tn.size() != T ||
        static_cast<std::size_t>(tsc.rows()) != T || (T && static_cast<std::size_t>(tsc.cols()) != S) ||
        tv.size() != T * S)
      throw StoreError(st.path() + ": the trial datasets of " + g + " differ in shape (damaged store?)");
    r.trials.resize(T);
    for (std::size_t i = 0; i < T; ++i) {
      TrialOutcome& t = r.trials[i];
      t.trial = id[i];
      t.true_subject = ttr[i];
      t.predicted = tpr[i];
      t.repeat = trep[i];
      t.tests = tn[i];
      t.scores.assign(tsc.row(static_cast<Eigen::Index>(i)).data(), tsc.row(static_cast<Eigen::Index>(i)).data() + S);
      t.votes.assign(tv.begin() + static_cast<std::ptrdiff_t>(i * S), tv.begin() + static_cast<std::ptrdiff_t>((i + 1) * S));
    }
    r.trial_confusion = st.read_matrix(g + "/trial_confusion");
    r.trial_accuracy = st.read_scalar_double(g + "/trial_accuracy");
    r.trial_mean_class_accuracy = st.read_scalar_double(g + "/trial_mean_class_accuracy");
  }
  return r;
}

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
  plan.key = identify_key(plan.sync_key, opt.params, plan.model);
  plan.uses_syncs = opt.params.pca_scope == PcaScope::Global;
  if (plan.uses_syncs) {
    plan.model_key = model_key(plan.sync_key, plan.model);
    if (opt.params.covariance != Covariance::Pca) {
      SyncParams all = sp;
      all.scope = SyncScope::All;
      plan.action_sync_key = sync_key(all);
    }
  }
  if (honest_holdout(opt.params.holdout)) {
    plan_honest_protocol(in, opt, plan);
    return plan;
  }
  // Eligible: >= 2 cycles (the paper's holdout cycle), not excluded.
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
  plan.gallery = plan.eligible;
  return plan;
}

// --- the stages --------------------------------------------------------------------------------

std::size_t space_stage(Stages& st, const IdentifyPlan& plan) {
  const std::string key = "space:" + plan.sync_key + "|" + plan.action_sync_key;
  if (auto i = st.plan().find(key)) return *i;
  Stage s;
  s.family = "space";
  s.key = key;
  s.label = "space " + plan.sync_key + (plan.action_sync_key.empty() ? "" : " + action distances");
  s.inputs = {st.labels_stage(), st.sync(plan.sync), st.pca()};
  if (!plan.action_sync_key.empty()) {
    SyncParams all = plan.sync;
    all.scope = SyncScope::All;
    s.inputs.push_back(st.sync(all));
  }
  s.compute = [](const StageContext& c) {
    const auto& labels = c.input<CycleLabels>(0);
    const SyncResult* all = c.inputs.size() > 3 ? &c.input<SyncResult>(3) : nullptr;
    return make_stage_value(
        identify_detail::space_from_syncs(labels.subject.size(), c.input<SyncResult>(1), all, c.input<Pca>(2)));
  };
  s.cost = 1e-8 * static_cast<double>(st.labels().subject.size()) * plan.sync.F * plan.sync.b;
  return st.plan().add(std::move(s));
}

/// Estimated seconds of one thread's work for a protocol run (kernel calls x their timed cost).
std::function<double()> identify_cost_later(Stages& st, const IdentifyPlan& plan, const IdentifyParams& ip) {
  if (!st.estimating()) return [] { return 0.0; };
  std::map<int, double> n_of;  // cycles per subject
  for (int s : st.labels().subject) n_of[s] += 1;
  const double N = static_cast<double>(st.labels().subject.size());
  const SyncParams sp = plan.sync;
  double Nel = 0, sq = 0;  // eligible cycles; sum of n (n - 1) over the eligible subjects
  for (int s : plan.eligible) {
    Nel += n_of[s];
    sq += n_of[s] * (n_of[s] - 1);
  }
  const double S = static_cast<double>(plan.eligible.size());
  return [kernels = st.kernel_cost_later(sp), sp, ip, N, Nel, sq, S] {
    const KernelCost k = kernels();
    const double F = sp.F, cells = F * (2.0 * sp.D + 1) * sp.b;
    const double dist = k.dist * cells, path = k.path * cells;
    // A window scoring: the distances' two products; at alpha != 0 also the cosines' product
    // (about half of that) and the direction term's log for the few cells that can still win.
    // The window sums and decisions around the products take about as long again: x2, measured
    // on the paper set (2026-12-25: the 480-point subseq grid of docs/performance.md used 27.6
    // CPU-s where the products alone gave 16 s, a 12-point grid 1.5 for 0.9).
    const double window = 2.0 * F * F * k.window * (ip.alpha != 0 ? 1.5 : 1.0);
    const bool action = ip.covariance != Covariance::Pca;
    const double relearn_action = action ? (N - 1) * path : 0;  // per unit
    double units = 0, cost = 0;
    switch (ip.protocol) {
      case Protocol::FullCycle:
        units = Nel;
        cost = Nel * S * path + sq * path;
        break;
      case Protocol::KFold:
        units = std::min(static_cast<double>(ip.folds), Nel);
        cost = Nel * S * path + units * std::min(Nel, (Nel / units) * (Nel / std::max(S, 1.0))) * path;
        break;
      case Protocol::Subseq:
        units = ip.repeats;
        cost = units * (S * S * window + Nel * path);
        break;
      case Protocol::SubseqAll:
        units = Nel;
        cost = Nel * S * window + sq * path;
        break;
    }
    cost += units * relearn_action;
    if (ip.pca_scope == PcaScope::Fold)  // each unit: its own distances and full models
      cost += units * (sq * dist + Nel * path + (action ? N * (N - 1) * dist + N * path : 0));
    return cost;
  };
}

double identify_cost(Stages& st, const IdentifyPlan& plan, const IdentifyParams& ip) {
  return identify_cost_later(st, plan, ip)();
}

std::size_t identify_stage(Stages& st, const IdentifyPlan& plan, const IdentifyOptions& opt, bool write, bool naive) {
  const std::string key = "identify:" + plan.key + (naive ? "#naive" : "") + (write ? "" : "#unwritten");
  if (auto i = st.plan().find(key)) return *i;
  Stage s = keyed_stage("identify", plan.key, "/identify/" + plan.key);
  s.key = key;
  const bool global = plan.uses_syncs;
  if (global) s.inputs = {st.labels_stage(), space_stage(st, plan), st.models(plan.sync, plan.model)};
  else s.inputs = {st.labels_stage(), st.training()};
  if (global && plan.xformat) s.inputs.push_back(st.pca());  // projects the second-format test cycles
  const std::string gkey = plan.key;
  // A consumer that keeps the per-test arrays does not reuse a group stored without them.
  const bool keep = opt.keep_tests;
  s.stored = [gkey, keep](const Store& store) {
    return store.exists("/identify/" + gkey + "/accuracy") && (!keep || identify_tests_stored(store, gkey));
  };
  s.load = [gkey](const Store& store) { return make_stage_value(read_identify_result(store, gkey)); };
  auto shared_plan = std::make_shared<const IdentifyPlan>(plan);
  IdentifyOptions o = opt;
  s.compute = [shared_plan, o, global, naive](const StageContext& c) {
    IdentifyInputs in;
    const auto& labels = c.input<CycleLabels>(0);
    in.subject = labels.subject;
    in.trial = labels.trial;
    if (global) {
      in.space = std::shared_ptr<const identify_detail::Space>(c.inputs[1], &c.input<identify_detail::Space>(1));
      if (!naive)
        in.models =
            std::shared_ptr<const std::map<std::string, ActionModel>>(c.inputs[2], &c.input<SubjectModels>(2).models);
      if (c.inputs.size() > 3) in.pca = std::shared_ptr<const Pca>(c.inputs[3], &c.input<Pca>(3));
    } else {
      in.training = std::shared_ptr<const TrainingSet>(c.inputs[1], &c.input<TrainingSet>(1));
    }
    IdentifyOptions run = o;
    run.threads = c.threads;
    return make_stage_value(compute_identify_units(in, *shared_plan, run, c.cancel, naive, c.progress));
  };
  if (write)
    s.write = [keep](StoreWriter& w, const StageValue& v) { write_group(w, value_as<IdentifyResult>(v), keep); };
  if (st.deferring()) s.deferred_cost = identify_cost_later(st, plan, opt.params);
  else s.cost = identify_cost(st, plan, opt.params);
  s.progress_total = 1;  // set to the units when the run starts
  s.progress_name = std::string("identify ") + protocol_name(opt.params.protocol);
  s.progress_unit = "units";
  return st.plan().add(std::move(s));
}

void write_identify_group(StoreWriter& w, const IdentifyResult& r, bool keep_tests) {
  write_group(w, r, keep_tests);
}

IdentifyJob plan_identify_job(const IdentifyOptions& opt, bool write, bool naive, bool estimate) {
  IdentifyJob job;
  job.plan = std::make_unique<StagePlan>();
  const Store in = Store::open_read(opt.store);
  job.identify = plan_identify(in, opt);
  Stages st(*job.plan, in, estimate);
  job.target = identify_stage(st, job.identify, opt, write, naive);
  job.plan->target(job.target, true);  // identify recomputes its result (reusing its inputs)
  job.plan->resolve(in);
  return job;
}

namespace {

IdentifyResult identify_impl(const IdentifyOptions& opt, bool write, bool naive) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  const auto t0 = std::chrono::steady_clock::now();
  const IdentifyJob job = plan_identify_job(opt, write, naive);
  const auto runner = run_and_commit(*job.plan, opt.store, opt.threads, opt.hooks);
  const StageRunner& run = *runner;
  IdentifyResult r = run.get<IdentifyResult>(job.target);
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

}  // namespace

IdentifyResult run_identify(const IdentifyOptions& opt, bool write) { return identify_impl(opt, write, false); }

IdentifyResult run_identify_naive(const IdentifyOptions& opt) { return identify_impl(opt, false, true); }

}  // namespace gaitflow
