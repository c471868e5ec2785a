#include "pipelines/stages.hpp"

#include <algorithm>
#include <chrono>
#include <ctime>
#include <limits>
#include <cstdio>
#include <iostream>
#include <numeric>
#include <random>

#include "engine/distributed.hpp"
#include "engine/errors.hpp"
#include "engine/graph.hpp"
#include "engine/memory.hpp"
#include "engine/progress.hpp"
#include "engine/store.hpp"
#include "nodes/dsi.hpp"
#include "nodes/similarity.hpp"
#include "pipelines/identify.hpp"
#include "pipelines/producer.hpp"
#include "pipelines/train.hpp"

namespace gaitflow {

CycleLabels read_cycle_labels(const Store& st) {
  if (!st.exists("/cycles/subject")) throw DataError(st.path() + ": no cycles (run `gaitflow ingest` first)");
  CycleLabels l;
  const auto s = st.read_i32("/cycles/subject").data;
  l.subject.assign(s.begin(), s.end());
  l.trial = st.read_strings("/cycles/trial");
  l.start = st.read_i64("/cycles/start").data;
  l.stop = st.read_i64("/cycles/stop").data;
  if (l.trial.size() != l.subject.size() || l.start.size() != l.subject.size() || l.stop.size() != l.subject.size())
    throw StoreError(st.path() + ": the datasets of /cycles differ in length (damaged store?)");
  return l;
}

bool pca_stored(const Store& st) {
  return st.exists("/pca/mean") && st.exists("/pca/components") && st.exists("/pca/eigenvalues") &&
         st.exists("/pca/explained_variance_ratio");
}

Pca read_pca(const Store& st) {
  Pca p;
  const auto mean = st.read_f64("/pca/mean").data;
  const auto ev = st.read_f64("/pca/eigenvalues").data;
  const auto ratio = st.read_f64("/pca/explained_variance_ratio").data;
  p.mean = Eigen::Map<const Eigen::VectorXd>(mean.data(), static_cast<Eigen::Index>(mean.size()));
  p.components = st.read_matrix("/pca/components");
  p.eigenvalues = Eigen::Map<const Eigen::VectorXd>(ev.data(), static_cast<Eigen::Index>(ev.size()));
  p.explained_variance_ratio = Eigen::Map<const Eigen::VectorXd>(ratio.data(), static_cast<Eigen::Index>(ratio.size()));
  return p;
}

SyncParams read_sync_params(const Store& st, const std::string& g) {
  SyncParams p;
  p.b = static_cast<int>(st.read_attr_i64(g, "b"));
  p.mu = st.read_attr_double(g, "mu");
  p.D = static_cast<int>(st.read_attr_i64(g, "D"));
  p.F = static_cast<int>(st.read_attr_i64(g, "F"));
  p.boundary = parse_boundary(st.read_attr_string(g, "boundary"));
  return p;
}

SyncResult read_sync_group(const Store& st, const std::string& key) {
  const std::string g = "/sync/" + key;
  SyncResult r;
  r.key = key;
  SyncParams& p = r.params;
  p = read_sync_params(st, g);
  p.scope = parse_scope(st.read_attr_string(g, "scope"));
  p.precision = st.has_attr(g, "precision") ? parse_precision(st.read_attr_string(g, "precision")) : Precision::Double;
  const Eigen::Index cols = static_cast<Eigen::Index>(p.F) * p.b;
  auto read_set = [&](const std::string& sg) {
    SyncedSet s;
    s.cycles = st.read_i64(sg + "/cycles").data;
    const auto n = static_cast<Eigen::Index>(s.cycles.size());
    const auto res = st.read_f64(sg + "/resampled").data;
    const auto syn = st.read_f64(sg + "/synchronized").data;
    if (res.size() != static_cast<std::size_t>(n * cols) || syn.size() != res.size())
      throw StoreError(st.path() + ": " + sg + " does not match its F and b (damaged store?)");
    s.resampled = Eigen::Map<const RowMatrix>(res.data(), n, cols);
    s.synchronized = Eigen::Map<const RowMatrix>(syn.data(), n, cols);
    if (st.exists(sg + "/distance")) s.distance = st.read_matrix(sg + "/distance");  // --distances none: absent
    s.median = st.read_scalar_i64(sg + "/median");
    const auto disp = st.read_i32(sg + "/disparity").data;
    s.disparity.assign(disp.begin(), disp.end());
    return s;
  };
  if (p.scope == SyncScope::All) r.sets.emplace_back("all", read_set(g));
  else
    for (const auto& name : st.list(g)) r.sets.emplace_back(name, read_set(g + "/" + name));
  return r;
}

namespace {
/// CPU seconds the calling thread has used (POSIX thread CPU-time clock).
double thread_cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}
}  // namespace

