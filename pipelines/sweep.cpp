// The sweep (pipelines/sweep.hpp): every grid point planned through the stage graph
// (pipelines/stages.hpp), the union of their stages run in waves, results committed in batches.
#include "pipelines/sweep.hpp"

#include <oneapi/tbb/global_control.h>
#include <oneapi/tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <mutex>
#include <functional>
#include <memory>
#include <optional>
#include <set>
#include <tuple>
#include <unordered_map>

#include "engine/config.hpp"
#include "engine/distributed.hpp"
#include "engine/errors.hpp"
#include "engine/graph.hpp"
#include "engine/progress.hpp"
#include "engine/stage_graph.hpp"
#include "engine/store.hpp"
#include "pipelines/producer.hpp"
#include "pipelines/stages.hpp"

namespace fs = std::filesystem;

namespace gaitflow {

// --- keys --------------------------------------------------------------------------------------

namespace {

std::string exclude_text(const std::vector<int>& ex) {
  std::string s;
  for (int v : ex) s += (s.empty() ? "" : ",") + std::to_string(v);
  return s;
}

std::string sweep_description(const SweepOptions& opt) {
  const IdentifyParams& b = opt.base;
  std::string s = "protocol=" + std::string(protocol_name(b.protocol));
  if (b.protocol == Protocol::Subseq) s += " repeats=" + std::to_string(b.repeats);
  if (b.protocol == Protocol::KFold) s += " folds=" + std::to_string(b.folds);
  if (b.protocol == Protocol::Subseq || b.protocol == Protocol::KFold) s += " seed=" + std::to_string(b.seed);
  s += " exclude=" + exclude_text(b.exclude);
  s += " ends=" + std::string(ends_name(opt.model.ends));
  if (opt.model.ends == ModelEnds::Splice) s += std::to_string(opt.model.splice_window);
  // Defaults of the parameters not on the grid (they are part of every point).
  SweepPoint d;
  d.sync = opt.base_sync;
  d.params = b;
  s += " base=" + describe_point(d);
  return s + " grid=" + opt.grid.canonical();
}

std::uint64_t fnv1a(const std::string& s) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

}  // namespace

std::string sweep_key(const SweepOptions& opt) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(fnv1a(sweep_description(opt))));
  return std::string(protocol_name(opt.base.protocol)) + "_" + buf;
}

// --- the run -----------------------------------------------------------------------------------

namespace {

using Clock = std::chrono::steady_clock;
/// The most computed points held for a commit (each holds its tests in memory until committed).
constexpr std::size_t kMaxPendingPoints = 64;
/// A commit's time as estimated before the first one (measured on the paper set, 12 MB, 2 cores):
/// about 0.1 s plus a copy of the store and the compressed writes at about 40 MB/s.
double commit_seconds_estimate(const std::string& store) {
  std::error_code ec;
  const auto bytes = std::filesystem::file_size(store, ec);
  return 0.1 + (ec ? 0.0 : static_cast<double>(bytes)) / 4e7;
}
double since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }


/// The stage families a sweep counts (the others, e.g. the in-memory space, are not stages users tune).
std::optional<SweepStage> sweep_stage_of(const std::string& family) {
  if (family == "pca") return SweepStage::Pca;
  if (family == "resample") return SweepStage::Resample;
  if (family == "sync") return SweepStage::Sync;
  if (family == "models") return SweepStage::Models;
  if (family == "identify") return SweepStage::Identify;
  return std::nullopt;
}

class SweepRun {
 public:
  SweepRun(const SweepOptions& opt, bool estimate_costs) : opt_(opt), estimate_costs_(estimate_costs) {}
  SweepRun(const SweepRun&) = delete;
  SweepRun& operator=(const SweepRun&) = delete;

  /// Plans every point (validating it) and resolves the plan against the store; no work.
  void plan();
  SweepEstimate estimate(int ranks) const;
  const StagePlan& stage_plan() const { return plan_; }
  /// The tasks of a distributed run (sweep_tasks), largest estimated cost first.
  std::vector<std::vector<std::size_t>> tasks(std::vector<double>* costs) const;
  /// `before_compute` (if set): called once the training set is read, before any stage is
  /// computed (the estimate and its --yes check: its kernels' timing overlaps that read).
  SweepSummary run(const std::function<void()>& before_compute = {});

