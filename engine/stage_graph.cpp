#include "engine/stage_graph.hpp"

#include <oneapi/tbb/flow_graph.h>

#include <chrono>
#include <cstdio>
#include <sstream>
#include <stdexcept>
#include <thread>
#include <utility>

#include "engine/graph.hpp"
#include "engine/progress.hpp"
#include "engine/store.hpp"

namespace gaitflow {

const char* stage_status_name(StageStatus s) {
  switch (s) {
    case StageStatus::Unneeded: return "unneeded";
    case StageStatus::Reuse: return "reuse";
    case StageStatus::Compute: return "compute";
    case StageStatus::External: return "done before";
  }
  return "?";
}

// --- planning ----------------------------------------------------------------------------------

std::size_t StagePlan::add(Stage s) {
  if (auto it = index_.find(s.key); it != index_.end()) return it->second;
  for (std::size_t in : s.inputs)
    if (in >= stages_.size())
      throw std::logic_error("stage " + s.key + ": input " + std::to_string(in) + " not planned");
  const std::size_t i = stages_.size();
  index_.emplace(s.key, i);
  stages_.push_back(std::move(s));
  is_target_.push_back(0);
  force_.push_back(0);
  status_.push_back(StageStatus::Unneeded);
  return i;
}

std::optional<std::size_t> StagePlan::find(const std::string& key) const {
  if (auto it = index_.find(key); it != index_.end()) return it->second;
  return std::nullopt;
}

void StagePlan::target(std::size_t i, bool force) {
  if (!is_target_.at(i)) targets_.push_back(i);
  is_target_[i] = 1;
  if (force) force_[i] = 1;
}

void StagePlan::need(std::size_t i) {
  if (status_[i] != StageStatus::Unneeded) return;
  const Stage& s = stages_[i];
  if (s.external) {
    status_[i] = StageStatus::External;
    return;
  }
  if (!force_[i] && s.stored && s.stored(*resolving_)) {
    status_[i] = StageStatus::Reuse;
    for (std::size_t in : s.inputs)
      if (stages_[in].external) status_[in] = StageStatus::External;
    return;
  }
  if (!s.compute) throw std::logic_error("stage " + s.key + " is not stored and cannot be computed");
  status_[i] = StageStatus::Compute;
  for (std::size_t in : s.inputs) need(in);
}

void StagePlan::resolve(const Store& store) {
  status_.assign(stages_.size(), StageStatus::Unneeded);
  resolving_ = &store;
  // Forced targets first: a stage both forced and an input of another is computed.
  for (std::size_t t : targets_)
    if (force_[t]) need(t);
  for (std::size_t t : targets_) need(t);
  resolving_ = nullptr;
}

std::map<std::string, std::pair<std::size_t, std::size_t>> StagePlan::counts() const {
  std::map<std::string, std::pair<std::size_t, std::size_t>> c;
  for (std::size_t i = 0; i < stages_.size(); ++i) {
    if (status_[i] == StageStatus::Compute) c[stages_[i].family].first++;
    if (status_[i] == StageStatus::Reuse) c[stages_[i].family].second++;
  }
  return c;
}

double StagePlan::cost(std::size_t i) const {
  const Stage& s = stages_.at(i);
  return s.deferred_cost ? s.deferred_cost() : s.cost;
}

double StagePlan::compute_cost() const {
  double s = 0;
  for (std::size_t i = 0; i < stages_.size(); ++i)
    if (status_[i] == StageStatus::Compute) s += cost(i);
  return s;
}

namespace {

std::string cost_text(double seconds) {
  char buf[32];
  if (seconds < 0.01) return "<0.01 s";
  if (seconds < 100) std::snprintf(buf, sizeof buf, "%.2g s", seconds);
  else return progress::clock_text(seconds);
  return buf;
}

std::string dot_escape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    o += c;
  }
  return o;
}

}  // namespace

