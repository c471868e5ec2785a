// gaitflow._core, store level: the commands (ingest, sync, train, identify, sweep, plan) through the
// same planners and run functions as the CLI (pipelines/*.hpp), run by run_interruptible (Ctrl-C
// and progress), and the readers of what they stored. Parameters arrive as a dict of the CLI's
// option names (b, mu, D, F, boundary, scope, precision, d, ends, ...); unknown names are refused.
#include <set>

#include "engine/config.hpp"
#include "engine/graph.hpp"
#include "engine/store.hpp"
#include "pipelines/identify.hpp"
#include "pipelines/ingest.hpp"
#include "pipelines/stages.hpp"
#include "pipelines/sweep.hpp"
#include "pipelines/sync.hpp"
#include "pipelines/train.hpp"
#include "python/bindings.hpp"

namespace gaitflow::python {

namespace {

/// The keyword parameters of one call; done() refuses any that no option used.
class Kw {
 public:
  Kw(const py::dict& d, std::string call) : d_(d), call_(std::move(call)) {}
  template <class T>
  void get(const char* name, T& out) {
    used_.insert(name);
    if (d_.contains(name) && !d_[name].is_none()) {
      try {
        out = d_[name].cast<T>();
      } catch (const py::cast_error&) {
        throw UsageError(call_ + ": " + name + "=" + py::str(d_[name]).cast<std::string>() + " has the wrong type");
      }
    }
  }
  template <class E, std::size_t N>
  void get_enum(const char* name, E& out, const EnumTable<E, N>& table) {
    std::string s;
    get(name, s);
    if (!s.empty()) out = parse_enum(table, s, name);
  }
  void done() const {
    for (const auto& item : d_) {
      const std::string k = py::str(item.first);
      if (!used_.count(k)) throw UsageError(call_ + ": unknown parameter '" + k + "'");
    }
  }

