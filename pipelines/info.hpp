#pragma once
#include <map>
#include <ostream>
#include <string>

namespace gaitflow {

class Store;
struct C3dInfo;

/// Per-subject figures of an ingested store.
struct SubjectSummary {
  int trials = 0, kept = 0;
  long long postures = 0;                ///< frames of the kept cycles
  std::map<std::string, int> discarded;  ///< reason (without its details) -> count
  double mean_length() const { return kept ? static_cast<double>(postures) / kept : 0.0; }
};
std::map<int, SubjectSummary> summarize_subjects(const Store& s);

/// Human-readable summary of a store: provenance, trials, cycles per subject (kept, discarded by
/// reason, postures, mean cycle length) and the results groups it holds. `markdown` prints the
/// per-subject table as a Markdown table.
void print_store_info(const std::string& path, std::ostream& out);
/// The kept cycles of every ingested trial, one line per subject ("02_01 2, 02_02 2, ..."); a
/// store of more than 200 trials (augment) gets one line with the range.
void print_cycles_per_trial(const Store& s, std::ostream& out);
/// `gaitflow info FILE.c3d`: a C3D file's layout, analog channels, labels, marker set and events.
void print_c3d_info(const C3dInfo& info, const std::string& path, std::ostream& out);
void print_subject_table(const std::map<int, SubjectSummary>& rows, std::ostream& out, bool markdown);

}  // namespace gaitflow