 private:
  void finish_point(std::size_t g, bool computed);
  void report_stage(const std::string& what);
  void take_row(std::size_t g, const IdentifyResult& r, bool computed);
  bool cancelled() const { return opt_.cancel && opt_.cancel->load(); }

  const SweepOptions& opt_;
  bool estimate_costs_ = false;
  Clock::time_point t0_ = Clock::now();
  StagePlan plan_;
  std::vector<std::size_t> target_;  // grid order -> identify stage
  std::vector<std::size_t> order_;   // plan order -> grid index
  std::vector<std::string> sync_key_;  // grid order -> the key of the synchronisation it reads
  SweepSummary sum_;
  std::vector<char> have_;  // grid order: row finished
  std::size_t syncs_to_compute_ = 0;
  std::size_t group_size_ = 1;  // the most points sharing one run (d, alpha)
  std::mutex report_mutex_;
  Clock::time_point last_stage_report_{};
  double stage_seconds_ = 0;  // compute seconds of the syncs and models not yet counted in a batch
  std::vector<double> task_costs_;  // distributed runs: each task's estimated cost
  std::unique_ptr<Store> in_;       // the store as planned: the run's reader (StageRunner::adopt_reader)
};

void SweepRun::plan() {
  in_ = std::make_unique<Store>(Store::open_read(opt_.store));
  const Store& in = *in_;
  const std::size_t n = opt_.grid.points();
  // The points' kernels (F resolved as plan_identify() resolves it), timed ahead while the
  // labels are read and the points planned.
  std::vector<SyncParams> ahead;
  if (estimate_costs_) {
    std::optional<int> longest;
    for (std::size_t i = 0; i < n && ahead.size() < 64; ++i) {
      SyncParams p = grid_point(opt_.grid, i, opt_.base_sync, opt_.base).sync;
      if (p.F == 0) {
        if (!longest) longest = resolve_frames(in, p).F;
        p.F = *longest;
      }
      ahead.push_back(p);
    }
  }
  Stages st(plan_, in, estimate_costs_, ahead);
  sum_.rows.resize(n);
  target_.resize(n);
  sync_key_.resize(n);
  std::map<std::string, IdentifyPlan> memo;  // a point without its alpha -> its plan (alpha is cheap to vary)
  std::unordered_map<std::string, std::size_t> point_of;  // identify key -> grid index
  std::vector<IdentifyPlan> plans(n);
  std::vector<IdentifyOptions> opts(n);
  for (std::size_t i = 0; i < n; ++i) {
    SweepPoint pt = grid_point(opt_.grid, i, opt_.base_sync, opt_.base);
    IdentifyOptions io;
    io.store = opt_.store;
    io.sync = pt.sync;
    io.model = opt_.model;
    io.params = pt.params;
    io.threads = opt_.threads;
    io.keep_tests = opt_.keep_tests;
    IdentifyPlan ip;
    try {
      SweepPoint no_alpha = pt;
      no_alpha.params.alpha = 0;
      const std::string m = describe_point(no_alpha);
      auto it = memo.find(m);
      if (it == memo.end()) it = memo.emplace(m, plan_identify(in, io)).first;
      ip = it->second;
      pt.params.validate(ip.sync.F);
    } catch (const UsageError& e) {
      throw UsageError("grid point " + std::to_string(i) + " (" + describe_point(pt) + "): " + e.what());
    }
    ip.key = identify_key(ip.sync_key, pt.params, ip.model);
    sync_key_[i] = ip.sync_key;
    pt.sync = ip.sync;
    SweepRow& row = sum_.rows[i];
    row.identify_key = ip.key;
    row.point = pt;
    if (auto [it, fresh] = point_of.emplace(ip.key, i); !fresh)
      throw UsageError("--grid: points " + std::to_string(it->second) + " and " + std::to_string(i) +
                       " are the same computation (/identify/" + ip.key + "; F=0 means F=" + std::to_string(pt.sync.F) +
                       ")");
    plans[i] = std::move(ip);
    opts[i] = std::move(io);
  }
  // The points that differ only in d, alpha and covariance (model, action) share one run of their
  // units (identify_shared_stages(): the left-out models once, the posture distances or the full
  // cycles' warps once, every point decided from them); the others are planned alone.
  std::map<std::string, std::vector<std::vector<std::size_t>>> runs;  // point without d, alpha -> runs
  std::vector<std::pair<std::string, std::size_t>> run_of(n);
  for (std::size_t i = 0; i < n; ++i) {
    SweepPoint p = sum_.rows[i].point;
    p.params.alpha = 0;
    p.params.d = 0;
    p.params.covariance = Covariance::Pca;  // model and action share a run; pca's space is another plan
    const std::string m = identify_runs_shareable(opts[i].params) ? describe_point(p) : "#" + std::to_string(i);
    auto& list = runs[m];
    std::size_t r = 0;
    while (r < list.size() && !identify_plans_shareable(plans[list[r].front()], plans[i])) ++r;
    if (r == list.size()) list.emplace_back();
    list[r].push_back(i);
    run_of[i] = {m, r};
  }
  std::vector<char> planned(n, 0);
  for (std::size_t i = 0; i < n; ++i) {
    if (planned[i]) continue;
    const std::vector<std::size_t>& group = runs.at(run_of[i].first).at(run_of[i].second);
    std::vector<IdentifyPlan> gp;
    std::vector<IdentifyOptions> go;
    for (std::size_t k : group) {
      gp.push_back(plans[k]);
      go.push_back(opts[k]);
    }
    const std::vector<std::size_t> stages = identify_shared_stages(st, gp, go);
    for (std::size_t k = 0; k < group.size(); ++k) {
      target_[group[k]] = stages[k];
      planned[group[k]] = 1;
      plan_.target(stages[k]);
    }
    group_size_ = std::max(group_size_, group.size());
  }
  if (!opt_.keep_syncs)
    for (std::size_t i = 0; i < plan_.size(); ++i)
      if (plan_.stage(i).family == "sync" || plan_.stage(i).family == "models") plan_.drop_write(i);
  plan_.resolve(in);
  // Plan order: grouped by the first input stage a point reads that is computed here (its sync's
  // space, or its models), so each distinct synchronisation is computed once, early, and the
  // points that read it follow it.
  std::vector<std::tuple<std::size_t, std::size_t, std::size_t>> rank(n);
  std::map<std::size_t, std::size_t> group;
  for (std::size_t i = 0; i < n; ++i) {
    // A point's inputs (a point of a shared alpha run: that run's).
    const Stage* s = &plan_.stage(target_[i]);
    if (s->inputs.size() == 1 && plan_.stage(s->inputs[0]).family == "identify_shared") s = &plan_.stage(s->inputs[0]);
    const std::size_t g0 = group.emplace(s->inputs.size() > 1 ? s->inputs[1] : 0, group.size()).first->second;
    const std::size_t g1 = s->inputs.size() > 2 ? s->inputs[2] : 0;
    rank[i] = {g0, g1, i};
  }
  order_.resize(n);
  for (std::size_t i = 0; i < n; ++i) order_[i] = i;
  std::stable_sort(order_.begin(), order_.end(), [&](std::size_t a, std::size_t b) { return rank[a] < rank[b]; });
  for (std::size_t i = 0; i < plan_.size(); ++i)
    if (plan_.stage(i).family == "sync" && plan_.status(i) == StageStatus::Compute) ++syncs_to_compute_;
}

