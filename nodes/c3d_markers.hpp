#pragma once
// Marker sets of C3D files: which markers make each joint of the body model (method.md §1).
//
// Built in. Auto-detected (the first whose markers the file has all of): "CMU", then "Plug-in
// Gait" (SPEC §1 fixes the CMU joints); "CMU anatomical" by name, or first with the name
// "anatomical" (the default of the cross-format tools compare-formats and ingest-xformat):
//  - "CMU anatomical" (issue 17; `--markers cmu-anatomical`): joint
//    centres from the landmarks (nodes/c3d_joint_centres.hpp): hips by Harrington et al. (2007)
//    on LFWT/RFWT (ASIS) and LBWT/RBWT (PSIS); shoulders 17% of the biacromial width below
//    LSHO/RSHO in the ISB thorax frame of C7, CLAV, STRN, T10 (Rab et al. 2002); elbows, knees,
//    ankles medial of LELB/LKNE/LANK by half a fixed joint width plus the marker radius; wrists
//    palmar of mid(LWRA, LWRB) / mid(RWRA, RWRB) (Plug-in Gait's rule); head =
//    mean(LFHD, RFHD, LBHD, RBHD);
//  - "CMU" (SPEC §1: the joints as the markers; `--markers cmu`): head = mean(LFHD, RFHD), shoulders
//    LSHO/RSHO, elbows LELB/RELB, wrists mean(LWRA, LWRB) / mean(RWRA, RWRB), hips
//    mean(LFWT, LBWT) / mean(RFWT, RBWT), knees LKNE/RKNE, ankles LANK/RANK;
//  - "Plug-in Gait" (Vicon's lower/full-body model): the same markers except the hips, which
//    are hip joint centres predicted from the pelvis markers LASI, RASI and LPSI + RPSI (or SACR)
//    by the Harrington et al. (2007) regression (hip_joint_centres() below).
// Both sets take the feet (Joints::feet) from LHEE, LTOE, RHEE, RTOE where the file has all
// four; a file without them has no feet. A user map (read_marker_map, `ingest --markers FILE`;
// format in docs/data.md) names the markers of every joint instead.
//
// Labels are compared in upper case with any "subject:" prefix stripped.
#include <Eigen/Core>
#include <array>
#include <string>
#include <vector>

#include "engine/messages.hpp"

namespace gaitflow {

struct MarkerSet {
  std::string name;  ///< "CMU", "Plug-in Gait", or the map file's "name" (else its path)
  /// Per joint (0-based body-model index): the markers whose mean it is. Empty for the pelvis
  /// and the neck (derived) and, with hip_regression, for both hips.
  std::array<std::vector<std::string>, kJoints> joints;
  /// Hips by hip_joint_centres() from left/right ASIS and the posterior pelvis markers (the first
  /// of `posterior` whose markers the file has all of; their mean is the mid-PSIS point).
  bool hip_regression = false;
  std::string left_asis = "LASI", right_asis = "RASI";
  std::vector<std::vector<std::string>> posterior{{"LPSI", "RPSI"}, {"SACR"}};
  /// Left heel, left toe, right heel, right toe (one marker each); used when all four exist
  /// (`feet_required`: a file without them is an error, as a user map asks).
  std::array<std::string, 4> feet{"LHEE", "LTOE", "RHEE", "RTOE"};
  bool feet_required = false;
  /// "CMU anatomical": shoulders, elbows, knees and ankles moved from the lateral markers to the
  /// joint centres (c3d_joint_centres.hpp); needs hip_regression and the four thorax markers.
  bool anatomical = false;
  std::array<std::string, 4> thorax{"C7", "CLAV", "STRN", "T10"};  ///< C7, IJ, PX, T8 stand-in
  double shoulder_fraction = 0.17;  ///< Rab et al. (2002): of |RSHO - LSHO|, below the acromion
  /// Marker to joint centre, metres: half a joint width (thickness at the wrist) + the marker
  /// radius (7 mm). Widths are adult means (knee 100 mm, ankle 70 mm, elbow 70 mm, wrist
  /// thickness 40 mm), not fitted to any trial; Plug-in Gait measures them per subject.
  double knee_offset = 0.057, ankle_offset = 0.042, elbow_offset = 0.042, wrist_offset = 0.027;
};

const MarkerSet& cmu_marker_set();
const MarkerSet& cmu_anatomical_marker_set();
const MarkerSet& plugin_gait_marker_set();

/// A built-in set by name (case-insensitive): "cmu-anatomical", "cmu" (SPEC §1's set),
/// "plugin-gait"; nullptr for any other name (also for "anatomical": see
/// anatomical_detection()).
const MarkerSet* builtin_marker_set(const std::string& name);
/// The marker-set name "anatomical" (case-insensitive): detect CMU anatomical, then CMU, then
/// Plug-in Gait.
bool is_anatomical_detection(const std::string& name);
/// The candidates of that detection, in order.
std::vector<const MarkerSet*> anatomical_detection();

/// Reads a user marker map (JSON, docs/data.md). Throws InputError (exit 2) naming the file for a
/// malformed map, an unknown joint name or a joint without markers.
MarkerSet read_marker_map(const std::string& path);
/// The same for map text already in memory (`name` is the file named in errors).
MarkerSet parse_marker_map(const std::string& text, const std::string& name);

/// Point indices of a marker set in one file.
struct ResolvedMarkers {
  const MarkerSet* set = nullptr;
  std::array<std::vector<std::size_t>, kJoints> joints;  ///< points averaged per joint
  std::size_t lasi = 0, rasi = 0;                         ///< hip_regression only
  std::vector<std::size_t> posterior;                     ///< hip_regression only
  std::array<std::size_t, 4> thorax{};                    ///< anatomical only
  bool has_feet = false;
  std::array<std::size_t, 4> feet{};
  /// Every point used, ascending, without repeats.
  std::vector<std::size_t> used() const;
};

/// Finds the markers of `set` (nullptr: auto-detect CMU, then Plug-in Gait) among the file's
/// `labels` (as stored). Throws DataError (exit 3) naming the file, the markers it has, and for
/// each candidate set the markers it lacks.
ResolvedMarkers resolve_markers(const std::vector<std::string>& labels, const MarkerSet* set, const std::string& file);
/// The same among `candidates`, the first that fits (nullptr entries are not allowed).
ResolvedMarkers resolve_markers_among(const std::vector<std::string>& labels,
                                      const std::vector<const MarkerSet*>& candidates, const std::string& file);

/// Left and right hip joint centres by Harrington et al. (2007), J Biomech 40:595-602, the
/// regression on pelvic width PW = |RASI − LASI| and depth PD (mid-ASIS to mid-PSIS along the
/// pelvis's anterior axis), in the pelvis frame of the ISB (origin mid-ASIS; z from LASI to RASI;
/// x anterior, in the plane of the ASISs and mid-PSIS; y = z × x, superior):
///   x = −0.24 PD − 9.9 mm, y = −0.30 PW − 10.9 mm, z = ±(0.33 PW + 7.3) mm (+ right).
/// Inputs and outputs in metres, any proper world frame. NaN in, NaN out.
std::array<Eigen::Vector3d, 2> hip_joint_centres(const Eigen::Vector3d& lasi, const Eigen::Vector3d& rasi,
                                                 const Eigen::Vector3d& mid_psis);

}  // namespace gaitflow
