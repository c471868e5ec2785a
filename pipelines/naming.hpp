#pragma once
// Names people can read for what gaitflow prints and exports (docs/outputs.md, "Names"): a cycle
// is "35_14 cycle 0 (frames 16–149)", never a bare row of /cycles; a stored result is named by its
// parameters ("fullcycle b10 D40 mu0.05 alpha1"), its store key kept only as an id. Every command,
// the text reports and the CSV export name things through these functions.
#include <cstdint>
#include <set>
#include <string>
#include <vector>

#include "pipelines/identify.hpp"

namespace gaitflow {

struct CycleLabels;

/// For every row of /cycles: its index among the kept cycles of its trial (the k of "SS_TT:k").
std::vector<int> cycles_in_trial(const CycleLabels& labels);

/// "35_14 cycle 0 (frames 16–149)": the trial, the cycle's index within it, and its first and last
/// frame (0-based, inclusive: the last is /cycles/stop − 1; stop is the first frame of the next).
std::string cycle_name(const std::string& trial, int k, std::int64_t start, std::int64_t stop);
/// The name of row `row` of /cycles (throws std::out_of_range for a row outside it).
std::string cycle_name(const CycleLabels& labels, std::int64_t row);

/// The short name of an identification result by its parameters: the protocol, then always
/// b, D, mu and alpha, then each other parameter that differs from its default (d, boundary,
/// covariance, pca_scope, holdout, R, K, seed, ends, excluded subjects), and any parameter named in
/// `shown` whatever its value ("F" for F, "d", "b", ...: a sweep shows every parameter its grid
/// varies). E.g. "fullcycle b10 D40 mu0.05 alpha1", "subseq b10 D40 mu0.05 alpha0 d5 cov-model R5".
std::string result_name(const IdentifyParams& p, const SyncParams& sync, ModelEnds ends = ModelEnds::Periodic,
                        const std::set<std::string>& shown = {});
/// The name of a result (its models' ends read from its key).
std::string result_name(const IdentifyResult& r);
/// The name of a stored /identify/<key> group (from its attributes).
std::string stored_result_name(const Store& store, const std::string& identify_key);

/// The short name of a sweep table: "<protocol> sweep <grid>", e.g. "fullcycle sweep mu=0,0.05 D=20,40".
std::string sweep_name(const std::string& protocol, const std::string& grid);

struct SweepTable;
/// The name of each row of a stored sweep table: result_name of the row's parameters, showing
/// every parameter the table varies (so the names of one table differ from each other).
std::vector<std::string> sweep_row_names(const Store& store, const SweepTable& table);

}  // namespace gaitflow