std::vector<std::vector<std::size_t>> SweepRun::tasks(std::vector<double>* costs) const {
  // One task per synchronisation the points read (each is then computed by one rank), in plan
  // order; its cost is that of the distinct stages its points compute (their syncs, models and
  // identifications; a stored point costs a read, counted as 1 ms).
  std::map<std::string, std::size_t> task_of;
  std::vector<std::vector<std::size_t>> tasks;
  for (std::size_t g : order_) {
    const auto [it, fresh] = task_of.emplace(sync_key_[g], tasks.size());
    if (fresh) tasks.emplace_back();
    tasks[it->second].push_back(g);
  }
  std::vector<double> cost(tasks.size(), 0.0);
  for (std::size_t t = 0; t < tasks.size(); ++t) {
    std::set<std::size_t> seen;
    std::vector<std::size_t> todo;
    for (std::size_t g : tasks[t]) todo.push_back(target_[g]);
    while (!todo.empty()) {
      const std::size_t i = todo.back();
      todo.pop_back();
      if (!seen.insert(i).second) continue;
      if (plan_.status(i) == StageStatus::Reuse) cost[t] += plan_.is_target(i) ? 1e-3 : 0.0;
      if (plan_.status(i) != StageStatus::Compute) continue;
      cost[t] += plan_.cost(i);
      for (std::size_t j : plan_.stage(i).inputs) todo.push_back(j);
    }
  }
  // Largest first (then plan order): the last tasks dealt, which decide how evenly the ranks
  // finish, are the smallest.
  std::vector<std::size_t> by(tasks.size());
  for (std::size_t t = 0; t < by.size(); ++t) by[t] = t;
  std::stable_sort(by.begin(), by.end(), [&](std::size_t a, std::size_t b) { return cost[a] > cost[b]; });
  std::vector<std::vector<std::size_t>> out;
  if (costs) costs->clear();
  for (std::size_t t : by) {
    out.push_back(tasks[t]);
    if (costs) costs->push_back(cost[t]);
  }
  return out;
}