std::string StagePlan::text() const {
  std::map<std::size_t, std::size_t> id;  // plan index -> shown number
  for (std::size_t i = 0; i < stages_.size(); ++i)
    if (status_[i] != StageStatus::Unneeded) id.emplace(i, id.size() + 1);
  std::size_t computed = 0, reused = 0;
  for (const auto& [i, n] : id) {
    if (status_[i] == StageStatus::Compute) computed++;
    if (status_[i] == StageStatus::Reuse) reused++;
  }
  std::ostringstream o;
  o << "plan: " << id.size() << " stages, " << computed << " to compute, " << reused
    << " reused from the store; estimated work " << cost_text(compute_cost()) << " (one thread)\n";
  std::size_t label_width = 0;
  for (const auto& [i, n] : id) label_width = std::max(label_width, stages_[i].label.size());
  for (const auto& [i, n] : id) {
    const Stage& s = stages_[i];
    std::string from;
    for (std::size_t in : s.inputs)
      if (status_[in] != StageStatus::Unneeded) from += (from.empty() ? "<- " : ",") + std::to_string(id.at(in));
    char head[16];
    std::snprintf(head, sizeof head, "%4zu ", n);
    const char* what = status_[i] == StageStatus::Compute ? "compute"
                       : status_[i] == StageStatus::Reuse ? "reuse  "
                                                          : "before ";
    o << head << s.label << std::string(label_width + 2 - s.label.size(), ' ') << what;
    o << "  " << (status_[i] == StageStatus::Compute ? "~" + cost_text(cost(i)) : std::string("-"));
    if (!from.empty()) o << "  " << from;
    if (!s.store_path.empty()) o << "  " << s.store_path;
    if (is_target_[i]) o << "  (target)";
    o << "\n";
  }
  return o.str();
}

std::string StagePlan::dot(const std::string& title) const {
  std::ostringstream o;
  o << "digraph \"" << dot_escape(title) << "\" {\n"
    << "  rankdir=LR;\n  node [shape=box, style=\"rounded,filled\", fontname=\"Helvetica\", fontsize=10];\n"
    << "  label=\"" << dot_escape(title) << "\\nfilled: computed, white: reused from the store\";\n";
  for (std::size_t i = 0; i < stages_.size(); ++i) {
    if (status_[i] == StageStatus::Unneeded) continue;
    const Stage& s = stages_[i];
    const bool c = status_[i] == StageStatus::Compute, ext = status_[i] == StageStatus::External;
    o << "  s" << i << " [label=\"" << dot_escape(s.label) << "\\n"
      << (c ? "compute ~" + cost_text(cost(i)) : std::string(ext ? "done before" : "reuse")) << "\", fillcolor=\""
      << (c     ? "lightsteelblue"
          : ext ? "khaki"
                : "white")
      << "\"" << (is_target_[i] ? ", penwidth=2" : "") << "];\n";
  }
  for (std::size_t i = 0; i < stages_.size(); ++i)
    if (status_[i] != StageStatus::Unneeded)
      for (std::size_t in : stages_[i].inputs)
        if (status_[in] != StageStatus::Unneeded) o << "  s" << in << " -> s" << i << ";\n";
  o << "}\n";
  return o.str();
}

// --- running -----------------------------------------------------------------------------------

StageRunner::StageRunner(const StagePlan& plan, std::string store_path, StageRunOptions opt)
    : plan_(plan), store_path_(std::move(store_path)), opt_(std::move(opt)) {
  const std::size_t n = plan_.size();
  values_.resize(n);
  done_.assign(n, 0);
  seconds_.assign(n, -1.0);
  consumers_left_.assign(n, 0);
  for (std::size_t i = 0; i < n; ++i)
    if (plan_.status(i) == StageStatus::Compute)
      for (std::size_t in : plan_.stage(i).inputs) consumers_left_[in]++;
}

StageRunner::~StageRunner() {
  if (commit_thread_.joinable()) commit_thread_.join();  // its result is dropped (an error unwinding)
}

bool StageRunner::held_for_commit(std::size_t i) const {
  for (std::size_t p : pending_)
    if (p == i) return true;
  for (std::size_t p : committing_)
    if (p == i) return true;
  return false;
}