KernelCost time_kernels(int F, int D, int b, Boundary boundary) {
  // Cost grows with the cells; time them at a small size (a few milliseconds in all).
  const int Fc = std::min(F, 256), Dc = std::min({D, Fc - 1, 128});
  std::mt19937_64 rng(7);
  std::normal_distribution<double> nd(0.0, 1.0);
  std::vector<double> x(static_cast<std::size_t>(Fc) * static_cast<std::size_t>(b)), y(x.size());
  for (auto& v : x) v = nd(rng);
  for (auto& v : y) v = nd(rng);
  const DsiParams p{Dc, 0.05, boundary, Precision::Double};
  ThreadDsiWorkspace tws;  // the thread's: warm for the stages this thread runs next
  DsiWorkspace& ws = tws.get();
  std::vector<int> path;
  const double cells = static_cast<double>(Fc) * (2.0 * Dc + 1) * b;
  // The calling thread's CPU time, best of several calls: on a loaded machine the wall time of
  // one call includes the time the thread waited for a core (the estimate varied 7x between
  // three `sweep --plan` runs at load average 3 when it was timed by the wall clock). At least 5
  // calls and 0.25 ms per kernel (was 2 ms, then 0.5: the same estimates, 11.5-11.8 s for the
  // 480-point grid in 3 runs each; 11.5 s at 0.25 ms, 3 runs; a 6-point grid's kernels 4 -> 2.4 ms).
  const auto per_cell = [&](const auto& fn) {
    fn();  // warm-up (the workspace grows once)
    double best = std::numeric_limits<double>::infinity(), spent = 0;
    for (int n = 0; n < 1000 && (n < 5 || spent < 2.5e-4); ++n) {
      const double t0 = thread_cpu_seconds();
      fn();
      const double t = thread_cpu_seconds() - t0;
      best = std::min(best, t);
      spent += t;
    }
    return best / cells;
  };
  KernelCost k;
  k.dist = per_cell([&] { (void)dsi_distance(x.data(), y.data(), Fc, b, p, ws); });
  k.path = per_cell([&] { (void)dsi_path(x.data(), y.data(), Fc, b, p, path, ws); });
  const Eigen::Map<const RowMatrix> X(x.data(), Fc, b), M(y.data(), Fc, b);
  RowMatrix P;
  double sink = 0;
  const double window_cells = static_cast<double>(Fc) * Fc;
  k.window = per_cell([&] {
               P = X * M.transpose() + X.cwiseAbs2() * M.transpose();
               sink += P(0, 0);
             }) *
             cells / window_cells;
  if (sink == 42.4242) k.window += 1e-30;  // keeps the timed work from being optimised away
  return k;
}

// --- the families ------------------------------------------------------------------------------

Stage keyed_stage(const std::string& family, const std::string& key, const std::string& path) {
  Stage s;
  s.family = family;
  s.key = family + ":" + key;
  s.label = family + " " + key;
  s.store_path = path;
  return s;
}

namespace {
constexpr std::size_t kMaxTimedKernels = 16;
}