SweepEstimate SweepRun::estimate(int ranks) const {
  SweepEstimate e;
  e.points = sum_.rows.size();
  e.workers = effective_threads(opt_.threads) * std::max(1, ranks);
  for (std::size_t t : target_) e.to_compute += plan_.status(t) == StageStatus::Compute;
  e.syncs = syncs_to_compute_;
  // Besides the stages' work: the last commit with the table, which nothing overlaps; the earlier
  // commits run in the background while the next points compute (at most about a fifth of the
  // compute, see run()). With --keep-syncs each new synchronisation is written too (a commit's
  // worth each). Measured on the paper set, quiet (2026-12-25): 480 points 11.6 s estimated for
  // a 12.1 s run; 12 subseq points 0.7 for 0.81; 24 fullcycle 0.75 for 0.67; 12 kfold 0.4 for 0.44.
  if (e.to_compute == 0) return e;  // every point stored: read, nothing computed or committed
  const double serial = commit_seconds_estimate(opt_.store) +
                        (opt_.keep_syncs ? static_cast<double>(e.syncs) * commit_seconds_estimate(opt_.store) / e.workers : 0.0);
  e.seconds = serial + plan_.compute_cost() / e.workers;
  return e;
}

void SweepRun::take_row(std::size_t g, const IdentifyResult& r, bool computed) {
  SweepRow& row = sum_.rows[g];
  row.accuracy = r.accuracy;
  row.mean_class_accuracy = r.mean_class_accuracy;
  row.seconds = r.seconds;
  row.tests = r.test_count();
  row.computed = computed;
}

void SweepRun::finish_point(std::size_t g, bool computed) {
  have_[g] = 1;
  sum_.rows[g].computed = computed;
  sum_.finished++;
  if (!opt_.progress) return;
  SweepProgress ev;
  ev.kind = SweepProgress::Kind::Point;
  ev.done = sum_.finished;
  ev.total = sum_.rows.size();
  ev.row = &sum_.rows[g];
  ev.index = g;
  ev.counts = sum_.counts;
  ev.elapsed = since(t0_);
  ev.eta = ev.done ? ev.elapsed / static_cast<double>(ev.done) * static_cast<double>(ev.total - ev.done) : -1;
  std::lock_guard lock(report_mutex_);
  opt_.progress(ev);
}

