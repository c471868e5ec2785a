#pragma once
// `gaitflow paper`: the paper's experiments end to end on the CMU data (the main job).
#include <string>

namespace gaitflow {

struct PaperOptions {
  std::string data_dir;      ///< resolved CMU data directory
  std::string out = "out/paper";
  int threads = 0;
  bool figures = true;       ///< run scripts/plot.py
  bool table = true;         ///< accuracy for alpha in {0,1,4} x covariance in {pca,model,action}
};

/// Ingest, sync (all, subject), action and subject models, the gait-analysis example, both
/// identification protocols (b = 10, d = 10, R = 10), figures and out/summary.md with the tables
/// and per-stage times. Returns the path of summary.md.
std::string run_paper(const PaperOptions& opt);

}  // namespace gaitflow
