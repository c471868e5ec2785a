#pragma once
// `gaitflow paper`: the paper's experiments end to end on the CMU data (the main job).
#include <memory>
#include <string>
#include <vector>

#include "engine/stage_graph.hpp"
#include "pipelines/identify.hpp"
#include "pipelines/ingest.hpp"

namespace gaitflow {

struct PaperOptions {
  std::string data_dir;  ///< resolved CMU data directory
  std::string out = "out/paper";
  int threads = 0;
  bool figures = true;  ///< draw the figures and report.html (scripts/report.py --serve, while the rest runs)
  bool table = true;    ///< accuracy for alpha in {0,1,4} x covariance in {pca,model,action}
  CycleChoice cycles;   ///< `--cycles`, `--cycle-foot` of the ingest (default: the paper's leg-angle cycles)
  bool keep_tests = true;  ///< store the identifications' per-test arrays (`--no-keep-tests`: not)
};

/// The ingest of `paper` (its 67 trials from opt.data_dir, opt's cycles and threads) into `store`;
/// `paper` and `paper --plan` both ingest with it.
IngestOptions paper_ingest_options(const PaperOptions& opt, const std::string& store);

/// The stage graph of `paper` after its ingest, planned against the ingested store.
struct PaperJob {
  std::unique_ptr<StagePlan> plan;
  std::size_t pca = 0, sync_all = 0, sync_subject = 0, models_all = 0, models_subject = 0, analyze = 0, angles = 0;
  std::vector<std::size_t> identify;  ///< fullcycle, subseq (alpha 1, pca), then the table's runs
  /// The honest protocols (issue 17) of fullcycle and subseq at alpha 1, pca: holdout trial,
  /// speed, and xformat when the store has /xformat (`honest_holdouts` in that order per protocol).
  std::vector<std::size_t> honest;
  std::vector<Holdout> honest_holdouts;
};
PaperJob plan_paper(const std::string& store, const PaperOptions& opt, bool estimate = false);

/// Ingest, sync (all, subject), action and subject models, the gait-analysis example, the joint
/// angles (/angles/<sync all key>), both
/// identification protocols (b = 10, d = 10, R = 10), figures and out/summary.md with the tables
/// and per-stage times. Returns the path of summary.md.
std::string run_paper(const PaperOptions& opt);

}  // namespace gaitflow