void SweepRun::report_stage(const std::string& what) {
  if (!opt_.progress) return;
  std::lock_guard lock(report_mutex_);
  const auto now = Clock::now();
  if (now - last_stage_report_ < std::chrono::milliseconds(200)) return;
  last_stage_report_ = now;
  SweepProgress ev;
  ev.kind = SweepProgress::Kind::Stage;
  ev.done = sum_.finished;
  ev.total = sum_.rows.size();
  ev.stage = what;
  ev.counts = sum_.counts;
  ev.elapsed = since(t0_);
  opt_.progress(ev);
}

SweepSummary SweepRun::run(const std::function<void()>& before_compute) {
  sum_.key = sweep_key(opt_);
  const std::size_t n = sum_.rows.size();
  // The work: the whole plan order, or (distributed) the tasks rank 0 made from its estimate,
  // broadcast (so every rank deals the same list), drawn one at a time.
  std::vector<std::vector<std::size_t>> tasks;
  if (opt_.draw) {
    std::string text;
    if (dist::is_root()) {
      std::vector<double> costs;
      tasks = this->tasks(&costs);
      for (std::size_t t = 0; t < tasks.size(); ++t) {
        char c[40];
        std::snprintf(c, sizeof c, "%.17g", costs[t]);
        text += c;
        for (std::size_t g : tasks[t]) text += " " + std::to_string(g);
        text += "\n";
      }
      task_costs_ = costs;
    }
    dist::broadcast(text);
    if (!dist::is_root()) {
      tasks.clear();
      task_costs_.clear();
      std::size_t at = 0;
      while (at < text.size()) {
        const std::size_t end = text.find('\n', at);
        const std::vector<std::string> f = split(text.substr(at, end - at), ' ');
        task_costs_.push_back(std::stod(f.at(0)));
        tasks.emplace_back();
        for (std::size_t k = 1; k < f.size(); ++k) tasks.back().push_back(static_cast<std::size_t>(std::stoull(f[k])));
        at = end + 1;
      }
    }
  } else {
    tasks.push_back(order_);
  }
  have_.assign(n, 0);
  const int threads = effective_threads(opt_.threads);
  // Points in flight: 2 runs of units (or threads / 4), a run being the points that share it.
  const std::size_t L = opt_.max_in_flight ? opt_.max_in_flight
                                           : std::max<std::size_t>(2, static_cast<std::size_t>(threads) / 4) * group_size_;
  oneapi::tbb::global_control limit_threads(oneapi::tbb::global_control::max_allowed_parallelism,
                                            static_cast<std::size_t>(threads));
  StageRunOptions ro;
  ro.threads = opt_.threads;
  ro.cancel = opt_.cancel;
  ro.producer = producer_string();
  ro.progress = false;  // the sweep reports points and stages itself
  ro.status = [this](const std::string& what) { report_stage(what); };
  ro.staged = opt_.staged;
  ro.on_stage = [this](std::size_t i, StageStatus status, double seconds) {
    if (const auto k = sweep_stage_of(plan_.stage(i).family)) {
      std::lock_guard lock(report_mutex_);
      auto& c = status == StageStatus::Compute ? sum_.counts.computed : sum_.counts.reused;
      c[static_cast<std::size_t>(*k)]++;
      if (status == StageStatus::Compute && *k != SweepStage::Identify) stage_seconds_ += seconds;
    }
  };
  StageRunner runner(plan_, opt_.store, ro);
  runner.adopt_reader(std::move(in_));  // the files the plan opened, not opened again
  if (before_compute) {
    // The training set first, alone (a read: nothing is computed), while the kernels' timing
    // ends on a worker; then the estimate.
    if (const auto t = plan_.find("training"); t && plan_.status(*t) == StageStatus::Reuse) runner.run({*t});
    before_compute();
  }
  std::vector<std::size_t> pending;  // computed points not yet committed
  double pending_seconds = 0, last_commit_seconds = commit_seconds_estimate(opt_.store);
  // A commit writes the batch's groups and a new root (a version-1 store: a copy of the whole
  // file, whose time grows with the store; docs/store.md, "Files on disk"): a batch (points, syncs, models) is committed once its compute time reaches
  // 4x the last commit's time (before the first: its estimate), which keeps commits at most 20%
  // of the compute however large the store grows, or once it holds commit_points results
  // (default kMaxPendingPoints)
  // (memory; a kill loses at most that).
  const std::size_t max_pending = opt_.commit_points ? opt_.commit_points : std::max(L, kMaxPendingPoints);
  std::exception_ptr failure;
  // A batch is committed in the background while the next waves compute (StageRunner::
  // commit_async()); its points are reported finished once it is written, so a kill loses at
  // most the batch being written and the one computing.
  std::vector<std::size_t> committing;  // the points of the background commit
  auto finished_points = [&](std::vector<std::size_t>& done) {
    for (std::size_t g : done) {
      runner.release(target_[g]);
      finish_point(g, true);
    }
    done.clear();
  };
  auto wait_commit = [&] {
    if (!runner.committing()) return;
    last_commit_seconds = runner.wait_commit();
    finished_points(committing);
  };
  auto commit_background = [&] {
    wait_commit();
    committing.swap(pending);
    pending_seconds = 0;
    runner.commit_async();
  };
  auto commit = [&](bool with_table) {
    wait_commit();
    std::function<void(StoreWriter&)> extra;
    if (with_table) extra = [&](StoreWriter& w) { write_sweep_table(w, opt_, sum_, since(t0_)); };
    last_commit_seconds = runner.commit(extra);
    pending_seconds = 0;
    finished_points(pending);
  };
  // One task's points: those stored read, the others computed in waves. `last`: no task
  // follows (not a distributed run), so the batch of its last wave is left to the final commit,
  // which writes it with the table (a background commit of it would overlap nothing and
  // the final commit would wait for it: two commits' time at the end instead of one).
  auto run_points = [&](const std::vector<std::size_t>& order, bool last) {
    std::vector<std::size_t> stored, computed;
    for (std::size_t g : order) (plan_.status(target_[g]) == StageStatus::Reuse ? stored : computed).push_back(g);
    for (std::size_t k = 0; k < stored.size() && !cancelled(); k += L) {
      std::vector<std::size_t> wave;
      for (std::size_t j = k; j < std::min(stored.size(), k + L); ++j) wave.push_back(target_[stored[j]]);
      runner.run(wave);
      for (std::size_t j = k; j < std::min(stored.size(), k + L); ++j) {
        const std::size_t g = stored[j];
        if (!runner.done(target_[g])) continue;
        take_row(g, runner.get<IdentifyResult>(target_[g]), false);
        runner.release(target_[g]);
        finish_point(g, false);
      }
    }
    // The points to compute, L at a time in plan order (each point parallel inside, over its
    // test units; a wave computes the syncs and models its points need that are not there yet).
    for (std::size_t k = 0; k < computed.size() && !cancelled(); k += L) {
      std::vector<std::size_t> wave;
      const std::size_t end = std::min(computed.size(), k + L);
      for (std::size_t j = k; j < end; ++j) wave.push_back(target_[computed[j]]);
      try {
        runner.run(wave);
      } catch (const Interrupted&) {}
      for (std::size_t j = k; j < end; ++j) {
        const std::size_t g = computed[j];
        if (!runner.done(target_[g])) continue;
        const IdentifyResult& r = runner.get<IdentifyResult>(target_[g]);
        take_row(g, r, true);
        pending.push_back(g);
        pending_seconds += r.seconds;
      }
      {
        std::lock_guard lock(report_mutex_);
        pending_seconds += stage_seconds_;
        stage_seconds_ = 0;
      }
      if (cancelled() || (last && end == computed.size())) break;
      if (pending.size() >= max_pending || pending_seconds >= 4 * last_commit_seconds) commit_background();
    }
  };
  try {
    for (std::size_t done_tasks = 0; !cancelled();) {
      const std::size_t t = opt_.draw ? opt_.draw() : done_tasks;
      if (t >= tasks.size()) break;
      run_points(tasks[t], !opt_.draw && t + 1 == tasks.size());
      ++done_tasks;
      sum_.tasks++;
      sum_.cost += t < task_costs_.size() ? task_costs_[t] : 0.0;
    }
    wait_commit();
  } catch (...) {
    failure = std::current_exception();
  }
  if (failure) {
    try {  // the background commit's points: finished if it was written
      wait_commit();
    } catch (...) {}
    pending.insert(pending.end(), committing.begin(), committing.end());  // not written: pending again
    committing.clear();
  }
  sum_.interrupted = cancelled();
  const auto finished = static_cast<std::size_t>(std::count(have_.begin(), have_.end(), 1));
  const bool complete = !failure && !sum_.interrupted && finished + pending.size() == n && !opt_.draw;
  // Whatever finished is committed (also after an error or an interrupt); the table only when
  // every point has its result (a distributed rank: never, rank 0 writes it).
  try {
    if (complete || runner.pending() > 0) commit(complete);
  } catch (...) {
    if (!failure) throw;
  }
  if (failure) std::rethrow_exception(failure);
  sum_.seconds = since(t0_);
  sum_.have = have_;
  return sum_;
}

}  // namespace