KernelTimings::KernelTimings(const std::vector<SyncParams>& ahead) {
  if (ahead.empty()) return;
  std::vector<KernelKey> keys;
  for (const SyncParams& p : ahead) {
    const KernelKey k{p.F, p.D, p.b, static_cast<int>(p.boundary)};
    if (std::find(keys.begin(), keys.end(), k) == keys.end() && keys.size() < kMaxTimedKernels) keys.push_back(k);
  }
  // Timed on the CPU clock of the thread that runs them.
  ahead_ = std::make_unique<oneapi::tbb::task_group>();
  ahead_->run([this, keys] {
    warm_heap(std::size_t{2} << 20);  // a worker's fresh arena: its timing's buffers without page faults
    for (const auto& [F, D, b, boundary] : keys)
      ahead_costs_.emplace(KernelKey{F, D, b, boundary}, time_kernels(F, D, b, static_cast<Boundary>(boundary)));
  });
}

KernelTimings::~KernelTimings() {
  if (!ahead_) return;
  try {
    (void)ahead_->wait();
  } catch (...) {  // never asked for: nothing to report
  }
}

KernelCost KernelTimings::get(const SyncParams& p) {
  std::lock_guard lock(mutex_);
  if (ahead_) {
    (void)ahead_->wait();  // rethrows what the timing threw
    ahead_.reset();
    kernels_.merge(ahead_costs_);
  }
  const KernelKey key{p.F, p.D, p.b, static_cast<int>(p.boundary)};
  if (auto it = kernels_.find(key); it != kernels_.end()) return it->second;
  if (kernels_.size() < kMaxTimedKernels) return kernels_.emplace(key, time_kernels(p.F, p.D, p.b, p.boundary)).first->second;
  KernelCost mean;  // beyond 16 distinct kernels, the mean of those timed
  for (const auto& [k, c] : kernels_) {
    mean.dist += c.dist / static_cast<double>(kernels_.size());
    mean.path += c.path / static_cast<double>(kernels_.size());
    mean.window += c.window / static_cast<double>(kernels_.size());
  }
  return mean;
}

Stages::Stages(StagePlan& plan, const Store& store, bool estimate_costs, const std::vector<SyncParams>& ahead)
    : plan_(plan),
      estimate_(estimate_costs),
      deferring_(estimate_costs && !ahead.empty()),
      kernels_(std::make_shared<KernelTimings>(estimate_costs ? ahead : std::vector<SyncParams>{})) {
  labels_ = std::make_shared<const CycleLabels>(read_cycle_labels(store));  // while the kernels are timed
}

KernelCost Stages::kernel_cost(const SyncParams& p) {
  if (!estimate_) return {};
  return kernels_->get(p);
}

std::function<KernelCost()> Stages::kernel_cost_later(const SyncParams& p) {
  if (!estimate_) return [] { return KernelCost{}; };
  return [k = kernels_, p] { return k->get(p); };
}

std::size_t Stages::ingest(const std::string& label) {
  Stage s;
  s.family = "ingest";
  s.key = "ingest";
  s.label = label;
  s.store_path = "/trials, /cycles, /postures";
  s.external = true;
  ingest_ = plan_.add(std::move(s));
  return *ingest_;
}

std::size_t Stages::ingested(const std::string& family, const std::string& label, const std::string& path,
                             std::function<StageValue(const Store&)> load, std::function<StageValue()> held) {
  Stage s;
  if (ingest_) s.inputs = {*ingest_};
  s.family = s.key = family;
  s.label = label;
  s.store_path = path;
  s.stored = [](const Store&) { return true; };  // what ingest wrote (read_* name a missing part)
  s.load = std::move(load);
  s.held = std::move(held);
  return plan_.add(std::move(s));
}

std::size_t Stages::labels_stage() {
  // Read while planning: held, so not behind another stage's read (a sweep's start: the thread
  // taking the labels waited for the training set's read instead of decoding half of it).
  auto l = labels_;
  return ingested("labels", "labels (/cycles)", "/cycles", nullptr, [l] { return StageValue(l); });
}

std::size_t Stages::training() {
  return ingested("training", "training set (/postures)", "/postures",
                  [](const Store& st) { return make_stage_value(read_training_set(st)); });
}

