#pragma once
// The training pipeline (method.md §8): action models learnt from synchronised sets.
#include <map>
#include <memory>
#include <string>

#include "nodes/model.hpp"
#include "pipelines/sync.hpp"

namespace gaitflow {

struct TrainOptions {
  std::string store;
  SyncParams sync;
  ModelOptions model;
  int threads = 0;
  RunHooks hooks;  ///< cancel flag and progress watcher (the Python package)
};

struct TrainSummary {
  std::string sync_key, model_key;
  bool sync_reused = false, model_reused = false;
  std::map<std::string, std::int64_t> n_cycles;  ///< per model name
  double seconds = 0;
};

/// `/models/<key>` name for a sync key and model options.
std::string model_key(const std::string& sync_key, const ModelOptions& m);

/// Training planned against its store: the plan (resolved), its models and sync stages.
struct TrainJob {
  std::unique_ptr<StagePlan> plan;
  std::size_t models = 0, sync = 0;
  SyncParams params;  ///< resolved
};
/// Plans run_train (no work): `estimate` times the kernels for the stages' costs.
TrainJob plan_train(const TrainOptions& opt, bool estimate = false);

/// Runs or reuses the sync it needs, learns one model per synchronised set and writes
/// /models/<key>/<name>/{mean,sigma,direction,cycles} (name = "all" or the subject "SS").
TrainSummary run_train(const TrainOptions& opt);

/// Reads the models of /models/<key> (all names).
std::map<std::string, ActionModel> read_models(const Store& store, const std::string& key);

/// Writes one model under `group`.
void write_model(StoreWriter& w, const std::string& group, const ActionModel& m,
                 const std::vector<std::int64_t>& cycles, const std::string& sync_key);

}  // namespace gaitflow