void write_sweep_table(StoreWriter& w, const SweepOptions& opt, const SweepSummary& sum, double seconds) {
  const std::string g = "/sweeps/" + sum.key;
  if (w.exists(g)) w.remove(g);
  w.create_group(g);
  const std::size_t n = sum.rows.size();
  std::vector<double> mu(n), alpha(n), acc(n), mca(n), secs(n);
  std::vector<std::int64_t> D(n), b(n), F(n), d(n), tests(n);
  std::vector<std::string> boundary(n), cov(n), scope(n), holdout(n), key(n);
  std::size_t best = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const SweepRow& r = sum.rows[i];
    mu[i] = r.point.sync.mu;
    D[i] = r.point.sync.D;
    b[i] = r.point.sync.b;
    F[i] = r.point.sync.F;
    boundary[i] = boundary_name(r.point.sync.boundary);
    alpha[i] = r.point.params.alpha;
    d[i] = r.point.params.d;
    cov[i] = covariance_name(r.point.params.covariance);
    scope[i] = pca_scope_name(r.point.params.pca_scope);
    holdout[i] = holdout_name(r.point.params.holdout);
    acc[i] = r.accuracy;
    mca[i] = r.mean_class_accuracy;
    secs[i] = r.seconds;
    tests[i] = static_cast<std::int64_t>(r.tests);
    key[i] = r.identify_key;
    const SweepRow& bb = sum.rows[best];
    if (better_point(r.accuracy, r.mean_class_accuracy, bb.accuracy, bb.mean_class_accuracy)) best = i;
  }
  w.write(g + "/mu", mu);
  w.write(g + "/D", D);
  w.write(g + "/b", b);
  w.write(g + "/F", F);
  w.write(g + "/boundary", boundary);
  w.write(g + "/alpha", alpha);
  w.write(g + "/d", d);
  w.write(g + "/covariance", cov);
  w.write(g + "/pca_scope", scope);
  w.write(g + "/holdout", holdout);
  w.write(g + "/accuracy", acc);
  w.write(g + "/mean_class_accuracy", mca);
  w.write(g + "/seconds", secs);
  w.write(g + "/tests", tests);
  w.write(g + "/identify_key", key);
  const IdentifyParams& bp = opt.base;
  w.set_attr(g, "grid", opt.grid.canonical());
  w.set_attr(g, "description", sweep_description(opt));
  w.set_attr(g, "protocol", protocol_name(bp.protocol));
  if (bp.protocol == Protocol::Subseq) w.set_attr(g, "repeats", static_cast<std::int64_t>(bp.repeats));
  if (bp.protocol == Protocol::KFold) w.set_attr(g, "folds", static_cast<std::int64_t>(bp.folds));
  w.set_attr(g, "seed", static_cast<std::int64_t>(bp.seed));
  w.set_attr(g, "excluded_subjects", exclude_text(bp.exclude));
  w.set_attr(g, "ends", ends_name(opt.model.ends));
  w.set_attr(g, "points", static_cast<std::int64_t>(n));
  w.set_attr(g, "columns",
             "mu,D,b,F,boundary,alpha,d,covariance,pca_scope,holdout,accuracy,mean_class_accuracy,seconds,tests,"
             "identify_key");
  w.set_attr(g, "best_point", static_cast<std::int64_t>(best));
  std::string stages;
  for (std::size_t s = 0; s < kSweepStages; ++s)
    stages += (s ? " " : "") + std::string(sweep_stage_name(static_cast<SweepStage>(s))) + "=" +
              std::to_string(sum.counts.computed[s]) + "/" + std::to_string(sum.counts.reused[s]);
  w.set_attr(g, "last_run_stages_computed_reused", stages);
  w.set_attr(g, "last_run_stages_computed", static_cast<std::int64_t>(sum.counts.total_computed()));
  w.set_attr(g, "last_run_stages_reused", static_cast<std::int64_t>(sum.counts.total_reused()));
  w.set_attr(g, "last_run_seconds", seconds);
}

