#pragma once
// The ingest pipeline: trials -> joints -> cycles -> postures -> store.
#include <string>
#include <vector>

#include "engine/messages.hpp"
#include "engine/stage_graph.hpp"

namespace gaitflow {

/// Root attribute listing the trials `ingest --skip-missing` left out (comma-separated ids; absent when none).
inline constexpr const char* kSkippedTrialsAttr = "skipped_trials";

struct IngestOptions {
  std::string store;              ///< output HDF5 file
  std::string data_dir;           ///< resolved CMU data directory
  std::vector<TrialSpec> trials;  ///< in the order they are written
  PostureFrame frame = PostureFrame::Heading;
  int threads = 0;     ///< 0: all cores
  bool force = false;  ///< also replace a store written by a newer gaitflow
  RunHooks hooks;      ///< cancel flag (no trial is started once set; nothing is written) and watcher
  std::vector<std::string>
      skipped;  ///< trial ids left out for missing files (--skip-missing): root attr skipped_trials
};

struct IngestSummary {
  std::size_t trials = 0, cycles = 0, discarded = 0, postures = 0;
  double seconds = 0;
};

/// Parses one trial's motion file (spec.format resolved, spec.skeleton for AMC). Throws InputError.
Joints load_joints(const TrialSpec& spec);

/// Ingest's cycle rule on r.joints (r.spec named): the detected cycles (nodes/cycles.hpp), less
/// those without forward displacement (heading frame) or with a degenerate limb, and the postures
/// of each kept cycle (its frames and the closing frame); fills r.cycles, r.discarded (sorted by
/// start) and r.postures. Throws DataError when every candidate is implausible motion.
void split_cycles(TrialResult& r, PostureFrame frame);

/// Loads one trial: parse, joints, cycles, postures (no store I/O). Throws InputError.
TrialResult process_trial(const TrialSpec& spec, PostureFrame frame);

/// Parses and processes every trial in parallel (oneTBB flow graph) and writes the store
/// atomically from one serial writer in trial-list order.
IngestSummary run_ingest(const IngestOptions& opt);

}  // namespace gaitflow