const Store& StageRunner::reader() {
  if (!reader_) reader_ = std::make_unique<Store>(Store::open_read(store_path_));
  return *reader_;
}

void StageRunner::close_reader() {
  std::lock_guard lock(store_mutex_);
  reader_.reset();
}

void StageRunner::adopt_reader(std::unique_ptr<Store> store) {
  if (!store) return;
  if (store->path() != store_path_) throw std::logic_error("adopt_reader: " + store->path() + " is not " + store_path_);
  std::lock_guard lock(store_mutex_);
  reader_ = std::move(store);
}

StageValue StageRunner::value(std::size_t i) const {
  if (!done_.at(i) || !values_[i]) throw std::logic_error("stage " + plan_.stage(i).key + " has no value");
  return values_[i];
}

void StageRunner::release(std::size_t i) {
  std::lock_guard lock(state_mutex_);
  if (held_for_commit(i)) return;  // written at the next commit (or the one running)
  values_.at(i).reset();
}

void StageRunner::run() {
  std::vector<char> want(plan_.size(), 0);
  for (std::size_t i = 0; i < plan_.size(); ++i)
    want[i] = (plan_.status(i) == StageStatus::Compute || plan_.status(i) == StageStatus::Reuse) && !done_[i];
  run_set(want);
}

void StageRunner::run(const std::vector<std::size_t>& targets) {
  std::vector<char> want(plan_.size(), 0);
  std::vector<std::size_t> stack(targets.begin(), targets.end());
  while (!stack.empty()) {
    const std::size_t i = stack.back();
    stack.pop_back();
    if (want[i] || done_[i]) continue;
    if (plan_.status(i) != StageStatus::Compute && plan_.status(i) != StageStatus::Reuse) continue;
    want[i] = 1;
    if (plan_.status(i) == StageStatus::Compute)
      for (std::size_t in : plan_.stage(i).inputs) stack.push_back(in);
  }
  run_set(want);
}

void StageRunner::run_set(const std::vector<char>& want) {
  namespace flow = oneapi::tbb::flow;
  using Clock = std::chrono::steady_clock;
  const std::size_t n = plan_.size();
  bool any = false;
  for (char w : want) any = any || w;
  if (!any) return;
  // Progress stages are opened here, on the command's thread, in run order.
  std::vector<std::unique_ptr<progress::Stage>> bars(n);
  if (opt_.progress)
    for (std::size_t i = 0; i < n; ++i) {
      const Stage& s = plan_.stage(i);
      if (want[i] && plan_.status(i) == StageStatus::Compute && s.progress_total > 0)
        bars[i] = std::make_unique<progress::Stage>(s.progress_name, s.progress_total, s.progress_unit);
    }
  std::vector<const progress::Stage*> open;
  for (const auto& b : bars)
    if (b) open.push_back(b.get());
  const WatchedStages watching(opt_.watch, open);
  auto body = [&](std::size_t i) {
    if (opt_.cancel && opt_.cancel->load()) return;  // a task boundary: start nothing new
    const Stage& s = plan_.stage(i);
    const auto t0 = Clock::now();
    StageValue v;
    const bool reuse = plan_.status(i) == StageStatus::Reuse;
    if (reuse && s.held) {
      v = s.held();
    } else if (reuse) {
      std::lock_guard lock(store_mutex_);
      v = s.load(reader());
    } else {
      std::vector<StageValue> in;
      {
        std::lock_guard lock(state_mutex_);
        for (std::size_t k : s.inputs) {
          if (!done_[k] || !values_[k]) return;  // an input was skipped (cancelled)
          in.push_back(values_[k]);
        }
      }
      StageContext ctx{in, opt_.threads, opt_.cancel, bars[i].get(), opt_.status};
      v = s.compute(ctx);
    }
    const double secs = std::chrono::duration<double>(Clock::now() - t0).count();
    std::lock_guard lock(state_mutex_);
    values_[i] = std::move(v);
    done_[i] = 1;
    seconds_[i] = secs;
    if (!reuse) {
      if (s.write) pending_.push_back(i);
      for (std::size_t k : s.inputs)
        if (--consumers_left_[k] == 0 && !plan_.is_target(k) && !held_for_commit(k)) values_[k].reset();
    }
    if (opt_.on_stage) opt_.on_stage(i, plan_.status(i), secs);
  };
  run_in_arena(opt_.threads, [&] {
    flow::graph g;
    flow::broadcast_node<flow::continue_msg> start(g);
    std::vector<std::unique_ptr<flow::continue_node<flow::continue_msg>>> nodes(n);
    for (std::size_t i = 0; i < n; ++i)
      if (want[i])
        nodes[i] = std::make_unique<flow::continue_node<flow::continue_msg>>(g, [&body, i](const flow::continue_msg&) {
          body(i);
          return flow::continue_msg{};
        });
    for (std::size_t i = 0; i < n; ++i) {
      if (!want[i]) continue;
      bool has_pred = false;
      if (plan_.status(i) == StageStatus::Compute)
        for (std::size_t in : plan_.stage(i).inputs)
          if (want[in]) {
            flow::make_edge(*nodes[in], *nodes[i]);
            has_pred = true;
          }
      if (!has_pred) flow::make_edge(start, *nodes[i]);
    }
    start.try_put(flow::continue_msg{});
    g.wait_for_all();
  });
}