SweepEstimate estimate_sweep(const SweepOptions& opt, int ranks) {
  SweepRun run(opt, true);
  run.plan();
  return run.estimate(ranks);
}

std::string sweep_plan(const SweepOptions& opt, bool dot) {
  SweepRun run(opt, true);
  run.plan();
  const SweepEstimate e = run.estimate(1);
  return dot ? run.stage_plan().dot("gaitflow sweep " + opt.grid.canonical())
             : describe_estimate(e) + "\n" + run.stage_plan().text();
}

namespace {

/// "12.3 s" under a minute, else "m:ss" / "h:mm:ss".
std::string duration_text(double seconds) {
  if (seconds >= 60) return progress::clock_text(seconds);
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f s", seconds);
  return buf;
}

}  // namespace

std::string describe_estimate(const SweepEstimate& e) {
  return "sweep: " + std::to_string(e.points) + " points: " + std::to_string(e.to_compute) + " to compute (" +
         std::to_string(e.points - e.to_compute) + " stored), " + std::to_string(e.syncs) +
         " synchronisations; estimated " + duration_text(e.seconds) + " with " + std::to_string(e.workers) + " threads";
}

void check_sweep_size(const SweepEstimate& e, bool yes) {
  if (yes || (e.to_compute <= kConfirmPoints && e.seconds <= kConfirmSeconds)) return;
  throw UsageError("sweep: " + std::to_string(e.to_compute) + " points to compute (of " + std::to_string(e.points) +
                   "), estimated " + duration_text(e.seconds) + " with " + std::to_string(e.workers) +
                   " threads; a sweep of more than " + std::to_string(kConfirmPoints) +
                   " points or an estimated hour needs --yes (pass --yes to run it, or use a smaller --grid)");
}

