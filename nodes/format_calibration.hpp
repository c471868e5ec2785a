#pragma once
// A format calibration learned from paired readings (issue 17; method.md "Cross-format
// alignment"): constant per-joint offsets, in a body frame, that take a second-format reading's
// joints (C3D, after its marker set) to where the AMC skeleton puts them, estimated on trials
// that have both files and applied to *other subjects'* readings only.
//
// Body frame at each frame (from the reading's own joints, so it exists in every format):
// z = unit(right hip − left hip), y = the pelvis-to-neck direction made orthogonal to z, x = y × z
// (anterior); a distal joint's offset is in its limb's frame instead (elbow: upper arm, wrist:
// forearm, knee: thigh, ankle: shank; y along the limb towards its proximal joint, z the body's
// right axis made orthogonal to it). Learning, per paired trial: the second reading is registered
// onto the AMC's by one rigid motion (a yaw about the vertical fitted to the 13 measured joints
// over all frames, least squares, and the translation that puts the pelvis on the pelvis: a shift
// common to all joints is a translation, not an offset), then offset_j = mean over frames of
// frame_jᵀ · (AMC_j − reading_j); the register-and-average step is repeated three times with the
// offsets applied, and the trials' offsets are averaged. The pelvis and neck stay derived
// (complete_derived_joints).
//
// Honesty: the file holds the offsets from every trial (`all`, for subjects not in it) and, per
// subject it was learned from, the offsets learned without that subject (`without`);
// offsets_for() gives a reading of subject s `without[s]`, never offsets that saw s.
#include <Eigen/Core>
#include <array>
#include <map>
#include <string>
#include <vector>

#include "engine/messages.hpp"

namespace gaitflow {

struct JointOffsets {
  std::array<Eigen::Vector3d, kJoints> offset{};  ///< metres, body frame (x anterior, y up, z right)
  std::vector<std::string> trials;                ///< learned from
};

struct FormatCalibration {
  std::string format = "c3d";  ///< the format it corrects
  std::string markers;         ///< the marker set it was learned with ("" = detected)
  JointOffsets all;
  std::map<std::string, JointOffsets> without;  ///< subject (e.g. "07") -> learned from the others
};

/// One paired trial: its AMC reading and the other format's.
struct PairedReading {
  std::string trial, subject;
  const Joints* amc = nullptr;
  const Joints* other = nullptr;
};

/// Offsets from the given pairs (averaged over them). Throws DataError without a pair with
/// finite frames.
JointOffsets learn_joint_offsets(const std::vector<PairedReading>& pairs);
/// `all` from every pair, `without[s]` for each subject s from the pairs of the other subjects
/// (absent when no other subject is paired).
FormatCalibration learn_format_calibration(const std::vector<PairedReading>& pairs);

/// Adds the offsets to `j`'s measured joints (body frame of each frame), then re-derives the
/// pelvis and neck.
void apply_joint_offsets(Joints& j, const JointOffsets& o);

/// The offsets for a reading of `subject`: `without[subject]` when the calibration was learned
/// from that subject, else `all`. Throws UsageError naming `file` when it was learned from that
/// subject only (no offsets without it).
const JointOffsets& offsets_for(const FormatCalibration& c, const std::string& subject, const std::string& file);

std::string format_calibration_json(const FormatCalibration& c);
/// Throws InputError naming `path` for a malformed file.
FormatCalibration read_format_calibration(const std::string& path);
FormatCalibration parse_format_calibration(const std::string& text, const std::string& name);

}  // namespace gaitflow