std::size_t Stages::pca() {
  Stage s;
  s.family = "pca";
  s.key = "pca";
  s.label = "pca";
  s.store_path = "/pca";
  s.inputs = {training()};
  s.stored = [](const Store& st) { return pca_stored(st); };
  s.load = [](const Store& st) { return make_stage_value(read_pca(st)); };
  s.compute = [](const StageContext& c) { return make_stage_value(fit_training_pca(c.input<TrainingSet>(0))); };
  s.write = [](StoreWriter& w, const StageValue& v) { write_pca(w, value_as<Pca>(v)); };
  s.cost = 1e-9 * static_cast<double>(labels_->subject.size()) * 150 * 36 * 36;  // covariance of the postures
  return plan_.add(std::move(s));
}

std::size_t Stages::resample(int b, int F) {
  Stage s;
  s.family = "resample";
  s.key = "resample_b" + std::to_string(b) + "_F" + std::to_string(F);
  s.label = "resample b=" + std::to_string(b) + " F=" + std::to_string(F);
  s.inputs = {training(), pca()};
  const auto N = static_cast<Eigen::Index>(labels_->subject.size());
  // A stored sync of the same b and F holds exactly this resampling (same Ω, same spline).
  auto gather = [b, F, N](const Store& st, RowMatrix* out) {
    if (!st.exists("/sync") || !st.exists("/pca/mean")) return false;
    const Eigen::Index cols = static_cast<Eigen::Index>(F) * b;
    for (const auto& k : st.list("/sync")) {
      const std::string g = "/sync/" + k;
      if (!st.has_attr(g, "b") || st.read_attr_i64(g, "b") != b || st.read_attr_i64(g, "F") != F) continue;
      std::vector<std::string> sets;
      if (st.exists(g + "/resampled")) sets.push_back(g);
      else
        for (const auto& name : st.list(g)) sets.push_back(g + "/" + name);
      std::vector<char> filled(static_cast<std::size_t>(N), 0);
      for (const auto& set : sets) {
        const auto rows = st.read_i64(set + "/cycles").data;
        if (!out) {
          for (auto r : rows)
            if (r >= 0 && r < N) filled[static_cast<std::size_t>(r)] = 1;
          continue;
        }
        const auto res = st.read_f64(set + "/resampled").data;
        if (res.size() != rows.size() * static_cast<std::size_t>(cols)) continue;
        for (std::size_t r = 0; r < rows.size(); ++r) {
          if (rows[r] < 0 || rows[r] >= N) continue;
          out->row(rows[r]) =
              Eigen::Map<const Eigen::RowVectorXd>(res.data() + r * static_cast<std::size_t>(cols), cols);
          filled[static_cast<std::size_t>(rows[r])] = 1;
        }
      }
      if (std::all_of(filled.begin(), filled.end(), [](char c) { return c != 0; })) return true;
    }
    return false;
  };
  s.stored = [gather](const Store& st) { return gather(st, nullptr); };
  s.load = [gather, N, b, F](const Store& st) {
    RowMatrix R(N, static_cast<Eigen::Index>(F) * b);
    if (!gather(st, &R))
      throw StoreError(st.path() + ": the stored resampling b=" + std::to_string(b) + " F=" + std::to_string(F) +
                       " is incomplete (damaged store?)");
    return make_stage_value(std::move(R));
  };
  s.compute = [b, F](const StageContext& c) {
    return make_stage_value(resample_set(c.input<TrainingSet>(0), c.input<Pca>(1), b, F, c.threads));
  };
  s.cost = 5e-8 * static_cast<double>(N) * F * kPostureDim;
  return plan_.add(std::move(s));
}