 private:
  py::dict d_;
  std::string call_;
  std::set<std::string> used_;
};

SyncParams sync_params(Kw& kw, SyncParams p = {}) {
  kw.get("b", p.b);
  kw.get("mu", p.mu);
  kw.get("D", p.D);
  kw.get("F", p.F);
  kw.get_enum("boundary", p.boundary, kBoundaryNames);
  kw.get_enum("scope", p.scope, kScopeNames);
  kw.get_enum("precision", p.precision, kPrecisionNames);
  return p;
}

ModelOptions model_options(Kw& kw) {
  ModelOptions m;
  kw.get("d", m.d);
  kw.get_enum("ends", m.ends, kEndsNames);
  kw.get("splice_window", m.splice_window);
  return m;
}

IdentifyParams identify_params(Kw& kw, int d) {
  IdentifyParams p;
  kw.get_enum("protocol", p.protocol, kProtocolNames);
  kw.get("alpha", p.alpha);
  p.d = d;  // as the CLI: --d is the direction window and the subsequence length
  kw.get("repeats", p.repeats);
  kw.get("folds", p.folds);
  kw.get("seed", p.seed);
  kw.get_enum("covariance", p.covariance, kCovarianceNames);
  kw.get_enum("pca_scope", p.pca_scope, kPcaScopeNames);
  kw.get_enum("holdout", p.holdout, kHoldoutNames);
  kw.get_enum("method", p.method, kMethodNames);
  kw.get_enum("fusion", p.fusion, kFusionNames);
  kw.get_enum("fusion_unit", p.fusion_unit, kFusionUnitNames);
  kw.get("exclude", p.exclude);
  kw.get("skip_ineligible", p.skip_ineligible);
  return p;
}

IdentifyOptions identify_options(const std::string& store, const py::dict& d, int threads) {
  Kw kw(d, "identify");
  IdentifyOptions o;
  o.store = store;
  SyncParams base;
  base.scope = SyncScope::Subject;
  o.sync = sync_params(kw, base);
  if (o.sync.scope != SyncScope::Subject) throw UsageError("identify uses per-subject models: scope must be subject");
  o.model = model_options(kw);
  o.params = identify_params(kw, o.model.d);
  kw.get("keep_tests", o.keep_tests);
  kw.done();
  check_threads(threads);
  o.threads = threads;
  return o;
}

SweepOptions sweep_options(const std::string& store, const std::string& grid, const py::dict& d, int threads) {
  Kw kw(d, "sweep");
  SweepOptions o;
  o.store = store;
  o.grid = parse_grid(grid);
  if (o.grid.axes.empty()) throw UsageError("grid is empty: name at least one parameter (e.g. grid='mu=0.05')");
  SyncParams base;
  base.scope = SyncScope::Subject;
  o.base_sync = sync_params(kw, base);
  o.model = model_options(kw);
  o.base = identify_params(kw, o.model.d);
  kw.get("yes", o.yes);
  kw.get("max_in_flight", o.max_in_flight);
  kw.get("commit_points", o.commit_points);
  kw.get("keep_tests", o.keep_tests);
  kw.get("keep_syncs", o.keep_syncs);
  kw.done();
  check_threads(threads);
  o.threads = threads;
  return o;
}

py::dict sync_dict(const SyncParams& p) {
  py::dict d;
  d["b"] = p.b;
  d["mu"] = p.mu;
  d["D"] = p.D;
  d["F"] = p.F;
  d["boundary"] = boundary_name(p.boundary);
  d["scope"] = scope_name(p.scope);
  d["precision"] = precision_name(p.precision);
  return d;
}

py::dict ingest(const std::string& store, const std::string& data, const std::string& trials, const std::string& format,
                const std::string& frame, int threads, bool force, const py::object& progress) {
  IngestOptions opt;
  opt.store = store;
  opt.frame = parse_enum(kPostureFrameNames, frame, "frame");
  check_threads(threads);
  opt.threads = threads;
  opt.force = force;
  const Format fmt = parse_enum(kFormatNames, format, "format");
  const IngestSummary s = run_interruptible(
      [&](const std::atomic<bool>& cancel, Watch& w) {
        opt.data_dir = resolve_data_dir(data);
        for (const auto& id : select_trials(trials, opt.data_dir)) opt.trials.push_back(locate_trial(id, opt.data_dir, fmt));
        opt.hooks = w.hooks(cancel);
        return run_ingest(opt);
      },
      progress);
  py::dict d;
  d["trials"] = s.trials;
  d["cycles"] = s.cycles;
  d["discarded"] = s.discarded;
  d["postures"] = s.postures;
  d["seconds"] = s.seconds;
  d["data_dir"] = opt.data_dir;
  return d;
}

py::dict sync(const std::string& store, const py::dict& params, int threads, bool force, const py::object& progress) {
  Kw kw(params, "sync");
  SyncOptions opt;
  opt.store = store;
  opt.params = sync_params(kw);
  kw.get_enum("median", opt.median.method, kMedianMethodNames);
  kw.get_enum("median_bound", opt.median.bound, kMedianBoundNames);
  kw.get("confidence", opt.median.confidence);
  kw.get("seed", opt.median.seed);
  kw.get_enum("distances", opt.distances, kDistancesNames);
  kw.get_enum("stream", opt.stream, kStreamNames);
  kw.done();
  check_threads(threads);
  opt.threads = threads;
  opt.force = force;
  const SyncSummary s = run_command(opt, [](const auto& o) { return run_sync(o); }, progress);
  py::dict d;
  d["key"] = s.key;
  d["reused"] = s.reused;
  d["F"] = s.F;
  d["explained"] = to_numpy(s.explained);
  d["median_method"] = s.median_method;
  d["pairs"] = s.pairs;
  d["seconds"] = s.seconds;
  return d;
}

py::dict read_sync(const std::string& store, const std::string& key) {
  const Store st = Store::open_read(store);
  if (!st.exists("/sync/" + key)) throw DataError(store + ": no /sync/" + key + " (run sync first)");
  const SyncResult r = read_sync_group(st, key);
  py::dict d;
  d["key"] = r.key;
  d["params"] = sync_dict(r.params);
  py::list sets;
  const auto F = static_cast<py::ssize_t>(r.params.F), b = static_cast<py::ssize_t>(r.params.b);
  for (const auto& [name, s] : r.sets) {
    const auto N = static_cast<py::ssize_t>(s.cycles.size());
    py::dict e;
    e["name"] = name;
    e["cycles"] = to_numpy(s.cycles);
    e["resampled"] = to_numpy(s.resampled, {N, F, b});
    e["distance"] = to_numpy(s.distance);
    e["median"] = s.median;
    e["disparity"] = to_numpy(s.disparity, {N, F});
    e["synchronized"] = to_numpy(s.synchronized, {N, F, b});
    sets.append(e);
  }
  d["sets"] = sets;
  return d;
}

py::dict read_cycles(const std::string& store) {
  const Store st = Store::open_read(store);
  const CycleLabels l = read_cycle_labels(st);
  py::dict d;
  d["subject"] = to_numpy(l.subject);
  d["trial"] = l.trial;
  d["start"] = to_numpy(l.start);
  d["stop"] = to_numpy(l.stop);
  if (st.exists("/cycles/discarded/trial")) {
    d["discarded_trial"] = st.read_strings("/cycles/discarded/trial");
    d["discarded_start"] = to_numpy(st.read_i64("/cycles/discarded/start").data);
    d["discarded_stop"] = to_numpy(st.read_i64("/cycles/discarded/stop").data);
    d["discarded_reason"] = st.read_strings("/cycles/discarded/reason");
  }
  return d;
}

py::dict train(const std::string& store, const py::dict& params, int threads, const py::object& progress) {
  Kw kw(params, "train");
  TrainOptions opt;
  opt.store = store;
  opt.sync = sync_params(kw);
  opt.model = model_options(kw);
  kw.done();
  check_threads(threads);
  opt.threads = threads;
  const TrainSummary s = run_command(opt, [](const auto& o) { return run_train(o); }, progress);
  py::dict d;
  d["sync_key"] = s.sync_key;
  d["model_key"] = s.model_key;
  d["sync_reused"] = s.sync_reused;
  d["model_reused"] = s.model_reused;
  d["seconds"] = s.seconds;
  const Store st = Store::open_read(store);
  py::dict models;
  for (const auto& [name, m] : read_models(st, s.model_key)) {
    py::dict e;
    e["mean"] = to_numpy(m.mean);
    e["sigma"] = to_numpy(m.sigma);
    e["direction"] = to_numpy(m.direction);
    e["n_cycles"] = m.n_cycles;
    e["cycles"] = to_numpy(st.read_i64("/models/" + s.model_key + "/" + name + "/cycles").data);
    models[py::str(name)] = e;
  }
  d["models"] = models;
  return d;
}

py::dict identify_dict(const IdentifyResult& r) {
  py::dict d;
  d["key"] = r.key;
  d["sync_key"] = r.sync_key;
  d["subjects"] = r.subjects;
  d["confusion"] = to_numpy(r.confusion);
  d["accuracy"] = r.accuracy;
  d["mean_class_accuracy"] = r.mean_class_accuracy;
  d["seconds"] = r.seconds;
  d["sync"] = sync_dict(r.sync);
  const TestColumns c = test_columns(r.tests);
  d["true"] = to_numpy(c.true_subject);
  d["predicted"] = to_numpy(c.predicted);
  d["cycle"] = to_numpy(c.cycle);
  d["repeat"] = to_numpy(c.repeat);
  d["window"] = to_numpy(c.window);
  d["score"] = to_numpy(c.score);
  if (!c.scores.empty()) {  // [tests, subjects]: every subject's score per full-cycle test
    const RowMatrix m = Eigen::Map<const RowMatrix>(c.scores.data(), static_cast<Eigen::Index>(c.cycle.size()),
                                                    static_cast<Eigen::Index>(r.subjects.size()));
    d["scores"] = to_numpy(m);
  }
  d["tests_kept"] = r.tests_kept;  // false: stored without its per-test arrays (the arrays above are empty)
  d["n_tests"] = static_cast<std::int64_t>(r.test_count());
  d["test_cycles"] = r.test_cycles;  // "/xformat": the cycle rows point into /xformat, not /cycles
  d["not_testable"] = r.not_testable;
  d["not_testable_reason"] = r.not_testable_reason;
  if (r.params.fusion != Fusion::None) {  // the fused decisions (one per query trial, or per cycle)
    const TrialColumns t = trial_columns(r.trials);
    d["trial_id"] = t.id;
    d["trial_true"] = to_numpy(t.true_subject);
    d["trial_predicted"] = to_numpy(t.predicted);
    d["trial_repeat"] = to_numpy(t.repeat);
    d["trial_tests"] = to_numpy(t.tests);
    d["trial_accuracy"] = r.trial_accuracy;
    d["trial_mean_class_accuracy"] = r.trial_mean_class_accuracy;
  }
  py::dict p;
  p["protocol"] = protocol_name(r.params.protocol);
  p["alpha"] = r.params.alpha;
  p["d"] = r.params.d;
  p["repeats"] = r.params.repeats;
  p["folds"] = r.params.folds;
  p["seed"] = r.params.seed;
  p["covariance"] = name_of(kCovarianceNames, r.params.covariance);
  p["pca_scope"] = pca_scope_name(r.params.pca_scope);
  p["holdout"] = holdout_name(r.params.holdout);
  p["method"] = method_name(r.params.method);
  p["fusion"] = fusion_name(r.params.fusion);
  p["fusion_unit"] = fusion_unit_name(r.params.fusion_unit);
  p["exclude"] = r.params.exclude;
  d["params"] = p;
  return d;
}

py::dict identify(const std::string& store, const py::dict& params, int threads, const py::object& progress) {
  IdentifyOptions opt = identify_options(store, params, threads);
  const IdentifyResult r = run_command(opt, [](const auto& o) { return run_identify(o); }, progress);
  return identify_dict(r);
}

py::dict read_identify(const std::string& store, const std::string& key) {
  const Store st = Store::open_read(store);
  if (!st.exists("/identify/" + key)) throw DataError(store + ": no /identify/" + key);
  return identify_dict(read_identify_result(st, key));
}

py::dict sweep(const std::string& store, const std::string& grid, const py::dict& params, int threads,
               const py::object& progress) {
  SweepOptions opt = sweep_options(store, grid, params, threads);
  const SweepSummary s = run_interruptible(
      [&](const std::atomic<bool>& cancel, Watch& w) {
        (void)remove_stale_store_temp_files(opt.store);  // as the CLI: left by a killed process
        opt.cancel = &cancel;
        w.set_counter("sweep points", opt.grid.points(), "points");
        opt.progress = [&w](const SweepProgress& e) { w.set_done(e.done); };
        SweepSummary sum = run_sweep(opt);
        if (sum.interrupted) throw Interrupted();  // the finished stages are committed, as the CLI's
        return sum;
      },
      progress);
  py::dict d;
  d["key"] = s.key;
  d["seconds"] = s.seconds;
  py::list rows;
  for (const SweepRow& r : s.rows) {
    py::dict e = sync_dict(r.point.sync);
    e.attr("pop")("scope");
    e.attr("pop")("precision");
    e["alpha"] = r.point.params.alpha;
    e["d"] = r.point.params.d;
    e["covariance"] = name_of(kCovarianceNames, r.point.params.covariance);
    e["pca_scope"] = pca_scope_name(r.point.params.pca_scope);
    e["holdout"] = holdout_name(r.point.params.holdout);
    e["accuracy"] = r.accuracy;
    e["mean_class_accuracy"] = r.mean_class_accuracy;
    e["tests"] = r.tests;
    e["seconds"] = r.seconds;
    e["computed"] = r.computed;
    e["name"] = describe_point(r.point);
    e["identify_key"] = r.identify_key;
    rows.append(e);
  }
  d["rows"] = rows;
  return d;
}

std::string plan(const std::string& command, const std::string& store, const py::dict& params, int threads, bool dot) {
  const std::string title = "gaitflow " + command;
  auto show = [&](const StagePlan& p) { return dot ? p.dot(title) : title + "\n" + p.text(); };
  check_threads(threads);
  if (command == "sync") {
    Kw kw(params, "plan sync");
    SyncOptions opt;
    opt.store = store;
    opt.params = sync_params(kw);
    bool force = false;
    kw.get("force", force);
    opt.force = force;
    kw.done();
    opt.threads = threads;
    return show(*plan_sync(opt, true).plan);
  }
  if (command == "train") {
    Kw kw(params, "plan train");
    TrainOptions opt;
    opt.store = store;
    opt.sync = sync_params(kw);
    opt.model = model_options(kw);
    kw.done();
    opt.threads = threads;
    return show(*plan_train(opt, true).plan);
  }
  if (command == "identify")
    return show(*plan_identify_job(identify_options(store, params, threads), true, false, true).plan);
  if (command == "sweep") {
    py::dict p = params.attr("copy")();
    if (!p.contains("grid")) throw UsageError("plan sweep: give grid=");
    const std::string grid = p["grid"].cast<std::string>();
    p.attr("pop")("grid");
    return sweep_plan(sweep_options(store, grid, p, threads), dot);
  }
  throw UsageError("plan: unknown command '" + command + "' (sync | train | identify | sweep)");
}

/// An attribute's value whatever its type (text, integer or float).
py::object attr_value(const Store& st, const std::string& obj, const std::string& name) {
  try {
    return py::str(st.read_attr_string(obj, name));
  } catch (const StoreError&) {
  }
  try {
    return py::int_(st.read_attr_i64(obj, name));
  } catch (const StoreError&) {
  }
  return py::float_(st.read_attr_double(obj, name));
}

py::list results(const std::string& store) {
  const Store st = Store::open_read(store);
  py::list out;
  for (const char* coll : {"sync", "models", "identify", "analysis", "sweeps", "openset"}) {
    const std::string c = std::string("/") + coll;
    if (!st.is_group(c)) continue;
    for (const std::string& k : st.list(c)) {
      const std::string g = c + "/" + k;
      py::dict e;
      e["kind"] = coll;
      e["key"] = k;
      e["path"] = g;
      e["stale"] = st.stale_reason(g);
      py::dict attrs;
      for (const std::string& a : st.list_attrs(g)) attrs[py::str(a)] = attr_value(st, g, a);
      for (const char* ds : {"accuracy", "mean_class_accuracy"})
        if (st.is_dataset(g + "/" + ds) && st.shape(g + "/" + ds).empty())
          attrs[ds] = st.read_scalar_double(g + "/" + ds);
      e["attrs"] = attrs;
      out.append(e);
    }
  }
  return out;
}

py::object read_dataset(const std::string& store, const std::string& path) {
  const Store st = Store::open_read(store);
  if (!st.is_dataset(path)) throw DataError(store + ": no dataset " + path);
  std::vector<py::ssize_t> shape;
  for (hsize_t s : st.shape(path)) shape.push_back(static_cast<py::ssize_t>(s));
  try {
    return to_numpy(st.read_f64(path).data, shape);
  } catch (const StoreError&) {
  }
  try {
    return to_numpy(st.read_i64(path).data, shape);
  } catch (const StoreError&) {
  }
  return py::cast(st.read_strings(path));
}

}  // namespace

void add_store_functions(py::module_& m) {
  m.def("ingest", &ingest, py::arg("store"), py::arg("data"), py::arg("trials"), py::arg("format"), py::arg("frame"),
        py::arg("threads"), py::arg("force"), py::arg("progress"));
  m.def("sync", &sync, py::arg("store"), py::arg("params"), py::arg("threads"), py::arg("force"), py::arg("progress"));
  m.def("read_sync", &read_sync, py::arg("store"), py::arg("key"));
  m.def("read_cycles", &read_cycles, py::arg("store"));
  m.def("train", &train, py::arg("store"), py::arg("params"), py::arg("threads"), py::arg("progress"));
  m.def("identify", &identify, py::arg("store"), py::arg("params"), py::arg("threads"), py::arg("progress"));
  m.def("read_identify", &read_identify, py::arg("store"), py::arg("key"));
  m.def("sweep", &sweep, py::arg("store"), py::arg("grid"), py::arg("params"), py::arg("threads"), py::arg("progress"));
  m.def("plan", &plan, py::arg("command"), py::arg("store"), py::arg("params"), py::arg("threads"), py::arg("dot"));
  m.def("results", &results, py::arg("store"));
  m.def("read", &read_dataset, py::arg("store"), py::arg("path"));
}

}  // namespace gaitflow::python
