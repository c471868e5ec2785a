#pragma once
// Gait analysis (method.md §9): chosen performances on one time pattern, compared limb by limb.
#include <memory>
#include <string>
#include <vector>

#include "pipelines/train.hpp"

namespace gaitflow {

struct AnalyzeOptions {
  std::string store;
  std::vector<std::string> cycles;  ///< "SS_TT:k" = k-th kept cycle of trial SS_TT
  std::vector<std::string> limbs;   ///< limb names (body_model.hpp)
  SyncParams sync;                  ///< scope is forced to `all` (the action's time pattern)
  ModelOptions model;
  int threads = 0;
};

struct LimbDifference {
  std::string limb, a, b;  ///< performances a and b
  double max_deg = 0, mean_deg = 0;
  int at_phase = 0;  ///< sample p of F where the angle is largest
};

struct AnalyzeSummary {
  std::string key;
  int F = 0;
  std::vector<LimbDifference> differences;
  std::vector<double> mean_deviation_sigma;  ///< per performance: mean over t of ‖z_t‖/sqrt(b)
  std::vector<std::string> cycle_names;      ///< per performance: cycle_name ("02_01 cycle 0 (frames 5–131)")
};

/// Parses "02_01:0,05_01:0" (throws UsageError).
std::vector<std::string> parse_cycle_list(const std::string& s);

/// Synchronises the chosen cycles to the action model's mean (scope all), then writes
/// /analysis/<key>/ with, over the common time axis: `cosines` [P, L, F, 3] (world frame),
/// `angles` [pairs, L, F] (degrees), `pairs` [pairs, 2], `deviation` [P, F, b] (σ units),
/// `deviation_norm` [P, F], `disparity` [P, F], `cycles` (rows of /cycles).
AnalyzeSummary run_analyze(const AnalyzeOptions& opt);

class Stages;
/// The analyze stage (and the stages it needs) for options whose sync is resolved, scope all.
/// Validates the cycles and limbs (UsageError / DataError).
std::size_t analyze_stage(Stages& st, const AnalyzeOptions& opt, const std::string& store_path);
/// The summary of a run analyze stage.
const AnalyzeSummary& analyze_summary(const StageRunner& run, std::size_t stage);

/// Analysis planned against its store.
struct AnalyzeJob {
  std::unique_ptr<StagePlan> plan;
  std::size_t target = 0;
};
AnalyzeJob plan_analyze(const AnalyzeOptions& opt, bool estimate = false);

}  // namespace gaitflow
