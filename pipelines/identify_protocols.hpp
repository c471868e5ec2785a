#pragma once
// The honest identification protocols of issue 17 (method.md §10, "Honest protocols"): trial-
// disjoint (--holdout trial), speed-stratified (--holdout speed) and cross-format trial-disjoint
// (--holdout xformat), planned beside the paper's leave-one-cycle-out; the second-format test
// cycles in /xformat (`gaitflow ingest-xformat`); the side-by-side table.
#include <map>
#include <ostream>
#include <string>
#include <vector>

#include "engine/messages.hpp"
#include "pipelines/identify.hpp"
#include "pipelines/ingest.hpp"

namespace gaitflow {

/// /xformat: cycles of second-format readings (cgspeed BVH, C3D) of trials whose AMC reading is
/// the training data. Never part of /cycles, so no model, sync or PCA ever learns from them.
struct XformatCycles {
  std::vector<std::string> trial, format, source;  ///< per cycle
  std::vector<std::int32_t> subject, index;        ///< index: the cycle's index within its reading
  std::vector<std::int64_t> start, stop;           ///< frames of the reading (T-pose dropped)
  std::vector<RowMatrix> postures;                 ///< per cycle: (stop - start + 1) x 36, heading frame
  std::vector<std::int64_t> row;                   ///< per cycle: its row of /xformat (a plan keeps a subset)
  std::vector<std::string> skipped;                ///< "SS_TT fmt: why" for readings not ingested
};
/// Reads /xformat (empty when the store has none).
XformatCycles read_xformat(const Store& store);

/// Walking speed per trial (m/s): the median of its strides' `speed` (/trials/<t>/gait); trials
/// without a finite stride speed are absent.
std::map<std::string, double> trial_speeds(const Store& store);

/// Fills plan.gallery, eligible, not_testable(_reason), test_trials and xformat for an honest
/// holdout (plan_identify calls it). Throws DataError when fewer than 2 gallery subjects or no
/// testable subject remain, or (xformat) the store has no /xformat.
void plan_honest_protocol(const Store& store, const IdentifyOptions& opt, IdentifyPlan& plan);

struct XformatIngestOptions {
  std::string store, data_dir;
  std::vector<Format> formats{Format::Bvh, Format::C3d};
  std::vector<std::string> trials;  ///< empty: every trial of the store
  /// C3D marker map or built-in set name (TrialSpec::markers); default: CMU anatomical where the
  /// file has its markers, else detect (nodes/c3d_markers.hpp); "" = SPEC §1's detection
  std::string markers = "anatomical";
  std::string format_calibration;   ///< compare-formats --write-calibration file, applied to C3D readings
                                    ///< leave-one-subject-out (nodes/format_calibration.hpp); empty: none
  int threads = 0;
};
struct XformatIngestSummary {
  std::size_t readings = 0, cycles = 0;
  std::vector<std::string> skipped;
};
/// Reads the second-format files of the store's trials (those present; the others are listed in
/// `skipped` with the reason) with the store's cycle rule, and (re)writes /xformat.
XformatIngestSummary run_ingest_xformat(const XformatIngestOptions& opt);

/// The protocols side by side: one row per result (protocol, holdout, tests, accuracy, mean per
/// subject, the subjects not testable). `markdown`: a Markdown table.
void print_protocol_table(const std::vector<IdentifyResult>& results, std::ostream& out, bool markdown = false);

/// Holdout xformat: accuracy per second format, over cycles (or windows) and over readings
/// (a reading named by the majority of its tests, ties to the lowest subject), e.g.
/// "bvh: 20/22 tests (90.9%), 16/17 readings (94.1%); c3d: ...". "" for other results.
std::string xformat_breakdown(const Store& store, const IdentifyResult& r);

/// The holdouts a side-by-side comparison runs on `store`: cycle, trial, speed, and xformat when
/// the store has /xformat.
std::vector<Holdout> comparison_holdouts(const Store& store);

/// Runs opt's protocol under every comparison holdout (opt.params.holdout is ignored), storing
/// each result; the paper's first.
std::vector<IdentifyResult> run_protocol_comparison(const IdentifyOptions& opt);

}  // namespace gaitflow
