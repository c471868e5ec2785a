#pragma once
// Private to pipelines/ (not installed): the enrolled gallery of query mode and the open-set
// evaluation: the per-subject models of the whole training set (every subject with >= 2 cycles),
// the PCA space they live in, and each cycle's label and source format. One loader, so `identify
// --query`, `openset` and `train`'s calibration score against exactly the same models.
#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "pipelines/detail/identify_units.hpp"

namespace gaitflow {

class StageRunner;

namespace identify_detail {

struct Gallery {
  std::unique_ptr<StageRunner> runner;  ///< holds the space and the PCA the pointers refer to
  const Space* space = nullptr;
  const Pca* pca = nullptr;
  IdentifyPlan plan;
  Context ctx;  ///< ctx.eligible = the enrolled subjects (ascending); subject/trial per cycle
  std::map<int, ActionModel> full;
  std::unique_ptr<ActionModel> action;  ///< covariance action/model only
  std::vector<ScoredModel> models;      ///< one per enrolled subject, ctx.eligible order
  std::vector<std::string> cycle_format;  ///< per cycle: its trial's format ("amc", "bvh", "c3d")
  std::vector<std::string> formats;       ///< the training data's formats (sorted, distinct)
  /// The world model (ScoreNorm::World): every training cycle's model, from the all-scope
  /// distances (space->action_dist), and 1/c to score against it; null unless loaded `with_world`.
  std::unique_ptr<ActionModel> world;
  RowMatrix world_inv_c;
};

/// Loads (computing and committing what is missing: syncs, models, PCA) the gallery of `store`.
/// `with_world`: also the all-scope sync's distances and the world model of every training cycle.
Gallery load_gallery(const std::string& store, const SyncParams& sync, const ModelOptions& model,
                     const IdentifyParams& params, int threads, bool with_world = false);

/// The world model without the training cycles `removed` (a query's trial or subject), learnt
/// from the all-scope distances like the whole-action model (needs a gallery `with_world`).
ActionModel world_without(const Gallery& g, const std::set<std::int64_t>& removed);

/// The score of resampled cycle x [F*b] against world model `w` (scored as against a subject's).
double world_score(const Gallery& g, const ActionModel& w, const double* x);

/// The scores of resampled cycle x [F*b] against every enrolled model (ctx.eligible order).
std::vector<double> gallery_scores(const Gallery& g, const double* x);

}  // namespace identify_detail
}  // namespace gaitflow
