#include "nodes/loo_model.hpp"

#include "engine/errors.hpp"
#include "engine/memory.hpp"

namespace gaitflow {

std::int64_t select_median_subset(const RowMatrix& distance, const std::vector<char>& keep) {
  std::int64_t best = -1;
  double best_sum = 0;
  for (Eigen::Index n = 0; n < distance.rows(); ++n) {
    if (!keep[static_cast<std::size_t>(n)]) continue;
    double sum = 0;
    for (Eigen::Index m = 0; m < distance.cols(); ++m)
      if (m != n && keep[static_cast<std::size_t>(m)]) sum += distance(n, m);
    if (best < 0 || sum < best_sum) {
      best = n;
      best_sum = sum;
    }
  }
  return best;
}

ActionModel model_from_subset(const RowMatrix& resampled, const RowMatrix& distance, const std::vector<char>& keep,
                              int F, int b, const DsiParams& dsi, const ModelOptions& opt) {
  const std::int64_t med = select_median_subset(distance, keep);
  if (med < 0) throw DataError("cannot learn a model: every cycle of the set was left out");
  Eigen::Index kept = 0;
  for (char k : keep) kept += k ? 1 : 0;
  // The synchronised cycles in the thread's scratch memory: a sweep learns thousands of these
  // models, and fresh memory for each was most of a subseq sweep's page faults.
  ThreadScratch scratch(static_cast<std::size_t>(kept) * static_cast<std::size_t>(resampled.cols()));
  Eigen::Map<RowMatrix> synced(scratch.data(), kept, resampled.cols());
  std::vector<int> path;
  ThreadDsiWorkspace tws;
  DsiWorkspace& ws = tws.get();
  Eigen::Index r = 0;
  for (Eigen::Index m = 0; m < resampled.rows(); ++m) {
    if (!keep[static_cast<std::size_t>(m)]) continue;
    if (m == med) {
      synced.row(r++) = resampled.row(m);
      continue;
    }
    dsi_path(resampled.row(med).data(), resampled.row(m).data(), F, b, dsi, path, ws);
    synchronize(resampled.row(m).data(), path, F, b, dsi.boundary, synced.row(r++).data());
  }
  return learn_model(synced, F, b, opt);
}

}  // namespace gaitflow
