#pragma once
// Gait identification (SPEC §10): leave-one-out protocols over the training set, and query mode.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "nodes/similarity.hpp"
#include "pipelines/train.hpp"

namespace gaitflow {

enum class Protocol { FullCycle, Subseq, SubseqAll };
const char* protocol_name(Protocol p);
Protocol parse_protocol(const std::string& s);  // throws UsageError

enum class PcaScope { Global, Fold };

/// What a test leaves out of the models it is scored against.
enum class Holdout {
  Cycle,  ///< the tested cycle only (the paper's protocol)
  Trial,  ///< every cycle of the tested cycle's trial: sibling cycles of one recording are nearly
          ///< identical, so this estimates how well a *new recording* of the person is named
};
const char* holdout_name(Holdout h);
Holdout parse_holdout(const std::string& s);
const char* pca_scope_name(PcaScope p);
PcaScope parse_pca_scope(const std::string& s);

struct IdentifyParams {
  Protocol protocol = Protocol::FullCycle;
  double alpha = 1.0;       ///< direction weight
  int d = 10;               ///< subsequence / direction window
  int repeats = 10;         ///< R (subseq)
  std::uint64_t seed = 1;   ///< subseq draws
  Covariance covariance = Covariance::Pca;
  PcaScope pca_scope = PcaScope::Global;
  Holdout holdout = Holdout::Cycle;
  std::vector<int> exclude{55};  ///< subjects left out of the protocols (SPEC: S55)
  void validate(int F) const;    ///< throws UsageError
};

struct IdentifyOptions {
  std::string store;
  SyncParams sync;      ///< scope is forced to `subject`
  ModelOptions model;   ///< model.d is set from params.d
  IdentifyParams params;
  int threads = 0;
};

/// One test: a full cycle, or one window of a test cycle (subseq).
struct TestOutcome {
  std::int32_t true_subject = 0, predicted = 0;
  std::int64_t cycle = -1;   ///< row of /cycles
  std::int32_t repeat = 0;   ///< repetition (subseq), 0 otherwise
  std::int32_t window = -1;  ///< first posture of the window (subseq), -1 for full cycles
  double score = 0;          ///< best log similarity
};

struct IdentifyResult {
  std::string key;
  std::vector<std::int32_t> subjects;  ///< eligible subjects (rows/columns of the confusion)
  RowMatrix confusion;                 ///< [S, S] percent, rows = true subject
  double accuracy = 0;                 ///< fraction of tests correct
  double mean_class_accuracy = 0;      ///< mean of the confusion's diagonal / 100
  std::vector<TestOutcome> tests;
  double seconds = 0;
  IdentifyParams params;   ///< what made it
  SyncParams sync;         ///< resolved (F set)
  std::string sync_key;
};

/// `/identify/<key>` of a parameter set.
std::string identify_key(const std::string& sync_key, const IdentifyParams& p);

/// Runs a protocol (reusing or running the subject-scope sync it needs) and, when `write`, writes
/// /identify/<key> (replacing an older group of the same key).
IdentifyResult run_identify(const IdentifyOptions& opt, bool write = true);

/// Writes results as /identify/<key> groups in one atomic store update.
void write_identify_results(const std::string& store, const std::vector<IdentifyResult>& results);

/// The same protocol computed naively: every left-out model learnt by a full re-synchronisation
/// of its reduced set (all pairs recomputed). For tests of the fast leave-one-out.
IdentifyResult run_identify_naive(const IdentifyOptions& opt);

/// Query mode: new trials named against the per-subject models of the whole training set.
struct QueryOptions {
  std::string store;
  std::vector<std::string> paths;  ///< files or directories
  Format format = Format::Auto;
  SyncParams sync;
  ModelOptions model;
  IdentifyParams params;           ///< alpha, d, covariance are used
  bool has_reject = false;
  double reject_below = 0;
  int threads = 0;
};
struct QueryCycle {
  std::string trial;
  std::int64_t start = 0, stop = 0;
  std::string predicted;  ///< "SS" or "unknown"
  double score = 0;
};
struct QueryTrial {
  std::string trial, predicted;
  std::map<std::string, int> votes;
};
struct QueryResult {
  std::vector<QueryCycle> cycles;
  std::vector<QueryTrial> trials;
};
QueryResult run_query(const QueryOptions& opt);

}  // namespace gaitflow