std::size_t Stages::sync(const SyncParams& p, bool distributed, const SyncMedian& how) {
  const std::string key = sync_key(p);
  if (auto i = plan_.find("sync:" + key)) return *i;
  Stage s = keyed_stage("sync", key, "/sync/" + key);
  s.inputs = {labels_stage(), resample(p.b, p.F)};
  s.stored = [key, how](const Store& st) {
    return sync_group_serves(st, key, how) && st.exists("/pca/explained_variance_ratio");
  };
  s.load = [key](const Store& st) { return make_stage_value(read_sync_group(st, key)); };
  // The pairs of its sets (this rank's share of them under MPI).
  const AllPairsShare share{distributed ? dist::rank() : 0, distributed ? dist::size() : 1};
  std::vector<std::size_t> set_pairs;
  std::size_t pairs = 0, n = 0;
  for (const auto& [name, rows] : sync_sets(labels_->subject, p.scope)) {
    set_pairs.push_back(
        all_pairs_share_pairs(static_cast<int>(rows.size()), share, all_pairs_kernel(p.b, p.dsi())));
    pairs += set_pairs.back();
    n += rows.size();
  }
  s.compute = [p, key, distributed, set_pairs, how](const StageContext& c) {
    const CycleLabels& labels = c.input<CycleLabels>(0);
    const RowMatrix& resampled = c.input<RowMatrix>(1);
    SyncResult r;
    r.params = p;
    r.key = key;
    const auto sets = sync_sets(labels.subject, p.scope);
    std::size_t total = 0, before = 0, k = 0;
    for (std::size_t sp : set_pairs) total += sp;
    for (const auto& [name, rows] : sets) {
      RowMatrix x(static_cast<Eigen::Index>(rows.size()), resampled.cols());
      for (std::size_t i = 0; i < rows.size(); ++i) x.row(static_cast<Eigen::Index>(i)) = resampled.row(rows[i]);
      const AllPairsProgress progress = [&](std::size_t done, std::size_t) {
        if (c.cancel && c.cancel->load()) throw Interrupted();  // a task boundary inside the all-pairs pass
        if (c.progress) c.progress->set_done(before + done);
        if (c.status) {
          char pct[32];
          std::snprintf(pct, sizeof pct, " %.0f%%",
                        total ? 100.0 * static_cast<double>(before + done) / static_cast<double>(total) : 100.0);
          c.status("sync " + key + pct);
        }
      };
      if (c.cancel && c.cancel->load()) throw Interrupted();
      r.sets.emplace_back(name,
                          synchronize_set(std::move(x), rows, p.F, p.b, p.dsi(), c.threads, progress, distributed, how));
      before += set_pairs[k++];
    }
    if (c.progress) c.progress->set_done(total);
    return make_stage_value(std::move(r));
  };
  s.write = [](StoreWriter& w, const StageValue& v) {
    const SyncResult& r = value_as<SyncResult>(v);
    write_sync_group(w, r.key, r.params, r.sets);
  };
  const double cells = static_cast<double>(p.F) * (2.0 * p.D + 1) * p.b;
  const auto cost = [pairs, n, cells](const KernelCost& k) {
    return (static_cast<double>(pairs) * k.dist + static_cast<double>(n) * k.path) * cells;
  };
  if (deferring_) s.deferred_cost = [k = kernel_cost_later(p), cost] { return cost(k()); };
  else s.cost = cost(kernel_cost(p));
  s.progress_total = pairs;
  s.progress_name = std::string("all-pairs DSI, scope ") + scope_name(p.scope);
  s.progress_unit = "pairs";
  return plan_.add(std::move(s));
}