SweepSummary run_sweep(const SweepOptions& opt) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  // The worker threads started now, while this thread opens the store and plans (oneTBB starts
  // them at the first parallel work, the training set's read: the worker came 10 ms into it and
  // left most of it to this thread).
  const int threads = effective_threads(opt.threads);
  const oneapi::tbb::global_control limit_threads(oneapi::tbb::global_control::max_allowed_parallelism,
                                                  static_cast<std::size_t>(threads));
  if (threads > 1) oneapi::tbb::this_task_arena::enqueue([] {});
  // A distributed run's rank 0 estimates every stage: its tasks are dealt by cost.
  const bool root_of_many = opt.draw && dist::is_root();
  SweepRun run(opt, (opt.check_size && !opt.draw) || root_of_many);
  run.plan();  // everything validated before any work
  const auto check = [&] {
    const SweepEstimate e = run.estimate(opt.draw ? dist::size() : 1);
    progress::note(describe_estimate(e));
    check_sweep_size(e, opt.yes);
  };
  if (!opt.check_size || (opt.draw && !root_of_many)) return run.run();
  if (opt.draw) {  // once, on rank 0, before the tasks are dealt (a refusal ends every rank)
    check();
    return run.run();
  }
  return run.run(check);  // after the training set's read, before any computing
}

std::vector<std::vector<std::size_t>> sweep_tasks(const SweepOptions& opt, std::vector<double>* costs) {
  SweepRun run(opt, true);
  run.plan();
  return run.tasks(costs);
}

}  // namespace gaitflow
