#include "pipelines/train.hpp"

#include <chrono>
#include <cstdio>

#include "engine/errors.hpp"
#include "engine/progress.hpp"
#include "engine/store.hpp"
#include "pipelines/producer.hpp"

namespace gaitflow {

std::string model_key(const std::string& sync_key, const ModelOptions& m) {
  std::string k = sync_key + "_d" + std::to_string(m.d) + "_" + ends_name(m.ends);
  if (m.ends == ModelEnds::Splice) k += std::to_string(m.splice_window);
  return k;
}

void write_model(StoreWriter& w, const std::string& g, const ActionModel& m,
                 const std::vector<std::int64_t>& cycles, const std::string& sync_key) {
  w.write(g + "/mean", m.mean);
  w.write(g + "/sigma", m.sigma);
  w.write(g + "/direction", m.direction);
  w.write(g + "/cycles", cycles);
  w.set_attr(g, "d", static_cast<std::int64_t>(m.d));
  w.set_attr(g, "sync", sync_key);
  w.set_attr(g, "n_cycles", m.n_cycles);
}

std::map<std::string, ActionModel> read_models(const Store& s, const std::string& key) {
  const std::string root = "/models/" + key;
  if (!s.exists(root)) throw DataError(s.path() + ": no models " + root + " (run `gaitflow train`)");
  std::map<std::string, ActionModel> out;
  for (const auto& name : s.list(root)) {
    const std::string g = root + "/" + name;
    ActionModel m;
    m.mean = s.read_matrix(g + "/mean");
    m.sigma = s.read_matrix(g + "/sigma");
    m.direction = s.read_matrix(g + "/direction");
    m.F = static_cast<int>(m.mean.rows());
    m.b = static_cast<int>(m.mean.cols());
    m.d = static_cast<int>(s.read_attr_i64(g, "d"));
    m.n_cycles = s.read_attr_i64(g, "n_cycles");
    out.emplace(name, std::move(m));
  }
  return out;
}

TrainSummary run_train(const TrainOptions& opt) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  const auto t0 = std::chrono::steady_clock::now();
  TrainSummary sum;
  SyncOptions so;
  so.store = opt.store;
  so.params = opt.sync;
  so.threads = opt.threads;
  {
    const Store in = Store::open_read(opt.store);
    const SyncParams p = resolve_sync_params(in, opt.sync, opt.threads);
    opt.model.validate(p.F);  // before any work
  }
  const SyncSummary ss = run_sync(so);
  sum.sync_key = ss.key;
  sum.sync_reused = ss.reused;
  sum.model_key = model_key(ss.key, opt.model);
  const std::string root = "/models/" + sum.model_key;

  const Store in = Store::open_read(opt.store);
  const std::string sg = "/sync/" + ss.key;
  const int F = static_cast<int>(in.read_attr_i64(sg, "F")), b = static_cast<int>(in.read_attr_i64(sg, "b"));
  std::vector<std::string> sets;
  if (opt.sync.scope == SyncScope::All) sets.push_back("");
  else sets = in.list(sg);
  if (in.exists(root)) {
    sum.model_reused = true;
    for (const auto& [name, m] : read_models(in, sum.model_key)) sum.n_cycles[name] = m.n_cycles;
    sum.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return sum;
  }
  struct Learnt {
    std::string name;
    ActionModel model;
    std::vector<std::int64_t> cycles;
  };
  std::vector<Learnt> learnt;
  progress::Stage stage("train " + ss.key, sets.size(), "models");
  for (const auto& set : sets) {
    const std::string g = set.empty() ? sg : sg + "/" + set;
    const auto syn = in.read_f64(g + "/synchronized");
    const auto N = static_cast<Eigen::Index>(syn.shape[0]);
    const RowMatrix X = Eigen::Map<const RowMatrix>(syn.data.data(), N, static_cast<Eigen::Index>(F) * b);
    learnt.push_back({set.empty() ? "all" : set, learn_model(X, F, b, opt.model), in.read_i64(g + "/cycles").data});
    stage.advance();
  }
  StoreWriter w(opt.store, producer_string());
  for (const auto& l : learnt) {
    write_model(w, root + "/" + l.name, l.model, l.cycles, ss.key);
    sum.n_cycles[l.name] = l.model.n_cycles;
  }
  w.set_attr(root, "sync", ss.key);
  w.set_attr(root, "d", static_cast<std::int64_t>(opt.model.d));
  w.set_attr(root, "ends", ends_name(opt.model.ends));
  w.commit();
  sum.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return sum;
}

}  // namespace gaitflow