std::size_t Stages::models(const SyncParams& p, const ModelOptions& m) {
  const std::string skey = sync_key(p), key = model_key(skey, m);
  if (auto i = plan_.find("models:" + key)) return *i;
  Stage s = keyed_stage("models", key, "/models/" + key);
  s.inputs = {sync(p)};
  s.stored = [key](const Store& st) { return st.exists("/models/" + key); };
  s.load = [key, skey, m](const Store& st) {
    SubjectModels sm;
    sm.key = key;
    sm.sync_key = skey;
    sm.options = m;
    sm.models = read_models(st, key);
    for (const auto& [name, model] : sm.models) {
      const std::string g = "/models/" + key + "/" + name + "/cycles";
      if (st.exists(g)) sm.cycles[name] = st.read_i64(g).data;
    }
    return make_stage_value(std::move(sm));
  };
  s.compute = [key, skey, m](const StageContext& c) {
    const SyncResult& sync = c.input<SyncResult>(0);
    SubjectModels sm;
    sm.key = key;
    sm.sync_key = skey;
    sm.options = m;
    std::vector<ActionModel> learnt(sync.sets.size());
    run_in_arena(c.threads, [&] {
      graph_for_each(learnt.size(), 2 * static_cast<std::size_t>(effective_threads(c.threads)), [&](std::size_t i) {
        learnt[i] = learn_model(sync.sets[i].second.synchronized, sync.params.F, sync.params.b, m);
      });
    });
    for (std::size_t i = 0; i < learnt.size(); ++i) {
      sm.models.emplace(sync.sets[i].first, std::move(learnt[i]));
      sm.cycles.emplace(sync.sets[i].first, sync.sets[i].second.cycles);
    }
    return make_stage_value(std::move(sm));
  };
  s.write = [](StoreWriter& w, const StageValue& v) {
    const SubjectModels& sm = value_as<SubjectModels>(v);
    const std::string root = "/models/" + sm.key;
    if (w.exists(root)) w.remove(root);
    for (const auto& [name, model] : sm.models)
      write_model(w, root + "/" + name, model, sm.cycles.at(name), sm.sync_key);
    w.set_attr(root, "sync", sm.sync_key);
    w.set_attr(root, "d", static_cast<std::int64_t>(sm.options.d));
    w.set_attr(root, "ends", ends_name(sm.options.ends));
  };
  s.cost = 1e-8 * static_cast<double>(labels_->subject.size()) * p.F * p.b * 10;
  return plan_.add(std::move(s));
}

Joints read_trial_joints(const Store& st, const std::string& trial) {
  const std::string g = "/trials/" + trial;
  const auto j = st.read_f64(g + "/joints");
  Joints joints;
  joints.xyz = Eigen::Map<const RowMatrix>(j.data.data(), static_cast<Eigen::Index>(j.shape.at(0)), 3 * kJoints);
  if (st.has_attr(g, "fps")) joints.fps = st.read_attr_double(g, "fps");
  // Heel and toe positions where ingest stored them ([T, 4, 3] or [T, 12]; the ankle angles).
  if (st.exists(g + "/feet")) {
    const auto f = st.read_f64(g + "/feet");
    if (f.data.size() == static_cast<std::size_t>(joints.xyz.rows()) * 12)
      joints.feet = Eigen::Map<const RowMatrix>(f.data.data(), joints.xyz.rows(), 12);
  }
  return joints;
}

std::size_t Stages::joints(const std::vector<std::string>& trials) {
  std::string key = "joints";
  for (const auto& t : trials) key += ":" + t;
  Stage s;
  s.family = "joints";
  s.key = key;
  s.label = "joints of " + std::to_string(trials.size()) + " trial(s)";
  s.store_path = "/trials";
  s.stored = [](const Store&) { return true; };
  s.load = [trials](const Store& st) {
    TrialJoints tj;
    for (const auto& t : trials) tj.emplace(t, read_trial_joints(st, t));
    return make_stage_value(std::move(tj));
  };
  return plan_.add(std::move(s));
}

StageRunOptions command_run_options(int threads, const RunHooks& hooks) {
  StageRunOptions ro;
  ro.threads = threads;
  ro.cancel = hooks.cancel;
  ro.watch = hooks.watch;
  ro.producer = producer_string();
  ro.write = dist::is_root();  // rank 0 alone writes the store
  return ro;
}

std::unique_ptr<StageRunner> run_and_commit(const StagePlan& plan, const std::string& store, int threads,
                                            const RunHooks& hooks) {
  auto run = std::make_unique<StageRunner>(plan, store, command_run_options(threads, hooks));
  run->run();
  if (hooks.cancelled()) throw Interrupted();  // stopped at a stage boundary: nothing is written
  run->commit();
  return run;
}

void print_plan(const StagePlan& plan, bool dot, const std::string& title) {
  if (dot) std::cout << plan.dot(title);
  else std::cout << title << "\n" << plan.text();
}

}  // namespace gaitflow
