#pragma once
#include <filesystem>
#include <string>
#include <vector>

namespace gaitflow {

class Store;
struct SweepTable;

/// `gaitflow export --csv DIR`: tidy tables (docs/outputs.md), one CSV per table, for store path
/// `what` ("/" or "" = everything; a group such as cycles, postures, pca, trials, sync, models,
/// analysis, identify, sweeps, augment; or a result group /sync/<key>, ... or anything inside it,
/// which exports that result's tables). Columns are named (trial, cycle, subject, frame or phase,
/// hip_x ... right_forearm_z, pc1 ...), cycles are named by trial and index within the trial,
/// subjects by name; numbers round-trip exactly. Returns the files written.
std::vector<std::string> export_tables(const std::string& store, const std::string& what, const std::string& dir);

/// The gait tables (`--what gait`, part of everything): gait_events, gait_strides, gait_trials,
/// gait_agreement and, when some trial has file events, gait_file_events (docs/outputs.md).
/// Returns the files written under `dir`.
std::vector<std::string> export_gait_tables(const Store& store, const std::filesystem::path& dir);

/// `gaitflow export --raw`: every dataset under store path `what` as it is stored, one CSV per
/// dataset named after its path. Rank-1 datasets are one column; rank-2 are a table (columns
/// c0, c1, ...); higher ranks are flattened to rows with their leading indices as the first
/// columns (i0, i1, ...). Returns the files written.
std::vector<std::string> export_raw(const std::string& store, const std::string& what, const std::string& dir);

/// `gaitflow export --format trc`: one OpenSim TRC marker file per trial (`trials`, empty = all),
/// the 15 joints (and left/right heel and toe where the store has feet) in metres, Y up, as
/// stored: header PathFileType 4, DataRate, CameraRate, NumFrames, NumMarkers, Units m,
/// OrigDataRate, OrigDataStartFrame, OrigNumFrames; then Frame# (from 1), Time, X/Y/Z per
/// marker; a missing value is an empty field. Returns the files written.
std::vector<std::string> export_trc(const std::string& store, const std::vector<std::string>& trials,
                                    const std::string& dir);
/// `gaitflow export --format mot`: one OpenSim motion file per trial: the sagittal joint angles
/// of every frame (nodes/joint_angles.hpp, the heading of the whole trial), header name,
/// version=1, nRows, nColumns, inDegrees=yes, endheader; columns time and the angles (ankles only
/// where the trial has feet); a missing value is NaN. Returns the files written.
std::vector<std::string> export_mot(const std::string& store, const std::vector<std::string>& trials,
                                    const std::string& dir);

/// `what` ("cycles", "/sync/", "" = "/") as an absolute store path without a trailing '/';
/// throws UsageError when the store has nothing there.
std::string export_path(const Store& store, const std::string& what);

/// Writes one stored sweep table as `file`: a `name` column (sweep_row_names), then its columns
/// (the point's parameters, accuracies, ..., identify_key as the id). Returns the file.
std::string write_sweep_table(const Store& store, const SweepTable& table, const std::filesystem::path& file);

}  // namespace gaitflow
