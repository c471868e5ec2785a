#include "pipelines/train.hpp"

#include <chrono>
#include <cstdio>

#include "engine/errors.hpp"
#include "engine/progress.hpp"
#include "engine/store.hpp"
#include "pipelines/producer.hpp"
#include "pipelines/stages.hpp"

namespace gaitflow {

std::string model_key(const std::string& sync_key, const ModelOptions& m) {
  std::string k = sync_key + "_d" + std::to_string(m.d) + "_" + ends_name(m.ends);
  if (m.ends == ModelEnds::Splice) k += std::to_string(m.splice_window);
  return k;
}

void write_model(StoreWriter& w, const std::string& g, const ActionModel& m, const std::vector<std::int64_t>& cycles,
                 const std::string& sync_key) {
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

TrainJob plan_train(const TrainOptions& opt, bool estimate) {
  TrainJob job;
  job.plan = std::make_unique<StagePlan>();
  const Store in = Store::open_read(opt.store);
  job.params = resolve_sync_params(in, opt.sync, opt.threads);
  opt.model.validate(job.params.F);  // before any work
  Stages st(*job.plan, in, estimate);
  job.models = st.models(job.params, opt.model);
  job.sync = st.sync(job.params);
  job.plan->target(job.models);
  job.plan->resolve(in);
  return job;
}

TrainSummary run_train(const TrainOptions& opt) {
  const ReadScope scope;  // what this command reads must still hold when it writes
  const auto t0 = std::chrono::steady_clock::now();
  const TrainJob job = plan_train(opt);
  TrainSummary sum;
  sum.sync_key = sync_key(job.params);
  sum.model_key = model_key(sum.sync_key, opt.model);
  sum.sync_reused = job.plan->status(job.sync) != StageStatus::Compute;
  sum.model_reused = job.plan->status(job.models) == StageStatus::Reuse;
  const auto runner = run_and_commit(*job.plan, opt.store, opt.threads, opt.hooks);
  const StageRunner& run = *runner;
  for (const auto& [name, m] : run.get<SubjectModels>(job.models).models) sum.n_cycles[name] = m.n_cycles;
  sum.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return sum;
}

}  // namespace gaitflow
