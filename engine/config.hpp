#pragma once
// Configuration shared by the commands: where the CMU data is, which trials make a set.
#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include "engine/messages.hpp"

namespace gaitflow {

/// Data directory: `cli_value` if non-empty, else $GAITFLOW_DATA, else `data/cmu` under the
/// current directory, else `../shared/data/cmu`. Throws UsageError naming every place tried
/// when none holds an `asfamc/` (or `bvh/`, `c3d/`) folder.
std::string resolve_data_dir(const std::string& cli_value);

/// The shortest decimal text that reads back as exactly `v` ("0.05", "1e-07", "40"; integers
/// without a point). The store's group keys print mu and alpha with it, so that two different
/// values never share a key (and a result computed for one is never reused for the other).
std::string key_number(double v);

/// A count from the environment: variable `name` when set (a whole number >= 1; UsageError
/// otherwise), else `fallback`. For the sizes of the streamed commands' slices (tests force tiny
/// ones: GAITFLOW_AUGMENT_CHUNK, GAITFLOW_SYNC_SLICE_ROWS, GAITFLOW_SYNC_BLOCK).
std::size_t env_count(const char* name, std::size_t fallback);

/// The items between the separators, empty ones kept: "a,,b" -> {"a", "", "b"}, "" -> {""}.
std::vector<std::string> split(const std::string& s, char sep = ',');

/// A subject's name in the store and in reports: its number with at least two digits ("07").
std::string subject_name(int subject);

/// The paper's training set (method.md §1): 67 trial ids "SS_TT".
const std::vector<std::string>& paper_trials();

/// Trial ids for a `--trials` value: "paper", "all" (every trial found in `data_dir`) or a comma
/// list of SS_TT ids. Throws UsageError on a malformed id.
std::vector<std::string> select_trials(const std::string& value, const std::string& data_dir);

/// The files for trial `id` in `data_dir` (layout of SOURCES.md: asfamc/SS/SS.asf + SS_TT.amc,
/// bvh/SS/SS_TT.bvh, c3d/SS/SS_TT.c3d). Format::Auto prefers AMC, then BVH, then C3D.
/// Throws DataError when no file of the requested format exists.
TrialSpec locate_trial(const std::string& id, const std::string& data_dir, Format format);
/// The same, or nothing when no file of the requested format exists.
std::optional<TrialSpec> find_trial(const std::string& id, const std::string& data_dir, Format format);
/// The paths find_trial looks at for `id` (AMC: the .amc and its subject's .asf).
std::vector<std::string> trial_paths_tried(const std::string& id, const std::string& data_dir, Format format);
/// Every trial of `ids` at once. When some are missing: a DataError listing all of them with the
/// paths tried, or, with `skip_missing` (and at least one found), the trials found; `skipped` (if
/// given) receives the missing ids either way.
std::vector<TrialSpec> locate_trials(const std::vector<std::string>& ids, const std::string& data_dir, Format format,
                                     bool skip_missing, std::vector<std::string>* skipped = nullptr);

/// A trial given as a path to a file (query mode): format from the extension unless `format`
/// says otherwise; AMC takes the ASF beside it (SS.asf from "SS_TT.amc", else the only .asf).
TrialSpec trial_from_path(const std::string& path, Format format);

}  // namespace gaitflow