double StageRunner::commit(const std::function<void(StoreWriter&)>& extra) {
  wait_commit();
  std::vector<std::size_t> pending;
  {
    std::lock_guard lock(state_mutex_);
    pending.swap(pending_);
  }
  return write(pending, extra);
}

void StageRunner::commit_async() {
  wait_commit();
  {
    std::lock_guard lock(state_mutex_);
    committing_.swap(pending_);
  }
  commit_seconds_ = 0;
  commit_error_ = nullptr;
  commit_thread_ = std::thread([this] {
    try {
      commit_seconds_ = write(committing_, {});
    } catch (...) {
      commit_error_ = std::current_exception();
    }
  });
}

double StageRunner::wait_commit() {
  if (!commit_thread_.joinable()) return 0;
  commit_thread_.join();
  {
    std::lock_guard lock(state_mutex_);
    // Not written after an error: pending again, so the next commit writes them.
    if (commit_error_) pending_.insert(pending_.begin(), committing_.begin(), committing_.end());
    else
      for (std::size_t i : committing_)  // consumers that finished while it wrote
        if (consumers_left_[i] == 0 && !plan_.is_target(i)) values_[i].reset();
    committing_.clear();
  }
  if (commit_error_) std::rethrow_exception(std::exchange(commit_error_, nullptr));
  return commit_seconds_;
}

double StageRunner::write(const std::vector<std::size_t>& pending, const std::function<void(StoreWriter&)>& extra) {
  const auto t0 = std::chrono::steady_clock::now();
  {
    // One thread at a time on the store: a run's loads wait while the writer works, and the
    // reader is closed (never a handle on the store while it is being replaced).
    std::lock_guard store_lock(store_mutex_);
    reader_.reset();
    if (!opt_.write || (pending.empty() && !extra)) return 0;
    // In the run's arena: the store's parallel chunk filters use --threads threads.
    run_in_arena(opt_.commit_threads > 0 ? opt_.commit_threads : opt_.threads, [&] {
      if (opt_.staged) {
        StoreWriter w = StoreWriter::staged(store_path_, opt_.producer);
        for (std::size_t i : pending) plan_.stage(i).write(w, values_[i]);
        if (extra) extra(w);
        opt_.staged(w.stage());
        return;
      }
      StoreWriter w(store_path_, opt_.producer);
      for (std::size_t i : pending) plan_.stage(i).write(w, values_[i]);
      if (extra) extra(w);
      w.commit();
    });
  }
  std::lock_guard lock(state_mutex_);
  for (std::size_t i : pending)
    if (consumers_left_[i] == 0 && !plan_.is_target(i)) values_[i].reset();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace gaitflow
